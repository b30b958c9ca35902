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
import math
from collections.abc import Sequence
from dataclasses import dataclass

from ..lazy_import import sympy as sp
from .tolerances import ROUND_TRIP_TOL

MAX_BRANCHES = 16


@dataclass(frozen=True)
class Guard:
    """A condition of the closed form's domain: ``expr`` ≥ 0 or ``expr`` ≠ 0."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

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

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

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
    """(equation index, unknown, degree) in order of preference (the order
    :func:`solve_closed_form` picks from: single-unknown equations by degree, then the
    equations linear in an unknown by the size of its coefficient; ties by equation,
    then unknown, in their original order)."""
    single = []
    linear = []
    for i, eq in enumerate(eqs):
        s, lin = _equation_candidates(eq, unknowns)
        single.extend((i, u, d) for d, _, u in s)
        linear.extend((i, u, 1, ops) for ops, _, u in lin)
    single.sort(key=lambda c: c[2])
    linear.sort(key=lambda c: c[3])
    return single + [c[:3] for c in linear]


def _equation_candidates(eq: sp.Expr, unknowns: list[sp.Symbol]):
    """The candidates of one equation: ``single`` [(degree, position, unknown)] when it
    has one unknown, of degree 1 or 2, and ``linear`` [(count_ops of the coefficient,
    position, unknown)] for each unknown it is linear in with a coefficient free of it;
    ``position`` is the unknown's index in ``unknowns`` (the tie-break)."""
    free = eq.free_symbols
    present = [(k, u) for k, u in enumerate(unknowns) if u in free]
    single: list[tuple[int, int, sp.Symbol]] = []
    linear: list[tuple[int, int, sp.Symbol]] = []
    for k, u in present:
        d = _degree(eq, u)
        if d is None or d == 0:
            continue
        lead = _coeffs(eq, u)[0]
        if len(present) == 1 and d <= 2:
            single.append((d, k, u))
        elif d == 1 and not lead.has(u):
            linear.append((sp.count_ops(lead), k, u))
    return single, linear


class _Equations:
    """The remaining equations, each with its candidates cached until it changes.

    Solving for one unknown changes only the equations that contain it (the others keep
    their candidates: the unknown was not among them), so an iteration costs the
    substitution into, and the degrees of, those equations alone.
    """

    def __init__(self, eqs: list[sp.Expr], unknowns: list[sp.Symbol]) -> None:
        self.order = {u: k for k, u in enumerate(unknowns)}  # original positions: same ties
        self.eqs: dict[int, sp.Expr] = dict(enumerate(eqs))
        self.cands: dict[int, tuple[list, list]] = {}
        self.unknowns = list(unknowns)
        for i, eq in self.eqs.items():
            self._refresh(i, eq)

    def _refresh(self, i: int, eq: sp.Expr) -> None:
        single, linear = _equation_candidates(eq, self.unknowns)
        # positions in the current unknowns are monotone in the original positions
        self.cands[i] = (
            [(d, self.order[u], u) for d, _, u in single],
            [(ops, self.order[u], u) for ops, _, u in linear],
        )

    def best(self) -> tuple[int, sp.Symbol, int] | None:
        """The first candidate of :func:`_candidates`: the single-unknown equation of least
        degree, else the linear one of least coefficient size (ties: equation, unknown)."""
        single = [(d, i, k, u) for i, (s, _) in self.cands.items() for d, k, u in s]
        if single:
            d, i, _, u = min(single, key=lambda c: c[:3])
            return i, u, d
        linear = [(ops, i, k, u) for i, (_, lin) in self.cands.items() for ops, k, u in lin]
        if linear:
            _, i, _, u = min(linear, key=lambda c: c[:3])
            return i, u, 1
        return None

    def solved(self, i: int, var: sp.Symbol) -> None:
        """Drop equation i and the unknown ``var`` it was solved for."""
        del self.eqs[i], self.cands[i]
        self.unknowns.remove(var)

    def containing(self, var: sp.Symbol) -> list[int]:
        return [i for i, eq in self.eqs.items() if var in eq.free_symbols]

    def substitute(self, var: sp.Symbol, value: sp.Expr) -> None:
        """var := value in the equations that contain var (numerators of the results)."""
        for i in self.containing(var):
            eq = sp.numer(sp.together(self.eqs[i].subs(var, value)))
            self.eqs[i] = eq
            self._refresh(i, eq)


def _restricted(expr: sp.Expr, values: dict[sp.Symbol, sp.Expr]) -> dict[sp.Symbol, sp.Expr]:
    """The entries of ``values`` whose keys occur in ``expr``, in the same order (a
    substitution of the others would leave it unchanged, and SymPy orders a dict's
    substitutions by their keys alone, so the result is the same)."""
    free = expr.free_symbols
    return {k: val for k, val in values.items() if k in free}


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
    system = _Equations(eqs, xi)
    steps: list[tuple[sp.Symbol, list[_Root]]] = []  # var, its branches
    while system.unknowns:
        pick = system.best()
        if pick is None:
            return None
        i, var, degree = pick
        coeffs = _coeffs(system.eqs[i], var)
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
        system.solved(i, var)
        if len(roots) > 1 and system.containing(var):
            # a branch choice that later equations depend on: leave it to Newton
            return None
        system.substitute(var, roots[0].symbolic)
    if sum(1 for e in system.eqs.values() if sp.simplify(e) != 0):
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
            sym_root, num_root = roots[pick].symbolic, roots[pick].numeric
            sol[var] = sym_root.subs(_restricted(sym_root, sol))
            num[var] = num_root.subs(_restricted(num_root, num))
            branch_guards.extend(roots[pick].guards)
        if point_xi is None:
            if len(combos) == 1:
                best, best_num, best_guards = sol, num, branch_guards
            break
        try:
            # numbers for numbers (xreplace: the same values as subs, to rounding, without
            # subs' per-node matching, which cost O(n²) at n = 64)
            values = [complex(sol[x].xreplace(point_z)) for x in xi]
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
    back = [Guard(g.expr.subs(_restricted(g.expr, best_num)), g.kind, g.text) for g in (*guards, *best_guards)]
    numeric = tuple(best_num[x] for x in xi)
    symbolic = tuple(best[x] for x in xi)
    return ClosedForm(symbolic, tuple(back), () if numeric == symbolic else numeric)


def _domain_guards(exprs: Sequence[sp.Expr]) -> list[Guard]:
    """The guards of given expressions: every non-constant denominator ≠ 0 and every
    argument of an even root (b^(p/q), q even) ≥ 0, each once."""
    found: dict[tuple[sp.Expr, str], Guard] = {}
    for e in exprs:
        for node in sp.preorder_traversal(e):
            if not node.is_Pow or node.base.is_number:
                continue
            if node.exp.is_Rational and not node.exp.is_Integer and node.exp.q % 2 == 0:
                found.setdefault((node.base, "nonnegative"), Guard(node.base, "nonnegative"))
            if node.exp.is_negative:
                found.setdefault((node.base, "nonzero"), Guard(node.base, "nonzero"))
    return list(found.values())


def given_closed_form(
    inverse: Sequence[sp.Expr],
    phi: Sequence[sp.Expr],
    xi: Sequence[sp.Symbol],
    z: Sequence[sp.Symbol],
    operating_point: Sequence[float] | None,
) -> ClosedForm:
    """A closed-form Φ⁻¹ given by the user (verified symbolically to satisfy Φ∘Φ⁻¹ = id
    and to land on the state manifold): its guards, and — where an operating point ξ₀
    is known — the check that it is the branch through it, Φ⁻¹(Φ(ξ₀)) = ξ₀ (to the
    round-trip tolerance), else a ConfigError."""
    from ..errors import ConfigError

    inverse = tuple(inverse)
    if operating_point is not None:
        point = dict(zip(xi, map(float, operating_point), strict=True))
        try:
            exact = {x: sp.Float(c, 30) for x, c in point.items()}
            zval = {zi: sp.Float(complex(p.xreplace(exact).evalf(30)).real, 30) for zi, p in zip(z, phi, strict=True)}
            back = [complex(e.xreplace(zval).evalf(30)) for e in inverse]
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            back = [complex(math.nan)] * len(inverse)
        scale = 1 + max(abs(c) for c in point.values())
        err = max((abs(b - point[x]) for b, x in zip(back, xi, strict=True)), default=0.0)
        if not err <= ROUND_TRIP_TOL * scale:
            shown = ", ".join(f"{x} = {b.real:.6g}" for b, x in zip(back, xi, strict=True))
            raise ConfigError(
                "[linearization] inverse is not the branch of Φ⁻¹ through the operating point: "
                f"Φ⁻¹(Φ(ξ₀)) gives {shown} (off by {err:.3g}); give the inverse of that branch"
            )
    # denominators first: a vanishing one makes a root's argument NaN, and is the cause to report
    guards = sorted(_domain_guards(inverse), key=lambda g: g.kind != "nonzero")
    return ClosedForm(inverse, tuple(guards))
