"""The inverse Φ⁻¹ of the linearizing coordinates: closed form with guards, or Newton.

Closed form (:mod:`flatdisc.scheme.closed_form`) where Φ(ξ) = z can be solved one
unknown at a time; every square-root argument and every denominator is a guard: a
negative discriminant or a vanishing denominator is a chart exit, never a NaN, and so is
a result that misses the round trip Φ(ξ) ≈ z.

Otherwise damped Newton on Φ(ξ) = z from a guess (the current state), batched with a
per-sample convergence mask, and the same iteration on floats for one point. Both follow
the stopping rule of :mod:`flatdisc.scheme.tolerances` (tolerance, stall acceptance,
polishing), which the exported C reads too.

Failures are :class:`flatdisc.chart_exit.ChartExit` codes, one per sample (``int8``
arrays, ``OK`` where the sample is fine); :meth:`PhiInverse.explain` gives the message
of one failed sample, which :class:`ChartError` carries with its code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..chart_exit import ChartExit, codes
from ..errors import ChartError
from ..lazy_import import sympy as sp
from ..model.manifold import StateSpace
from .closed_form import MAX_BRANCHES, ClosedForm, Guard, given_closed_form, quadratic_root, solve_closed_form
from .codegen import VectorFunction
from .tolerances import (
    ARMIJO,
    COND_MAX,
    DENOMINATOR_MIN,
    LINE_SEARCH_HALVINGS,
    NEWTON_MAXITER,
    NEWTON_TOL,
    POLISH_STEPS,
    ROUND_TRIP_TOL,
    STALL_FACTOR,
)

__all__ = [
    "MAX_BRANCHES",
    "POLISH_STEPS",
    "ClosedForm",
    "Guard",
    "PhiInverse",
    "given_closed_form",
    "quadratic_root",
    "solve_closed_form",
]

_NO_DESCENT = "Newton's method for Φ⁻¹ did not converge (no descent step)"
_TEXTS = {
    ChartExit.NOT_FINITE: "the closed-form inverse is not finite here",
    ChartExit.BRANCH: "the inverse does not satisfy Φ(ξ) = z (another branch of the inverse)",
    ChartExit.NEWTON_SINGULAR: "singular DΦ during Newton's method (on the chart boundary)",
}


def _cond1_and_inverse(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(κ₁(J), J⁻¹) for a stack of finite square matrices; κ₁ = ‖J‖₁‖J⁻¹‖₁ is inf where
    J is exactly singular. (One LU per matrix: several times cheaper than the SVD of
    np.linalg.cond, and the test the exported C code performs.)"""
    try:
        inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        inv = np.empty_like(J)
        for k in range(len(J)):
            try:
                inv[k] = np.linalg.inv(J[k])
            except np.linalg.LinAlgError:
                inv[k] = np.inf
    with np.errstate(invalid="ignore", over="ignore"):
        cond = np.abs(J).sum(axis=-2).max(axis=-1) * np.abs(inv).sum(axis=-2).max(axis=-1)
    cond[~np.isfinite(cond)] = np.inf
    return cond, inv


def _max_abs(values) -> float:
    """max |c|, NaN if any entry is NaN."""
    out = 0.0
    for c in values:
        a = abs(c)
        if a != a:
            return math.nan
        if a > out:
            out = a
    return out


def _regular_inverse(Jl: list[float] | None, n: int) -> np.ndarray | None:
    """DΦ⁻¹ for one point (DΦ row-major as floats), or None where DΦ is not finite or
    singular by the rule of :data:`COND_MAX` (the scalar form of :func:`_cond1_and_inverse`)."""
    if Jl is None or not all(math.isfinite(c) for c in Jl):
        return None
    J = np.array(Jl, dtype=float).reshape(n, n)
    try:
        inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        return None
    cond = float(np.abs(J).sum(axis=0).max() * np.abs(inv).sum(axis=0).max())
    return inv if cond <= COND_MAX else None


class PhiInverse:
    """ξ = Φ⁻¹(z), closed form (with guards) or damped Newton from a guess."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    def __init__(
        self,
        phi_fn: VectorFunction,
        jac_fn: VectorFunction,
        z_syms: Sequence[sp.Symbol],
        closed_form: ClosedForm | None,
        *,
        tol: float = NEWTON_TOL,
        maxiter: int = NEWTON_MAXITER,
        space: StateSpace | None = None,
    ) -> None:
        self.phi_fn = phi_fn
        self.jac_fn = jac_fn
        self.nz = phi_fn.size  # z
        self.n = phi_fn.arg_sizes[0] if space is None else space.N  # ξ (ambient)
        # on a manifold Newton steps in the tangent coordinates η of T(ξ) and retracts
        self.space = space if space is not None and not space.is_euclidean else None
        self.tol = tol
        self.maxiter = maxiter
        self.closed_form = closed_form
        self.method = "closed-form" if closed_form is not None else "newton"
        if closed_form is not None:
            self._sol = VectorFunction([z_syms], closed_form.numeric, name="phi_inverse")
            self._guards = VectorFunction([z_syms], [g.expr for g in closed_form.guards], name="guards")
            self._kinds = [g.kind for g in closed_form.guards]
            self._guard_text = [g.label for g in closed_form.guards]

    def __call__(self, z: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """Φ⁻¹(z) for a batch; raises :class:`ChartError` if any sample leaves the chart."""
        xi, ok, code = self.solve(z, guess)
        if not ok.all():
            idx = int(np.flatnonzero(~ok.reshape(-1))[0])
            zflat = np.asarray(z, dtype=float).reshape(-1, self.nz)
            gflat = None if guess is None else np.broadcast_to(guess, zflat.shape[:-1] + (self.n,)).reshape(-1, self.n)
            state = gflat[idx] if gflat is not None else zflat[idx]
            kind = ChartExit(int(code.reshape(-1)[idx]))
            text = self.explain(kind, zflat[idx], None if gflat is None else gflat[idx])
            raise ChartError(text, state=state, code=kind)
        return xi

    def solve(self, z: np.ndarray, guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ξ, ok, code): per-sample results; failed samples hold NaN in ξ and their
        :class:`ChartExit` in ``code`` (an ``int8`` array, ``OK`` where ok)."""
        return self._solve(z, guess)[:3]

    def _solve(self, z, guess):
        """(ξ, ok, code, stalled); ``stalled``: Newton failures without a descent step."""
        z = np.asarray(z, dtype=float)
        if self.closed_form is not None:
            xi, ok, code = self._closed(z)
            return xi, ok, code, np.zeros(ok.shape, dtype=bool)
        if guess is None:  # a chart exit of every sample, as the exported C returns it
            batch = z.shape[:-1]
            code = np.full(batch, ChartExit.NO_GUESS, dtype=np.int8)
            return np.full(batch + (self.n,), np.nan), np.zeros(batch, dtype=bool), code, np.zeros(batch, dtype=bool)
        guess = np.asarray(guess, dtype=float)
        one = z.shape == (self.nz,) and guess.shape == (self.n,) and self.space is None
        point = self._newton_point(z, guess) if one else None
        if point is not None:
            return point
        return self._newton(z, np.broadcast_to(guess, z.shape[:-1] + (self.n,)))

    def explain(self, code: ChartExit | int, z: np.ndarray, guess: np.ndarray | None = None) -> str:
        """The message of one failed sample: ``code`` as :meth:`solve` returned it for the
        point z (and guess); names the guard that failed, or how Newton failed."""
        code = ChartExit(int(code))
        z = np.asarray(z, dtype=float).reshape(self.nz)
        if code in (ChartExit.DISCRIMINANT, ChartExit.SINGULAR_INVERSE) and self._kinds:
            g = self._guards(z[None, :])[0]
            for j, kind in enumerate(self._kinds):
                if kind == "nonnegative" and not g[j] >= 0:
                    return f"negative discriminant {self._guard_text[j]} < 0 of the closed-form inverse"
                if kind == "nonzero" and not abs(g[j]) > DENOMINATOR_MIN:
                    return f"singular closed-form inverse: {self._guard_text[j]} = 0"
        if code is ChartExit.NEWTON and guess is not None:
            stalled = self._solve(z, np.asarray(guess, dtype=float).reshape(self.n))[3]
            if bool(np.all(stalled)):
                return _NO_DESCENT
            return f"Newton's method for Φ⁻¹ did not converge in {self.maxiter} iterations"
        return _TEXTS.get(code, code.message)

    def reasons(self, code: np.ndarray, z: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """:meth:`explain` for every failed sample of a batch: an object array of messages,
        ``""`` where ``code`` is ``OK``."""
        code = np.asarray(code)
        out = np.full(code.shape, "", dtype=object)
        zf = np.broadcast_to(np.asarray(z, dtype=float), code.shape + (self.nz,))
        gf = None if guess is None else np.broadcast_to(np.asarray(guess, dtype=float), code.shape + (self.n,))
        for idx in np.ndindex(code.shape):
            if code[idx] != ChartExit.OK:
                out[idx] = self.explain(code[idx], zf[idx], None if gf is None else gf[idx])
        return out

    def _closed(self, z):
        code = codes(z.shape[:-1])
        if self._kinds:
            g = self._guards(z)
            for j, kind in enumerate(self._kinds):
                col = g[..., j]
                if kind == "nonnegative":
                    bad, why = ~(col >= 0), ChartExit.DISCRIMINANT
                else:
                    bad, why = ~(np.abs(col) > DENOMINATOR_MIN), ChartExit.SINGULAR_INVERSE
                code[bad & (code == ChartExit.OK)] = why
        xi = self._sol(z)
        self._round_trip(z, xi, code)
        ok = code == ChartExit.OK
        xi[~ok] = np.nan
        return xi, ok, code

    def _round_trip(self, z, xi, code):
        finite = np.isfinite(xi).all(axis=-1)
        code[(code == ChartExit.OK) & ~finite] = ChartExit.NOT_FINITE
        ok = code == ChartExit.OK
        with np.errstate(invalid="ignore"):
            res = np.abs(self.phi_fn(np.where(ok[..., None], xi, 0.0)) - z).max(axis=-1)
        scale = 1 + np.abs(z).max(axis=-1)
        code[ok & ~(res <= ROUND_TRIP_TOL * scale)] = ChartExit.BRANCH

    def _jac(self, xi):
        """DΦ(ξ), or on a manifold DΦ(ξ)·T(ξ): square, (…, n_z, n_z)."""
        J = self.jac_fn(xi).reshape(xi.shape[:-1] + (self.nz, self.n))
        return J if self.space is None else J @ self.space.tangent(xi)

    def _move(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """x − dx, or on a manifold the retraction x ⊕ (−dx) (a point of M for every dx)."""
        return x - dx if self.space is None else self.space.retract(x, -dx)

    def _newton_point(self, z: np.ndarray, guess: np.ndarray):
        """The batched Newton iteration below for one point, on floats (the same tests and
        steps); None where the scalar code cannot evaluate Φ or DΦ (then the batch path)."""
        n, tol = self.n, self.tol
        zl = z.tolist()
        x = guess.tolist()
        scale = 1 + _max_abs(zl)
        f = self.phi_fn.scalar(x)
        if f is None:
            return None
        r = [a - b for a, b in zip(f, zl, strict=True)]
        norm = _max_abs(r)
        inv = None  # DΦ⁻¹ of the last iteration, reused by the polishing steps

        def result(code: ChartExit, stalled: bool = False):
            ok = code is ChartExit.OK
            xi = np.array(self._polish_point(x, r, norm, zl, inv), dtype=float) if ok else np.full(n, np.nan)
            return xi, np.array(ok), np.array(code, dtype=np.int8), np.array(stalled)

        for _ in range(self.maxiter):
            if norm <= tol * scale:
                return result(ChartExit.OK)
            Jl = self.jac_fn.scalar(x)
            if Jl is None:
                return None
            inv = _regular_inverse(Jl, n) if all(math.isfinite(c) for c in r) else None
            if inv is None:
                return result(ChartExit.NEWTON_SINGULAR)
            dx = (inv @ np.array(r)).tolist()
            t = 1.0
            accepted = False
            for _ls in range(LINE_SEARCH_HALVINGS):
                trial = [a - t * d for a, d in zip(x, dx, strict=True)]
                ft = self.phi_fn.scalar(trial)
                if ft is not None:
                    tr = [a - b for a, b in zip(ft, zl, strict=True)]
                    tn = _max_abs(tr)
                    if math.isfinite(tn) and tn < (1 - ARMIJO * t) * norm:
                        x, r, norm = trial, tr, tn
                        accepted = True
                        break
                t /= 2
            if not accepted:
                # no descent step: converged only within STALL_FACTOR·tol
                if not norm <= tol * scale * STALL_FACTOR:
                    return result(ChartExit.NEWTON, stalled=True)
                return result(ChartExit.OK)
        return result(ChartExit.NEWTON)

    def _polish_point(self, x: list[float], r: list[float], norm: float, zl: list[float], inv) -> list[float]:
        """Up to :data:`POLISH_STEPS` Newton steps x ← x − DΦ⁻¹(Φ(x) − z) from a converged
        iterate, each kept only if it lowers ‖Φ(x) − z‖∞ (so x cannot drift). DΦ⁻¹ is that
        of the last iteration (a simplified Newton step: at a residual of 1e-13 it already
        contracts to rounding), or DΦ(x)⁻¹ where the guess had converged at once (none if
        DΦ(x) is singular)."""
        if inv is None and norm > 0.0:
            inv = _regular_inverse(self.jac_fn.scalar(x), self.n)
        if inv is None:
            return x
        for _ in range(POLISH_STEPS):
            if not norm > 0.0:
                break
            dx = (inv @ np.array(r)).tolist()
            trial = [a - d for a, d in zip(x, dx, strict=True)]
            ft = self.phi_fn.scalar(trial)
            if ft is None:
                break
            tr = [a - b for a, b in zip(ft, zl, strict=True)]
            tn = _max_abs(tr)
            if not tn < norm:
                break
            x, r, norm = trial, tr, tn
        return x

    def _polish(self, x: np.ndarray, r: np.ndarray, norm: np.ndarray, zf: np.ndarray, inv: np.ndarray, ok) -> None:
        """The batched :meth:`_polish_point`, in place on the samples in ``ok``; ``inv``
        holds each sample's DΦ⁻¹ of its last iteration (NaN where it had none)."""
        idx = np.flatnonzero(ok & (norm > 0.0))
        if idx.size == 0:
            return
        fresh = idx[~np.isfinite(inv[idx]).all(axis=(-1, -2))]
        if fresh.size:
            J = self._jac(x[fresh])
            good = np.isfinite(J).all(axis=(-1, -2))
            if good.any():
                cond, inv_f = _cond1_and_inverse(J[good])
                inv[fresh[good]] = np.where((cond <= COND_MAX)[:, None, None], inv_f, np.nan)
            idx = idx[np.isfinite(inv[idx]).all(axis=(-1, -2))]
        for _ in range(POLISH_STEPS):
            if idx.size == 0:
                break
            trial = self._move(x[idx], np.einsum("...ij,...j->...i", inv[idx], r[idx]))
            tr = self.phi_fn(trial) - zf[idx]
            tn = np.abs(tr).max(axis=-1)
            better = np.isfinite(tn) & (tn < norm[idx])
            a = idx[better]
            x[a], r[a], norm[a] = trial[better], tr[better], tn[better]
            idx = a[norm[a] > 0.0]

    def _newton(self, z, guess):
        batch = z.shape[:-1]
        zf = z.reshape(-1, self.nz)
        x = np.array(guess, dtype=float).reshape(-1, self.n)
        if self.space is not None:  # start on the manifold
            x = self.space.project(x)
        count = zf.shape[0]
        ok = np.zeros(count, dtype=bool)
        failed = np.zeros(count, dtype=bool)
        stalled = np.zeros(count, dtype=bool)
        code = codes(count)
        scale = 1 + np.abs(zf).max(axis=-1)
        r = self.phi_fn(x) - zf
        norm = np.abs(r).max(axis=-1)
        last_inv = np.full((count, self.nz, self.nz), np.nan)  # for the polishing steps
        for _ in range(self.maxiter):
            ok |= (norm <= self.tol * scale) & ~failed
            active = ~ok & ~failed
            if not active.any():
                break
            idx = np.flatnonzero(active)
            J = self._jac(x[idx])
            finite = np.isfinite(J).all(axis=(-1, -2)) & np.isfinite(r[idx]).all(axis=-1)
            cond = np.full(idx.size, np.inf)
            inv = np.full(J.shape, np.nan)
            if finite.any():
                cond[finite], inv[finite] = _cond1_and_inverse(J[finite])
            sing = ~(cond <= COND_MAX)
            if sing.any():
                failed[idx[sing]] = True
                code[idx[sing]] = ChartExit.NEWTON_SINGULAR
            idx, inv = idx[~sing], inv[~sing]
            if idx.size == 0:
                continue
            last_inv[idx] = inv
            dx = np.einsum("...ij,...j->...i", inv, r[idx])
            t = np.ones(idx.size)
            pending = np.ones(idx.size, dtype=bool)
            new_x = x[idx].copy()
            new_r = r[idx].copy()
            new_norm = norm[idx].copy()
            for _ls in range(LINE_SEARCH_HALVINGS):
                p = np.flatnonzero(pending)
                if p.size == 0:
                    break
                trial = self._move(x[idx[p]], t[p, None] * dx[p])
                tr = self.phi_fn(trial) - zf[idx[p]]
                tn = np.abs(tr).max(axis=-1)
                accept = np.isfinite(tn) & (tn < (1 - ARMIJO * t[p]) * norm[idx[p]])
                a = p[accept]
                new_x[a], new_r[a], new_norm[a] = trial[accept], tr[accept], tn[accept]
                pending[a] = False
                t[p[~accept]] /= 2
            # no descent step: converged only within STALL_FACTOR·tol
            stuck = pending & ~(norm[idx] <= self.tol * scale[idx] * STALL_FACTOR)
            failed[idx[stuck]] = stalled[idx[stuck]] = True
            code[idx[stuck]] = ChartExit.NEWTON
            ok[idx[pending & ~stuck]] = True
            x[idx], r[idx], norm[idx] = new_x, new_r, new_norm
        code[~ok & ~failed] = ChartExit.NEWTON
        self._polish(x, r, norm, zf, last_inv, ok)
        x[~ok] = np.nan
        return x.reshape(batch + (self.n,)), ok.reshape(batch), code.reshape(batch), stalled.reshape(batch)
