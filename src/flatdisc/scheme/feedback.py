"""The flat feedback u = ψ(x, y, v) of a verified certificate, compiled, with its chart
guard: a denominator of ψ that vanishes (|d| ≤ :data:`~.tolerances.DENOMINATOR_MIN`) or a
non-finite value is a chart exit (:attr:`ChartExit.FEEDBACK_SINGULAR`,
:attr:`ChartExit.FEEDBACK_NOT_FINITE`), never a NaN passed on to the plant.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..chart_exit import ChartExit, codes
from ..errors import ChartError
from ..lazy_import import sympy as sp
from .codegen import VectorFunction
from .tolerances import DENOMINATOR_MIN

if TYPE_CHECKING:
    from ..certificate.verify import VerifiedCertificate

_NOT_FINITE = "the feedback ψ is not finite"


class Feedback:
    """u = ψ(ξ, v) with the non-constant denominators of ψ (parameters substituted)."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    def __init__(self, vc: VerifiedCertificate) -> None:
        values = vc.system.parameter_values()
        xi, v = list(vc.xi), list(vc.v)
        self.n_xi, self.n_v = len(xi), len(v)
        psi = [e.subs(values) for e in vc.psi]
        self.psi_fn = VectorFunction([xi, v], psi, name="psi")
        dens = sorted({sp.denom(sp.together(e)) for e in psi} - {sp.Integer(1)}, key=sp.default_sort_key)
        dens = [d for d in dens if not d.is_number]
        self._psi_den = VectorFunction([xi, v], dens, name="psi_den") if dens else None
        self._psi_den_text = [sp.sstr(d) for d in dens]

    def __call__(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """u = ψ(x, y, v); :class:`ChartError` where a denominator of ψ vanishes."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        if xi.shape == (self.n_xi,) and v.shape == (self.n_v,):
            # one point: the scalar code, same tests; anything unusual takes the array path
            vals = xi.tolist() + v.tolist()
            dens = () if self._psi_den is None else self._psi_den.scalar(vals)
            if dens is not None and all(abs(d) > DENOMINATOR_MIN for d in dens):
                u = self.psi_fn.scalar(vals)
                if u is not None and all(math.isfinite(c) for c in u):
                    return np.array(u, dtype=float)
        if self._psi_den is not None:
            den = self._psi_den(xi, v)
            bad = ~(np.abs(den) > DENOMINATOR_MIN)
            if bad.any():
                idx = np.argwhere(bad)[0]
                state = xi.reshape(-1, self.n_xi)[0] if xi.ndim == 1 else xi[tuple(idx[:-1])]
                raise ChartError(self._singular(int(idx[-1])), state=state, code=ChartExit.FEEDBACK_SINGULAR)
        u = self.psi_fn(xi, v)
        if not np.isfinite(u).all():
            raise ChartError(_NOT_FINITE, state=xi, code=ChartExit.FEEDBACK_NOT_FINITE)
        return u

    def _singular(self, j: int) -> str:
        return f"the feedback ψ is singular: {self._psi_den_text[j]} = 0"

    def _bad_denominators(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """|d_j(ξ, v)| ≤ DENOMINATOR_MIN per sample and denominator j (NaN counts as zero)."""
        return ~(np.abs(self._psi_den(xi, v)) > DENOMINATOR_MIN)

    def masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, ok, code) per sample: u = ψ(x, y, v) where defined; failed samples hold
        NaN and their :class:`ChartExit` code (``int8``): ``FEEDBACK_SINGULAR`` where a
        denominator of ψ vanishes, ``FEEDBACK_NOT_FINITE`` where ψ is not finite;
        :meth:`reasons` gives their messages."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        code = codes(np.broadcast_shapes(xi.shape[:-1], v.shape[:-1]))
        if self._psi_den is not None:
            code[self._bad_denominators(xi, v).any(axis=-1)] = ChartExit.FEEDBACK_SINGULAR
        u = self.psi_fn(xi, v)
        code[(code == ChartExit.OK) & ~np.isfinite(u).all(axis=-1)] = ChartExit.FEEDBACK_NOT_FINITE
        ok = code == ChartExit.OK
        u[~ok] = np.nan
        return u, ok, code

    def reasons(self, code: np.ndarray, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The messages of the codes :meth:`masked` gave for (ξ, v): an object array,
        ``""`` where ``OK``; a singular ψ names its first vanishing denominator."""
        code = np.asarray(code)
        out = np.full(code.shape, "", dtype=object)
        out[code == ChartExit.FEEDBACK_NOT_FINITE] = _NOT_FINITE
        singular = code == ChartExit.FEEDBACK_SINGULAR
        if singular.any() and self._psi_den is not None:
            first = np.argmax(self._bad_denominators(np.asarray(xi, dtype=float), np.asarray(v, dtype=float)), axis=-1)
            first = np.broadcast_to(first, code.shape)
            for idx in np.ndindex(code.shape):
                if singular[idx]:
                    out[idx] = self._singular(int(first[idx]))
        return out
