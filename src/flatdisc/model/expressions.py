"""Restricted parser from strings to SymPy expressions.

User strings (from TOML files or the command line) are parsed with Python's :mod:`ast`
and translated node by node into SymPy. Only numbers, the declared symbols, the
operators ``+ - * / **`` and a fixed set of elementary functions are accepted; anything
else (attribute access, subscripts, lambdas, keyword arguments, unknown names) is a
:class:`~flatdisc.errors.ConfigError`. Nothing is ever passed to ``eval`` or ``sympify``.
Float literals become exact rationals (``0.05`` → 1/20) so symbolic checks stay exact.
"""

from __future__ import annotations

import ast
import numbers
from collections.abc import Callable, Mapping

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
}
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}
RESERVED = frozenset(FUNCTIONS) | frozenset(CONSTANTS)

MAX_LENGTH = 20_000
MAX_EXPONENT = 64  # a numeric exponent beyond this is almost surely a typo and can hang SymPy

_BINOPS: dict[type, Callable[[sp.Expr, sp.Expr], sp.Expr]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
}


class _Reject(Exception):
    """Internal: the text is not an allowed expression; the message says why."""


def parse_expression(
    text: object,
    symbols: Mapping[str, sp.Symbol],
    *,
    where: str = "expression",
) -> sp.Expr:
    """Parse ``text`` into a SymPy expression over ``symbols``.

    ``where`` names the location for error messages, e.g. ``"seed.toml: [system] dynamics[2]"``.
    Numbers (int or float) are accepted as well as strings.
    """
    if isinstance(text, bool):
        raise ConfigError(f"{where}: expected an expression, got the boolean {text!r}")
    if isinstance(text, int):
        return sp.Integer(text)
    if isinstance(text, float):
        return _number(text, where)
    if not isinstance(text, str):
        raise ConfigError(f"{where}: expected an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ConfigError(f"{where}: expression longer than {MAX_LENGTH} characters")
    if not text.strip():
        raise ConfigError(f"{where}: empty expression")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"{where}: syntax error in '{text}': {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise ConfigError(f"{where}: expression '{text[:60]}...' is too deeply nested") from None
    try:
        expr = _convert(tree.body, symbols)
    except _Reject as exc:
        raise ConfigError(f"{where}: {exc} in '{text}'") from None
    except RecursionError:
        raise ConfigError(f"{where}: expression '{text[:60]}...' is too deeply nested") from None
    if expr.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        raise ConfigError(f"{where}: '{text}' is not finite (it evaluates to {expr})")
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


def _convert(node: ast.AST, symbols: Mapping[str, sp.Symbol]) -> sp.Expr:
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Reject(f"literal {value!r} is not a number")
        if isinstance(value, int):
            return sp.Integer(value)
        try:
            return _number(value, "")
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
        operand = _convert(node.operand, symbols)
        if isinstance(node.op, ast.USub):
            return -operand
        if isinstance(node.op, ast.UAdd):
            return operand
        raise _Reject(f"operator '{type(node.op).__name__}' is not allowed")
    if isinstance(node, ast.BinOp):
        left = _convert(node.left, symbols)
        right = _convert(node.right, symbols)
        if isinstance(node.op, ast.Pow):
            if right.is_number and (not right.is_finite or abs(float(right)) > MAX_EXPONENT):
                raise _Reject(f"exponent {right} exceeds the limit of {MAX_EXPONENT}")
            return left**right
        if isinstance(node.op, ast.BitXor):
            raise _Reject("'^' is not a power here; write '**'")
        op = _BINOPS.get(type(node.op))
        if op is None:
            raise _Reject(f"operator '{type(node.op).__name__}' is not allowed")
        if isinstance(node.op, ast.Div) and right == 0:
            raise _Reject("division by zero")
        return op(left, right)
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            name = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            allowed = ", ".join(sorted(FUNCTIONS))
            raise _Reject(f"call of '{name}' is not allowed (allowed functions: {allowed})")
        if node.keywords:
            raise _Reject("keyword arguments are not allowed")
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise _Reject("starred arguments are not allowed")
        args = [_convert(a, symbols) for a in node.args]
        try:
            return FUNCTIONS[node.func.id](*args)
        except TypeError:
            raise _Reject(f"wrong number of arguments for '{node.func.id}'") from None
    if isinstance(node, ast.Attribute):
        raise _Reject(f"attribute access '.{node.attr}' is not allowed")
    if isinstance(node, ast.Lambda):
        raise _Reject("lambda is not allowed")
    raise _Reject(f"'{type(node).__name__}' is not allowed (only numbers, symbols, + - * / ** and functions)")
