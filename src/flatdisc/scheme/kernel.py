"""The fused, generated step of the lifted scheme for one pair (A_h, B_h):

    z = Φ(ξ);  w = A_h z + B_h v;  ξ⁺ = Φ⁻¹(w) (closed form);  ok = guards ∧ Φ(ξ⁺) ≈ w

as one straight-line function (CSE'd) for NumPy batches and for single float points.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import sympy as sp

from ..errors import InputError
from .codegen import Program
from .tolerances import DENOMINATOR_MIN, ROUND_TRIP_TOL

if TYPE_CHECKING:
    from .coordinates import Coordinates


def linear_text(M: np.ndarray, N: np.ndarray, z: Sequence[str], v: Sequence[str]) -> list[str]:
    """Rows of M z + N v as sums of products with exact float literals (zeros skipped)."""
    rows = []
    for i in range(M.shape[0]):
        terms = []
        for coef, name in [*zip(M[i], z, strict=True), *zip(N[i], v, strict=True)]:
            if coef == 0.0:
                continue
            terms.append(name if coef == 1.0 else f"{float(coef)!r}*{name}")
        rows.append(" + ".join(terms) if terms else "0.0")
    return rows


class StepKernel:
    """One generated function for a step of the lifted scheme (CSE'd, straight-line):

        z = Φ(ξ);  w = A_h z + B_h v;  ξ⁺ = Φ⁻¹(w) (closed form);  ok = guards ∧ Φ(ξ⁺) ≈ w

    compiled for NumPy (a batch, no Python loop over it) and for floats (one point). The
    acceptance test is that of :class:`PhiInverse` (discriminants ≥ 0, |denominators| >
    :data:`~.tolerances.DENOMINATOR_MIN`, round trip ‖Φ(ξ⁺) − w‖∞ ≤
    :data:`~.tolerances.ROUND_TRIP_TOL`·(1 + ‖w‖∞)); samples it rejects are recomputed by
    :class:`PhiInverse` for their codes. With a Newton inverse only z ↦ w is fused.
    """

    def __init__(self, coords: Coordinates, A_h: np.ndarray, B_h: np.ndarray, v: Sequence[sp.Symbol]) -> None:
        xi, v = list(coords.xi), list(v)
        n, m = len(xi), len(v)
        phi = list(coords.phi_fn.exprs)
        self.n, self.m = n, m
        self.closed = coords.inverse.closed_form is not None
        prog = Program("flatdisc_step", [*xi, *v])
        zs = [sp.Symbol(f"_z{i}") for i in range(n)]
        ws = [sp.Symbol(f"_w{i}") for i in range(n)]
        for i in range(n):
            prog.local(zs[i], f"_z{i}")
            prog.local(ws[i], f"_w{i}")
        prog.assign(zs, phi)
        zn, vn = [f"_z{i}" for i in range(n)], [prog.name_of(s) for s in v]
        lin = [f"_w{i} = {row}" for i, row in enumerate(linear_text(A_h, B_h, zn, vn))]
        prog.text(lin, lin)
        wn = [f"_w{i}" for i in range(n)]
        self._linear = prog.compile("numpy", wn)
        self._linear_point = prog.compile("math", wn)
        if not self.closed:
            return
        cf = coords.inverse.closed_form
        to_w = dict(zip(coords.z_syms, ws, strict=True))
        ss = [sp.Symbol(f"_s{i}") for i in range(n)]
        gs = [sp.Symbol(f"_g{j}") for j in range(len(cf.guards))]
        rs = [sp.Symbol(f"_r{i}") for i in range(n)]
        for group, name in ((ss, "_s"), (gs, "_g"), (rs, "_r")):
            for i, sym in enumerate(group):
                prog.local(sym, f"{name}{i}")
        prog.assign([*ss, *gs], [e.xreplace(to_w) for e in (*cf.numeric, *(g.expr for g in cf.guards))])
        prog.assign(rs, [e.xreplace(dict(zip(xi, ss, strict=True))) for e in phi])
        np_tests, py_tests = [], []
        for j, g in enumerate(cf.guards):
            if g.kind == "nonnegative":
                np_tests.append(f"(_g{j} >= 0.0)")
                py_tests.append(f"(_g{j} >= 0.0)")
            else:
                np_tests.append(f"(numpy.abs(_g{j}) > {DENOMINATOR_MIN!r})")
                py_tests.append(f"(abs(_g{j}) > {DENOMINATOR_MIN!r})")

        def nested_max(items: list[str]) -> str:
            out = items[0]
            for it in items[1:]:
                out = f"numpy.maximum({out}, {it})"
            return out

        np_lines = [
            f"_scale = 1.0 + {nested_max([f'numpy.abs(_w{i})' for i in range(n)])}",
            f"_res = {nested_max([f'numpy.abs(_r{i} - _w{i})' for i in range(n)])}",
            "_ok = " + " & ".join([*np_tests, f"(_res <= {ROUND_TRIP_TOL!r}*_scale)"]),
        ]
        py_lines = [
            f"_tol = {ROUND_TRIP_TOL!r}*(1.0 + max({', '.join(f'abs(_w{i})' for i in range(n))}))",
            "_ok = " + " and ".join([*py_tests, *(f"(abs(_r{i} - _w{i}) <= _tol)" for i in range(n))]),
        ]
        prog.text(np_lines, py_lines)
        outs = [*(f"_s{i}" for i in range(n)), "_ok"]
        self._batch = prog.compile("numpy", outs)
        self._point = prog.compile("math", outs)
        self.source = self._batch.source

    @staticmethod
    def _columns(a: np.ndarray, k: int, what: str) -> list[np.ndarray]:
        if a.shape[-1:] != (k,):
            raise InputError(f"step: {what} with last axis {a.shape[-1:]} where {k} was expected")
        return [a[..., j] for j in range(k)]

    def point(self, xi, v) -> np.ndarray | None:
        """ξ⁺ at one point (1-D float arrays), or None if it is rejected or cannot be
        evaluated with floats (the caller then takes the batched path)."""
        if not (
            isinstance(xi, np.ndarray)
            and isinstance(v, np.ndarray)
            and xi.shape == (self.n,)
            and v.shape == (self.m,)
            and xi.dtype == np.float64
            and v.dtype == np.float64
        ):
            return None
        try:
            out = self._point(*xi.tolist(), *v.tolist())
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):
            return None
        if out[-1] is not True:
            return None
        return np.array(out[:-1], dtype=float)

    def _evaluate(self, fn, xi: np.ndarray, v: np.ndarray) -> tuple[tuple[int, ...], list]:
        """(batch shape, the output columns) of a generated batch function at (ξ, v)."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        cols = self._columns(xi, self.n, "ξ") + self._columns(v, self.m, "v")
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return np.broadcast_shapes(xi.shape[:-1], v.shape[:-1]), list(fn(*cols))

    def _stacked(self, batch: tuple[int, ...], columns: list) -> np.ndarray:
        out = np.empty(batch + (self.n,))
        for j, col in enumerate(columns):
            out[..., j] = col
        return out

    def batch(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ξ⁺, ok) for a batch; rejected samples hold whatever the formulas gave."""
        batch, (*sol, ok) = self._evaluate(self._batch, xi, v)
        return self._stacked(batch, sol), np.array(np.broadcast_to(ok, batch), dtype=bool)

    def linear_point(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """w = A_h Φ(ξ) + B_h v at one point on floats, or None (then :meth:`linear`)."""
        if not (xi.shape == (self.n,) and v.shape == (self.m,) and xi.dtype == v.dtype == np.float64):
            return None
        try:
            return np.array(self._linear_point(*xi.tolist(), *v.tolist()), dtype=float)
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):
            return None

    def linear(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """w = A_h Φ(ξ) + B_h v for a batch (or one point)."""
        return self._stacked(*self._evaluate(self._linear, xi, v))
