"""The inverse Φ⁻¹ of the linearizing coordinates.

Closed form where the equations Φ(ξ) = z can be solved one unknown at a time: an equation
with a single unknown of degree 1 or 2, or one that is linear in some unknown. A root of
a·y² + b·y + c = 0 is a branch y_ε = (−b + ε√Δ)/(2a), Δ = b² − 4ac, ε = ±1; the branch
whose value at Φ(ξ₀) is ξ₀ is kept. For floating point it is evaluated per point in the
cancellation-free form: (−b + ε√Δ)/(2a) where ε·b ≤ 0 (no cancellation in −b + ε√Δ),
and the equal 2c/(−b − ε√Δ) where ε·b > 0 (no cancellation in −b − ε√Δ; this form stays
finite as a → 0). The choice follows the sign of b at each evaluation, so a trajectory
along which b changes sign keeps full relative accuracy (:attr:`ClosedForm.numeric`); the
symbolic solution (:attr:`ClosedForm.solution`) is the one analytic form fixed by sign b
at the operating point. Every square-root argument and every denominator becomes a
guard: a negative discriminant or a vanishing denominator is a :class:`ChartError`,
never a NaN.

Otherwise damped Newton on Φ(ξ) = z from a guess (the current state), batched with a
per-sample convergence mask. Once the residual is below the tolerance
(1e-13·(1 + ‖z‖∞)), up to :data:`POLISH_STEPS` further Newton steps polish the iterate
to rounding; each is kept only if it lowers ‖Φ(ξ) − z‖∞, so the iterate cannot drift.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..errors import ChartError
from .codegen import VectorFunction

MAX_BRANCHES = 16
COND_MAX = 1e12  # DΦ counts as singular when its 1-norm condition number exceeds this
POLISH_STEPS = 2  # Newton steps after convergence, each kept only if it lowers the residual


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


@dataclass(frozen=True)
class Guard:
    """A condition of the closed form's domain: ``expr`` ≥ 0 or ``expr`` ≠ 0."""

    expr: sp.Expr
    kind: str  # "nonnegative" (a discriminant) | "nonzero" (a denominator)
    text: str = ""  # how a failure names it (default: the expression)

    @property
    def label(self) -> str:
        return self.text or sp.sstr(self.expr)


@dataclass(frozen=True)
class ClosedForm:
    """ξ = Φ⁻¹(z) as expressions in z, with the guards of its domain.

    ``solution``: one analytic expression per component (for symbolic work);
    ``evaluation``: the same functions written for floating point (quadratic roots in the
    cancellation-free form chosen per evaluation, a ``Piecewise`` on the sign of b), which
    the guards refer to. Empty ``evaluation`` means ``solution`` serves both.
    """

    solution: tuple[sp.Expr, ...]
    guards: tuple[Guard, ...]
    evaluation: tuple[sp.Expr, ...] = ()

    @property
    def numeric(self) -> tuple[sp.Expr, ...]:
        """The expressions to evaluate in floating point."""
        return self.evaluation or self.solution


@dataclass(frozen=True)
class _Root:
    """A root of one equation for one unknown: analytic form, floating-point form, guards."""

    symbolic: sp.Expr
    numeric: sp.Expr
    guards: tuple[Guard, ...] = ()


def quadratic_root(a: sp.Expr, b: sp.Expr, c: sp.Expr, eps: int, s0: int = 1) -> _Root:
    """The branch y_ε = (−b + ε√Δ)/(2a), Δ = b² − 4ac, of a·y² + b·y + c = 0.

    numeric: (−b + ε√Δ)/(2a) where ε·b ≤ 0, else 2c/(−b − ε√Δ) (the same number, since
    y₊·y₋ = c/a): each adds terms of one sign, so neither cancels, and the second is
    finite as a → 0. symbolic: the one of the two forms that is cancellation-free where
    sign b = ``s0`` (the sign at the operating point). The guard is the denominator of
    the form in use (2a or −b − ε√Δ) ≠ 0; the caller adds Δ ≥ 0.
    """
    root = sp.sqrt(sp.expand(b**2 - 4 * a * c))
    near = (-b + eps * root) / (2 * a)  # cancellation-free where ε·b ≤ 0
    far_den = -b - eps * root
    far = 2 * c / far_den  # cancellation-free where ε·b > 0
    cond = sp.Le(eps * b, 0)
    numeric = sp.Piecewise((near, cond), (far, True))
    den = sp.Piecewise((2 * a, cond), (far_den, True))
    guards = () if den.is_number else (Guard(den, "nonzero", f"{sp.sstr(2 * a)} or {sp.sstr(far_den)}"),)
    symbolic = near if eps * s0 < 0 else far
    return _Root(symbolic, numeric, guards)


def _degree(eq: sp.Expr, var: sp.Symbol) -> int | None:
    try:
        return sp.Poly(eq, var).degree()
    except sp.PolynomialError:
        return None


def _coeffs(eq: sp.Expr, var: sp.Symbol) -> list[sp.Expr]:
    return sp.Poly(eq, var).all_coeffs()


def _candidates(eqs: list[sp.Expr], unknowns: list[sp.Symbol]):
    """(equation index, unknown, degree) in order of preference."""
    single = []
    linear = []
    for i, eq in enumerate(eqs):
        present = [u for u in unknowns if eq.has(u)]
        for u in present:
            d = _degree(eq, u)
            if d is None or d == 0:
                continue
            lead = _coeffs(eq, u)[0]
            if len(present) == 1 and d <= 2:
                single.append((i, u, d))
            elif d == 1 and not lead.has(u):
                linear.append((i, u, d, sp.count_ops(lead)))
    single.sort(key=lambda c: c[2])
    linear.sort(key=lambda c: c[3])
    return single + [c[:3] for c in linear]


def solve_closed_form(
    phi: Sequence[sp.Expr],
    xi: Sequence[sp.Symbol],
    z: Sequence[sp.Symbol],
    operating_point: Sequence[float] | None,
) -> ClosedForm | None:
    """Φ⁻¹ in closed form on the branch through ``operating_point``, or None."""
    xi = list(xi)
    point_xi = None if operating_point is None else dict(zip(xi, map(float, operating_point), strict=True))
    point_z = None
    if point_xi is not None:
        values = [p.subs(point_xi) for p in phi]
        # with symbolic parameters the point has no numeric image: no branch can be chosen
        point_z = (
            {zi: float(val) for zi, val in zip(z, values, strict=True)}
            if all(val.is_number for val in values)
            else None
        )
        if point_z is None:
            point_xi = None
    eqs = [sp.numer(sp.together(p - zi)) for p, zi in zip(phi, z, strict=True)]
    guards: list[Guard] = [
        Guard(sp.denom(sp.together(p)), "nonzero") for p in phi if not sp.denom(sp.together(p)).is_number
    ]
    unknowns = list(xi)
    steps: list[tuple[sp.Symbol, list[_Root]]] = []  # var, its branches
    while unknowns:
        cands = _candidates(eqs, unknowns)
        if not cands:
            return None
        i, var, degree = cands[0]
        coeffs = _coeffs(eqs[i], var)
        if degree == 1:
            c1, c0 = coeffs
            if not c1.is_number:
                guards.append(Guard(c1, "nonzero"))
            root = sp.cancel(-c0 / c1)
            roots = [_Root(root, root)]
        else:
            a, b, c = coeffs
            s0 = 1
            if point_z is not None:
                bval = float(b.subs(point_z))
                s0 = -1 if bval < 0 else 1
            guards.append(Guard(sp.expand(b**2 - 4 * a * c), "nonnegative"))
            # the branch ε = −s0 first: (−b − s0√Δ)/(2a), then 2c/(−b − s0√Δ)
            roots = [quadratic_root(a, b, c, -s0, s0), quadratic_root(a, b, c, s0, s0)]
        steps.append((var, roots))
        unknowns.remove(var)
        del eqs[i]
        if len(roots) > 1 and any(e.has(var) for e in eqs):
            # a branch choice that later equations depend on: leave it to Newton
            return None
        eqs = [sp.numer(sp.together(e.subs(var, roots[0].symbolic))) for e in eqs]
    if sum(1 for e in eqs if sp.simplify(e) != 0):
        return None
    # back-substitute: each step's roots may mention unknowns solved later
    choices = [range(len(r)) for _, r in steps]
    combos = list(itertools.product(*choices))[:MAX_BRANCHES]
    best, best_num, best_guards = None, {}, []
    for combo in combos:
        sol: dict[sp.Symbol, sp.Expr] = {}
        num: dict[sp.Symbol, sp.Expr] = {}
        branch_guards: list[Guard] = []
        for (var, roots), pick in reversed(list(zip(steps, combo, strict=True))):
            sol[var] = roots[pick].symbolic.subs(sol)
            num[var] = roots[pick].numeric.subs(num)
            branch_guards.extend(roots[pick].guards)
        if point_xi is None:
            if len(combos) == 1:
                best, best_num, best_guards = sol, num, branch_guards
            break
        try:
            values = [complex(sol[x].subs(point_z)) for x in xi]
        except (TypeError, ZeroDivisionError):
            continue
        err = max(abs(val - point_xi[x]) for val, x in zip(values, xi, strict=True))
        if err < 1e-8 * (1 + max(abs(p) for p in point_xi.values())):
            best, best_num, best_guards = sol, num, branch_guards
            break
    if best is None:
        return None
    # the guards are evaluated with the floating-point forms
    back = [Guard(g.expr.subs(best_num), g.kind, g.text) for g in (*guards, *best_guards)]
    numeric = tuple(best_num[x] for x in xi)
    symbolic = tuple(best[x] for x in xi)
    return ClosedForm(symbolic, tuple(back), () if numeric == symbolic else numeric)


class PhiInverse:
    """ξ = Φ⁻¹(z), closed form (with guards) or damped Newton from a guess."""

    def __init__(
        self,
        phi_fn: VectorFunction,
        jac_fn: VectorFunction,
        z_syms: Sequence[sp.Symbol],
        closed_form: ClosedForm | None,
        *,
        tol: float = 1e-13,
        maxiter: int = 60,
    ) -> None:
        self.phi_fn = phi_fn
        self.jac_fn = jac_fn
        self.n = phi_fn.size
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
        xi, ok, reasons = self.solve(z, guess)
        if not ok.all():
            idx = np.argwhere(~ok.reshape(-1))[0, 0]
            zflat = np.asarray(z, dtype=float).reshape(-1, self.n)
            state = guess.reshape(-1, self.n)[idx] if guess is not None else zflat[idx]
            raise ChartError(reasons.reshape(-1)[idx], state=state)
        return xi

    def solve(self, z: np.ndarray, guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ξ, ok, reason): per-sample results; failed samples hold NaN in ξ."""
        z = np.asarray(z, dtype=float)
        if self.closed_form is not None:
            xi, ok, reason = self._closed(z)
        else:
            if guess is None:
                raise ValueError("Newton inverse needs a guess (the current state)")
            guess = np.asarray(guess, dtype=float)
            point = self._newton_point(z, guess) if z.shape == (self.n,) and guess.shape == (self.n,) else None
            if point is not None:
                return point
            xi, ok, reason = self._newton(z, np.broadcast_to(guess, z.shape))
        return xi, ok, reason

    def _closed(self, z):
        batch = z.shape[:-1]
        ok = np.ones(batch, dtype=bool)
        reason = np.full(batch, "", dtype=object)
        if self._kinds:
            g = self._guards(z)
            for j, kind in enumerate(self._kinds):
                col = g[..., j]
                if kind == "nonnegative":
                    bad = ~(col >= 0)
                    why = f"negative discriminant {self._guard_text[j]} < 0 of the closed-form inverse"
                else:
                    bad = ~(np.abs(col) > 1e-12)
                    why = f"singular closed-form inverse: {self._guard_text[j]} = 0"
                fresh = bad & ok
                reason[fresh] = why
                ok &= ~bad
        xi = self._sol(z)
        self._round_trip(z, xi, ok, reason)
        xi[~ok] = np.nan
        return xi, ok, reason

    def _round_trip(self, z, xi, ok, reason):
        finite = np.isfinite(xi).all(axis=-1)
        bad = ok & ~finite
        reason[bad] = "the closed-form inverse is not finite here"
        ok &= finite
        with np.errstate(invalid="ignore"):
            res = np.abs(self.phi_fn(np.where(ok[..., None], xi, 0.0)) - z).max(axis=-1)
        scale = 1 + np.abs(z).max(axis=-1)
        bad = ok & ~(res <= 1e-8 * scale)
        reason[bad] = "the inverse does not satisfy Φ(ξ) = z (another branch of the inverse)"
        ok &= ~bad

    def _jac(self, xi):
        return self.jac_fn(xi).reshape(xi.shape[:-1] + (self.n, self.n))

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

        def result(ok: bool, why: str):
            if ok:
                xi = np.array(self._polish_point(x, r, norm, zl, inv), dtype=float)
            else:
                xi = np.full(n, np.nan)
            return xi, np.array(ok), np.array(why, dtype=object)

        for _ in range(self.maxiter):
            if norm <= tol * scale:
                return result(True, "")
            Jl = self.jac_fn.scalar(x)
            if Jl is None:
                return None
            cond = math.inf
            if all(math.isfinite(c) for c in Jl) and all(math.isfinite(c) for c in r):
                J = np.array(Jl, dtype=float).reshape(n, n)
                try:
                    inv = np.linalg.inv(J)
                    cond = float(np.abs(J).sum(axis=0).max() * np.abs(inv).sum(axis=0).max())
                except np.linalg.LinAlgError:
                    cond = math.inf
            if not cond <= COND_MAX:
                inv = None
                return result(False, "singular DΦ during Newton's method (on the chart boundary)")
            dx = (inv @ np.array(r)).tolist()
            t = 1.0
            accepted = False
            for _ls in range(30):
                trial = [a - t * d for a, d in zip(x, dx, strict=True)]
                ft = self.phi_fn.scalar(trial)
                if ft is not None:
                    tr = [a - b for a, b in zip(ft, zl, strict=True)]
                    tn = _max_abs(tr)
                    if math.isfinite(tn) and tn < (1 - 1e-4 * t) * norm:
                        x, r, norm = trial, tr, tn
                        accepted = True
                        break
                t /= 2
            if not accepted:
                if not norm <= tol * scale * 100:
                    return result(False, "Newton's method for Φ⁻¹ did not converge (no descent step)")
                return result(True, "")
        return result(False, f"Newton's method for Φ⁻¹ did not converge in {self.maxiter} iterations")

    def _polish_point(self, x: list[float], r: list[float], norm: float, zl: list[float], inv) -> list[float]:
        """Up to :data:`POLISH_STEPS` Newton steps x ← x − DΦ⁻¹(Φ(x) − z) from a converged
        iterate, each kept only if it lowers ‖Φ(x) − z‖∞ (so x cannot drift). DΦ⁻¹ is that
        of the last iteration (a simplified Newton step: at a residual of 1e-13 it already
        contracts to rounding), or DΦ(x)⁻¹ where the guess had converged at once."""
        if inv is None:
            Jl = self.jac_fn.scalar(x)
            if Jl is None or not all(math.isfinite(c) for c in Jl):
                return x
            try:
                inv = np.linalg.inv(np.array(Jl, dtype=float).reshape(self.n, self.n))
            except np.linalg.LinAlgError:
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
            trial = x[idx] - np.einsum("...ij,...j->...i", inv[idx], r[idx])
            tr = self.phi_fn(trial) - zf[idx]
            tn = np.abs(tr).max(axis=-1)
            better = np.isfinite(tn) & (tn < norm[idx])
            a = idx[better]
            x[a], r[a], norm[a] = trial[better], tr[better], tn[better]
            idx = a[norm[a] > 0.0]

    def _newton(self, z, guess):
        shape = z.shape
        zf = z.reshape(-1, self.n)
        x = np.array(guess, dtype=float).reshape(-1, self.n)
        count = zf.shape[0]
        ok = np.zeros(count, dtype=bool)
        failed = np.zeros(count, dtype=bool)
        reason = np.full(count, "", dtype=object)
        scale = 1 + np.abs(zf).max(axis=-1)
        r = self.phi_fn(x) - zf
        norm = np.abs(r).max(axis=-1)
        last_inv = np.full((count, self.n, self.n), np.nan)  # for the polishing steps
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
                reason[idx[sing]] = "singular DΦ during Newton's method (on the chart boundary)"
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
            for _ls in range(30):
                p = np.flatnonzero(pending)
                if p.size == 0:
                    break
                trial = x[idx[p]] - t[p, None] * dx[p]
                tr = self.phi_fn(trial) - zf[idx[p]]
                tn = np.abs(tr).max(axis=-1)
                accept = np.isfinite(tn) & (tn < (1 - 1e-4 * t[p]) * norm[idx[p]])
                a = p[accept]
                new_x[a], new_r[a], new_norm[a] = trial[accept], tr[accept], tn[accept]
                pending[a] = False
                t[p[~accept]] /= 2
            stuck = pending & ~(norm[idx] <= self.tol * scale[idx] * 100)
            failed[idx[stuck]] = True
            reason[idx[stuck]] = "Newton's method for Φ⁻¹ did not converge (no descent step)"
            # a sample that cannot descend but is within 100·tol counts as converged
            ok[idx[pending & ~stuck]] = True
            x[idx], r[idx], norm[idx] = new_x, new_r, new_norm
        left = ~ok & ~failed
        reason[left] = f"Newton's method for Φ⁻¹ did not converge in {self.maxiter} iterations"
        self._polish(x, r, norm, zf, last_inv, ok)
        x[~ok] = np.nan
        return x.reshape(shape), ok.reshape(shape[:-1]), reason.reshape(shape[:-1])
