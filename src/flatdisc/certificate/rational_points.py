"""Rational points for the zero test of :mod:`flatdisc.certificate.zero_test`: random rational
points, uniformly drawn points of S^k and of the circles' rational parametrization
s = 2t/(1+t²), c = (1−t²)/(1+t²) (S = {k/1000 : |k| ≤ 10⁹}), the degree bound of an
algebraized rational expression tree (for the Schwartz–Zippel bound d/|S|) and its exact
evaluation in rational arithmetic."""

from __future__ import annotations

import random
from collections.abc import Iterable, Mapping
from fractions import Fraction

import sympy as sp

from .algebraize import Algebraizer

RANGE = 10**9  # numerators k of the rational coordinates k/DENOMINATOR
DENOMINATOR = 1000


def random_point(symbols: Iterable[sp.Symbol], rng: random.Random) -> dict[sp.Symbol, sp.Expr]:
    """A random rational point, positive for positive symbols, in (−1, 1) otherwise,
    kept away from 0 so that typical chart boundaries are avoided."""
    point = {}
    for s in symbols:
        value = sp.Rational(rng.randint(150, 900), 1000)
        if not s.is_positive and rng.random() < 0.5:
            value = -value
        point[s] = value
    return point


# ---------------------------------------------------------------- exact evaluation


def degree_bound(expr: sp.Expr, weights: Mapping[sp.Symbol, int]) -> tuple[int, int]:
    """(deg numerator, deg denominator) bounds of a rational expression tree, a symbol of
    weight w counting as a polynomial of degree w (2 for s, c in the parameter t)."""
    cache: dict[sp.Expr, tuple[int, int]] = {}

    def walk(e: sp.Expr) -> tuple[int, int]:
        if e in cache:
            return cache[e]
        if e.is_Symbol:
            w = weights.get(e, 1)
            out = (w, w if e in weights else 0)  # s = 2t/(1+t²): numerator and denominator of degree 2
        elif e.is_Rational:
            out = (0, 0)
        elif e.is_Add:
            parts = [walk(a) for a in e.args]
            den = sum(d for _, d in parts)
            out = (max(n + den - d for n, d in parts), den)
        elif e.is_Mul:
            parts = [walk(a) for a in e.args]
            out = (sum(n for n, _ in parts), sum(d for _, d in parts))
        elif e.is_Pow:
            n, d = walk(e.base)
            k = int(e.exp)
            out = (k * n, k * d) if k >= 0 else (-k * d, -k * n)
        else:  # pragma: no cover - algebraized trees hold nothing else
            raise TypeError(type(e))
        cache[e] = out
        return out

    return walk(expr)


def eval_exact(expr: sp.Expr, point: Mapping[sp.Symbol, Fraction]) -> Fraction:
    """R(point) in exact rational arithmetic; ZeroDivisionError on a pole."""
    cache: dict[sp.Expr, Fraction] = {}

    def walk(e: sp.Expr) -> Fraction:
        hit = cache.get(e)
        if hit is not None:
            return hit
        if e.is_Symbol:
            out = point[e]
        elif e.is_Rational:
            out = Fraction(int(e.p), int(e.q))
        elif e.is_Add:
            out = sum((walk(a) for a in e.args), Fraction(0))
        elif e.is_Mul:
            out = Fraction(1)
            for a in e.args:
                out *= walk(a)
        elif e.is_Pow:
            out = walk(e.base) ** int(e.exp)
        else:  # pragma: no cover
            raise TypeError(type(e))
        cache[e] = out
        return out

    return walk(expr)


def variety_point(symbols: Iterable[sp.Symbol], alg: Algebraizer, rng: random.Random) -> dict[sp.Symbol, Fraction]:
    """A uniformly drawn point of S^k on the variables and of the circles' rational
    parametrization (see the module docstring)."""
    point: dict[sp.Symbol, Fraction] = {}
    circle_syms = {x for pair in alg.circles.values() for x in pair}
    for s in symbols:
        if s in circle_syms:
            continue
        k = rng.randint(1, RANGE) if s.is_positive else rng.randint(-RANGE, RANGE)
        point[s] = Fraction(k, DENOMINATOR)
    for s, c in alg.circles.values():
        t = Fraction(rng.randint(-RANGE, RANGE), DENOMINATOR)
        point[s] = 2 * t / (1 + t * t)
        point[c] = (1 - t * t) / (1 + t * t)
    return point
