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


# -- issue 14: real constants, bounded work, printouts that parse back, names ----------------

from flatdisc.model.expressions import (  # noqa: E402
    MAX_DIGITS,
    MAX_EXPONENT,
    MAX_TERMS,
    expansion_terms,
    name_problem,
)
from flatdisc.model.system import check_parameter_values, with_parameter_values  # noqa: E402


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("x**sqrt(-1)", "not a real number"),
        ("log(-1)*x", "not a real number"),
        ("(-8)**(1/3)*x", "not a real number"),
        ("acos(2)", "not a real number"),
        ("log(x, 0)", "base 0"),
        ("log(x, 1)", "base 1"),
        ("atan2(0, 0)", "not finite"),
        ("x/(y - y)", "division by zero"),
        ("exp(710)*x", "range of a double"),
        ("sqrt(x, 2)", "wrong number of arguments"),
    ],
)
def test_non_real_and_degenerate_constants_are_refused(text, fragment):
    with pytest.raises(ConfigError, match=fragment):
        parse_expression(text, SYMS)


def test_real_constants_are_kept_exactly():
    assert parse_expression("asin(1/3)*x", SYMS) == sp.asin(sp.Rational(1, 3)) * x
    assert parse_expression("log(x, 2)", SYMS) == sp.log(x) / sp.log(2)
    assert parse_expression("sqrt(2 - sqrt(3))", SYMS) == sp.sqrt(2 - sp.sqrt(3))
    assert parse_expression("exp(709)", SYMS) == sp.exp(709)  # below the largest double e^709.78


def test_limits_are_exact_at_their_boundaries():
    top = 10**MAX_DIGITS - 1  # MAX_DIGITS digits
    assert parse_expression(str(top), SYMS) == top
    with pytest.raises(ConfigError, match=f"limit of {MAX_DIGITS} digits"):
        parse_expression(f"{top}*10", SYMS)  # folds to MAX_DIGITS + 1 digits
    assert parse_expression(f"x**{MAX_EXPONENT}", SYMS) == x**MAX_EXPONENT
    assert parse_expression("(x**8)**8", SYMS) == x**64
    with pytest.raises(ConfigError, match=f"limit of {MAX_EXPONENT}"):
        parse_expression("(x**8)**9", SYMS)
    with pytest.raises(ConfigError, match=f"more than {MAX_TERMS} terms"):
        parse_expression("(x + y + 1)**64", SYMS)  # C(66, 2) = 2145 terms


def test_long_sums_and_products_parse_in_one_level():
    assert parse_expression(" + ".join(["x"] * 4000), SYMS) == 4000 * x
    assert parse_expression(" - ".join(["x"] * 3001), SYMS) == -2999 * x
    assert parse_expression("*".join(["x", "y"] * 32), SYMS) == x**32 * y**32
    assert parse_expression("x/2/3*6", SYMS) == x  # left to right, as Python reads it


_poly_leaf = st.sampled_from([x, y, sp.Integer(1), sp.Integer(2)])


@st.composite
def _polynomials(draw, depth=3):
    if depth == 0 or draw(st.booleans()):
        return draw(_poly_leaf)
    kind = draw(st.sampled_from(["add", "mul", "pow"]))
    a, b = draw(_polynomials(depth - 1)), draw(_polynomials(depth - 1))
    if kind == "add":
        return a + b
    if kind == "mul":
        return a * b
    return a ** draw(st.integers(0, 4))


@given(_polynomials())
def test_expansion_terms_bounds_the_expansion(e):
    """The estimate is an upper bound on the number of terms sp.expand produces."""
    assert len(sp.Add.make_args(sp.expand(e))) <= expansion_terms(e)


_FUNS = [sp.sin, sp.cos, sp.tan, sp.atan, sp.sinh, sp.cosh, sp.tanh, sp.exp, sp.log, sp.sqrt, sp.Abs]
_CONST = st.sampled_from([sp.pi, sp.E, sp.Integer(2), sp.Integer(-3), sp.Rational(1, 3), sp.Rational(-7, 4)])


@st.composite
def _expressions(draw, depth=3):
    """Real expressions of the parser's vocabulary (functions of symbolic arguments)."""
    if depth == 0:
        return draw(st.sampled_from([x, y]))
    kind = draw(st.sampled_from(["leaf", "const", "add", "mul", "div", "pow", "fun", "atan2"]))
    if kind == "leaf":
        return draw(st.sampled_from([x, y]))
    sub = draw(_expressions(depth - 1))
    if kind == "const":
        return draw(_CONST) * sub
    if kind == "fun":
        return draw(st.sampled_from(_FUNS))(sub)
    other = draw(_expressions(depth - 1))
    if kind == "add":
        return sub + draw(_CONST) * other
    if kind == "mul":
        return sub * other
    if kind == "div":
        return sub / (other + draw(_CONST))
    if kind == "atan2":
        return sp.atan2(sub, other)
    return sub ** draw(st.sampled_from([2, 3, -1, sp.Rational(1, 2), sp.Rational(-2, 3)]))


@given(_expressions())
def test_printed_text_parses_back_to_the_same_expression(e):
    """What SymPy prints (sstr: check, derive, derive --write, the TOML writer) parses back,
    E as Euler's number and Abs as abs: the same function (equal values at a point), and a
    parsed expression prints and parses back to itself, structurally (a fixed point)."""
    from hypothesis import assume

    from flatdisc.io.toml_writer import toml_value

    assume(not e.has(sp.zoo, sp.nan, sp.oo, sp.I) and e.free_symbols)
    # a negative constant under a fractional power is split off by SymPy as (-3)**(1/3): not real
    assume(not any(n.is_number and n.is_extended_real is False for n in sp.preorder_traversal(e)))
    text = sp.sstr(e)
    parsed = parse_expression(text, SYMS)
    assert parse_expression(sp.sstr(parsed), SYMS) == parsed, text
    point = {x: sp.Rational(7, 10), y: sp.Rational(13, 10)}
    try:
        a, b = complex(e.evalf(30, subs=point)), complex(parsed.evalf(30, subs=point))
    except TypeError:  # a pole at the point: nothing to compare there
        return
    assert abs(a - b) <= 1e-12 * (1 + abs(a)), text
    assert toml_value(parsed) == f'"{sp.sstr(parsed)}"'


@pytest.mark.parametrize("name", ["E", "I", "pi", "oo", "zoo", "nan", "exp", "Abs", "lambda", "if", "None", "_x"])
def test_reserved_names_and_keywords_are_refused(name):
    assert name_problem(name) is not None


def test_names_are_ascii_identifiers_and_sympy_names_are_plain():
    msg = name_problem("ｘ1")
    assert msg is not None and "ASCII" in msg and "'x1'" in msg  # what NFKC would alias it to
    assert name_problem("θ") is not None
    for name in ("x1", "S", "N", "beta", "gamma", "Q", "e", "theta"):
        assert name_problem(name) is None
        s = sp.Symbol(name, real=True)
        assert parse_expression(f"2*{name}", {name: s}) == 2 * s


def test_parameter_values_that_make_a_denominator_vanish_are_named():
    k, m = sp.symbols("k m", real=True)
    items = [("f.toml: [linearization] feedback[0]", y / (k * (1 + x))), ("dyn", m * x)]
    check_parameter_values(items, {k: 2.0, m: None})  # finite: nothing to say
    with pytest.raises(ConfigError, match=r"feedback\[0\] = .* k = 0 \(a denominator vanishes\)"):
        check_parameter_values(items, {k: 0.0, m: None})
    with pytest.raises(ConfigError, match=r"k = -1 \(it contains"):
        check_parameter_values([("g", sp.sqrt(k) * x)], {k: -1.0})


def test_with_parameter_values_substitutes_exactly_and_refuses_symbolic():
    k, m = sp.symbols("k m", real=True)
    t = sp.Symbol("t", real=True)
    (ref,) = with_parameter_values([("r", k * sp.sin(t))], {k: 0.05})
    assert ref == sp.Rational(1, 20) * sp.sin(t)
    with pytest.raises(ConfigError, match="m are symbolic"):
        with_parameter_values([("r", m * t)], {m: None})


def test_api_symbols_refuse_the_names_a_config_refuses():
    import flatdisc as fd

    assert [s.name for s in fd.symbols(["x1", "gamma", "S"])] == ["x1", "gamma", "S"]
    for name in ("E", "I", "lambda", "ｘ1", "sin"):
        with pytest.raises(fd.ExpressionTypeError):
            fd.symbols([name])
