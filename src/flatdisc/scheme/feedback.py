"""The flat feedback u = ψ(x, y, v) of a verified certificate, compiled, with its chart
guard: a denominator of ψ that vanishes (|d| ≤ 1e-12) or a non-finite value is a chart
exit, never a NaN passed on to the plant.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from ..certificate.verify import VerifiedCertificate
from ..errors import ChartError
from .codegen import VectorFunction


class Feedback:
    """u = ψ(ξ, v) with the non-constant denominators of ψ (parameters substituted)."""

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

    def masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
