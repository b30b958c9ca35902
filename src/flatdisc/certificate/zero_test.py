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
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from fractions import Fraction

import mpmath
import sympy as sp

from ..model.expressions import as_expr

PRECISION = 50  # significant digits of the numeric decision
PROBES = 6  # real points of the numeric decision
EXACT_PROBES = 4  # rational points of the Schwartz–Zippel decision
RANGE = 10**9  # numerators k of the rational coordinates k/DENOMINATOR
DENOMINATOR = 1000
SYMBOLIC_LIMIT = 1500  # count_ops above which no symbolic normal form is attempted

_TRIG_REWRITES = {
    sp.tan: lambda a: sp.sin(a) / sp.cos(a),
    sp.cot: lambda a: sp.cos(a) / sp.sin(a),
    sp.sec: lambda a: 1 / sp.cos(a),
    sp.csc: lambda a: 1 / sp.sin(a),
}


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


def _display(expr: sp.Expr) -> sp.Expr:
    """A readable form of a non-zero residual, without spending long on it: factored
    when it is a small rational function (factoring around exp, powers with rational
    exponents etc. can take SymPy minutes), else as it is."""
    if sp.count_ops(expr) < 150 and _plain_rational(expr):
        try:
            return sp.factor(expr)
        except (sp.PolynomialError, TypeError, ValueError):
            return expr
    return expr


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
