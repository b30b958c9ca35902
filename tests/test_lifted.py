"""The lifted scheme F_h = Φ⁻¹(A_h Φ + B_h v): the flatness identity, the lifted map's
axioms, local error orders, the exact flow, closed forms, inverses and chart exits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import flatdisc as fd
from flatdisc.chart_exit import ChartExit
from flatdisc.maps import Alpha, Exact
from flatdisc.scheme.base import Scheme

MAPS = [Alpha(0.0), Alpha(0.5), Alpha(1.0), Exact()]


def chart_points(rng, count):
    """Random (x, y) of the seed example with 1 + x3 − x4·y ≥ 0.7 (well inside the branch of the op point)."""
    pts = []
    while len(pts) < count:
        p = rng.uniform([-1, -0.5, -0.5, -0.5, -0.5], [1, 0.5, 0.5, 0.5, 0.5])
        if 1 + p[2] - p[3] * p[4] >= 0.7:
            pts.append(p)
    return np.array(pts)


@pytest.mark.parametrize("dmap", MAPS, ids=repr)
def test_flatness_identity_batched(seed_model, dmap):
    model = seed_model.with_scheme(dmap)
    rng = np.random.default_rng(1)
    xi = chart_points(rng, 500)
    v = rng.uniform(-1, 1, size=(500, 2))
    nxt = model.step(xi, v)
    lhs = model.phi(nxt)
    rhs = model.phi(xi) @ model.linear.A_h.T + v @ model.linear.B_h.T
    assert np.abs(lhs - rhs).max() <= 1e-10


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-0.3, 0.3), min_size=5, max_size=5),
    st.lists(st.floats(-1, 1), min_size=2, max_size=2),
    st.sampled_from(MAPS),
)
def test_flatness_identity_property(seed_model, xi, v, dmap):
    xi = np.array(xi)
    model = seed_model.with_scheme(dmap)
    nxt = model.step(xi, np.array(v))
    err = model.phi(nxt) - model.linear.step(model.phi(xi), np.array(v))
    assert np.abs(err).max() <= 1e-10


@pytest.mark.parametrize("dmap", [Alpha(0.0), Alpha(0.5), Alpha(1.0)], ids=repr)
def test_lifted_map_satisfies_the_axioms(seed_model, dmap):
    model = seed_model.with_scheme(dmap)
    rng = np.random.default_rng(2)
    for xi in chart_points(rng, 5):
        d1, d2 = model.lifted_map(xi, np.zeros(5))
        assert np.allclose(d1, xi, atol=1e-13) and np.allclose(d2, xi, atol=1e-13)  # axiom (i)
        eps = 1e-6
        jac = np.empty((5, 5))
        for j in range(5):
            e = np.zeros(5)
            e[j] = eps
            p1, p2 = model.lifted_map(xi, e)
            m1, m2 = model.lifted_map(xi, -e)
            jac[:, j] = ((p2 - p1) - (m2 - m1)) / (2 * eps)
        assert np.abs(jac - np.eye(5)).max() < 1e-7  # axiom (ii): T D₂ − T D₁ = I


def flow(model, xi0, v, h):
    sol = solve_ivp(lambda t, s: model.F(s, v), (0, h), xi0, method="DOP853", rtol=1e-13, atol=1e-14)
    return sol.y[:, -1]


def slope(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


@pytest.mark.parametrize("dmap, order", [(Alpha(0.0), 1), (Alpha(1.0), 1), (Alpha(0.5), 2)], ids=repr)
def test_local_error_order(seed_model, dmap, order):
    # a scheme of order p has local error O(h^{p+1}), and states p
    xi0 = np.array([0.5, 0.2, 0.1, 0.2, 0.1])
    v = np.array([0.3, -0.2])
    hs = 0.1 / 2.0 ** np.arange(5)
    errs = [np.abs(seed_model.with_scheme(dmap, h).step(xi0, v) - flow(seed_model, xi0, v, h)).max() for h in hs]
    assert abs(slope(hs, errs) - (order + 1)) < 0.2
    assert seed_model.with_scheme(dmap).order == seed_model.with_scheme(dmap).scheme.order == order


def test_exact_map_is_the_flow(seed_model):
    xi0 = np.array([0.5, 0.2, 0.1, 0.2, 0.1])
    v = np.array([0.3, -0.2])
    for h in (0.2, 0.05):
        model = seed_model.with_scheme(Exact(), h)
        assert np.abs(model.step(xi0, v) - flow(seed_model, xi0, v, h)).max() < 1e-10


def test_baseline_orders(seed_model):
    xi0 = np.array([0.5, 0.2, 0.1, 0.2, 0.1])
    v = np.array([0.3, -0.2])
    hs = 0.2 / 2.0 ** np.arange(4)
    for make, order in ((lambda m: m.euler(), 1), (lambda m: m.rk4(), 4)):
        errs = [np.abs(make(seed_model.with_scheme(h=h)).step(xi0, v) - flow(seed_model, xi0, v, h)).max() for h in hs]
        assert abs(slope(hs, errs) - (order + 1)) < 0.3
        assert make(seed_model).order == order


def test_exact_scheme_states_it(seed_model):
    assert seed_model.with_scheme(Exact()).order == math.inf


@pytest.mark.parametrize("name", ["euler", "rk4"])
def test_a_baseline_model_steps_by_its_scheme_and_keeps_the_coordinates(seed_model, name):
    # the model of `compare`: Φ, Φ⁻¹, ψ and (A_h, B_h) of the flat model, ξ⁺ by Euler/RK4 of ξ' = F(ξ, v)
    base = seed_model.with_scheme(Exact())
    model = base.with_baseline(name)
    rng = np.random.default_rng(7)
    xi, v = chart_points(rng, 20), rng.uniform(-1, 1, size=(20, 2))
    h, F = model.h, model.F
    if name == "euler":
        want = xi + h * F(xi, v)
    else:
        k1 = F(xi, v)
        k2 = F(xi + h / 2 * k1, v)
        k3 = F(xi + h / 2 * k2, v)
        want = xi + h / 6 * (k1 + 2 * k2 + 2 * k3 + F(xi + h * k3, v))
    assert np.abs(model.step(xi, v) - want).max() <= 1e-15 * (1 + np.abs(want).max())
    out, ok, _ = model.step_masked(xi, v)
    assert ok.all() and np.array_equal(out, model.step(xi, v))
    assert model.scheme.inverse is None and model.inverse is base.inverse and model.linear is base.linear
    assert np.array_equal(model.feedback(xi, v), base.feedback(xi, v))
    with pytest.raises(fd.ConfigError):
        base.with_baseline("midpoint")


def test_a_baseline_step_that_is_not_finite_is_a_chart_error(seed_model):
    model = seed_model.with_baseline("euler")
    xi = np.array([[0.1, 0.0, 0.0, 0.0, 0.0], [np.inf, 0.0, 0.0, 0.0, 0.0]])
    out, ok, code = model.step_masked(xi, np.zeros((2, 2)))
    assert ok.tolist() == [True, False] and np.isnan(out[1]).all()
    assert code.dtype == np.int8 and code.tolist() == [ChartExit.OK, ChartExit.NOT_FINITE]
    assert model.step_reasons(code, xi, np.zeros((2, 2))).tolist() == ["", "the Euler step is not finite"]
    with pytest.raises(fd.ChartError, match="Euler step is not finite"):
        model.step(xi[1], np.zeros(2))


@pytest.mark.parametrize("dmap", MAPS, ids=repr)
def test_every_scheme_has_the_scheme_interface(seed_model, dmap):
    model = seed_model.with_scheme(dmap)
    for scheme in (model.scheme, model.euler(), model.rk4()):
        assert isinstance(scheme, Scheme) and scheme.h == model.h
    assert model.scheme.inverse is model.inverse
    # another map or step shares the compiled coordinates; equal pairs share one kernel
    assert model.coords is seed_model.coords and model.psi is seed_model.psi
    assert seed_model.with_scheme(dmap).step_kernel() is model.step_kernel()


def test_diwold_scheme_equals_its_closed_form(diwold_vc, diwold_problem):
    h = 0.05
    model = fd.discretize(diwold_vc, Alpha(0.0), h)
    rng = np.random.default_rng(4)
    x = rng.uniform(-0.5, 0.5, size=(200, 2))
    u = rng.uniform(-1, 1, size=200)
    v = (u * (1 + x[:, 1]))[:, None]  # u = v/(1 + x2)
    expected = np.column_stack([(x[:, 0] + h * x[:, 1] * (1 + x[:, 1])) * (1 + h * u), x[:, 1] + h * (1 + x[:, 1]) * u])
    assert np.abs(model.step(x, v) - expected).max() < 1e-13


def test_closed_form_and_newton_inverses_agree(seed_vc, seed_problem):
    closed = fd.discretize(seed_vc, seed_problem.map, seed_problem.h)
    newton = fd.discretize(seed_vc, seed_problem.map, seed_problem.h, inverse="newton")
    assert closed.inverse.method == "closed-form" and newton.inverse.method == "newton"
    rng = np.random.default_rng(5)
    xi = chart_points(rng, 300)
    v = rng.uniform(-1, 1, size=(300, 2))
    assert np.abs(closed.step(xi, v) - newton.step(xi, v)).max() < 1e-10


def test_newton_inverse_on_the_unicycle(unicycle_problem):
    vc = fd.verify(unicycle_problem.system, unicycle_problem.certificate)
    model = fd.discretize(vc, Alpha(0.5), 0.05)
    assert model.inverse.method == "newton"
    xi = np.array([0.0, 0.0, 0.3, 1.0])
    v = np.array([0.2, -0.1])
    nxt = model.step(xi, v)
    assert np.abs(model.phi(nxt) - model.linear.step(model.phi(xi), v)).max() < 1e-11


def test_negative_discriminant_is_a_chart_error(seed_model):
    # z4·z5 large against (1 + z3)² has no real preimage: the discriminant is negative
    with pytest.raises(fd.ChartError, match="negative discriminant"):
        seed_model.inverse(np.array([0.0, 0.0, 0.0, 1.0, 1.0]))


def test_chart_error_in_a_batch_reports_the_sample(seed_model):
    z = np.array([[0.0, 0.0, 0.1, 0.2, 0.0], [0.0, 0.0, 0.0, 1.0, 1.0]])
    xi, ok, code = seed_model.inverse.solve(z)
    assert ok.tolist() == [True, False] and code.tolist() == [ChartExit.OK, ChartExit.DISCRIMINANT]
    assert "negative discriminant" in seed_model.inverse.explain(code[1], z[1])
    assert np.isfinite(xi[0]).all() and np.isnan(xi[1]).all()


def test_newton_reports_singular_jacobian(seed_vc, seed_problem):
    newton = fd.discretize(seed_vc, seed_problem.map, seed_problem.h, inverse="newton")
    with pytest.raises(fd.ChartError):
        # no real preimage: Newton must stop with a clear reason, not return NaN
        newton.inverse(np.array([0.0, 0.0, 0.0, 1.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0, 1.0]))


def test_feedback_singular_on_the_chart_boundary(seed_model):
    xi = np.array([0.0, 0.0, 0.0, 1.0, 1.0])  # 1 + x3 − x4·y = 0
    with pytest.raises(fd.ChartError, match="singular"):
        seed_model.feedback(xi, np.zeros(2))


def test_chart_exits_are_codes_with_the_messages_of_the_raised_errors(seed_model):
    """step_masked/feedback_masked give ChartExit codes; reasons() gives, per failed
    sample, exactly the message (and code) of the ChartError the one-point call raises."""
    rng = np.random.default_rng(3)
    xi = rng.uniform(-3.0, 3.0, size=(64, seed_model.n_xi))
    xi[0] = [0.0, 0.0, -1.0, 0.0, 0.0]  # x3 - x4*y + 1 = 0: ψ is singular there
    v = rng.uniform(-3.0, 3.0, size=(64, seed_model.n_v))
    for masked, reasons, point in (
        (seed_model.step_masked, seed_model.step_reasons, seed_model.step),
        (seed_model.feedback_masked, seed_model.feedback_reasons, seed_model.feedback),
    ):
        _, ok, code = masked(xi, v)
        assert code.dtype == np.int8 and np.array_equal(ok, code == ChartExit.OK) and not ok.all()
        texts = reasons(code, xi, v)
        for i in np.flatnonzero(~ok):
            with pytest.raises(fd.ChartError) as info:
                point(xi[i], v[i])
            assert info.value.code == ChartExit(int(code[i])) and info.value.reason == texts[i]
        assert (texts[ok] == "").all()
    assert ChartExit(int(seed_model.feedback_masked(xi, v)[2][0])) is ChartExit.FEEDBACK_SINGULAR
