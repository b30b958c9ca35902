"""The discrete polynomial plan of the kinematic car's lane change converges to the
continuous one as h halves.

Continuous problem (python-control's kincar-flatsys.py): flat outputs (x, y), from
x = (0, −2, 0) at speed 10, δ = 0 to (100, 2, 0) at speed 10, δ = 0 in T = 10 s. The ends fix
each flat output's value, first and second derivative (ẋ = v cos θ, ẏ = v sin θ; the
second derivatives vanish for constant speed and δ = 0), so with 6 coefficients the plan
is the unique quintic: x(t) = 10t and y(t) = −2 + 4(10s³ − 15s⁴ + 6s⁵), s = t/T — computed
here from the six conditions, with neither python-control nor flatdisc.

Discrete problem: the same ends as ξ = (x, y, θ, speed), v[0] = v[N] = 0 and 6 Chebyshev
coefficients per flat output. The conditions fix η[0..2] and η[N..N+2], values centred on
the samples k = 1 and k = N + 1, and the discrete flat output is η = L_h z with
L_h = (1, 0) per chain for α = 0 and (1, −h/2) for the exact map. So the discrete plan is
the continuous one with its lateral motion delayed by d = h (α = 0) or d = h/2 (exact),
to O(h²):

    max_k ‖(x, y)[k] − (x, y)(kh)‖ = d·max|ẏ| + O(h²)      (first order),
    max_k ‖(x, y)[k] − (x(kh), y(kh − d))‖ = O(h²)          (second order),

and x[k] = 10kh exactly (the straight line meets every condition and lies in the basis).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import Polynomial

import flatdisc as fd
from flatdisc.examples_path import bundled_example
from flatdisc.planning.plan import plan

T = 10.0
STEPS = (0.1, 0.05, 0.025, 0.0125)
START, GOAL = (0.0, -2.0, 0.0, 10.0), (100.0, 2.0, 0.0, 10.0)  # (x, y, θ, speed)


def quintic(start: tuple[float, float, float], end: tuple[float, float, float], horizon: float) -> Polynomial:
    """The polynomial of degree 5 with (p, p', p'') = ``start`` at 0 and ``end`` at ``horizon``."""
    rows, rhs = [], []
    for t, values in ((0.0, start), (horizon, end)):
        for d, value in enumerate(values):
            # d-th derivative of Σ c_j t^j at t
            rows.append([0.0 if j < d else np.prod(range(j - d + 1, j + 1)) * t ** (j - d) for j in range(6)])
            rhs.append(value)
    return Polynomial(np.linalg.solve(np.array(rows), np.array(rhs)))


def flat_ends(xi: tuple[float, ...]) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(x, ẋ, ẍ) and (y, ẏ, ÿ) of the state (x, y, θ, speed) with constant speed and δ = 0."""
    x, y, theta, speed = xi
    return (x, speed * np.cos(theta), 0.0), (y, speed * np.sin(theta), 0.0)


@pytest.fixture(scope="module")
def certificate():
    problem = fd.load(bundled_example("kincar"))
    return fd.verify(problem.system, problem.certificate)


def test_the_continuous_plan_is_the_textbook_quintic():
    (x0, y0), (xf, yf) = flat_ends(START), flat_ends(GOAL)
    px, py = quintic(x0, xf, T), quintic(y0, yf, T)
    t = np.linspace(0.0, T, 101)
    s = t / T
    np.testing.assert_allclose(px(t), 10.0 * t, atol=1e-9)
    np.testing.assert_allclose(py(t), -2.0 + 4.0 * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-12)


@pytest.mark.parametrize(("dmap", "delay"), [(fd.Exact(), 0.5), (fd.Alpha(0.0), 1.0)], ids=["exact", "alpha0"])
def test_polynomial_plan_converges_to_the_continuous_quintic(certificate, dmap, delay):
    (x0, y0), (xf, yf) = flat_ends(START), flat_ends(GOAL)
    px, py = quintic(x0, xf, T), quintic(y0, yf, T)
    dy = py.deriv()
    tt = np.linspace(0.0, T, 20001)
    max_dy = float(np.abs(dy(tt)).max())  # 15/8 · 4/T = 0.75 m/s at t = T/2

    errors, delayed = [], []
    for h in STEPS:
        N = round(T / h)
        model = fd.discretize(certificate, dmap, h, operating_point=START)
        p = plan(model, START, GOAL, N, start_input=[0, 0], goal_input=[0, 0], basis="polynomial", coefficients=6)
        t = h * np.arange(N + 1)
        np.testing.assert_allclose(p.t, t)
        # the straight line is the discrete solution too, to rounding (1e-9 of the 100 m travelled)
        assert np.abs(p.x[:, 0] - px(t)).max() <= 1e-9 * 100.0  # measured ≤ 7e-10
        errors.append(np.hypot(p.x[:, 0] - px(t), p.x[:, 1] - py(t)).max())
        delayed.append(np.hypot(p.x[:, 0] - px(t), p.x[:, 1] - py(t - delay * h)).max())

    errors, delayed = np.array(errors), np.array(delayed)
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all((orders > 0.95) & (orders < 1.05)), orders  # measured 1.00
    # the leading term: the delay d = delay·h of a motion of speed up to max|ẏ|
    np.testing.assert_allclose(errors / np.array(STEPS), delay * max_dy, rtol=5e-3)  # measured 1e-4 at h = 0.1
    orders_delayed = np.log2(delayed[:-1] / delayed[1:])
    assert np.all((orders_delayed > 1.9) & (orders_delayed < 2.1)), orders_delayed  # measured 2.00
    assert delayed[-1] < 1e-2 * errors[-1]


def test_readme_planning_example_runs(monkeypatch, capsys):
    """README's "Point-to-point planning" Python block (a plain block) runs and its asserts hold."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    section = readme[readme.index("### Point-to-point planning") :]
    block = re.search(r"```py\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(root)
    exec(compile(block, "README.md[plan]", "exec"), {})
    # the printed end-point error of the open loop: within 1e-3 of the 4 m lane change, and not
    # zero: the plant holds u = (speed, δ) over a sample where the model holds v
    assert 1e-4 < float(capsys.readouterr().out.split()[-1]) < 1e-3
