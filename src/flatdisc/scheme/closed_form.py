"""Φ⁻¹ in closed form: the equations Φ(ξ) = z solved one unknown at a time.

An equation with a single unknown of degree 1 or 2, or one that is linear in some
unknown, is solved for it. A root of a·y² + b·y + c = 0 is a branch
y_ε = (−b + ε√Δ)/(2a), Δ = b² − 4ac, ε = ±1; the branch whose value at Φ(ξ₀) is ξ₀ is
kept. For floating point it is evaluated per point in the cancellation-free form:
(−b + ε√Δ)/(2a) where ε·b ≤ 0 (no cancellation in −b + ε√Δ), and the equal
2c/(−b − ε√Δ) where ε·b > 0 (no cancellation in −b − ε√Δ; this form stays finite as
a → 0). The choice follows the sign of b at each evaluation, so a trajectory along which
b changes sign keeps full relative accuracy (:attr:`ClosedForm.numeric`); the symbolic
solution (:attr:`ClosedForm.solution`) is the one analytic form fixed by sign b at the
operating point. Every square-root argument and every denominator becomes a
:class:`Guard` of the domain, which :class:`flatdisc.scheme.inverse.PhiInverse` checks.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import sympy as sp

from .tolerances import ROUND_TRIP_TOL

MAX_BRANCHES = 16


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
        # the branch through the operating point: the round-trip tolerance of Φ⁻¹
        if err < ROUND_TRIP_TOL * (1 + max(abs(p) for p in point_xi.values())):
            best, best_num, best_guards = sol, num, branch_guards
            break
    if best is None:
        return None
    # the guards are evaluated with the floating-point forms
    back = [Guard(g.expr.subs(best_num), g.kind, g.text) for g in (*guards, *best_guards)]
    numeric = tuple(best_num[x] for x in xi)
    symbolic = tuple(best[x] for x in xi)
    return ClosedForm(symbolic, tuple(back), () if numeric == symbolic else numeric)
