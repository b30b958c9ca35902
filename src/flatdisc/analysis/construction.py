"""Constructing a flat output of a static feedback linearizable discrete system by
straightening the nested distributions (Frobenius).

When every Δ_k is projectable, D_1 ⊂ D_2 ⊂ … ⊂ D_s = TX with

    D_1(x⁺) = im ∂f/∂u,   D_{k+1}(x⁺) = ∂f/∂x·D_k(x) + im ∂f/∂u   at (x, u) = (g(x⁺), u*),

where g = f(·, u*)⁻¹ for a fixed input u* (any fibre point gives the same spaces). The
D_k are involutive; a chain of length κ has its head y with dy ⊥ D_{κ−1}, and
y, y⁺, …, y^{[κ−1]} are functions of x alone with d y^{[l]} ⊥ D_{κ−1−l}. So, from the top
level j = s down to 1, the first integrals of D_{j−1} are completed by new chain heads
independent of the shifts of the heads already found (ranks at a random point).

First integrals of an involutive distribution are found (a) for a constant distribution
as linear forms, (b) for a rank-one distribution spanned by ∂_{x_i} + Σ c_b ∂_{x_b} by
solving its characteristic equations dx_b/dx_i = c_b with SymPy's ``dsolve`` and solving
the general solution for the integration constants. Elsewhere the construction gives up
(returns None) rather than guess. Then γ (x = γ(y, …, y^{[s−1]})) and the input map
(u = ξ(y, …, y^{[s]})) are solved for with SymPy where it can.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import sympy as sp

from .discrete import DiscreteSystem
from .generic import independent_columns

MAX_OPS = 3000


@dataclass(frozen=True)
class ConstructedFlatOutput:
    """y (functions of x), the chain lengths, and γ and the input map when SymPy solved for them."""

    output: tuple[sp.Expr, ...]
    chains: tuple[int, ...]
    gamma: tuple[sp.Expr, ...] | None
    input_map: tuple[sp.Expr, ...] | None
    shift_symbols: tuple[tuple[sp.Symbol, ...], ...]

    def as_dict(self) -> dict[str, Any]:
        return {
            "output": [sp.sstr(e) for e in self.output],
            "chains": list(self.chains),
            "gamma": None if self.gamma is None else [sp.sstr(e) for e in self.gamma],
            "input_map": None if self.input_map is None else [sp.sstr(e) for e in self.input_map],
            "shift_symbols": [[str(s) for s in row] for row in self.shift_symbols],
        }


def _point(symbols, rng: random.Random) -> dict[sp.Symbol, sp.Rational]:
    return {s: sp.Rational(rng.randint(150, 900), 1000) for s in symbols}


def _simplify(e: sp.Expr) -> sp.Expr:
    e = sp.cancel(sp.together(e))
    return sp.simplify(e) if sp.count_ops(e) < 200 else e


def distributions(system: DiscreteSystem, dims: Sequence[int], values: dict) -> list[sp.Matrix] | None:
    """Bases of D_1, …, D_s as matrices of functions of x (columns), or None."""
    if system.map is None or system.inverse is None or system.inverse_inputs is None:
        return None
    x, u = list(system.states), list(system.inputs)
    f = sp.Matrix(system.map).subs(values)
    fx, fu = f.jacobian(x), f.jacobian(u)
    at = dict(zip(u, [e.subs(values) for e in system.inverse_inputs], strict=True))
    back = dict(zip(x, [e.subs(values) for e in system.inverse], strict=True))
    rng = random.Random(1)
    point = _point(x, rng)
    out: list[sp.Matrix] = []
    prev = sp.zeros(len(x), 0)
    for d in dims:
        cols = (fx * prev).row_join(fu) if prev.shape[1] else fu
        cols = cols.subs(at).subs(back, simultaneous=True)
        if sum(sp.count_ops(e) for e in cols) > MAX_OPS:
            return None
        cols = cols.applyfunc(_simplify)
        keep = independent_columns(cols, point, d)
        if len(keep) != d:
            return None
        prev = sp.Matrix.hstack(*[cols[:, j] for j in keep])
        out.append(prev)
    return out


def first_integrals(D: sp.Matrix, x: Sequence[sp.Symbol]) -> list[sp.Expr] | None:
    """n − rank D independent functions constant along D, or None (see the module docstring)."""
    n, d = D.shape
    if d == 0:
        return list(x)
    if not (D.free_symbols & set(x)):
        ann = D.T.nullspace()
        return [sp.expand((row.T * sp.Matrix(x))[0]) for row in ann]
    if d != 1:
        return None
    col = D[:, 0]
    i = next((k for k in range(n) if col[k] != 0 and not (col[k].free_symbols & set(x))), None)
    if i is None:
        i = next(k for k in range(n) if col[k] != 0)
    c = [sp.cancel(col[b] / col[i]) for b in range(n)]
    t = sp.Symbol("t_char", real=True)
    others = [b for b in range(n) if b != i]
    funcs = [sp.Function(f"X{b}")(t) for b in others]
    subs = {x[i]: t, **{x[b]: fb for b, fb in zip(others, funcs, strict=True)}}
    eqs = [sp.Eq(fb.diff(t), c[b].subs(subs)) for b, fb in zip(others, funcs, strict=True)]
    try:
        sol = sp.dsolve(eqs if len(eqs) > 1 else eqs[0])
    except (NotImplementedError, ValueError, TypeError):
        return None
    sols = sol if isinstance(sol, list) else [sol]
    constants = sorted({s for e in sols for s in e.free_symbols if s.name.startswith("C")}, key=str)
    if len(constants) != len(others):
        return None
    back = {t: x[i], **{fb: x[b] for b, fb in zip(others, funcs, strict=True)}}
    eqs_c = [sp.Eq(e.lhs.subs(back), e.rhs.subs(back)) for e in sols]
    try:
        found = sp.solve(eqs_c, constants, dict=True)
    except (NotImplementedError, ValueError):
        return None
    if not found:
        return None
    return [sp.simplify(found[0][cst]) for cst in constants]


def construct_flat_output(
    system: DiscreteSystem, dims: Sequence[int], values: dict | None = None
) -> ConstructedFlatOutput | None:
    """A flat output for the static feedback linearizable case (``dims`` = dim D_1 … D_s
    from the test), or None where SymPy cannot carry the construction through."""
    values = values or {}
    Ds = distributions(system, dims, values)
    if Ds is None:
        return None
    x, u = list(system.states), list(system.inputs)
    n = len(x)
    f = sp.Matrix(system.map).subs(values)
    ustar = dict(zip(u, [e.subs(values) for e in system.inverse_inputs], strict=True))  # type: ignore[union-attr]
    s = len(dims)
    d = [0, *dims]
    rng = random.Random(2)
    point = _point(x, rng)
    heads: list[tuple[sp.Expr, int]] = []  # (y, chain length)
    for j in range(s, 0, -1):
        integrals = first_integrals(Ds[j - 2] if j >= 2 else sp.zeros(n, 0), x)
        if integrals is None:
            return None
        have: list[sp.Expr] = []
        for y, kappa in heads:
            e = y
            for _ in range(kappa - j + 1):
                have.append(e)
                e = e.subs(dict(zip(x, f.subs(ustar), strict=True)), simultaneous=True)
        new_count = (d[j] - d[j - 1]) - ((d[j + 1] - d[j]) if j < s else 0)
        grad = lambda es: sp.Matrix(es).jacobian(x).subs(point) if es else sp.zeros(0, n)  # noqa: E731
        for cand in integrals:
            if new_count == 0:
                break
            if grad([*have, cand]).rank() > len(have):
                have.append(cand)
                heads.append((cand, j))
                new_count -= 1
        if new_count:
            return None
    heads.sort(key=lambda t: -t[1])
    output = tuple(sp.simplify(y) for y, _ in heads)
    chains = tuple(k for _, k in heads)
    gamma, inmap, syms = _parametrization(system, output, chains, f, values)
    return ConstructedFlatOutput(output, chains, gamma, inmap, syms)


def _parametrization(system: DiscreteSystem, output, chains, f: sp.Matrix, values: dict):
    x, u = list(system.states), list(system.inputs)
    names = [[sp.Symbol(f"y{i + 1}_{k}", real=True) for k in range(kappa + 1)] for i, kappa in enumerate(chains)]
    syms = tuple(tuple(row) for row in names)
    if len(x) > 4:
        return None, None, syms
    step = dict(zip(x, f, strict=True))
    eqs_x, eqs_u = [], []
    for i, (y, kappa) in enumerate(zip(output, chains, strict=True)):
        e = y
        for k in range(kappa):
            eqs_x.append(sp.numer(sp.cancel(sp.together(e - names[i][k]))))
            e = e.subs(step, simultaneous=True)
        eqs_u.append(sp.numer(sp.cancel(sp.together(e - names[i][kappa]))))
    rng = random.Random(3)
    xp = _point(x, rng)
    up = _point(u, rng)
    try:
        sols = sp.solve(eqs_x, x, dict=True)
        gamma = _pick(sols, x, _values(output, chains, step, names, xp, up, kappa_shift=0), xp)
        if gamma is None:
            return None, None, syms
        eq_u = [
            sp.numer(sp.cancel(sp.together(e.subs(dict(zip(x, gamma, strict=True)), simultaneous=True)))) for e in eqs_u
        ]
        sol_u = sp.solve(eq_u, u, dict=True)
        inmap = _pick(sol_u, u, _values(output, chains, step, names, xp, up, kappa_shift=1), up)
    except (NotImplementedError, ValueError, KeyError, TypeError):
        return None, None, syms
    return gamma, inmap, syms


def _values(output, chains, step, names, xp, up, *, kappa_shift: int) -> dict:
    """The values of y_i_k at the point (xp, up) (shifts up to κ_i − 1 + kappa_shift)."""
    vals = {}
    for i, (y, kappa) in enumerate(zip(output, chains, strict=True)):
        e = y
        for k in range(kappa + kappa_shift):
            vals[names[i][k]] = sp.simplify(e.subs({**xp, **up}))
            e = e.subs(step, simultaneous=True)
    return vals


def _pick(sols: list[dict], unknowns, yvals: dict, expected: dict) -> tuple[sp.Expr, ...] | None:
    """The solution that reproduces the point it was generated from."""
    for sol in sols:
        if any(v not in sol for v in unknowns):
            continue
        try:
            ok = all(
                abs(complex(sp.N(sol[v].subs(yvals).subs(expected), 20)) - complex(expected[v])) < 1e-12
                for v in unknowns
            )
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if ok:
            return tuple(sp.simplify(sol[v]) for v in unknowns)
    return None
