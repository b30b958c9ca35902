"""Discrete point-to-point planning: the plan is a trajectory of F_h between the boundary
states, of least cost (against an independent closed form), within its bounds (and
refused with a typed error where they cannot be met or the chart is left)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.config import from_dict
from flatdisc.planning.parametrization import cost_matrix, parametrize
from flatdisc.planning.plan import plan
from flatdisc.scheme.lifted import discretize

from .conftest import UNICYCLE

START, GOAL = [0.0, 0.0, 0.0, 1.0], [5.0, 2.0, 0.0, 1.0]  # (px, py, th, speed): a lane change


@pytest.fixture(scope="module")
def unicycle():
    pr = from_dict(UNICYCLE)
    vc = fd.verify(pr.system, pr.certificate)
    return discretize(vc, pr.map, pr.h, operating_point=pr.system.operating_point)


def _steps_by_model(model, p) -> float:
    """max_k ‖F_h(ξ[k], v[k]) − ξ[k+1]‖∞ recomputed one step at a time with model.step."""
    return max(float(np.abs(model.step(p.xi[k], p.v[k]) - p.xi[k + 1]).max()) for k in range(p.steps))


def test_plan_is_a_trajectory_of_F_h_between_the_boundary_states(unicycle):
    p = plan(unicycle, START, GOAL, 60)
    assert np.allclose(p.xi[0], START, atol=1e-12) and np.allclose(p.xi[-1], GOAL, atol=1e-12)
    assert _steps_by_model(unicycle, p) < 1e-13
    assert p.residual_max < 1e-13
    # u = ψ(ξ, v) and z = Φ(ξ) along the plan
    assert np.allclose(p.u, unicycle.feedback(p.xi[:-1], p.v), atol=1e-13)
    assert np.allclose(p.z, unicycle.phi(p.xi), atol=1e-12)
    assert np.allclose(p.eta, p.z @ unicycle.linear.structure.L.T)


@pytest.mark.parametrize("alpha", [0.0, 0.5])
def test_input_cost_plan_is_the_minimum_energy_control_of_the_gramian(unicycle, alpha):
    """min Σ‖v[k]‖² s.t. z[N] = A^N z0 + Σ A^{N−1−k} B v[k] has the closed form
    v[k] = Bᵀ(Aᵀ)^{N−1−k} W⁻¹ (z_N − A^N z_0), W = Σ_j A^j B Bᵀ (Aᵀ)^j — independent of
    the flat-output parametrization the planner uses."""
    model = unicycle.with_scheme(fd.Alpha(alpha))
    N = 40
    p = plan(model, START, GOAL, N)
    A, B = model.linear.A_h, model.linear.B_h
    z0, zN = model.phi(np.array(START)), model.phi(np.array(GOAL))
    powers = [np.linalg.matrix_power(A, j) for j in range(N + 1)]
    W = sum(powers[j] @ B @ B.T @ powers[j].T for j in range(N))
    lam = np.linalg.solve(W, zN - powers[N] @ z0)
    v = np.array([B.T @ powers[N - 1 - k].T @ lam for k in range(N)])
    assert np.allclose(p.v, v, rtol=1e-8, atol=1e-9)
    assert p.cost == pytest.approx(float((zN - powers[N] @ z0) @ lam), rel=1e-9)


def test_every_basis_meets_the_boundary_and_the_free_basis_is_cheapest(unicycle):
    free = plan(unicycle, START, GOAL, 50, basis="free")
    for basis, c in (("polynomial", 6), ("bspline", 12)):
        p = plan(unicycle, START, GOAL, 50, basis=basis, coefficients=c)
        assert np.allclose(p.xi[[0, -1]], [START, GOAL], atol=1e-10)
        assert p.cost >= free.cost * (1 - 1e-12)
        assert _steps_by_model(unicycle, p) < 1e-13


def test_unique_polynomial_plan_is_a_polynomial_of_degree_2kappa_minus_1(unicycle):
    """Four boundary values per chain of length 2 and four coefficients: η_i[k] is the
    one cubic through them (a cubic has a vanishing fourth difference)."""
    p = plan(unicycle, START, GOAL, 30, basis="polynomial", coefficients=4)
    assert p.dof == 0
    for i in range(2):
        assert np.abs(np.diff(p.eta[:, i], 4)).max() < 1e-10


def test_start_and_goal_inputs_are_met(unicycle):
    p = plan(unicycle, START, GOAL, 50, start_input=[0.1, -0.2], goal_input=[0.0, 0.3])
    assert np.allclose(p.v[0], [0.1, -0.2], atol=1e-10)
    assert np.allclose(p.v_goal, [0.0, 0.3], atol=1e-9)


def test_bounded_plan_meets_the_bound_and_infeasible_bound_is_refused(unicycle):
    """The y chain is a discrete double integrator py⁺ = py + h·vy, vy⁺ = vy + h·w2 (α = 0):
    rest to rest over d in T = Nh with |w2| ≤ a is possible iff a ≥ 4d/T² (bang-bang)."""
    N, d = 100, GOAL[1] - START[1]
    a_min = 4 * d / (N * unicycle.h) ** 2
    free = plan(unicycle, START, GOAL, N)
    assert np.abs(free.v[:, 1]).max() > 1.2 * a_min  # the bound below is active
    p = plan(unicycle, START, GOAL, N, bounds={"w2": (-1.2 * a_min, 1.2 * a_min)})
    assert np.abs(p.v[:, 1]).max() <= 1.2 * a_min * (1 + 1e-7)
    assert {a.name for a in p.active} == {"w2"} and p.bound_violation_max <= 1e-7
    assert p.cost >= free.cost and _steps_by_model(unicycle, p) < 1e-13
    with pytest.raises(fd.PlanError, match="w2"):
        plan(unicycle, START, GOAL, N, bounds={"w2": (-0.95 * a_min, 0.95 * a_min)})


def test_bound_on_a_nonlinear_signal(unicycle):
    p = plan(unicycle, START, GOAL, 80, bounds={"th": (-0.4, 0.4), "om": (-1.0, 1.0)})
    assert np.abs(p.xi[:, 2]).max() <= 0.4 + 1e-7 and np.abs(p.u[:, 1]).max() <= 1.0 + 1e-7
    assert any(a.name == "th" for a in p.active)


def test_plan_through_the_chart_boundary_is_refused_with_the_step(unicycle):
    """Turning the speed around along a straight line passes through speed = 0, where
    Φ⁻¹ is singular (the chart boundary of the unicycle)."""
    with pytest.raises(fd.ChartError) as err:
        plan(unicycle, [0, 0, 0, 1], [0.5, 0, 0, -1], 40)
    assert err.value.step is not None and 0 < err.value.step < 40
    assert err.value.exit_code == 3


def test_free_compensator_ends_minimise_the_cost(unicycle):
    fixed = plan(unicycle, START, GOAL, 50)
    free = plan(unicycle, START[:3], GOAL[:3], 50, compensator_guess=[1.0])
    assert free.cost <= fixed.cost * (1 + 1e-9)
    assert np.allclose(free.x[[0, -1]], [START[:3], GOAL[:3]], atol=1e-10)
    for y0 in (free.y[0, 0] * 1.05, free.y[0, 0] * 0.95):  # a local minimum over y[0]
        other = plan(unicycle, START[:3] + [y0], GOAL[:3] + [free.y[-1, 0]], 50)
        assert other.cost >= free.cost * (1 - 1e-9)


def test_smooth_cost_rows_are_scaled_differences():
    """The smooth cost of a sequence sampled from a polynomial of degree κ+1 is the
    (κ+1)-th derivative squared, summed: (κ+1)!² per sample for t^{κ+1}."""
    model_like = parametrize(_double_integrator_structure(), 20)
    G = cost_matrix(model_like, "smooth", 0.1)
    h = 0.1
    eta = np.concatenate([(h * np.arange(22)) ** 3, np.zeros(22)])  # chain lengths 2: N + 2 values
    assert np.allclose(G @ eta, np.concatenate([np.full(19, 6.0), np.zeros(19)]))


def _double_integrator_structure():
    from flatdisc.certificate.linear import flat_structure

    A = np.kron(np.eye(2), np.array([[1.0, 0.1], [0.0, 1.0]]))
    B = np.kron(np.eye(2), np.array([[0.0], [0.1]]))
    return flat_structure(A, B, shift=1.0, scale=0.1)


DOUBLE_INTEGRATOR = """
name = "double-integrator"
[system]
states = ["p", "q"]
inputs = ["u"]
dynamics = ["q", "u"]
[linearization]
new_inputs = ["v"]
feedback = ["v"]
coordinates = ["p", "q"]
[discretization]
map = "exact"
h = 0.1
[controller]
poles = [0.8, 0.85]
[plan]
start = [0.0, 0.0]
goal = [1.0, 0.0]
steps = 30
start_input = [0.0]
goal_input = [0.0]
[plan.bounds]
u = [-inf, 0.9]
"""


def test_cli_plan_of_an_exact_linear_model_lands_exactly_in_open_loop(cli, write, tmp_path):
    """For x'' = u with the exact map, u = v and the ZOH model is exact: the plant under
    the planned inputs ends at the goal up to the integrator's tolerance."""
    out = tmp_path / "out"
    code, text, err = cli("plan", write(DOUBLE_INTEGRATOR), "--out", out, "--json")
    assert code == 0, err
    d = json.loads(text)
    assert d["open_loop"]["end_point_error_norm"] < 1e-8
    assert d["fh_residual_max"] < 1e-13
    assert max(d["input_max_abs"]) <= 0.9 + 1e-7 or d["active_bounds"]
    assert d["tracking"]["verdict"] == "converged"
    assert sorted(p.name for p in out.iterdir()) == ["plan.csv", "plan.png", "summary.json"]
    rows = (out / "plan.csv").read_text().splitlines()
    assert len(rows) == 1 + 31


@pytest.mark.parametrize(
    "change, message",
    [
        ("steps = 30", "exactly one of steps and horizon"),
        ("start = [0.0]", "start"),
        ('basis = "cubic"', "basis"),
        ("coefficients = 0", "coefficients"),
        ("goal_input = [0.0, 1.0]", "goal_input"),
    ],
)
def test_bad_plan_tables_are_config_errors(cli, write, change, message):
    key = change.split(" = ")[0]
    text = DOUBLE_INTEGRATOR
    if key == "steps":
        text = text.replace("steps = 30", "steps = 30\nhorizon = 3.0")
    else:
        text = "\n".join(line for line in text.splitlines() if not line.startswith(key + " ="))
        text = text.replace("[plan]\n", f"[plan]\n{change}\n")
    code, _, err = cli("plan", write(text), "--out", write("", "unused").parent / "o")
    assert code == 2 and message in err and "Traceback" not in err


def test_unknown_bound_signal_and_infeasible_plan_exit_codes(cli, write, tmp_path):
    text = DOUBLE_INTEGRATOR.replace("u = [-inf, 0.9]", "speed = [0, 1]")
    code, _, err = cli("plan", write(text), "--out", tmp_path / "a")
    assert code == 2 and "speed" in err
    # 1 m in 3 s from rest to rest needs |u| ≥ 4/9 (bang-bang); 0.3 cannot do it
    text = DOUBLE_INTEGRATOR.replace("u = [-inf, 0.9]", "u = [-0.3, 0.3]")
    code, _, err = cli("plan", write(text), "--out", tmp_path / "b")
    assert code == 3 and "PlanError" in err
    assert not (tmp_path / "b").exists()


def test_run_tracks_the_plan_as_reference(cli, write, tmp_path):
    text = (
        DOUBLE_INTEGRATOR
        + "[reference]\nplan = true\n[simulation]\nhorizon = 3.0\ninitial_state = [0.05, 0.0]\nreset_every = 1\n"
    )
    code, out, err = cli("run", write(text), "--out", tmp_path / "r", "--json")
    assert code == 0, err
    d = json.loads(out)
    # the initial offset 0.05 decays with the poles 0.8, 0.85 over 30 steps (0.85³⁰ ≈ 0.008)
    assert d["verdict"] == "converged" and max(d["tracking_error_final"]) < 0.05 * 0.05
    # longer than the plan: the goal is held with the goal input (an equilibrium here)
    code, out, err = cli(
        "run", write(text.replace("horizon = 3.0", "horizon = 5.0")), "--out", tmp_path / "s", "--json"
    )
    assert code == 0, err
    assert json.loads(out)["steps"] == 50


def test_api_plan_result(unicycle):
    r = fd.plan(unicycle, START, GOAL, 40, gain=-np.kron(np.eye(2), [[4.0, 4.0]]) * 0 + _gain(unicycle))
    d = r.to_dict()
    assert d["steps"] == 40 and d["fh_residual_max"] < 1e-13
    assert r.states.shape == (4, 41) and r.inputs.shape == (2, 41) and np.isnan(r.inputs[:, -1]).all()
    assert "PlanResult" in repr(r) and len(repr(r).splitlines()) <= 6
    tr = r.to_control()
    assert np.array_equal(tr.states, r.states) and np.array_equal(tr.inputs, r.inputs, equal_nan=True)
    assert list(tr.state_labels) == ["px", "py", "th", "xi"] and list(tr.input_labels) == ["V", "om"]
    fig = r.plot()
    assert len(fig.axes) >= 3
    ref = r.reference()
    assert np.allclose(ref.z[1:], ref.z[:-1] @ unicycle.linear.A_h.T + ref.v @ unicycle.linear.B_h.T)


def _gain(model):
    import control

    return -np.asarray(control.place(model.linear.A_h, model.linear.B_h, [0.8, 0.82, 0.84, 0.86]))


def shipped_with_plan():
    return sorted(p.stem for p in bundled_example("seed").parent.glob("*.toml") if "[plan]" in p.read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", shipped_with_plan())
def test_every_shipped_plan_is_exact_and_lands_near_the_goal_in_open_loop(name):
    r = fd.plan(bundled_example(name))
    d = r.to_dict()
    spec = r.plan.spec
    assert np.allclose(r.plan.xi[0][: len(spec.start)], spec.start, atol=1e-9)
    assert np.allclose(r.plan.xi[-1][: len(spec.goal)], spec.goal, atol=1e-9)
    assert d["fh_residual_max"] < 1e-10 and d["bound_violation_max"] <= 1e-7
    # the model holds v, the plant u: the open loop misses by O(h), a small fraction of the move
    move = np.linalg.norm(np.subtract(spec.goal, spec.start)[: r.plan.n_x])
    assert d["open_loop"]["complete"] and d["open_loop"]["end_point_error_norm"] < 0.01 * move
    assert d["tracking"]["verdict"] == "converged"


def test_smooth_cost_plan_equals_a_direct_kkt_solve(unicycle):
    """The smooth-cost plan against an independent dense solve of min ‖D η‖² subject to the
    fixed entries (KKT system built here with numpy.diff, not with the planner's matrices)."""
    N = 30
    p = plan(unicycle, START, GOAL, N, cost="smooth")
    h, T = unicycle.h, unicycle.linear.structure.T
    z0, zN = unicycle.phi(np.array(START)), unicycle.phi(np.array(GOAL))
    f0, fN = T @ z0, T @ zN  # (η1[0], η1[1], η2[0], η2[1]) at both ends: chains (2, 2)
    for i in range(2):
        L = N + 2
        D = np.diff(np.eye(L), 3, axis=0) / h**3
        fixed = [0, 1, N, N + 1]
        vals = [f0[2 * i], f0[2 * i + 1], fN[2 * i], fN[2 * i + 1]]
        E = np.eye(L)[fixed]
        K = np.block([[2 * D.T @ D, E.T], [E, np.zeros((4, 4))]])
        eta = np.linalg.solve(K, np.concatenate([np.zeros(L), vals]))[:L]
        assert np.allclose(p.eta[:, i], eta[: N + 1], rtol=1e-9, atol=1e-9)
