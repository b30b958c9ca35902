"""Printouts show the configured system: numeric [parameters] by their values in every printed
expression (check, derive, analyze, C comments, run summary), symbolic ones kept symbolic; a
chart boundary factor that is a nonzero constant for the given values is left out with a note.

The printed expressions are parsed back and compared as mathematics with the certificate's
expressions with the values substituted."""

from __future__ import annotations

import json
import re

import pytest
import sympy as sp

from flatdisc.model.display import shown, shown_text

from .helpers import _as_sympy, same_expressions

# k in a denominator of the feedback (chart boundary x1 + k = 0, i.e. x1 = −20), c in a factor
# that is 1 for c = 20 (never zero: no boundary), d an offset of the flat output
NUMERIC = """\
name = "param-denominator"

[parameters]
k = 20.0
c = 20.0
d = 0.5

[system]
states = ["x1", "x2"]
inputs = ["u"]
dynamics = ["x2", "(x1 + k)*((c - 20)*x1 + 1)*u"]

[linearization]
compensator_states = []
new_inputs = ["v"]
compensator_dynamics = []
feedback = ["v/((x1 + k)*((c - 20)*x1 + 1))"]
coordinates = ["x1 + d", "x2"]

[discretization]
map = "alpha"
alpha = 0.5
h = 0.05

[reference]
flat_outputs = ["0.5 + 0.1*sin(t)"]

[controller]
poles = [0.8, 0.85]

[simulation]
horizon = 0.5
initial_state = [0.0, 0.1]
reset_every = 0
"""

# m kept symbolic: it stays in the printouts, d = 0.5 is substituted beside it
SYMBOLIC = """\
name = "param-symbolic"

[parameters]
m = "symbolic"
d = 0.5

[system]
states = ["x1", "x2"]
inputs = ["u"]
dynamics = ["x2", "(x1 + m)*u"]

[linearization]
compensator_states = []
new_inputs = ["v"]
compensator_dynamics = []
feedback = ["v/(x1 + m)"]
coordinates = ["x1 + d*m", "x2"]

[discretization]
h = 0.05
"""

x1, x2, v, m = (sp.Symbol(n, real=True) for n in ("x1", "x2", "v", "m"))
PARAMETER_NAMES = {"k", "c", "d"}


def _names(text: str) -> set[str]:
    return set(re.findall(r"[A-Za-z_]\w*", text))


@pytest.fixture
def numeric(write):
    return write(NUMERIC, "numeric.toml")


def test_check_prints_the_real_chart_boundary(numeric, cli):
    code, out, err = cli("check", str(numeric), "--json")
    assert code == 0, err
    rep = json.loads(out)
    # x1 + k = 0 with k = 20 is x1 = −20; (c − 20)·x1 + 1 is 1: left out, with a note
    assert same_expressions(rep["chart_boundary"], [x1 + 20])
    assert len(rep["chart_boundary_notes"]) == 1
    assert same_expressions(rep["coordinates"], [x1 + sp.Rational(1, 2), x2])
    assert same_expressions(rep["flat_outputs"], [x1 + sp.Rational(1, 2)])
    # L_h·Φ for the midpoint rule on a double integrator: z1 − (h/2) z2 = x1 + 1/2 − x2/40
    assert same_expressions(rep["discrete_flat_outputs_in_states"], [x1 + sp.Rational(1, 2) - x2 / 40])
    for key in ("chart_boundary", "coordinates", "flat_outputs", "discrete_flat_outputs_in_states"):
        assert not any(_names(t) & PARAMETER_NAMES for t in rep[key]), key
    code, text, _ = cli("check", str(numeric))
    (line,) = [ln for ln in text.splitlines() if ln.strip().startswith("chart boundary:")]
    factor = line.split(":", 1)[1].strip().removesuffix("= 0")
    assert same_expressions([factor], [x1 + 20])


def test_derive_and_c_export_print_the_values(numeric, cli, tmp_path):
    code, out, err = cli("derive", str(numeric), "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert same_expressions(rep["feedback"], [v / (x1 + 20)])
    assert same_expressions(rep["coordinates"], [x1 + sp.Rational(1, 2), x2])
    assert same_expressions(rep["chart_boundary"], [x1 + 20])
    assert not any(_names(t) & PARAMETER_NAMES for key in ("feedback", "coordinates") for t in rep[key])
    code, _, err = cli("export", str(numeric), "--lang", "c", "--out", str(tmp_path / "c"))
    assert code == 0, err
    header = (tmp_path / "c" / "flatdisc_model.h").read_text()
    comment = header[: header.index("*/")]
    fields = dict(re.findall(r"^ \* ([a-z ]+(?:\([a-z]+\))?)[:=] (.*)$", comment, re.M))
    boundary = [b.strip().removesuffix("= 0") for b in fields["chart boundary"].split(",")]
    assert same_expressions(boundary, [x1 + 20])
    assert same_expressions([fields["flat outputs"]], [x1 + sp.Rational(1, 2)])
    (line,) = [ln for ln in comment.splitlines() if ln.startswith(" * z = phi(xi) = ")]
    phi = line.removeprefix(" * z = phi(xi) = ").strip("()").split(",")
    assert same_expressions(phi, [x1 + sp.Rational(1, 2), x2])
    source = (tmp_path / "c" / "flatdisc_model.c").read_text()
    guards = re.findall(r"/\* (.*) != 0 \*/", source)
    assert guards and same_expressions(guards, [x1 + 20])


def test_analyze_and_run_summary_print_the_values(numeric, cli, tmp_path):
    code, out, err = cli("analyze", str(numeric), "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert same_expressions(rep["flat_output"], [x1 + sp.Rational(1, 2) - x2 / 40])
    assert same_expressions(rep["continuous_flat_output_check"]["output"], [x1 + sp.Rational(1, 2)])
    code, out, err = cli("run", str(numeric), "--out", str(tmp_path / "run"), "--json")
    assert code == 0, err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert same_expressions(summary["flat_outputs"], [x1 + sp.Rational(1, 2)])


def test_symbolic_parameters_stay_symbolic(write, cli):
    code, out, err = cli("check", str(write(SYMBOLIC, "symbolic.toml")), "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert same_expressions(rep["chart_boundary"], [x1 + m])
    assert same_expressions(rep["coordinates"], [x1 + m / 2, x2])
    assert "m" in _names(rep["coordinates"][0]) and "d" not in _names(rep["coordinates"][0])


def test_shown_substitutes_exactly_and_keeps_exponents():
    k, q = sp.Symbol("k", real=True), sp.Symbol("q", positive=True)
    # exact decimals as decimals, other rationals exact, exponents rational
    e = shown(sp.sqrt(x1) / k + x1**k + q / 3, {k: 0.3, q: None})
    assert e == sp.sqrt(x1) * sp.Rational(10, 3) + x1 ** sp.Rational(3, 10) + q / 3
    assert sp.nsimplify(shown(x1 * 49 / (5 * k), {k: 1.0})) == sp.Rational(49, 5) * x1
    assert _as_sympy(shown_text(k * x1, {k: 0.1})) == x1 / 10
    # nothing substituted: printed unchanged (no decimals forced on x/2)
    assert shown_text(x1 / 2, {k: 20.0}) == sp.sstr(x1 / 2)
