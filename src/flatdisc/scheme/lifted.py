"""The lifted, flatness-preserving scheme (the Theorem's part (ii)).

With z = Φ(ξ) and Λ_h: z⁺ = A_h z + B_h v from a map D',

    F_h(ξ, v) = Φ⁻¹(A_h Φ(ξ) + B_h v),

so Φ(F_h(ξ, v)) = A_h Φ(ξ) + B_h v holds to rounding and the discrete system is
difference flat with flat outputs L_h Φ. The lifted map on the extended state space is

    D(ξ, ν) = (Φ⁻¹ × Φ⁻¹)(D'(Φ(ξ), DΦ(ξ) ν)).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import numpy as np
import sympy as sp

from ..certificate.verify import VerifiedCertificate
from ..errors import ChartError
from ..maps.base import DiscretizationMap
from .baselines import RK4, Euler
from .codegen import Program, VectorFunction
from .inverse import PhiInverse, solve_closed_form
from .linear_scheme import LinearScheme, discretize_linear


def full_operating_point(vc: VerifiedCertificate, point: Sequence[float] | None) -> tuple[float, ...] | None:
    """An operating point of ξ = (x, y); a point of x alone is completed with y = 0."""
    if point is None:
        point = vc.system.operating_point
    if point is None:
        return None
    point = tuple(float(p) for p in point)
    n, r = vc.system.n, len(vc.certificate.compensator_states)
    if len(point) == n:
        point = point + (0.0,) * r
    if len(point) != n + r:
        raise ValueError(f"operating point has {len(point)} entries; expected {n} (x) or {n + r} (x, y)")
    return point


class DiscreteModel:
    """ξ⁺ = F_h(ξ, v) for a verified certificate, a map and a step h, with compiled numerics.

    Arrays have the components on the last axis and any leading axes as a batch.
    """

    def __init__(
        self,
        vc: VerifiedCertificate,
        dmap: DiscretizationMap,
        h: float,
        *,
        operating_point: Sequence[float] | None = None,
        inverse: str = "auto",
    ) -> None:
        if inverse not in ("auto", "closed-form", "newton"):
            raise ValueError(f"inverse must be 'auto', 'closed-form' or 'newton', not {inverse!r}")
        self.certificate = vc
        values = vc.system.parameter_values()
        A, B = vc.numeric_AB()
        self.linear: LinearScheme = discretize_linear(A, B, h, dmap, reference_rows=vc.structure.L)
        self.h = self.linear.h
        self.map = dmap
        xi, v = vc.xi, vc.v
        self.n_xi, self.n_v, self.n_u = len(xi), len(v), vc.system.m
        self.z_syms = sp.symbols(f"z1:{self.n_xi + 1}", real=True)
        phi = [p.subs(values) for p in vc.phi]
        D = sp.Matrix(phi).jacobian(xi)
        self.phi_fn = VectorFunction([xi], phi, name="phi")
        self.jac_fn = VectorFunction([xi], list(D), name="dphi")
        self.F_fn = VectorFunction([xi, v], [e.subs(values) for e in vc.F], name="F")
        psi = [e.subs(values) for e in vc.psi]
        self.psi_fn = VectorFunction([xi, v], psi, name="psi")
        dens = sorted({sp.denom(sp.together(e)) for e in psi} - {sp.Integer(1)}, key=sp.default_sort_key)
        dens = [d for d in dens if not d.is_number]
        self._psi_den = VectorFunction([xi, v], dens, name="psi_den") if dens else None
        self._psi_den_text = [sp.sstr(d) for d in dens]
        self.flat_fn = VectorFunction([xi], [e.subs(values) for e in vc.flat_outputs], name="flat_outputs")
        self.operating_point = full_operating_point(vc, operating_point)
        closed = None
        if inverse != "newton":
            closed = solve_closed_form(phi, xi, self.z_syms, self.operating_point)
            if closed is None and inverse == "closed-form":
                raise ValueError("no closed-form inverse of Φ on the branch through the operating point")
        self.inverse = PhiInverse(self.phi_fn, self.jac_fn, self.z_syms, closed)

    def with_scheme(self, dmap: DiscretizationMap | None = None, h: float | None = None) -> DiscreteModel:
        """The same compiled model with another map and/or step (no recompilation)."""
        other = copy.copy(self)
        other.map = self.map if dmap is None else dmap
        A, B = self.linear.A, self.linear.B
        ref = self.certificate.structure.L
        other.linear = discretize_linear(A, B, self.h if h is None else h, other.map, reference_rows=ref)
        other.h = other.linear.h
        return other

    # -- coordinates -------------------------------------------------------------------
    def phi(self, xi: np.ndarray) -> np.ndarray:
        """z = Φ(ξ)."""
        return self.phi_fn(xi)

    def jacobian(self, xi: np.ndarray) -> np.ndarray:
        """DΦ(ξ), shape (…, n, n)."""
        xi = np.asarray(xi, dtype=float)
        return self.jac_fn(xi).reshape(xi.shape[:-1] + (self.n_xi, self.n_xi))

    def flat_outputs(self, xi: np.ndarray) -> np.ndarray:
        """The continuous flat outputs L·Φ(ξ)."""
        return self.flat_fn(xi)

    def discrete_flat_outputs(self, xi: np.ndarray) -> np.ndarray:
        """The flat outputs L_h·Φ(ξ) of the discrete system."""
        return self.phi(xi) @ self.linear.structure.L.T

    # -- dynamics ----------------------------------------------------------------------
    def F(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The extended vector field F(ξ, v)."""
        return self.F_fn(xi, v)

    def step_kernel(self) -> StepKernel:
        """The fused generated step Φ → A_hΦ + B_hv → Φ⁻¹ for this (A_h, B_h), built once."""
        key = (self.linear.A_h.tobytes(), self.linear.B_h.tobytes())
        cache = self.__dict__.setdefault("_kernels", {})
        if key not in cache:
            cache[key] = StepKernel(self)
        return cache[key]

    def _step_slow(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z_next = self.linear.step(self.phi(xi), np.asarray(v, dtype=float))
        out, ok, code = self.inverse.solve(z_next, xi)
        return out, ok, self.inverse.reasons(code, z_next, xi)

    def step_masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F_h(ξ, v), ok, reason) per sample; failed samples hold NaN."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        kern = self.step_kernel()
        if kern.closed:
            out, ok = kern.batch(xi, v)
            reason = np.full(ok.shape, "", dtype=object)
            if not ok.all():
                # the failed samples again through the reference path, for their reasons
                bad = ~ok
                xb = np.broadcast_to(xi, ok.shape + (self.n_xi,))[bad]
                vb = np.broadcast_to(v, ok.shape + (self.n_v,))[bad]
                out_b, ok_b, reason_b = self._step_slow(xb, vb)
                out[bad], ok[bad], reason[bad] = out_b, ok_b, reason_b
            return out, ok, reason
        w = kern.linear_point(xi, v)
        z_next = kern.linear(xi, v) if w is None else w
        out, ok, code = self.inverse.solve(z_next, xi)
        return out, ok, self.inverse.reasons(code, z_next, xi)

    def step(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """ξ⁺ = F_h(ξ, v); :class:`ChartError` if a sample leaves the chart."""
        kern = self.step_kernel()
        if kern.closed:
            fast = kern.point(xi, v)
            if fast is not None:
                return fast
        out, ok, reason = self.step_masked(xi, v)
        if not ok.all():
            i = int(np.flatnonzero(~ok.reshape(-1))[0])
            raise ChartError(str(reason.reshape(-1)[i]), state=np.asarray(xi, dtype=float).reshape(-1, self.n_xi)[i])
        return out

    def feedback(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """u = ψ(x, y, v); :class:`ChartError` where a denominator of ψ vanishes."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        if xi.shape == (self.n_xi,) and v.shape == (self.n_v,):
            # one point: the scalar code, same tests; anything unusual takes the array path
            vals = xi.tolist() + v.tolist()
            dens = () if self._psi_den is None else self._psi_den.scalar(vals)
            if dens is not None and all(abs(d) > 1e-12 for d in dens):
                u = self.psi_fn.scalar(vals)
                if u is not None and all(math.isfinite(c) for c in u):
                    return np.array(u, dtype=float)
        if self._psi_den is not None:
            den = self._psi_den(xi, v)
            bad = ~(np.abs(den) > 1e-12)
            if bad.any():
                idx = np.argwhere(bad)[0]
                state = xi.reshape(-1, self.n_xi)[0] if xi.ndim == 1 else xi[tuple(idx[:-1])]
                raise ChartError(f"the feedback ψ is singular: {self._psi_den_text[idx[-1]]} = 0", state=state)
        u = self.psi_fn(xi, v)
        if not np.isfinite(u).all():
            raise ChartError("the feedback ψ is not finite", state=xi)
        return u

    def feedback_masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, ok, reason) per sample: u = ψ(x, y, v) where defined; failed samples hold
        NaN and the reason (a vanishing denominator of ψ, or a non-finite value)."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        batch = np.broadcast_shapes(xi.shape[:-1], v.shape[:-1])
        ok = np.ones(batch, dtype=bool)
        reason = np.full(batch, "", dtype=object)
        if self._psi_den is not None:
            bad = ~(np.abs(self._psi_den(xi, v)) > 1e-12)
            for j, text in enumerate(self._psi_den_text):
                fresh = bad[..., j] & ok
                reason[fresh] = f"the feedback ψ is singular: {text} = 0"
                ok &= ~bad[..., j]
        u = self.psi_fn(xi, v)
        fresh = ok & ~np.isfinite(u).all(axis=-1)
        reason[fresh] = "the feedback ψ is not finite"
        ok &= ~fresh
        u[~ok] = np.nan
        return u, ok, reason

    def lifted_map(self, xi: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """D(ξ, ν) = (Φ⁻¹(D'₁(Φ(ξ), DΦ(ξ)ν)), Φ⁻¹(D'₂(Φ(ξ), DΦ(ξ)ν)))."""
        xi = np.asarray(xi, dtype=float)
        z = self.phi(xi)
        rho = np.einsum("...ij,...j->...i", self.jacobian(xi), np.asarray(nu, dtype=float))
        M1, M2 = self.linear.M1, self.linear.M2
        return self.inverse(z + rho @ M1.T, xi), self.inverse(z + rho @ M2.T, xi)

    # -- baselines ---------------------------------------------------------------------
    def euler(self) -> Euler:
        """Explicit Euler of ξ' = F(ξ, v) with the same step."""
        return Euler(self.F_fn, self.h)

    def rk4(self) -> RK4:
        """Classical RK4 of ξ' = F(ξ, v) with the same step."""
        return RK4(self.F_fn, self.h)


def _linear_text(M: np.ndarray, N: np.ndarray, z: Sequence[str], v: Sequence[str]) -> list[str]:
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
    1e-12, round trip ‖Φ(ξ⁺) − w‖∞ ≤ 1e-8 (1 + ‖w‖∞)); samples it rejects are recomputed
    by :class:`PhiInverse` for their reasons. With a Newton inverse only z ↦ w is fused.
    """

    def __init__(self, model: DiscreteModel) -> None:
        n, m = model.n_xi, model.n_v
        vc = model.certificate
        xi, v = list(vc.xi), list(vc.v)
        A_h, B_h = model.linear.A_h, model.linear.B_h
        phi = list(model.phi_fn.exprs)
        self.n, self.m = n, m
        self.closed = model.inverse.closed_form is not None
        prog = Program("flatdisc_step", [*xi, *v])
        zs = [sp.Symbol(f"_z{i}") for i in range(n)]
        ws = [sp.Symbol(f"_w{i}") for i in range(n)]
        for i in range(n):
            prog.local(zs[i], f"_z{i}")
            prog.local(ws[i], f"_w{i}")
        prog.assign(zs, phi)
        zn, vn = [f"_z{i}" for i in range(n)], [prog.name_of(s) for s in v]
        lin = [f"_w{i} = {row}" for i, row in enumerate(_linear_text(A_h, B_h, zn, vn))]
        prog.text(lin, lin)
        wn = [f"_w{i}" for i in range(n)]
        self._linear = prog.compile("numpy", wn)
        self._linear_point = prog.compile("math", wn)
        if not self.closed:
            return
        cf = model.inverse.closed_form
        to_w = dict(zip(model.z_syms, ws, strict=True))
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
                np_tests.append(f"(numpy.abs(_g{j}) > 1e-12)")
                py_tests.append(f"(abs(_g{j}) > 1e-12)")

        def nested_max(items: list[str]) -> str:
            out = items[0]
            for it in items[1:]:
                out = f"numpy.maximum({out}, {it})"
            return out

        np_lines = [
            f"_scale = 1.0 + {nested_max([f'numpy.abs(_w{i})' for i in range(n)])}",
            f"_res = {nested_max([f'numpy.abs(_r{i} - _w{i})' for i in range(n)])}",
            "_ok = " + " & ".join([*np_tests, "(_res <= 1e-8*_scale)"]),
        ]
        py_lines = [
            f"_tol = 1e-8*(1.0 + max({', '.join(f'abs(_w{i})' for i in range(n))}))",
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
            raise ValueError(f"step: {what} with last axis {a.shape[-1:]} where {k} was expected")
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

    def batch(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ξ⁺, ok) for a batch; rejected samples hold whatever the formulas gave."""
        cols = self._columns(xi, self.n, "ξ") + self._columns(v, self.m, "v")
        batch = np.broadcast_shapes(xi.shape[:-1], v.shape[:-1])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            *sol, ok = self._batch(*cols)
        out = np.empty(batch + (self.n,))
        for j, col in enumerate(sol):
            out[..., j] = col
        return out, np.array(np.broadcast_to(ok, batch), dtype=bool)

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
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        cols = self._columns(xi, self.n, "ξ") + self._columns(v, self.m, "v")
        batch = np.broadcast_shapes(xi.shape[:-1], v.shape[:-1])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            w = self._linear(*cols)
        out = np.empty(batch + (self.n,))
        for j, col in enumerate(w):
            out[..., j] = col
        return out


def discretize(
    vc: VerifiedCertificate,
    dmap: DiscretizationMap,
    h: float,
    *,
    operating_point: Sequence[float] | None = None,
    inverse: str = "auto",
) -> DiscreteModel:
    """The flatness-preserving discrete model ξ⁺ = Φ⁻¹(A_h Φ(ξ) + B_h v)."""
    return DiscreteModel(vc, dmap, h, operating_point=operating_point, inverse=inverse)
