"""Algebraizing an expression for the zero test of :mod:`flatdisc.certificate.zero_test`:
tan, cot, sec, csc as quotients of sin and cos, sin/cos of sums and integer multiples expanded,
each sin θ, cos θ of a symbol θ a circle pair (s_θ, c_θ) with s_θ² + c_θ² = 1, every other
non-rational atom a fresh symbol κ (then the result is *inexact*: R ≡ 0 proves E ≡ 0, not conversely)."""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from ..model.expressions import as_expr

_TRIG_REWRITES = {
    sp.tan: lambda a: sp.sin(a) / sp.cos(a),
    sp.cot: lambda a: sp.cos(a) / sp.sin(a),
    sp.sec: lambda a: 1 / sp.cos(a),
    sp.csc: lambda a: 1 / sp.sin(a),
}


@dataclass
class Algebraizer:
    """Maps expressions to rational functions in variables, circle pairs (s_θ, c_θ) and
    fresh symbols for non-rational atoms (see the module docstring). One instance keeps
    the same symbols for the same θ and the same atom across expressions."""

    keep_constants: bool = False  # leave √2, E, … as SymPy numbers instead of fresh symbols
    circles: dict[sp.Symbol, tuple[sp.Symbol, sp.Symbol]] = field(default_factory=dict)
    atoms: dict[sp.Expr, sp.Symbol] = field(default_factory=dict)
    exact: bool = True
    _cache: dict[sp.Expr, sp.Expr] = field(default_factory=dict)

    def __call__(self, expr: sp.Expr) -> sp.Expr:
        return self._walk(trig_normal(as_expr(expr)))

    def circle(self, theta: sp.Symbol) -> tuple[sp.Symbol, sp.Symbol]:
        if theta not in self.circles:
            self.circles[theta] = (sp.Dummy(f"s_{theta}"), sp.Dummy(f"c_{theta}"))
        return self.circles[theta]

    def _atom(self, e: sp.Expr) -> sp.Expr:
        if self.keep_constants and e.is_number:
            return e
        if e is not sp.pi:  # pi is transcendental: a free symbol for it loses nothing
            self.exact = False
        if e not in self.atoms:
            self.atoms[e] = sp.Dummy("kappa")
        return self.atoms[e]

    def _walk(self, e: sp.Expr) -> sp.Expr:
        hit = self._cache.get(e)
        if hit is not None:
            return hit
        if e.is_Symbol or e.is_Rational:
            out = e
        elif e.is_Float:
            out = sp.Rational(repr(float(e)))
        elif e.is_Add or e.is_Mul:
            out = e.func(*(self._walk(a) for a in e.args))
        elif e.is_Pow and e.exp.is_Integer:
            out = self._walk(e.base) ** e.exp
        elif e.is_Pow and e.exp.is_Rational and not e.base.is_number:
            # b^(p/q) = (b^(1/q))^p: one atom per root, so √b, 1/√b and b^(3/2) stay related
            out = self._atom(e.base ** sp.Rational(1, e.exp.q)) ** e.exp.p
        elif isinstance(e, (sp.sin, sp.cos)) and e.args[0].is_Symbol:
            s, c = self.circle(e.args[0])
            out = s if isinstance(e, sp.sin) else c
        else:
            out = self._atom(e)
        self._cache[e] = out
        return out


def trig_normal(expr: sp.Expr) -> sp.Expr:
    """tan, cot, sec, csc as quotients of sin, cos; sin/cos of sums and integer multiples
    expanded, so that every remaining sin/cos has a single symbol as argument when possible."""
    e = expr
    for f, rw in _TRIG_REWRITES.items():
        if e.has(f):
            e = e.replace(f, rw)
    if e.has(sp.sin, sp.cos):
        e = e.replace(
            lambda x: isinstance(x, (sp.sin, sp.cos)) and not x.args[0].is_Symbol and not x.args[0].is_number,
            lambda x: sp.expand_trig(x),
        )
    return e


def reduce(expr: sp.Expr) -> sp.Expr:
    """Exact rational normal form, with trigonometric identities applied when present."""
    out = sp.cancel(sp.together(expr))
    if out.has(sp.sin, sp.cos, sp.tan):
        out = sp.cancel(sp.together(sp.trigsimp(out)))
    return out
