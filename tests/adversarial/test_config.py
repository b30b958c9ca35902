"""Config and number checks (issue 14): numbers a double cannot hold, LQR weights, the
range of h, initial states and operating points on the chart boundary, sweep boxes, the
byte order mark and mutually exclusive tables. Each case is one typed line, exit 2 or 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatdisc.cli import bundled_example
from flatdisc.config.reader import real_text, tomllib_loads
from flatdisc.control.spec import ControllerSpec, check_lqr_weights
from flatdisc.errors import ConfigError

from .corpus import SEED, Case, check

DIWOLD = bundled_example("diwold").read_text()
HUGE = "1" + "0" * 400  # an integer beyond the double range (1.8e308)
RUN = ["run", "{config}", "--out", "{out}"]
CHECK = ["check", "{config}"]
GAIN = "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]"
EYE5 = "[[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]]"
# Q = diag(1, 0, 0, 1, 0): positive semidefinite, singular, (Q, A_h) detectable through the flat outputs
Q_SINGULAR = "[[1, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 0]]"
# a plan of a few steps, so that h can change without the plan's horizon being a multiple
SHORT_PLAN = ("horizon = 5.0\ncost", "steps = 4\ncost")


def lqr(Q: str, R: str) -> tuple[str, str]:
    return (GAIN, f"lqr = {{ Q = {Q}, R = {R} }}")


CASES = [
    # -- 1. numbers a double cannot hold, named by their key -------------------------------
    Case(
        "cfg-huge-int-h",
        CHECK,
        2,
        r"\[discretization\] h: an integer of about 401 digits",
        replace=[("h = 0.05", f"h = {HUGE}")],
    ),
    Case(
        "cfg-huge-int-horizon",
        RUN,
        2,
        r"\[simulation\] horizon: an integer",
        replace=[("horizon = 10.0", f"horizon = {HUGE}")],
    ),
    Case(
        "cfg-huge-int-alpha",
        CHECK,
        2,
        r"\[discretization\] alpha: an integer",
        replace=[("alpha = 0.0", f"alpha = {HUGE}")],
    ),
    Case(
        "cfg-huge-int-state",
        RUN,
        2,
        r"\[simulation\] initial_state\[1\]: an integer",
        replace=[("initial_state = [0.5, 0.2, 0.1, 0.2]", f"initial_state = [0.5, {HUGE}, 0.1, 0.2]")],
    ),
    Case(
        "cfg-huge-int-gain",
        RUN,
        2,
        r"\[controller\] gain\[1\]\[4\]: an integer",
        replace=[("-10, -10]]", f"-10, -{HUGE}]]")],
    ),
    Case(
        "cfg-huge-int-rtol",
        RUN,
        2,
        r"\[simulation.plant\] rtol: an integer",
        replace=[("rtol = 1e-10", f"rtol = {HUGE}")],
    ),
    Case(
        "cfg-huge-int-parameter",
        CHECK,
        2,
        r"\[parameters\] k: an integer",
        replace=[('name = "seed-example"', f'name = "seed-example"\n[parameters]\nk = {HUGE}')],
    ),
    Case(
        "cfg-huge-int-operating-point",
        CHECK,
        2,
        r"\[system\] operating_point\[0\]: an integer",
        replace=[("operating_point = [0.5,", f"operating_point = [{HUGE},")],
    ),
    Case(
        "cfg-huge-int-plan-start",
        ["plan", "{config}", "--out", "{out}"],
        2,
        r"\[plan\] start\[0\]: an integer",
        replace=[("start = [0.3,", f"start = [{HUGE},")],
    ),
    Case(
        "cfg-huge-int-plan-bound",
        ["plan", "{config}", "--out", "{out}"],
        2,
        r"\[plan.bounds\] u1\[1\]: an integer",
        replace=[('cost = "smooth"', f'cost = "smooth"\n[plan.bounds]\nu1 = [-1, {HUGE}]')],
    ),
    Case(
        "cfg-huge-int-pole",
        RUN,
        2,
        r"\[controller\] poles\[0\]: an integer",
        config=DIWOLD,
        replace=[("poles = [0.8,", f"poles = [{HUGE},")],
    ),
    Case(
        "cfg-huge-int-lqr",
        RUN,
        2,
        r"\[controller.lqr\] R\[0\]\[0\]: an integer",
        replace=[lqr(EYE5, f"[[{HUGE}, 0], [0, 1]]")],
    ),
    Case(
        "cfg-int-5000-digits", CHECK, 2, r"invalid TOML: Exceeds the limit", replace=[("h = 0.05", "h = " + "1" * 5000)]
    ),
    Case(
        "cfg-underflow-h",
        CHECK,
        2,
        r"\[discretization\] h: 1e-400 underflows to 0",
        replace=[("h = 0.05", "h = 1e-400")],
    ),
    Case(
        "cfg-overflow-alpha",
        CHECK,
        2,
        r"\[discretization\] alpha: 1e400 overflows a double",
        replace=[("alpha = 0.0", "alpha = 1e400")],
    ),
    Case(
        "cfg-underflow-state",
        RUN,
        2,
        r"\[simulation\] initial_state\[3\]: 2e-999 underflows",
        replace=[("initial_state = [0.5, 0.2, 0.1, 0.2]", "initial_state = [0.5, 0.2, 0.1, 2e-999]")],
    ),
    Case(
        "cfg-underflow-atol",
        RUN,
        2,
        r"\[simulation.plant\] atol: 1e-1_000 underflows",
        replace=[("atol = 1e-12", "atol = 1e-1_000")],
    ),
    Case("cfg-exact-zero-passes", CHECK, 0, replace=[("alpha = 0.0", "alpha = 0.0e-999")], outputs=True),
    Case(
        "cfg-cli-radius-underflow",
        ["sweep", "{config}", "--samples", "2", "--radius", "1e-400"],
        2,
        r"--radius: 1e-400 underflows",
    ),
    Case(
        "cfg-cli-radius-overflow",
        ["sweep", "{config}", "--samples", "2", "--radius", "1e400"],
        2,
        r"--radius: 1e400 overflows",
    ),
    Case(
        "cfg-csv-underflow",
        ["sweep", "{config}", "--initial-states", "{tmp}/x0.csv", "--out", "{out}"],
        2,
        r"x0.csv:2: 1e-400 underflows",
        files={"x0.csv": "x1,x2,x3,x4\n0.5,0.2,0.1,1e-400\n"},
    ),
    Case(
        "cfg-csv-huge",
        ["sweep", "{config}", "--initial-states", "{tmp}/x0.csv", "--out", "{out}"],
        2,
        r"x0.csv:2: 10000000000000000000… \(401 characters\) overflows a double",
        files={"x0.csv": f"x1,x2,x3,x4\n0.5,0.2,0.1,{HUGE}\n"},
    ),
    Case(
        "cfg-csv-beyond-blow-up",
        ["sweep", "{config}", "--initial-states", "{tmp}/x0.csv", "--out", "{out}"],
        2,
        r"x0.csv:3: .* exceeds 1e\+08",
        files={"x0.csv": "x1,x2,x3,x4\n0.5,0.2,0.1,0.2\n0.5,0.2,0.1,1e300\n"},
    ),
    # -- 2. LQR weights, control laws, poles ----------------------------------------------
    Case(
        "cfg-lqr-r-zero",
        RUN,
        2,
        r"\[controller.lqr\] R must be symmetric positive definite: its smallest eigenvalue is 0",
        replace=[lqr(EYE5, "[[0, 0], [0, 0]]")],
    ),
    Case(
        "cfg-lqr-r-indefinite",
        RUN,
        2,
        r"R must be symmetric positive definite: its smallest eigenvalue is -1",
        replace=[lqr(EYE5, "[[1, 0], [0, -1]]")],
    ),
    Case(
        "cfg-lqr-r-singular",
        RUN,
        2,
        r"R must be symmetric positive definite: its smallest eigenvalue is 0",
        replace=[lqr(EYE5, "[[1, 1], [1, 1]]")],
    ),
    Case(
        "cfg-lqr-r-asymmetric",
        RUN,
        2,
        r"R must be symmetric: R\[0\]\[1\] = 1 but R\[1\]\[0\] = 0",
        replace=[lqr(EYE5, "[[1, 1], [0, 1]]")],
    ),
    Case(
        "cfg-lqr-q-negative",
        RUN,
        2,
        r"Q must be symmetric positive semidefinite: it has the eigenvalue -1",
        replace=[lqr(EYE5.replace("[0, 0, 0, 0, 1]]", "[0, 0, 0, 0, -1]]"), "[[1, 0], [0, 1]]")],
    ),
    Case(
        "cfg-lqr-q-asymmetric",
        RUN,
        2,
        r"Q must be symmetric: Q\[0\]\[1\] = 2",
        replace=[lqr(EYE5.replace("[[1, 0,", "[[1, 2,", 1), "[[1, 0], [0, 1]]")],
    ),
    Case(
        "cfg-lqr-q-singular-passes",
        ["export", "{config}", "--lang", "c", "--out", "{out}"],
        0,
        replace=[lqr(Q_SINGULAR, "[[1, 0], [0, 1]]")],
        outputs=True,
    ),
    Case(
        "cfg-controller-no-law",
        RUN,
        2,
        r"\[controller\] needs exactly one of gain, poles, lqr \(got none\)",
        replace=[(GAIN, 'convention = "flatdisc"')],
    ),
    Case(
        "cfg-pole-nan",
        RUN,
        2,
        r"\[controller\] poles\[0\]: nan is not a finite number",
        config=DIWOLD,
        replace=[("poles = [0.8,", "poles = [nan,")],
    ),
    Case(
        "cfg-pole-inf-pair",
        RUN,
        2,
        r"\[controller\] poles\[1\]: \[0.5, inf\] is not a finite number",
        config=DIWOLD,
        replace=[("poles = [0.8, 0.85]", "poles = [0.8, [0.5, inf]]")],
    ),
    # -- 3. the range of h ----------------------------------------------------------------
    Case(
        "cfg-h-1e200-export",
        ["export", "{config}", "--lang", "c", "--out", "{out}"],
        2,
        r"\[discretization\] h: h = 1e\+200 is too large: .* h ≤ 1e\+75",
        config=DIWOLD,
        replace=[
            ("h = 0.05", "h = 1e200"),
            ("horizon = 10.0", "horizon = 1e200"),
            ("[controller]\npoles = [0.8, 0.85]\n", ""),
        ],
    ),
    Case(
        "cfg-h-1e200-run",
        RUN,
        2,
        r"h = 1e\+200 is too large",
        replace=[("h = 0.05", "h = 1e200"), ("horizon = 10.0", "horizon = 1e200"), SHORT_PLAN],
    ),
    Case(
        "cfg-h-1e-300-check",
        CHECK,
        2,
        r"h = 1e-300 is too small: the discrete flat parametrization divides by h\^κ",
        replace=[("h = 0.05", "h = 1e-300"), ("horizon = 10.0", "horizon = 1e-299"), SHORT_PLAN],
    ),
    Case(
        "cfg-h-1e-12-run",
        RUN,
        2,
        r"\[reference\] h = 1e-12 is too small for the discrete reference: .* by h\^3, whose rounding error",
        replace=[("h = 0.05", "h = 1e-12"), ("horizon = 10.0", "horizon = 1e-10"), SHORT_PLAN],
    ),
    Case(
        "cfg-h-1e-12-sweep",
        ["sweep", "{config}", "--samples", "2", "--out", "{out}"],
        2,
        r"h = 1e-12 is too small for the discrete reference",
        replace=[("h = 0.05", "h = 1e-12"), ("horizon = 10.0", "horizon = 1e-10"), SHORT_PLAN],
    ),
    # -- 4. initial states, operating points, sweep boxes ---------------------------------
    Case(
        "cfg-initial-state-on-boundary",
        RUN,
        2,
        r"\[simulation\]: the initial state .* \[0.5, -1\] is outside the chart",
        config=DIWOLD,
        replace=[("initial_state = [0.5, 0.5]", "initial_state = [0.5, -1.0]")],
    ),
    Case(
        "cfg-operating-point-on-boundary",
        RUN,
        2,
        r"\[system\] operating_point: \(x, y\) = \[0.5, -1\] is outside the chart: the coordinate Φ1 = x1/\(x2 \+ 1\)",
        config=DIWOLD,
        replace=[("operating_point = [0.5, 0.5]", "operating_point = [0.5, -1.0]")],
    ),
    Case(
        "cfg-operating-point-feedback-boundary",
        ["export", "{config}", "--lang", "c", "--out", "{out}"],
        2,
        r"operating_point: .* is on the chart boundary: the factor .*x3.* of a denominator of feedback is 0",
        replace=[("operating_point = [0.5, 0.2, 0.1, 0.2, 0.0]", "operating_point = [0.5, 0.2, -1.0, 0.2, 0.0]")],
    ),
    Case(
        "cfg-parameter-scaled-denominator-passes",  # k (1 + x2) with k = 1e-300: the chart boundary is 1 + x2 = 0
        ["export", "{config}", "--lang", "c", "--out", "{out}"],
        0,
        config=DIWOLD.replace('name = "diwold"', 'name = "diwold"\n[parameters]\nk = 1e-300')
        .replace('"(1 + x2)*u"]', '"k*(1 + x2)*u"]')
        .replace('"x2**2 + x2 + x1*u"', '"x2**2 + x2 + k*x1*u"')
        .replace('feedback = ["v/(1 + x2)"]', 'feedback = ["v/(k*(1 + x2))"]'),
        outputs=True,
    ),
    Case(
        "cfg-plan-goal-huge",
        ["plan", "{config}", "--out", "{out}"],
        2,
        r"\[plan\] goal: 1e\+09 exceeds 1e\+08",
        replace=[("goal = [0.4,", "goal = [1e9,")],
    ),
    Case(
        "cfg-operating-point-huge",
        CHECK,
        2,
        r"\[system\] operating_point: 1e\+300 exceeds 1e\+08",
        replace=[("operating_point = [0.5,", "operating_point = [1e300,")],
    ),
    Case(
        "cfg-compare-initial-state-on-boundary",
        ["compare", "{config}", "--out", "{out}"],
        2,
        r"\[simulation\]: the initial state .* \[0.5, -1\] is outside the chart",
        config=DIWOLD,
        replace=[("initial_state = [0.5, 0.5]", "initial_state = [0.5, -1.0]")],
    ),
    Case(
        "cfg-sweep-radius-1e300",
        ["sweep", "{config}", "--samples", "3", "--radius", "1e300", "--out", "{out}"],
        2,
        r"--radius 1e\+300: the box initial_state ± R reaches",
    ),
    Case(
        "cfg-sweep-centre-on-boundary",
        ["sweep", "{config}", "--samples", "2", "--radius", "0", "--out", "{out}"],
        2,
        r"the centre of the box\): the initial state .* is outside the chart",
        config=DIWOLD,
        replace=[("initial_state = [0.5, 0.5]", "initial_state = [0.5, -1.0]")],
    ),
    Case(
        "cfg-sweep-csv-on-boundary",
        ["sweep", "{config}", "--initial-states", "{tmp}/x0.csv", "--check", "0", "--out", "{out}"],
        2,
        r"initial state 0 .* \[0.5, -1\] is outside the chart: Φ\(ξ₀\) = \[inf, -1\] is not finite \(1 of 2",
        config=DIWOLD,
        files={"x0.csv": "x1,x2\n0.5,-1.0\n0.5,0.5\n"},
    ),
    # -- 5. byte order mark, mutually exclusive tables ------------------------------------
    Case("cfg-bom-accepted", CHECK, 0, config="\ufeff" + SEED, outputs=True),
    Case(
        "cfg-system-beside-discrete-analyze",
        ["analyze", "{config}"],
        2,
        r"\[system\] and \[discrete_system\] exclude each other",
        config=SEED + '\n[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["u"]\n',
    ),
    Case(
        "cfg-system-beside-discrete-run",
        RUN,
        2,
        r"it and \[system\] exclude each other",
        config=SEED + '\n[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["u"]\n',
    ),
    Case(
        "cfg-discrete-with-reference",
        ["analyze", "{config}"],
        2,
        r"reference: unknown section \(allowed: name, parameters, discrete_system\)",
        config='[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["u"]\n[reference]\nflat_outputs = ["t"]\n',
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_case(case, tmp_path):
    check(case, tmp_path)


# -- the same checks through the Python API ------------------------------------------------


def test_real_text_keeps_every_representable_literal():
    """Rounding may change a literal's value, never its kind: nonzero stays nonzero and finite
    stays finite; the smallest subnormal and the largest double are accepted."""
    assert real_text("5e-324") == 5e-324 and real_text("1.7976931348623157e308") == 1.7976931348623157e308
    assert real_text("-0.0") == 0.0 and real_text("0e-999") == 0.0 and math.isinf(real_text("-inf"))
    assert math.isnan(real_text("nan"))
    for text in ("1e-400", "-2.5e-330", "1e309", "-1e400", "1_0e-400"):
        with pytest.raises(ValueError, match="double"):
            real_text(text)


def test_tomllib_loads_names_nested_keys():
    with pytest.raises(ConfigError, match=r"^f: \[a.b\] c\[1\]\[0\]: 1e-400 underflows"):
        tomllib_loads("[a.b]\nc = [[1.0], [1e-400]]\n", "f")
    assert tomllib_loads("\ufeffx = 1.5\n", "f") == {"x": 1.5}


def test_lqr_weights_from_python():
    """The Python ControllerSpec refuses what the config refuses, with the eigenvalue."""
    with pytest.raises(ConfigError, match="eigenvalue is -2"):
        ControllerSpec(lqr=(((1.0,),), ((-2.0,),)))
    with pytest.raises(ConfigError, match="eigenvalue -3"):
        check_lqr_weights([[1.0, 0.0], [0.0, -3.0]], [[1.0]])
    check_lqr_weights(np.zeros((2, 2)), [[1e-300]])  # Q = 0 is PSD, a tiny R > 0 is PD
    with pytest.raises(ConfigError, match="exactly one control law"):
        ControllerSpec()
    with pytest.raises(ConfigError, match="exactly one control law"):
        ControllerSpec(gain=((1.0,),), poles=(0.5,))
    with pytest.raises(ConfigError, match=r"poles\[0\] = \(nan\+0j\) is not a finite number"):
        ControllerSpec(poles=(complex(math.nan, 0.0),))


def test_reference_bound_is_where_rounding_reaches_the_signal():
    """The refused h is below the stated bound, a slightly larger h passes: on the seed
    (κ = 3) the rounding error 2³ eps (1 + max|φ*|)/h³ meets max|φ*'''| + 1 + max|φ*| at
    h = (8 eps (1 + Y) / S)^(1/3)."""
    import flatdisc as fd
    from flatdisc.control.reference import _require_resolved

    problem = fd.load(bundled_example("seed"))
    t = problem.time
    refs = problem.reference
    times = np.linspace(0.0, 10.0, 201)
    Y = 0.35 + 0.0  # max|φ*_1| = 0.3 + 0.05
    S = 0.05 * (0.4 * math.pi) ** 3 + 1 + Y
    bound = (8 * np.finfo(float).eps * (1 + Y) / S) ** (1 / 3)
    _require_resolved(refs, t, (3, 2), 1.05 * bound, times)
    with pytest.raises(ConfigError, match="too small for the discrete reference"):
        _require_resolved(refs, t, (3, 2), 0.95 * bound, times)
