"""How verification decides DΦ·F − (AΦ + Bv) ≡ 0: identities modulo sin² + cos² = 1 are
proved, a non-zero rational residual is never accepted however small its values, A may
depend on parameters and hold non-simple constants, and a failure shows a point where
the residual is non-zero."""

from __future__ import annotations

import math

import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.certificate import zero_test
from flatdisc.certificate.rational_points import degree_bound, eval_exact
from flatdisc.config import from_dict


def _scalar(dynamics, coordinates, *, parameters=None, name="t", states=("x1", "x2"), inputs=("u",), feedback=("v",)):
    data = {
        "name": name,
        "system": {"states": list(states), "inputs": list(inputs), "dynamics": list(dynamics)},
        "linearization": {
            "compensator_states": [],
            "new_inputs": ["v"],
            "compensator_dynamics": [],
            "feedback": list(feedback),
            "coordinates": list(coordinates),
        },
        "discretization": {"map": "alpha", "alpha": 0.0, "h": 0.05},
    }
    if parameters:
        data["parameters"] = parameters
    return from_dict(data, source=name)


th, R, k2, q = sp.symbols("th R k2 q")


@pytest.mark.parametrize(
    "expr",
    [
        -2 * R * k2 * q * sp.sin(th) ** 2 - 2 * R * k2 * q * sp.cos(th) ** 2 + 2 * R * k2 * q,
        sp.sin(th - q) - sp.sin(th) * sp.cos(q) + sp.cos(th) * sp.sin(q),
        sp.tan(th) * sp.cos(th) ** 3 + sp.sin(th) ** 3 - sp.sin(th),
        sp.sin(2 * th) ** 2 + sp.cos(2 * th) ** 2 - 1,
    ],
)
def test_trigonometric_identities_are_proved_symbolically(expr):
    res = zero_test.test_zero(expr)
    assert res.zero and res.method == "symbolic"


def test_tiny_nonzero_monomial_is_refused_with_a_witness():
    x = sp.symbols("x1:5")
    res = zero_test.test_zero(sp.Mul(*x) ** 50)
    assert not res.zero
    value = math.prod(float(res.point[s]) for s in x) ** 50
    assert float(res.value) == pytest.approx(value, rel=1e-12)


def test_transcendental_identity_is_decided_numerically():
    a, b = sp.symbols("a b", positive=True)
    res = zero_test.test_zero(sp.log(a * b) - sp.log(a) - sp.log(b))
    assert res.zero and res.method.startswith("numeric at ") and "digits" in res.method
    bad = zero_test.test_zero(sp.log(a * b) - sp.log(a) - sp.log(b) + sp.exp(a) * sp.Rational(1, 10**40))
    assert not bad.zero


def test_degree_bound_and_exact_evaluation_agree_with_sympy():
    x, y = sp.symbols("x y")
    e = (x**3 * y - 1) / (x + y) ** 2 + x
    n, d = degree_bound(e, {})
    num, den = sp.fraction(sp.cancel(e))
    assert n >= sp.Poly(num, x, y).total_degree() and d >= sp.Poly(den, x, y).total_degree()
    from fractions import Fraction

    pt = {x: Fraction(3, 7), y: Fraction(-5, 2)}
    assert eval_exact(e, pt) == Fraction(str(e.subs({x: sp.Rational(3, 7), y: sp.Rational(-5, 2)})))


def test_seed_with_a_tiny_extra_term_is_refused(seed_problem):
    """x3' = u1 + (x1 x2 x3 x4)^50 with the seed certificate: the residual is a non-zero
    monomial (below 1e-22 at points in ±[0.15, 0.9]) and must be refused."""
    import dataclasses

    sysm = seed_problem.system
    x1, x2, x3, x4 = sysm.states
    dyn = list(sysm.dynamics)
    dyn[2] = dyn[2] + (x1 * x2 * x3 * x4) ** 50
    bad = dataclasses.replace(sysm, dynamics=tuple(dyn))
    with pytest.raises(fd.FlatnessError) as info:
        fd.verify(bad, seed_problem.certificate)
    msg = str(info.value)
    assert "z3 = " in msg and "not a constant linear combination" in msg


def test_tiny_constant_offset_is_refused_with_the_point_and_value(seed_problem):
    """x3' = u1 + 10⁻³⁰: A is still fitted, and the residual 10⁻³⁰ is shown non-zero at a point."""
    import dataclasses

    sysm = seed_problem.system
    dyn = list(sysm.dynamics)
    dyn[2] = dyn[2] + sp.Rational(1, 10**30)
    with pytest.raises(fd.FlatnessError) as info:
        fd.verify(dataclasses.replace(sysm, dynamics=tuple(dyn)), seed_problem.certificate)
    msg = str(info.value)
    assert "z3 = " in msg and "residual = 1/1000000000000000000000000000000" in msg
    assert "value ≈ 1.0e-30" in msg


def test_mass_spring_with_parameters_in_A():
    """p' = −(k/m) q + F/m, q' = p with k = 2, m = 1/2: A = [[0, 1], [−k/m, 0]], B = (0, 1/m)."""
    prob = _scalar(
        ["p", "-(k/m)*q + F/m"],
        ["q", "p"],
        parameters={"k": 2.0, "m": 0.5},
        states=("q", "p"),
        inputs=("F",),
    )
    vc = fd.verify(prob.system, prob.certificate)
    A, B = vc.numeric_AB()
    assert A.tolist() == [[0.0, 1.0], [-4.0, 0.0]] and B.tolist() == [[0.0], [2.0]]
    assert vc.kappa == (2,)
    k, m = sorted(prob.system.parameters, key=str)
    assert sp.simplify(vc.A[1, 0] + k / m) == 0


@pytest.mark.parametrize("coef", ["0.3333333333333", "sqrt(2)", "pi", "2*pi/7 + sqrt(3)"])
def test_non_simple_constants_in_A_are_recovered_exactly(coef):
    prob = _scalar([f"({coef})*x2", "u"], ["x1", "x2"])
    vc = fd.verify(prob.system, prob.certificate)
    want = prob.system.dynamics[0] / prob.system.states[1]
    assert sp.simplify(vc.A[0, 1] - want) == 0
    assert vc.method == "symbolic"


@pytest.mark.parametrize("feedback", ["v*sqrt(x1**2 + 4)**3", "v*(1 + x1**2)**(3/2)"])
def test_feedback_with_rational_powers_verifies_and_reports_its_boundary(feedback):
    """x' = u/G(x), u = v·G(x): no SymPy exception escapes the chart-boundary factoring."""
    g = feedback.removeprefix("v*")
    prob = _scalar([f"u/{g}"], ["x1"], states=("x1",), feedback=(feedback,))
    vc = fd.verify(prob.system, prob.certificate)
    assert vc.kappa == (1,)
    assert isinstance(vc.chart_boundary, tuple)


@pytest.mark.parametrize("feedback", ["v/sqrt(x1**2 + 4)**3", "v/(1 + x1**2)**(3/2)"])
def test_feedback_with_rational_powers_in_the_denominator(feedback):
    g = feedback.removeprefix("v/")
    prob = _scalar([f"u*{g}"], ["x1"], states=("x1",), feedback=(feedback,))
    vc = fd.verify(prob.system, prob.certificate)
    assert vc.kappa == (1,) and vc.method == "symbolic"
    # G = b^(3/2) vanishes where its base b does: the boundary is b = 0, not an exception
    (x1,) = prob.system.states
    base = x1**2 + 4 if "4" in feedback else x1**2 + 1
    assert vc.chart_boundary == (base,)


def test_large_rational_residuals_are_decided_by_exact_evaluation(monkeypatch):
    """Above the size limit no normal form is computed: a zero residual is accepted on exact
    evaluations with the Schwartz–Zippel bound, a non-zero one is still refused."""
    monkeypatch.setattr(zero_test, "SYMBOLIC_LIMIT", 0)
    x, y = sp.symbols("x y")
    zero = (x + y) ** 6 - sp.expand((x + y) ** 6) + sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1
    res = zero_test.test_zero(zero)
    assert res.zero and res.method.startswith("numeric at 4 points, exact rational arithmetic")
    assert not zero_test.test_zero(zero + (x * y) ** 60 / 10**40).zero


def test_mass_spring_check_cli_reports_the_numeric_A_and_the_method(tmp_path, capsys):
    import json

    from flatdisc.cli import main

    text = """
name = "mass-spring"
[parameters]
k = 2
m = 0.5
[system]
states = ["q", "p"]
inputs = ["F"]
dynamics = ["p", "-(k/m)*q + F/m"]
[linearization]
compensator_states = []
new_inputs = ["v"]
compensator_dynamics = []
feedback = ["v"]
coordinates = ["q", "p"]
[discretization]
map = "alpha"
alpha = 0.0
h = 0.05
"""
    path = tmp_path / "ms.toml"
    path.write_text(text)
    assert main(["check", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["A"] == [[0, 1], [-4, 0]] and rep["B"] == [[0], [2]]
    assert rep["verification"] == "symbolic"


def test_progress_lines_go_to_stderr_after_the_delay(seed_problem):
    import io

    from flatdisc.commands.check import StatusLines

    buf = io.StringIO()
    fd.verify(seed_problem.system, seed_problem.certificate, progress=StatusLines("check", delay=0.0, stream=buf))
    lines = buf.getvalue().splitlines()
    assert len(lines) >= 5 and all(line.startswith("check: ") for line in lines)
    quiet = io.StringIO()
    fd.verify(seed_problem.system, seed_problem.certificate, progress=StatusLines("check", delay=1e9, stream=quiet))
    assert quiet.getvalue() == ""


@pytest.mark.parametrize("f", ["exp(x2/3 + 1/5)", "log(x2/3 + 1/5)", "sqrt(x2/3 + 1/5)", "tanh(x2/3 + 1/5)"])
def test_wrong_transcendental_certificates_are_refused_as_typed_errors(f):
    """z2 = f(x2) with u = v: B = f'(x2) is not constant; refused with a readable message
    (factoring such residuals used to run for minutes)."""
    prob = _scalar([f, "u"], ["x1", f])
    with pytest.raises(fd.FlatnessError, match="B is not constant"):
        fd.verify(prob.system, prob.certificate)


@pytest.mark.parametrize("f", ["exp(x2)*sin(x2) + 2*x2", "asin(x2/3)", "x2*(1 + x2**2)**(3/2)", "atan2(x2, 2) + x2"])
def test_transcendental_changes_of_coordinates_verify(f):
    """x1' = f(x2), x2' = u with z = (x1, f(x2)) and u = v/f'(x2): z1' = z2, z2' = v."""
    x2 = sp.Symbol("x2")
    from flatdisc.model.expressions import parse_expression

    fe = parse_expression(f, {"x2": x2})
    prob = _scalar([f, "u"], ["x1", f], feedback=(f"v/({sp.sstr(sp.diff(fe, x2))})",))
    vc = fd.verify(prob.system, prob.certificate)
    assert vc.kappa == (2,) and vc.A.tolist() == [[0, 1], [0, 0]] and vc.B.tolist() == [[0], [1]]
