"""The restricted parser accepts arithmetic over declared symbols and nothing else."""

from __future__ import annotations

from fractions import Fraction

import pytest
import sympy as sp
from hypothesis import given
from hypothesis import strategies as st

from flatdisc.errors import ConfigError, InputError
from flatdisc.model.expressions import as_expr, parse_expression

x, y = sp.symbols("x y", real=True)
SYMS = {"x": x, "y": y}


def test_arithmetic_and_functions():
    e = parse_expression("x**2 + sin(y)/(1 + x) - 3*sqrt(y) + exp(-x) * pi", SYMS)
    assert sp.simplify(e - (x**2 + sp.sin(y) / (1 + x) - 3 * sp.sqrt(y) + sp.exp(-x) * sp.pi)) == 0


def test_floats_become_exact_rationals():
    assert parse_expression("0.05*x", SYMS) == sp.Rational(1, 20) * x
    assert parse_expression(0.3, SYMS) == sp.Rational(3, 10)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("__import__('os').system('true')", "not allowed"),
        ("x.__class__", "attribute"),
        ("(lambda: 1)()", "not allowed"),
        ("z + 1", "unknown name 'z'"),
        ("eval('1')", "not allowed"),
        ("x ^ 2", "'**'"),
        ("x[0]", "not allowed"),
        ("sin(x, y=1)", "keyword"),
        ("2**100000", "exponent"),
        ("x +", "syntax error"),
        ("'abc'", "not a number"),
        ("", "empty"),
    ],
)
def test_rejections_name_the_place_and_text(text, fragment):
    with pytest.raises(ConfigError) as info:
        parse_expression(text, SYMS, where="f.toml: [system] dynamics[0]")
    msg = str(info.value)
    assert "f.toml: [system] dynamics[0]" in msg
    assert fragment in msg


def test_deep_nesting_is_a_config_error_not_a_crash():
    with pytest.raises(ConfigError):
        parse_expression("(" * 2000 + "x" + ")" * 2000, SYMS)


@given(st.integers(-1000, 1000), st.integers(-1000, 1000), st.integers(1, 9))
def test_integer_polynomials_parse_exactly(a, b, k):
    e = parse_expression(f"{a}*x**{k} - ({b})*y/7", SYMS)
    assert sp.expand(e - (a * x**k - sp.Rational(b, 7) * y)) == 0


def test_as_expr_converts_numbers_exactly_and_refuses_text():
    assert as_expr(x) is x and as_expr(3) == sp.Integer(3) and as_expr(Fraction(1, 3)) == sp.Rational(1, 3)
    assert as_expr(0.25) - sp.Rational(1, 4) == 0  # 0.25 is a binary fraction: the Float is exact
    for bad in ("x", "__import__('os')", True, None):
        with pytest.raises(InputError):
            as_expr(bad)
