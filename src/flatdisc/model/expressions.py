"""Restricted parser from strings to SymPy expressions.

User strings (from TOML files or the command line) are parsed with Python's :mod:`ast`
and translated node by node into SymPy. Only numbers, the declared symbols, the
operators ``+ - * / **``, a fixed set of elementary functions and the constants ``pi`` and
``E`` are accepted; anything else (attribute access, subscripts, lambdas, keyword arguments,
unknown names, non-ASCII characters) is a :class:`~flatdisc.errors.ConfigError`. Nothing is
ever passed to ``eval`` or ``sympify``. Float literals become exact rationals (``0.05`` →
1/20) so symbolic checks stay exact.

Every expression is real and finite where it is defined: a constant that folds to a
non-real number (``sqrt(-1)``, ``log(-1)``, ``(-1)**(1/3)``, ``asin(2)``), to ``zoo`` or
``nan`` (``log(0)``, ``0**-1``, ``atan2(0, 0)``), a division by zero after folding, a
logarithm to a base that is not positive and ≠ 1, or a constant beyond the range of a double
is refused with the piece of text it comes from. The work is bounded before anything
expensive happens (:data:`MAX_DIGITS`, :data:`MAX_EXPONENT`, :data:`MAX_TERMS`,
:data:`MAX_DEPTH`, :data:`MAX_LENGTH`). Sums and products are flattened, so a sum of
thousands of terms parses.

What SymPy's :func:`~sympy.printing.str.sstr` prints for an expression of this vocabulary
parses back to the same expression (``E`` is Euler's number, ``Abs`` is ``abs``); that is
why ``E``, ``I``, ``oo``, ``zoo``, ``nan``, the function names and Python's keywords cannot
be declared as names (:func:`name_problem`). Names are ASCII identifiers only: Python's
parser would normalize ``ｘ1`` (fullwidth) to ``x1`` (NFKC), TOML keys are not normalized.
"""

from __future__ import annotations

import ast
import keyword
import math
import numbers
import re
import sys
from collections.abc import Callable, Iterable, Mapping

import sympy as sp

from ..errors import ConfigError, ExpressionTypeError

FUNCTIONS: dict[str, Callable[..., sp.Expr]] = {
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
    "asin": sp.asin,
    "acos": sp.acos,
    "atan": sp.atan,
    "atan2": sp.atan2,
    "sinh": sp.sinh,
    "cosh": sp.cosh,
    "tanh": sp.tanh,
    "exp": sp.exp,
    "log": sp.log,
    "sqrt": sp.sqrt,
    "abs": sp.Abs,
    "Abs": sp.Abs,  # as SymPy prints abs: printouts parse back
}
#: the number of arguments of each function (log: log(x) or log(x, base))
ARITY: dict[str, tuple[int, ...]] = {name: (1,) for name in FUNCTIONS} | {"atan2": (2,), "log": (1, 2)}
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi, "E": sp.E}  # E as SymPy prints exp(1)
#: what SymPy prints for values that are not real numbers: never a name (a printout would read back wrongly)
NON_REAL_NAMES = frozenset({"I", "oo", "zoo", "nan"})
RESERVED = frozenset(FUNCTIONS) | frozenset(CONSTANTS) | NON_REAL_NAMES

MAX_LENGTH = 20_000  # characters of one expression
MAX_EXPONENT = 64  # |a numeric exponent|, also after folding: (x1**64)**64 = x1**4096 is refused
MAX_DIGITS = 100  # decimal digits of an integer, numerator or denominator, also after folding
MAX_TERMS = 1_000  # terms the full expansion of an expression may produce (an upper bound)
MAX_DEPTH = 100  # nesting levels (a chain of + - or * / counts as one level)
MAX_MAGNITUDE = sys.float_info.max  # a constant larger than this overflows a double

_NOT_FINITE = (sp.zoo, sp.nan, sp.oo, sp.S.NegativeInfinity)
_LONG_NUMBER = re.compile(rf"(?<![A-Za-z_0-9])[0-9][0-9_]{{{MAX_DIGITS},}}")


class _Reject(Exception):
    """Internal: the text is not an allowed expression; the message says why."""


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot be a declared symbol (states, inputs, parameters, …), or None.

    A name is an ASCII identifier that does not start with ``_``, is no Python keyword
    (``lambda``, ``if``: an expression could not use it) and is none of :data:`RESERVED`
    (functions, ``pi``, ``E``, and ``I``, ``oo``, ``zoo``, ``nan``, which SymPy prints for
    values that are not real numbers). Other names SymPy uses (``S``, ``N``, ``beta``,
    ``gamma``) are plain symbols everywhere: text is never given to SymPy's own parser.
    """
    if not isinstance(name, str) or not name.isidentifier() or name.startswith("_"):
        return f"{name!r} is not a valid symbol name (a letter, then letters, digits, _)"
    if not name.isascii():
        bad = next(c for c in name if not c.isascii())
        return (
            f"{name!r} is not a valid symbol name: names are ASCII letters, digits and _ "
            f"({bad!r} is U+{ord(bad):04X}; Python would read it as {_nfkc(name)!r})"
        )
    if keyword.iskeyword(name):
        return f"'{name}' is a Python keyword, not a valid symbol name"
    if name in RESERVED:
        return f"'{name}' is the name of a function or constant of the expression syntax"
    return None


def _nfkc(name: str) -> str:
    import unicodedata

    return unicodedata.normalize("NFKC", name)


def _quoted(text: str) -> str:
    return text if len(text) <= 120 else text[:100] + " ... " + text[-15:]


def parse_expression(
    text: object,
    symbols: Mapping[str, sp.Symbol],
    *,
    where: str = "expression",
) -> sp.Expr:
    """Parse ``text`` into a real SymPy expression over ``symbols``.

    ``where`` names the location for error messages, e.g. ``"seed.toml: [system] dynamics[2]"``.
    Numbers (int or float) are accepted as well as strings. See the module docstring for
    what is refused and the limits on the work.
    """
    if isinstance(text, bool):
        raise ConfigError(f"{where}: expected an expression, got the boolean {text!r}")
    if isinstance(text, int):
        try:
            return _check_rational(sp.Integer(text))
        except _Reject as exc:
            raise ConfigError(f"{where}: {exc}") from None
    if isinstance(text, float):
        try:
            return _check_rational(_number(text, where))
        except _Reject as exc:
            raise ConfigError(f"{where}: {exc}") from None
    if not isinstance(text, str):
        raise ConfigError(f"{where}: expected an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ConfigError(f"{where}: expression longer than the limit of {MAX_LENGTH} characters")
    if not text.strip():
        raise ConfigError(f"{where}: empty expression")
    bad = next((c for c in text if not c.isascii()), None)
    if bad is not None:
        raise ConfigError(
            f"{where}: non-ASCII character {bad!r} (U+{ord(bad):04X}) in '{_quoted(text)}': "
            "expressions are ASCII (names, digits, operators)"
        )
    long = _LONG_NUMBER.search(text)
    if long:
        raise ConfigError(
            f"{where}: a number of {len(long.group().replace('_', ''))} digits in '{_quoted(text)}' exceeds "
            f"the limit of {MAX_DIGITS} digits"
        )
    old = sys.getrecursionlimit()
    try:
        # a long sum is a deep left-nested tree for ast; its depth is at most len(text)
        sys.setrecursionlimit(max(old, len(text) + 100))
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"{where}: syntax error in '{_quoted(text)}': {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise ConfigError(f"{where}: expression '{text[:60]}...' is too deeply nested") from None
    finally:
        sys.setrecursionlimit(old)
    try:
        expr = _Converter(symbols).convert(tree.body, 0)
        _check_whole(expr)
    except _Reject as exc:
        raise ConfigError(f"{where}: {exc} in '{_quoted(text)}'") from None
    except RecursionError:
        raise ConfigError(f"{where}: expression '{text[:60]}...' is too deeply nested") from None
    return expr


def as_expr(value: object) -> sp.Expr:
    """A SymPy object or a real number as a SymPy expression (integers and fractions
    exactly, a float as SymPy's Float of the same value); a string or any other object is an
    :class:`~flatdisc.errors.ExpressionTypeError` (an InputError and a TypeError): text is parsed only by :func:`parse_expression`, never by ``sympify``."""
    if isinstance(value, sp.Basic):
        return value  # type: ignore[return-value]
    if isinstance(value, bool):
        raise ExpressionTypeError("a bool is not an expression")
    if isinstance(value, numbers.Integral):
        return sp.Integer(int(value))
    if isinstance(value, numbers.Rational):
        return sp.Rational(int(value.numerator), int(value.denominator))
    if isinstance(value, numbers.Real):
        return sp.Float(float(value))
    raise ExpressionTypeError(
        f"expected a SymPy expression or a number, got {type(value).__name__} (text is parsed by parse_expression)"
    )


def _number(value: float, where: str) -> sp.Expr:
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(f"{where}: {value!r} is not a finite number")
    # repr gives the shortest decimal that round-trips, so 0.05 becomes exactly 1/20
    return sp.Rational(repr(value))


def _digits(n: int) -> int:
    """Decimal digits of |n| (exact)."""
    n = abs(int(n))
    if n < 10**18:
        return len(str(n))
    d = int(n.bit_length() * 0.30102999566398120)  # floor(log10(2**bits)) ≤ digits
    return d + 1 if n >= 10**d else d


def _check_rational(r: sp.Rational) -> sp.Rational:
    """``r`` if its numerator and denominator have at most :data:`MAX_DIGITS` digits."""
    for part in (r.p, r.q):
        if abs(part) >= 10**MAX_DIGITS:
            raise _Reject(f"a number of {_digits(part)} digits exceeds the limit of {MAX_DIGITS} digits")
    return r


def _check_coefficient(e: sp.Expr) -> None:
    """The leading numeric coefficient of a product or power (where folding multiplies
    numbers) within :data:`MAX_DIGITS`."""
    if e.is_Rational:
        _check_rational(e)
    elif e.is_Mul:
        coeff = e.args[0]
        if coeff.is_Rational:
            _check_rational(coeff)


def _check_number(e: sp.Expr, piece: str) -> None:
    """A constant (no symbols) is real, finite and within the range of a double."""
    if e in _NOT_FINITE:
        raise _Reject(f"'{piece}' is not finite (it evaluates to {e})")
    if e.is_Rational:
        _check_rational(e)
        return
    real = e.is_extended_real
    if real is False:
        raise _Reject(f"the constant '{piece}' = {e} is not a real number")
    try:
        value = e.evalf(20)
    except (ArithmeticError, ValueError, TypeError, RecursionError):
        raise _Reject(f"the constant '{piece}' cannot be evaluated") from None
    if not value.is_Number:
        re_part, im_part = value.as_real_imag()
        if real is None and im_part.is_Number and abs(im_part) > 1e-15 * (1 + abs(re_part)):
            raise _Reject(f"the constant '{piece}' = {e} is not a real number")
        value = re_part
    if value.is_Number and not (value.is_finite and abs(value) <= MAX_MAGNITUDE):
        raise _Reject(f"the constant '{piece}' = {e} is beyond the range of a double (|value| > {MAX_MAGNITUDE:g})")


def _check_whole(e: sp.Expr) -> None:
    """The whole expression: finite, exponents after folding within :data:`MAX_EXPONENT`,
    every number within :data:`MAX_DIGITS`, its expansion within :data:`MAX_TERMS` terms."""
    for node in sp.preorder_traversal(e):
        if node in _NOT_FINITE:
            raise _Reject(f"the expression is not finite (it evaluates to {e})")
        if node.is_Rational:
            _check_rational(node)
        elif node.is_Pow and node.exp.is_Rational and abs(node.exp) > MAX_EXPONENT:
            raise _Reject(
                f"the exponent {node.exp} of {_short(node)} (after folding) exceeds the limit of {MAX_EXPONENT}"
            )
    terms = expansion_terms(e)
    if terms > MAX_TERMS:
        raise _Reject(f"its expansion has more than {MAX_TERMS} terms (the limit)")


def _short(e: sp.Expr) -> str:
    text = sp.sstr(e)
    return text if len(text) <= 60 else text[:50] + "..."


def expansion_terms(e: sp.Expr, cap: int = MAX_TERMS) -> int:
    """An upper bound on the number of terms of ``sp.expand(e)`` (saturated at ``cap + 1``).

    A symbol or number is one term, a sum adds, a product multiplies, a power (b)**n with
    an integer n has at most C(T + |n| − 1, |n|) terms (the monomials of degree |n| in T
    terms of b); a function, or a power with another exponent, is one term whose arguments
    are bounded in turn.
    """
    memo: dict[sp.Basic, int] = {}

    def count(node: sp.Basic) -> int:
        if node in memo:
            return memo[node]
        if not node.args:
            out = 1
        elif node.is_Add:
            out = min(cap + 1, sum(count(a) for a in node.args))
        elif node.is_Mul:
            out = 1
            for a in node.args:
                out = min(cap + 1, out * count(a))
        elif node.is_Pow:
            t = count(node.base)
            count(node.exp)
            n = node.exp
            if n.is_Integer and t > 1:
                k = min(abs(int(n)), MAX_EXPONENT + 1)
                out = min(cap + 1, math.comb(t + k - 1, k))
            else:
                out = 1 if not n.is_Integer else t
        else:
            for a in node.args:
                count(a)
            out = 1
        if out > cap:
            raise _Reject(f"its expansion has more than {cap} terms (the limit)")
        memo[node] = out
        return out

    try:
        return count(e)
    except _Reject:
        return cap + 1


class _Converter:
    """AST → SymPy, bottom up; every intermediate result is checked (so no fold hides a
    zoo, a complex constant or a huge number)."""

    def __init__(self, symbols: Mapping[str, sp.Symbol]) -> None:
        self.symbols = symbols

    def convert(self, node: ast.AST, depth: int) -> sp.Expr:
        if depth > MAX_DEPTH:
            raise _Reject(f"nested deeper than the limit of {MAX_DEPTH} levels")
        result = self._convert(node, depth + 1)
        if not isinstance(result, sp.Symbol):
            if result.is_number:
                _check_number(result, ast.unparse(node))
            else:
                _check_coefficient(result)
                if any(a in _NOT_FINITE for a in result.args):
                    raise _Reject(f"'{_quoted(ast.unparse(node))}' is not finite (it evaluates to {result})")
        return result

    def _convert(self, node: ast.AST, depth: int) -> sp.Expr:
        symbols = self.symbols
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise _Reject(f"literal {value!r} is not a number")
            if isinstance(value, int):
                return _check_rational(sp.Integer(value))
            try:
                return _check_rational(_number(value, ""))
            except ConfigError:
                raise _Reject(f"{value!r} is not a finite number") from None
        if isinstance(node, ast.Name):
            if node.id in symbols:
                return symbols[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            if node.id in FUNCTIONS:
                raise _Reject(f"function '{node.id}' used without arguments")
            known = ", ".join(sorted(symbols)) or "none"
            raise _Reject(f"unknown name '{node.id}' (declared symbols: {known})")
        if isinstance(node, ast.UnaryOp):
            operand = self.convert(node.operand, depth)
            if isinstance(node.op, ast.USub):
                return -operand
            if isinstance(node.op, ast.UAdd):
                return operand
            raise _Reject(f"operator '{type(node.op).__name__}' is not allowed")
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, (ast.Add, ast.Sub)):
                terms = [
                    t if op is None or isinstance(op, ast.Add) else -t
                    for op, t in ((op, self.convert(n, depth)) for op, n in _chain(node, (ast.Add, ast.Sub)))
                ]
                return sp.Add(*terms)
            if isinstance(node.op, (ast.Mult, ast.Div)):
                factors = []
                for op, n in _chain(node, (ast.Mult, ast.Div)):
                    f = self.convert(n, depth)
                    if isinstance(op, ast.Div):
                        if f == 0:
                            raise _Reject(f"division by zero ('{_quoted(ast.unparse(n))}' is 0)")
                        f = sp.Pow(f, -1)
                    factors.append(f)
                return sp.Mul(*factors)
            if isinstance(node.op, ast.Pow):
                left = self.convert(node.left, depth)
                right = self.convert(node.right, depth)
                if right.is_number and abs(right) > MAX_EXPONENT:
                    raise _Reject(f"exponent {_short(right)} exceeds the limit of {MAX_EXPONENT}")
                if left == 0 and right.is_number and right.is_negative:
                    raise _Reject(f"division by zero ('{_quoted(ast.unparse(node))}')")
                return left**right
            if isinstance(node.op, ast.BitXor):
                raise _Reject("'^' is not a power here; write '**'")
            raise _Reject(f"operator '{type(node.op).__name__}' is not allowed")
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                name = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                allowed = ", ".join(sorted(FUNCTIONS))
                raise _Reject(f"call of '{name}' is not allowed (allowed functions: {allowed})")
            if node.keywords:
                raise _Reject("keyword arguments are not allowed")
            if any(isinstance(a, ast.Starred) for a in node.args):
                raise _Reject("starred arguments are not allowed")
            name = node.func.id
            if len(node.args) not in ARITY[name]:
                raise _Reject(f"wrong number of arguments for '{name}'")
            args = [self.convert(a, depth) for a in node.args]
            if name == "log" and len(args) == 2:
                base = args[1]
                if base.is_number and (base == 1 or base.is_extended_positive is not True):
                    raise _Reject(f"log to the base {_short(base)} (a base is positive and not 1)")
            try:
                return FUNCTIONS[name](*args)
            except TypeError:
                raise _Reject(f"wrong number of arguments for '{name}'") from None
        if isinstance(node, ast.Attribute):
            raise _Reject(f"attribute access '.{node.attr}' is not allowed")
        if isinstance(node, ast.Lambda):
            raise _Reject("lambda is not allowed")
        raise _Reject(f"'{type(node).__name__}' is not allowed (only numbers, symbols, + - * / ** and functions)")


def _chain(node: ast.AST, ops: tuple[type, ...]) -> list[tuple[ast.operator | None, ast.AST]]:
    """The operands of a left-nested chain ``a op b op c …`` of the operators ``ops`` with
    the operator before each (None for the first), without recursion."""
    items: list[tuple[ast.operator | None, ast.AST]] = []
    while isinstance(node, ast.BinOp) and isinstance(node.op, ops):
        items.append((node.op, node.right))
        node = node.left
    items.append((None, node))
    items.reverse()
    return items


def expression_text(expr: sp.Expr) -> str:
    """The text of ``expr`` that :func:`parse_expression` reads back as ``expr`` (SymPy's
    ``sstr``, whose ``E`` and ``Abs`` the parser knows); a ConfigError if ``expr`` is not
    real and finite (``I``, ``zoo``, ``nan`` have no text here)."""
    expr = as_expr(expr)
    if expr.has(*_NOT_FINITE, sp.I):
        raise ConfigError(f"{sp.sstr(expr)} is not a real, finite expression")
    return sp.sstr(expr)


def expressions_text(exprs: Iterable[sp.Expr]) -> list[str]:
    """:func:`expression_text` of each."""
    return [expression_text(e) for e in exprs]
