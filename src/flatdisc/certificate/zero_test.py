"""Deciding whether a symbolic expression vanishes identically, soundly.

An expression E(ξ) built from the states, inputs and parameters is first *algebraized*:
``tan``, ``cot``, ``sec``, ``csc`` become quotients of ``sin``/``cos``, ``sin``/``cos`` of sums
and integer multiples are expanded, and each ``sin θ``, ``cos θ`` of a symbol θ becomes a
pair of symbols (s_θ, c_θ) subject to s_θ² + c_θ² = 1. Since θ, sin θ, cos θ satisfy no
other algebraic relation, E ≡ 0 exactly when the algebraized rational function R vanishes
on the variety V = {s_θ² + c_θ² = 1}. ``pi`` is transcendental and is kept as a symbol.
Anything else that is not rational (exp, log, sqrt, other powers, inverse trig, abs,
constants such as √2) is replaced by a fresh symbol κ: then R ≡ 0 still *proves* E ≡ 0
(specialize κ), but R ≢ 0 does not prove E ≢ 0, and such an R is called inexact.

The decision, in order:

1. **Exact evaluation at random rational points of V** (Schwartz–Zippel). Each variable is
   drawn uniformly from S = {k/1000 : |k| ≤ 10⁹} (positive symbols from k ≥ 1), each circle
   through its rational parametrization s = 2t/(1+t²), c = (1−t²)/(1+t²) with t ∈ S, and R
   is evaluated in exact rational arithmetic. A numerator of degree ≤ d that is not
   identically zero vanishes at such a point with probability ≤ d/|S|; the degree bound d
   is computed from the expression tree. A non-zero value at a point proves R ≢ 0.
2. If R vanished at every point: a symbolic proof (``cancel`` and reduction of the
   numerator modulo s² + c² − 1) when R is small enough → ``"symbolic"``; otherwise R ≡ 0 is
   accepted with the Schwartz–Zippel bound → ``"numeric at N points, exact rational …"``.
   A symbolic normal form that is non-zero overrides the evaluations.
3. If R ≢ 0 and R is exact, E ≢ 0: a failure. If R is inexact, E is evaluated in mpmath at
   N real points with D significant digits, each coordinate of magnitude in [1/2, 2] (so
   that no term is tiny), and compared with the sum of the magnitudes of its terms; a value
   above 10⁻ᴰ of that scale is a non-zero value (a failure); otherwise E ≡ 0 is accepted as
   ``"numeric at N points, D digits"``.

A failure carries a real point and the value of E there.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass

import mpmath
import sympy as sp

from ..model.expressions import as_expr, expansion_terms
from .algebraize import Algebraizer
from .rational_points import RANGE, degree_bound, eval_exact, variety_point

PRECISION = 50  # significant digits of the numeric decision
PROBES = 6  # real points of the numeric decision
EXACT_PROBES = 4  # rational points of the Schwartz–Zippel decision
SYMBOLIC_LIMIT = 1500  # count_ops above which no symbolic normal form is attempted


@dataclass(frozen=True)
class ZeroTest:
    """The verdict on E ≡ 0.

    ``method`` is ``"symbolic"``, ``"numeric at N points, exact rational arithmetic (…)"``
    or ``"numeric at N points, D digits"``. For a non-zero E, ``point`` is a real point
    where E ≠ 0 and ``value`` the value there (``None`` if none could be evaluated).
    """

    zero: bool
    method: str
    residual: sp.Expr
    point: Mapping[sp.Symbol, float] | None = None
    value: float | complex | None = None

    def witness(self) -> str:
        """``at x1 = 0.62, x2 = -1.3: value ≈ 4.2e-05`` (empty without a point)."""
        if self.point is None:
            return ""
        coords = ", ".join(f"{s} = {mpmath.nstr(v, 6)}" for s, v in self.point.items())
        return f"{'at ' + coords + ': ' if coords else ''}value ≈ {mpmath.nstr(self.value, 8)}"


def _symbolic_zero(R: sp.Expr, alg: Algebraizer) -> bool:
    """R ≡ 0 on the variety, by cancel and reduction of the numerator modulo s² + c² − 1."""
    num = sp.numer(sp.cancel(sp.together(R)))
    for s, c in alg.circles.values():
        if num.has(s):
            num = sp.rem(sp.expand(num), s**2 + c**2 - 1, s)
    return sp.expand(num) == 0


# ---------------------------------------------------------------- numeric evaluation


def _magnitude(e: sp.Expr) -> sp.Expr:
    """An expression whose value is the size of the terms of e (|·| through sums and
    products), the scale against which cancellation to rounding is measured."""
    if e.is_Add or e.is_Mul:
        return e.func(*(_magnitude(a) for a in e.args))
    if e.is_Pow and e.exp.is_Integer and e.exp > 0:
        return _magnitude(e.base) ** e.exp
    return sp.Abs(e)


def _numeric_points(expr: sp.Expr, rng: random.Random, count: int):
    """Yield (point, value, scale) at ``count`` real points where E evaluates, with
    coordinates of magnitude in [1/2, 2], in mpmath at PRECISION + 20 digits."""
    free = sorted(expr.free_symbols, key=str)
    f = sp.lambdify(free, expr, "mpmath")
    g = sp.lambdify(free, _magnitude(expr), "mpmath")
    tries = 0
    found = 0
    with mpmath.workdps(PRECISION + 20):
        while found < count and tries < 4 * count:
            tries += 1
            point = {}
            for s in free:
                v = mpmath.mpf(rng.uniform(0.5, 2.0))
                if not s.is_positive and rng.random() < 0.5:
                    v = -v
                point[s] = v
            try:
                value = f(*point.values())
                scale = g(*point.values())
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                continue
            if isinstance(value, mpmath.mpc) and abs(value.imag) > 0 and abs(value.imag) > 1e-40 * abs(value):
                continue  # outside the real domain of a branch
            value = mpmath.re(value)
            if not (mpmath.isfinite(value) and mpmath.isfinite(scale)) or scale == 0:
                continue
            found += 1
            yield point, value, mpmath.re(scale)


def _witness(expr: sp.Expr, seed: int) -> tuple[dict | None, object]:
    """A real point where E is visibly non-zero (the largest relative value found)."""
    rng = random.Random(seed + 7919)
    best = None
    try:
        for point, value, scale in _numeric_points(expr, rng, PROBES):
            rel = abs(value) / scale
            if best is None or rel > best[0]:
                best = (rel, point, value)
    except Exception:  # noqa: BLE001 - a display aid only: an unprintable witness is no witness
        best = None
    if best is None:
        return None, None
    return best[1], best[2]


FACTOR_TERMS = 60  # factor a residual for a message only when its expansion has at most this many terms
FACTOR_DEGREE = 12  # … and no integer power above this (sin(x1)**64*cos(x2)**64 took minutes)


def _small_for_factor(e: sp.Expr) -> bool:
    """Whether factoring ``e`` for a message is cheap: few operations, plainly rational,
    at most FACTOR_TERMS terms expanded and no integer exponent above FACTOR_DEGREE."""
    if sp.count_ops(e) >= 150 or not _plain_rational(e):
        return False
    if any(p.exp.is_Integer and abs(p.exp) > FACTOR_DEGREE for p in e.atoms(sp.Pow)):
        return False
    return expansion_terms(e, cap=FACTOR_TERMS) <= FACTOR_TERMS


def _display(expr: sp.Expr) -> sp.Expr:
    """A readable form of a non-zero residual, without spending long on it: factored
    when it is a small rational function (factoring around exp, powers with rational
    exponents etc. can take SymPy minutes), else as it is."""
    if _small_for_factor(expr):
        try:
            return sp.factor(expr)
        except (sp.PolynomialError, TypeError, ValueError):
            return expr
    return expr


def readable(e: sp.Expr) -> str:
    """A short readable form of an expression for an error message: the cancelled,
    factored rational function when it is small and plainly rational, else as it is."""
    try:
        if _small_for_factor(e):
            return sp.sstr(sp.factor(sp.cancel(sp.together(e))))
    except (sp.PolynomialError, TypeError, ValueError, NotImplementedError):
        pass
    return sp.sstr(e)


def _plain_rational(expr: sp.Expr) -> bool:
    """Only +, ×, integer powers, symbols and rationals (sin/cos allowed as generators)."""
    for node in sp.preorder_traversal(expr):
        if node.is_Symbol or node.is_Rational or node.is_Add or node.is_Mul:
            continue
        if node.is_Pow and node.exp.is_Integer:
            continue
        if isinstance(node, (sp.sin, sp.cos)) and node.args[0].is_Symbol:
            continue
        return False
    return True


def _sz_method(points: int, degree: int) -> str:
    bound = (degree / RANGE) ** points if degree else 0.0  # |S| ≥ RANGE (positive symbols)
    exp10 = math.floor(math.log10(bound)) + 1 if bound > 0 else -300
    return f"numeric at {points} points, exact rational arithmetic (Schwartz–Zippel: P(error) < 1e{exp10})"


def test_zero(expr: sp.Expr, *, seed: int = 0) -> ZeroTest:
    """Is ``expr`` identically zero? See the module docstring for the method."""
    expr = as_expr(expr)
    if expr == 0:
        return ZeroTest(True, "symbolic", sp.Integer(0))
    rng = random.Random(seed)
    alg = Algebraizer()
    R = alg(expr)
    if R == 0:
        return ZeroTest(True, "symbolic", sp.Integer(0))
    free = sorted(R.free_symbols, key=str)
    weights = {x: 2 for pair in alg.circles.values() for x in pair}
    degree, _ = degree_bound(R, weights)
    nonzero_exact = False
    evaluated = 0
    for _ in range(4 * EXACT_PROBES):
        if evaluated == EXACT_PROBES:
            break
        try:
            value = eval_exact(R, variety_point(free, alg, rng))
        except ZeroDivisionError:
            continue
        evaluated += 1
        if value != 0:
            nonzero_exact = True
            break
    if not nonzero_exact:
        if sp.count_ops(R) < SYMBOLIC_LIMIT:
            if _symbolic_zero(R, alg):
                return ZeroTest(True, "symbolic", sp.Integer(0))
            nonzero_exact = True  # the normal form overrides the evaluations
        elif evaluated == EXACT_PROBES:
            return ZeroTest(True, _sz_method(EXACT_PROBES, degree), sp.Integer(0))
    if nonzero_exact and alg.exact:
        point, value = _witness(expr, seed)
        return ZeroTest(False, "symbolic", _display(expr), point, value)
    return _numeric_decision(expr, seed)


def _numeric_decision(expr: sp.Expr, seed: int) -> ZeroTest:
    """High-precision evaluation at real points (step 3 of the module docstring)."""
    rng = random.Random(seed + 104729)
    tol = mpmath.mpf(10) ** (-PRECISION)
    count = 0
    try:
        for point, value, scale in _numeric_points(expr, rng, PROBES):
            count += 1
            if abs(value) > tol * scale:
                return ZeroTest(False, f"numeric at {count} points, {PRECISION} digits", _display(expr), point, value)
    except Exception:  # noqa: BLE001 - mpmath may fail on an exotic function: undecided below
        count = 0
    if count < PROBES:
        return ZeroTest(
            False,
            f"undecided: only {count} of {PROBES} random points could be evaluated",
            _display(expr),
        )
    return ZeroTest(True, f"numeric at {PROBES} points, {PRECISION} digits", sp.Integer(0))
