"""`flatdisc analyze` on models with manifold states: the local charts (Cayley for SO(3),
stereographic for the spheres) and their inverses, the schemes pulled back to a chart,
and the verdicts against the same system written with the angle θ."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
import sympy as sp

from flatdisc.analysis.chart import block_chart, exp_step_exprs, state_chart
from flatdisc.analysis.generic import FLOAT
from flatdisc.analysis.manifold_report import analyze_manifold_problem, discretize_manifold
from flatdisc.analysis.manifold_schemes import lie_euler_system, pull_back
from flatdisc.analysis.report import analyze_file
from flatdisc.analysis.schemes import discretize_problem
from flatdisc.cli import bundled_example
from flatdisc.config import load
from flatdisc.errors import ConfigError
from flatdisc.io.limits import MAX_ANALYZE_STATES
from flatdisc.model.manifold import Manifold, StateSpace, _expm_so3

KIND_STATES = {"SO3": 9, "S1": 2, "S2": 3, "S3": 4}


def random_point(block: Manifold, rng: np.random.Generator) -> np.ndarray:
    return block.project(rng.normal(size=block.ambient_dim))


def block_of(kind: str) -> Manifold:
    return Manifold(kind, sp.symbols(f"q1:{KIND_STATES[kind] + 1}", real=True))


@pytest.mark.parametrize("kind", ["SO3", "S1", "S2", "S3"])
def test_chart_and_inverse_are_inverse(kind):
    """C(η) ∈ M exactly, C⁻¹(C(η)) = η symbolically, C(C⁻¹(q)) = q at random points of M near
    the centre, and C(0) is the centre (to rounding of the given point)."""
    rng = np.random.default_rng(1)
    block = block_of(kind)
    centre = random_point(block, rng)
    bc = block_chart(block, centre)
    sub = dict(zip(block.states, bc.forward, strict=True))
    for c in block.constraints():
        assert sp.cancel(c.subs(sub, simultaneous=True)) == 0
    for eta, back in zip(bc.eta, bc.inverse, strict=True):
        assert sp.cancel(back.subs(sub, simultaneous=True) - eta) == 0
    assert np.allclose([float(c) for c in bc.center], centre, atol=1e-14)
    fwd = sp.lambdify(bc.eta, list(bc.forward))
    inv = sp.lambdify(block.states, list(bc.inverse))
    for _ in range(20):
        eta = rng.uniform(-0.5, 0.5, size=block.dim)
        q = np.array(fwd(*eta), dtype=float)
        assert float(block.defect(q)) < 1e-14
        assert np.allclose(inv(*q), eta, atol=1e-13)
        q2 = block.retract(q, 0.3 * rng.normal(size=block.dim))  # another point of M near the centre
        assert np.allclose(fwd(*inv(*q2)), q2, atol=1e-13)


@pytest.mark.parametrize("kind", ["SO3", "S1", "S2"])
def test_chart_is_the_manifold_local_chart(kind):
    """The exact chart agrees with Manifold.local_chart (its centre and frame rounded) to rounding."""
    rng = np.random.default_rng(2)
    block = block_of(kind)
    centre = random_point(block, rng)
    bc = block_chart(block, centre)
    eta_l, vals = block.local_chart(centre)
    a = sp.lambdify(bc.eta, list(bc.forward))
    b = sp.lambdify(eta_l, vals)
    for _ in range(5):
        eta = rng.uniform(-0.5, 0.5, size=block.dim)
        assert np.allclose(a(*eta), b(*eta), atol=1e-13)


def test_cayley_chart_is_half_angle_exponential_coordinates():
    """cay(η) = exp(φ̂) with φ = 2 arctan(|η|) η/|η| = 2η + O(|η|³)."""
    rng = np.random.default_rng(3)
    block = block_of("SO3")
    bc = block_chart(block, np.eye(3).reshape(-1))
    fwd = sp.lambdify(bc.eta, list(bc.forward))
    for scale in (0.5, 1e-1, 1e-2):
        eta = scale * rng.normal(size=3)
        r = np.linalg.norm(eta)
        phi = 2 * np.arctan(r) * eta / r
        assert np.allclose(np.array(fwd(*eta)).reshape(3, 3), _expm_so3(phi), atol=1e-14)
        assert np.linalg.norm(phi - 2 * eta) <= r**3  # (2/3)|η|³ + …


@pytest.mark.parametrize("kind", ["SO3", "S1", "S2"])
def test_symbolic_exp_step_is_the_state_space_formula(kind):
    """exp_step_exprs (the analysis' symbolic Lie–Euler) = StateSpace.exp_step at random points."""
    rng = np.random.default_rng(4)
    block = block_of(kind)
    x = sp.Symbol("x", real=True)
    xi = (x, *block.states)
    Fs = sp.symbols(f"F1:{len(xi) + 1}", real=True)
    h = sp.Rational(1, 10)
    exprs = exp_step_exprs(xi, [block], Fs, h)
    fn = sp.lambdify([*xi, *Fs], list(exprs))
    space = StateSpace(xi, [block])
    for _ in range(5):
        q = random_point(block, rng)
        point = np.concatenate([[0.3], q])
        # a tangent field: T(q)·a, plus a Euclidean rate
        F = np.concatenate([[0.7], block.tangent_basis(q) @ rng.normal(size=block.dim)])
        assert np.allclose(fn(*point, *F), space.exp_step(point, F, 0.1), atol=1e-14)


def test_state_chart_orders_as_the_tangent_coordinates():
    px, c, s, v = sp.symbols("px c s v", real=True)
    chart = state_chart((px, c, s, v), [Manifold("S1", (c, s))], [1.0, 0.6, 0.8, 2.0])
    assert chart.coords[0] == px and chart.coords[2] == v and chart.dim == 3 and chart.N == 4
    assert chart.forward[0] == px and chart.forward[3] == v
    assert np.allclose(chart.to_ambient(chart.to_chart([1.0, 0.6, 0.8, 2.0])), [1.0, 0.6, 0.8, 2.0])


@pytest.fixture(scope="module")
def s1_report():
    return analyze_manifold_problem(load(bundled_example("unicycle_s1")), seed=0)


def test_unicycle_s1_every_scheme(s1_report):
    """F_h flat in the chart (conjugate to z⁺ = A_h z + B_h v), Lie–Euler flat in the chart
    (on S¹ it is Euler in θ), ambient Euler and RK4 leave S¹ and are analysed in R⁵."""
    reps = {r["scheme_name"]: r for r in s1_report["schemes"]}
    assert list(reps) == ["flat", "lie-euler", "euler", "rk4"]
    flat = reps["flat"]
    assert flat["verdict"] == "flat" and flat["dimensions"][-1] == 4 == flat["test"]["n"]
    assert flat["manifold"]["coordinates"] == "chart" and "stereographic chart of S¹" in flat["manifold"]["chart"]
    assert flat["manifold"]["one_step_defect"] < 1e-14 and flat["flat_output_check"]["is_flat_output"]
    assert s1_report["verdict"] == "flat" and s1_report["scheme_name"] == "flat"
    lie = reps["lie-euler"]
    assert lie["manifold"]["coordinates"] == "chart" and lie["manifold"]["one_step_defect"] < 1e-14
    assert lie["verdict"] == "flat" and lie["candidate_check"]["is_flat_output"]  # (px, py)
    for name in ("euler", "rk4"):
        r = reps[name]
        assert r["manifold"]["coordinates"] == "ambient" and r["manifold"]["leaves_manifold"]
        assert r["test"]["n"] == 5 and r["verdict"] == "not flat"
    # Euler's defect on S¹: |q⁺|² = 1 + h²ω², so ‖q⁺‖ − 1 ≈ h²ω²/2 (h = 0.05, |ω| ≲ 1 at the points)
    assert 1e-7 < reps["euler"]["manifold"]["one_step_defect"] < 0.05**2
    assert s1_report["continuous_flat_output_check"]["is_flat_output"]


def theta_of_eta(eta):
    """The chart of unicycle_s1 at (c, s) = (0, 1): (c, s) = (−2η, 1 − η²)/(1 + η²), θ = π/2 + 2 arctan η."""
    return np.pi / 2 + 2 * np.arctan(eta)


def test_lie_euler_on_s1_is_euler_in_theta():
    """Lie–Euler of unicycle_s1 in the chart and explicit Euler of unicycle (θ) are one map:
    η = tan((θ − π/2)/2) conjugates them; so their verdicts and dimensions agree."""
    s1 = load(bundled_example("unicycle_s1"))
    th = load(bundled_example("unicycle"))
    for which in ("extended", "original"):
        lie, info = discretize_manifold(s1, "lie-euler", system=which)
        assert info.coordinates == "chart"
        eul = discretize_problem(th, "euler", system=which)
        f1, f2 = lie.evaluator({}, FLOAT), eul.evaluator({}, FLOAT)
        rng = random.Random(5)
        for _ in range(10):
            px, py, eta, sp_ = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-0.4, 0.4), rng.uniform(0.5, 1))
            u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)])
            x_eta = np.array([px, py, eta, sp_][: lie.n])
            x_th = np.array([px, py, theta_of_eta(eta), sp_][: eul.n])
            a, _ = f1(x_eta, u)
            b, _ = f2(x_th, u)
            assert np.allclose(np.delete(a, 2), np.delete(b, 2), atol=1e-13)
            assert abs(theta_of_eta(a[2]) - b[2]) < 1e-12
        r1 = analyze_manifold_problem(s1, scheme="lie-euler", system=which)
        r2 = analyze_file(bundled_example("unicycle"), scheme="euler", system=which)
        assert r1["verdict"] == r2["verdict"] == "flat"
        assert r1["dimensions"] == r2["dimensions"]
        assert r1["static_feedback_linearizable"] == r2["static_feedback_linearizable"]


def test_flat_scheme_agrees_with_theta():
    """F_h on S¹ (in the chart) and F_h of unicycle (θ): the same Φ up to the chart, both flat."""
    r1 = analyze_manifold_problem(load(bundled_example("unicycle_s1")), scheme="flat")
    r2 = analyze_file(bundled_example("unicycle"), scheme="flat")
    assert r1["verdict"] == r2["verdict"] == "flat" and r1["dimensions"] == r2["dimensions"]
    assert r1["static_feedback_linearizable"] == r2["static_feedback_linearizable"]


def test_flat_scheme_in_the_chart_by_newton(tmp_path):
    """Without the given Φ⁻¹, F_h in the chart inverts Φ∘C (square) by Newton's method."""
    text = bundled_example("unicycle_s1").read_text()
    text = "\n".join(
        line for line in text.splitlines() if not line.startswith(("inverse", "speed_of_z", "[definitions]"))
    )
    path = tmp_path / "unicycle_s1_newton.toml"
    path.write_text(text)
    rep = analyze_file(path, scheme="flat")
    assert rep["verdict"] == "flat" and rep["manifold"]["coordinates"] == "chart"


def test_quadrotor_refused_with_the_limit():
    with pytest.raises(ConfigError) as exc:
        analyze_file(bundled_example("quadrotor"))
    msg = str(exc.value)
    assert f"limited to {MAX_ANALYZE_STATES} states" in msg and "MAX_ANALYZE_STATES" in msg
    assert "14 states in a local chart" in msg and "20 ambient states" in msg and "What to do" in msg


def test_cli_text_and_json(cli):
    code, out, err = cli("analyze", str(bundled_example("unicycle_s1")), "--scheme", "euler", "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["manifold"]["coordinates"] == "ambient" and rep["manifold"]["leaves_manifold"] is True
    code, out, err = cli("analyze", str(bundled_example("unicycle_s1")), "--scheme", "lie-euler")
    assert code == 0, err
    assert "local chart" in out and "stereographic chart of S¹" in out
    code, _, err = cli("analyze", str(bundled_example("quadrotor")))
    assert code == 2 and "MAX_ANALYZE_STATES" in err
    code, _, err = cli("analyze", str(bundled_example("unicycle")), "--scheme", "lie-euler")
    assert code == 2 and "manifold" in err


def so3_kinematics(rates: int):
    """R' = R ω̂ with ω = (w1, …, w_rates, 0, …) on SO(3), Lie–Euler at h = 1/10, in the
    chart centred at a rotation about z (and the ambient map)."""
    R = sp.symbols("R11 R12 R13 R21 R22 R23 R31 R32 R33", real=True)
    block = Manifold("SO3", R)
    w = sp.symbols(f"w1:{rates + 1}", real=True)
    om = [*w, *[0] * (3 - rates)]
    from flatdisc.model.manifold import hat

    field = list(sp.Matrix(3, 3, list(R)) * hat(om))
    p0 = np.array([[0.6, -0.8, 0], [0.8, 0.6, 0], [0, 0, 1.0]]).reshape(-1)
    chart = state_chart(R, [block], p0)
    amb = lie_euler_system(
        R, w, field, [block], sp.Rational(1, 10), {}, name="so3", label="lie-euler", operating_point=tuple(p0)
    )
    return amb, chart, block


def test_lie_euler_evaluator_is_the_jacobian_of_its_map():
    """The staged chain rule of the Lie–Euler evaluator (Rodrigues in 3 variables) = the
    Jacobian of the composed symbolic map, on SO(3) and on S² with a Euclidean entry."""
    rng = np.random.default_rng(6)
    amb, _, block = so3_kinematics(2)
    x, a, b, c = sp.symbols("x a b c", real=True)
    s2 = Manifold("S2", (a, b, c))
    u = sp.symbols("u1:3", real=True)
    field2 = [u[0] * a, b * u[1] - c * x, c * x - a * u[1], a * u[1] - b * u[0]]
    amb2 = lie_euler_system((x, a, b, c), u, field2, [s2], sp.Rational(1, 7), {}, name="s2", label="l")
    for ds, point in (
        (amb, lambda: block.project(rng.normal(size=9))),
        (amb2, lambda: np.concatenate([[0.4], s2.project(rng.normal(size=3))])),
    ):
        fn = sp.lambdify([*ds.states, *ds.inputs], list(ds.map))  # the composed map, for the values
        ev = ds.evaluator({}, FLOAT)
        for _ in range(3):
            q, v = point(), rng.uniform(-0.5, 0.5, size=ds.m)
            val, D = ev(q, v)
            p = np.concatenate([q, v])
            assert np.allclose(val, fn(*p), atol=1e-14)
            eps = 1e-6  # central differences: error O(eps²) ≈ 1e-12, rounding ≈ 1e-10
            cols = [(np.array(fn(*(p + eps * e))) - np.array(fn(*(p - eps * e)))) / (2 * eps) for e in np.eye(p.size)]
            assert np.allclose(D, np.array(cols).T, atol=1e-8)


def test_lie_euler_on_so3_verdicts():
    """Lie–Euler of R' = Rω̂: with three rates it is flat (∂f/∂u has rank n = 3: D₁ = T M);
    with two, D₁ = 0: im ∂f/∂w turns with w along each fibre, so the test stalls at once (not
    forward flat) while the continuous system is flat; Euler leaves SO(3) (9 ambient states
    > MAX_ANALYZE_STATES, so it is only measured)."""
    from flatdisc.analysis.forward_flatness import forward_flatness
    from flatdisc.analysis.manifold_schemes import one_step_defect

    for rates, flat, dims in ((3, True, (3,)), (2, False, (0,))):
        amb, chart, block = so3_kinematics(rates)
        assert one_step_defect(amb, chart, [block]) < 1e-14
        test = forward_flatness(pull_back(amb, chart, label="lie-euler, in the chart"), seed=0)
        assert test.flat is flat and test.dimensions == dims and test.clear_cut


def test_a_scheme_beyond_the_limit_is_refused_the_others_run(monkeypatch):
    """Without --scheme each scheme meets the limit on its own map: with a limit of 4 states,
    the chart maps (4 states) run and the ambient ones (5) are listed as refused."""
    from flatdisc.analysis import manifold_report
    from flatdisc.analysis.report import format_report

    def at_most_4(n, where):
        if n > 4:
            raise ConfigError(f"{where}: {n} states exceed the limit of 4")

    monkeypatch.setattr(manifold_report, "require_analyze_states", at_most_4)
    rep = analyze_manifold_problem(load(bundled_example("unicycle_s1")))
    verdicts = {r["scheme_name"]: r["verdict"] for r in rep["schemes"]}
    assert verdicts == {"flat": "flat", "lie-euler": "flat", "euler": "refused", "rk4": "refused"}
    assert "exceed the limit of 4" in rep["schemes"][2]["refused"]
    text = format_report(rep)
    assert "euler      refused" in text and "lie-euler  flat" in text
