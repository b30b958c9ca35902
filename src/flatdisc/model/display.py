"""Expressions as printed for a reader: numeric parameters by their values.

The symbolic work keeps every ``[parameters]`` entry a symbol (so that a certificate is
verified for all values, and A = −k/m stays exact); a printout, a generated file's comment or
a figure label shows what the configured system is. :func:`shown` substitutes the numeric
parameters (exactly, as the rationals of their decimal text, like
:meth:`ContinuousSystem.parameter_values`) and keeps the parameters declared ``"symbolic"``
symbols. Where it substituted anything, the exact decimals that result (p/q with q = 2^a 5^b,
such as 49/5) are shown as decimals (9.8); other rationals stay exact (10/3), exponents stay
rational (x**(1/2) is sqrt(x)). An expression without numeric parameters is printed unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from decimal import Decimal, localcontext

from ..lazy_import import sympy as sp

Parameters = Mapping["sp.Symbol", float | None]


def numeric_values(parameters: Parameters) -> dict[sp.Symbol, sp.Rational]:
    """{p: value} for the parameters with a numeric value (symbolic ones left out)."""
    return {p: sp.Rational(repr(float(v))) for p, v in parameters.items() if v is not None}


def _terminating(r: sp.Rational) -> bool:
    q = int(r.q)
    for f in (2, 5):
        while q % f == 0:
            q //= f
    return q == 1


def _decimal(r: sp.Rational) -> sp.Expr:
    """p/q as a Float printing as its exact decimal (q = 2^a 5^b), else r itself."""
    if r.is_Integer or not _terminating(r):
        return r
    with localcontext() as ctx:
        ctx.prec = 60
        text = str(Decimal(int(r.p)) / Decimal(int(r.q)))
    digits = len(text.lstrip("-").replace(".", "").split("E")[0].lstrip("0"))
    return sp.Float(text, max(15, digits))


def _decimals(e: sp.Expr) -> sp.Expr:
    """Every exact-decimal rational of e as a decimal, except in exponents."""
    if e.is_Rational:
        return _decimal(e)
    if e.is_Pow:
        return sp.Pow(_decimals(e.base), e.exp)
    if not e.args or isinstance(e, sp.Symbol):
        return e
    return e.func(*(_decimals(a) for a in e.args))


def shown(expr: sp.Expr, parameters: Parameters) -> sp.Expr:
    """``expr`` with the numeric parameters substituted (see the module docstring)."""
    if not isinstance(expr, sp.Basic):  # a plain number
        expr = sp.Float(expr) if isinstance(expr, float) else sp.Integer(expr)
    values = {p: v for p, v in numeric_values(parameters).items() if p in expr.free_symbols}
    if not values:
        return expr
    return _decimals(expr.xreplace(values))


def shown_text(expr: sp.Expr, parameters: Parameters) -> str:
    """SymPy's plain text of :func:`shown`."""
    return sp.sstr(shown(expr, parameters))


def shown_latex(expr: sp.Expr, parameters: Parameters) -> str:
    """LaTeX of :func:`shown` (for figure labels)."""
    return sp.latex(shown(expr, parameters))
