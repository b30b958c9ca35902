"""A symbolic certificate, valid for every value of the step h, that span{∂/∂u} is not
projectable along the map (the first step of the forward-flatness test).

With K = ker Df spanned by k_j, the distribution Δ₀ = span{∂/∂u} is projectable iff
Df·[k_j, ∂/∂u_i] = k_j(∂f/∂u_i) lies in im ∂f/∂u for all i, j (since Df·[k, e] = k(Df·e)
for every vector field e and every k ∈ K). Writing k_j = det(P) e_{s_j} − adj(P) Q e_j
(P the n pivot columns of Df, Q the others, s_j the fibre coordinates) and choosing m
rows R with det ∂f_R/∂u ≢ 0, the obstructions are the (m+1)-minors

    det(f_{u,R}) c_i − f_{u,i} adj(f_{u,R}) c_R,   c = k_j(∂f/∂u_l), i ∉ R,

all polynomial in the entries. For a fixed h₀ every obstruction vanishes identically in
(x, u) iff h₀ is a root of its content with respect to (x, u) (the gcd of its
coefficients, a polynomial in h). So the set of h > 0 where Δ₀ *is* projectable is the
set of positive roots of the gcd of the contents: usually empty, and then "Δ₀ is not
projectable" holds for every h > 0, not just for the sampled one. With one input this
means E₀ = 0, D₁ = 0: not forward flat for every h > 0; with more inputs it means not
static feedback linearizable for every h > 0.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Any

import sympy as sp

from .discrete import DiscreteSystem
from .generic import independent_columns

MAX_STATES = 4
MAX_OPS = 600


@dataclass(frozen=True)
class StepCertificate:
    """The obstruction (one representative, factored) and the exceptional positive h."""

    parameter: str
    obstruction: str
    exceptional: tuple[str, ...]
    statement: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "parameter": self.parameter,
            "obstruction": self.obstruction,
            "exceptional_values": list(self.exceptional),
            "statement": self.statement,
        }


def _generic_point(symbols, rng: random.Random) -> dict[sp.Symbol, sp.Rational]:
    return {
        s: sp.Rational(rng.randint(150, 900), 1000) * (1 if s.is_positive or rng.random() < 0.5 else -1)
        for s in symbols
    }


def _pick_columns(M: sp.Matrix, count: int, point: dict) -> list[int] | None:
    """``count`` ≥ 1 columns of M independent at ``point``, or None where there are fewer."""
    chosen = independent_columns(M, point, count)
    return chosen if len(chosen) == count else None


def _content(expr: sp.Expr, h: sp.Symbol) -> sp.Expr | None:
    """gcd of the coefficients (polynomials in h) of expr as a polynomial in everything else."""
    numer = sp.numer(sp.together(expr))
    numer = sp.expand(numer)
    if numer == 0:
        return sp.Integer(0)
    gens = sorted(numer.free_symbols - {h}, key=str)
    gens += sorted(numer.atoms(sp.Function), key=sp.default_sort_key)
    try:
        poly = sp.Poly(numer, *gens) if gens else None
    except sp.PolynomialError:
        return None
    if poly is None:
        return numer
    coeffs = poly.coeffs()
    if any(c.free_symbols - {h} for c in coeffs):
        return None
    return sp.factor(sp.gcd_list(coeffs)) if len(coeffs) > 1 else sp.factor(coeffs[0])


def step_certificate(system: DiscreteSystem, h: sp.Symbol, *, seed: int = 0) -> StepCertificate | None:
    """The certificate of the module docstring, or None where it does not apply (Δ₀ is
    projectable, the map is not available symbolically, or it is too large)."""
    if system.map is None or system.n > MAX_STATES:
        return None
    if sum(sp.count_ops(e) for e in system.map) > MAX_OPS:
        return None
    n, m = system.n, system.m
    w = [*system.states, *system.inputs]
    f = sp.Matrix(system.map)
    others = {p: sp.Rational(repr(float(v))) for p, v in system.parameters.items() if v is not None and p != h}
    f = f.subs(others)
    Df = f.jacobian(w)
    rng = random.Random(seed)
    point = _generic_point([*w, h, *[p for p in system.symbolic_parameters() if p != h]], rng)
    piv = _pick_columns(Df, n, point)
    if piv is None:
        return None
    free = [j for j in range(n + m) if j not in piv]
    P = Df.extract(list(range(n)), piv)
    Q = Df.extract(list(range(n)), free)
    detP = sp.cancel(P.det(method="berkowitz"))
    adjP = P.adjugate(method="berkowitz")
    fu = Df[:, n:]
    rows = _pick_columns(fu.T, m, point)
    if rows is None:
        return None
    fuR = fu.extract(rows, list(range(m)))
    detR = fuR.det(method="berkowitz")
    adjR = fuR.adjugate(method="berkowitz")
    entries: list[sp.Expr] = []
    for j in range(m):
        k = [sp.Integer(0)] * (n + m)
        k[free[j]] = detP
        kp = -adjP * Q[:, j]
        for a, col in enumerate(piv):
            k[col] = kp[a]
        for col_u in range(m):
            c = sp.Matrix([sum(k[i] * sp.diff(fu[r, col_u], w[i]) for i in range(n + m)) for r in range(n)])
            cR = c.extract(rows, [0])
            proj = fu * adjR * cR
            for i in range(n):
                if i not in rows:
                    entries.append(sp.cancel(sp.together(detR * c[i] - proj[i])))
    nonzero = [e for e in entries if e != 0]
    if not nonzero:
        return None
    contents = []
    for e in nonzero:
        c = _content(e, h)
        if c is None:
            return None
        contents.append(c)
    g = sp.gcd_list(contents) if len(contents) > 1 else contents[0]
    roots = sorted({r for r in sp.Poly(g, h).real_roots() if r > 0}) if g.has(h) else []
    exceptional = tuple(sp.sstr(r) for r in roots)
    representative = min(nonzero, key=sp.count_ops)
    what = "not forward flat" if m == 1 else "not static feedback linearizable"
    where = f"every {h} > 0" + (f" except {', '.join(exceptional)}" if exceptional else "")
    statement = (
        f"span{{∂/∂u}} is not projectable along the map for {where} (symbolic obstruction), so the system is "
        f"{what} for {where}"
    )
    return StepCertificate(str(h), sp.sstr(sp.factor(representative)), exceptional, statement)
