"""`flatdisc run`: the convergence verdict, absolute errors, --strict, the pre-run chart
checks and the explanation of chart exits (boundary reached vs Φ⁻¹ failed)."""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import tomllib

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.chart_exit import ChartExit
from flatdisc.cli import bundled_example
from flatdisc.errors import ChartError, ConfigError, InverseError
from flatdisc.examples_path import bundled_example as example_path
from flatdisc.simulation.chart_diagnosis import ChartBoundary, check_initial_state
from flatdisc.simulation.closed_loop import ClosedLoopResult, simulate
from flatdisc.simulation.plant import Plant
from flatdisc.simulation.verdict import tracking_verdict
from flatdisc.studies.experiment import prepare, run_experiment, summary

SEED = bundled_example("seed").read_text()
UNICYCLE = bundled_example("unicycle").read_text()
UNI_POLES = "poles = [0.85, 0.86, 0.87, 0.88]"
SEED_GAIN = "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]"


@pytest.fixture(scope="module")
def unicycle_run():
    """The shipped unicycle experiment (Newton Φ⁻¹): problem, certificate, model, gain."""
    problem = fd.load(bundled_example("unicycle"))
    vc, model, K, _ = prepare(problem)
    return problem, vc, model, K


# -- the verdict on synthetic error histories ---------------------------------------------


def fake_result(err: np.ndarray, ref: np.ndarray, *, complete=True, exit_kind=None) -> ClosedLoopResult:
    """A result with flat outputs φ = φ* + err (only what the verdict reads is meaningful)."""
    N1, m = err.shape
    z = np.zeros((N1, 1))
    return ClosedLoopResult(
        t=np.arange(N1) * 0.1,
        x_model=z,
        x_plant=z,
        y=z,
        u=np.zeros((N1 - 1, 1)),
        v=np.zeros((N1 - 1, m)),
        z=z,
        z_ref=z,
        flat_plant=ref + err,
        flat_ref=ref,
        relative_error=np.zeros(N1),
        residual=np.zeros(N1 - 1),
        complete=complete,
        error=None if complete else ChartError("stop", step=N1 - 1, time=0.1 * (N1 - 1)),
        exit_kind=exit_kind,
    )


T = np.linspace(0.0, 10.0, 201)
REF = np.column_stack([40 * np.sin(0.05 * np.pi * T), np.full_like(T, 2.0)])  # a 40 m manoeuvre, a set point


def test_decaying_error_converges():
    err = np.column_stack([5 * np.exp(-T), 0.3 * np.exp(-2 * T)])
    v = tracking_verdict(fake_result(err, REF))
    assert v.verdict == "converged"
    # the tolerance is 10 % of the manoeuvre (range of φ* or initial offset) plus the floor
    assert np.allclose(v.scale, [np.ptp(REF[:, 0]), 0.3])
    assert np.allclose(v.tolerance, 0.1 * v.scale + 1e-3 * (1 + np.abs(REF).max(axis=0)))


def test_large_final_error_diverges():
    # the case: 38 m of final tracking error on a 40 m manoeuvre
    err = np.column_stack([np.linspace(1.0, 38.0, len(T)), np.zeros_like(T)])
    v = tracking_verdict(fake_result(err, REF))
    assert v.verdict == "diverged" and np.isclose(v.tail_max[0], 38.0) and v.tail_max[0] > v.tolerance[0]


def test_growing_error_within_tolerance_diverges():
    # small, but more than doubling over the last tenth of the horizon: a slow instability
    err = np.column_stack([1e-4 * np.exp(T), np.zeros_like(T)])
    v = tracking_verdict(fake_result(err, REF))
    assert v.tail_max[0] < v.tolerance[0]
    assert v.verdict == "diverged" and v.tail_max[0] > 2 * v.previous_max[0]


def test_stopped_runs():
    err = np.zeros((50, 2))
    ref = REF[:50]
    assert tracking_verdict(fake_result(err, ref, complete=False, exit_kind="boundary")).verdict == "chart_exit"
    assert tracking_verdict(fake_result(err, ref, complete=False, exit_kind="inverse")).verdict == "chart_exit"
    assert tracking_verdict(fake_result(err, ref, complete=False, exit_kind="plant")).verdict == "diverged"
    assert tracking_verdict(fake_result(err, ref, complete=False, exit_kind="blow_up")).verdict == "diverged"


# -- a diverging closed loop ---------------------------------------------------------------

# a positive (destabilising) position gain: the unicycle drifts away from its circle
DIVERGING = UNICYCLE.replace(UNI_POLES, "gain = [[0.1, 0, 0, 0], [0, 0, 0.1, 0]]").replace(
    "horizon = 20.0", "horizon = 8.0"
)


@pytest.mark.slow
def test_diverging_run_warns_and_strict_exits_3(tmp_path, cli, write):
    path = write(DIVERGING)
    out = tmp_path / "out"
    code, stdout, err = cli("run", str(path), "--allow-unstable", "--out", str(out))
    assert code == 0
    summ = json.loads((out / "summary.json").read_text())
    assert summ["complete"] is True  # "complete" still means: the horizon was reached
    assert summ["verdict"] == "diverged" and "tracking failed" in err and "warning" in err
    assert len([line for line in err.splitlines() if "warning" in line]) == 1
    # the absolute figures are those of the trajectory
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    e1 = np.array([abs(float(r["flat1_plant"]) - float(r["flat1_ref"])) for r in rows])
    assert np.isclose(summ["tracking_error_final"][0], e1[-1], rtol=1e-12)
    assert np.isclose(summ["tracking_error_max"][0], e1.max(), rtol=1e-12)
    xm = np.array([[float(r[f"{s}_model"]) for s in ("px", "py", "th")] for r in rows])
    xp = np.array([[float(r[f"{s}_plant"]) for s in ("px", "py", "th")] for r in rows])
    assert np.isclose(summ["model_error_max_abs"], np.linalg.norm(xm - xp, axis=1).max(), rtol=1e-12)
    assert np.allclose(summ["model_error_max_abs_per_state"], np.abs(xm - xp).max(axis=0), rtol=1e-12)
    # diverged: the error at the end exceeds the documented tolerance by far
    conv = summ["convergence"]
    assert max(summ["tracking_error_final"]) > 3 * max(conv["tolerance"])

    code, _, err = cli("run", str(path), "--allow-unstable", "--strict", "--out", str(tmp_path / "o2"))
    assert code == 3 and "TrackingError" in err and "diverged" in err
    assert json.loads((tmp_path / "o2" / "summary.json").read_text())["verdict"] == "diverged"


@pytest.mark.slow
def test_converging_run_has_no_warning_and_strict_passes(tmp_path, cli):
    code, _, err = cli("run", "--strict", "--out", str(tmp_path / "out"))
    assert code == 0 and "warning" not in err
    summ = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summ["verdict"] == "converged"
    assert max(np.array(summ["convergence"]["tracking_error_window_max"]) / summ["convergence"]["tolerance"]) < 1


def shipped_with_reference():
    names = []
    for path in sorted(example_path("seed").parent.glob("*.toml")):
        if "reference" in tomllib.loads(path.read_text()):
            names.append(path.stem)
    return names


@pytest.mark.slow
@pytest.mark.parametrize("name", shipped_with_reference())
def test_every_shipped_example_converges(name):
    exp = run_experiment(fd.load(bundled_example(name)), progress=False)
    s = summary(exp)
    assert s["complete"] and s["verdict"] == "converged", s["verdict_reason"]
    conv = s["convergence"]
    assert np.all(np.array(conv["tracking_error_window_max"]) <= np.array(conv["tolerance"]))


# -- §3: checks before the first step ------------------------------------------------------


def test_initial_state_on_the_chart_boundary_is_a_config_error(tmp_path, cli, write):
    # the unicycle's chart is speed ≠ 0 (det DΦ = ±speed, and ψ divides by it)
    text = UNICYCLE.replace("initial_compensator = [0.5]", "initial_compensator = [0.0]")
    code, _, err = cli("run", str(write(text)), "--out", str(tmp_path / "o"))
    assert code == 2 and "ConfigError" in err and "chart boundary speed = 0" in err
    assert not (tmp_path / "o").exists()


def test_initial_state_on_another_branch_is_a_config_error(seed_problem):
    # Φ(ξ) = z is quadratic in x3: ξ₀ with x3 = −3, y = 0.5 lies on the other branch than the
    # operating point's, where the closed-form Φ⁻¹ returns the other preimage of Φ(ξ₀)
    vc, model, K, _ = prepare(seed_problem)
    xi0 = np.array([0.5, 0.2, -3.0, 0.2, 0.5])
    back = model.inverse(model.phi(xi0))
    assert np.allclose(model.phi(back), model.phi(xi0), atol=1e-12) and np.abs(back - xi0).max() > 1
    with pytest.raises(ConfigError, match="branch"):
        check_initial_state(model, xi0, np.zeros(2), where="case.toml")
    # ξ₀ itself is inside the chart: no boundary factor vanishes there
    assert all(b.relative > 1e-3 for b in ChartBoundary(model).values(xi0, np.zeros(2)))


class _NegatedJacobian:
    """A wrong DΦ (its negative): what a code-generation error in DΦ does to Newton's method."""

    def __init__(self, fn):
        self.fn = fn

    def scalar(self, values):
        out = self.fn.scalar(values)
        return None if out is None else tuple(-c for c in out)

    def __call__(self, *arrays):
        return -self.fn(*arrays)


def test_inverse_failure_at_the_initial_state_is_an_inverse_error(unicycle_run):
    problem, vc, model, K = unicycle_run
    sim = problem.simulation
    xi0 = np.array([*sim.initial_state, *sim.initial_compensator])
    check_initial_state(model, xi0, np.zeros(2))  # the real numerics pass
    broken_inverse = copy.copy(model.inverse)
    broken_inverse.jac_fn = _NegatedJacobian(model.inverse.jac_fn)
    broken = model.with_inverse(broken_inverse)
    with pytest.raises(InverseError) as info:
        check_initial_state(broken, xi0, np.zeros(2))
    assert isinstance(info.value, ChartError) and info.value.exit_code == 3
    assert np.array_equal(info.value.state, xi0) and "residual" in str(info.value)


# -- §3: chart exits during a run ----------------------------------------------------------


def test_chart_exit_reaches_the_boundary(seed_problem):
    text_problem = dataclasses.replace(
        seed_problem,
        simulation=dataclasses.replace(seed_problem.simulation, initial_state=(0.5, 0.2, -0.5, 1.0)),
        controller=dataclasses.replace(seed_problem.controller, gain=((-20, -20, -20, 0, 0), (0, 0, 0, -20, -20))),
    )
    exp = run_experiment(text_problem, progress=False)
    r = exp.result
    assert not r.complete and r.exit_kind == "boundary"
    assert type(r.error) is ChartError and "chart boundary" in str(r.error)
    assert summary(exp)["verdict"] == "chart_exit"
    assert r.chart_exit is ChartExit.DISCRIMINANT and r.error.code is ChartExit.DISCRIMINANT
    assert summary(exp)["error"]["chart_exit"] == "discriminant"
    # it is a real chart exit: the step's target w = A_hΦ(ξ[K]) + B_h v[K] has no real
    # preimage (negative discriminant of the quadratic in x3)
    k, xi = r.steps, np.asarray(r.error.state)
    assert np.allclose(exp.model.phi(xi), r.z[k], rtol=1e-14)
    v = exp.reference.v[k] + exp.K @ (r.z[k] - exp.reference.z[k])
    w = exp.model.linear.step(r.z[k], v)
    z3, z4, z5 = w[2], w[3], w[4]
    assert z3**2 + 2 * z3 - 4 * z4 * z5 + 1 < 0


def test_newton_failure_inside_the_chart_is_an_inverse_error(unicycle_run):
    p, vc, model, K = unicycle_run
    weak_inverse = copy.copy(model.inverse)
    weak_inverse.maxiter = 1  # Newton cannot reach 1e-13 in one iteration from ξ[k]
    weak = model.with_inverse(weak_inverse)
    from flatdisc.control.reference import discrete_reference

    ref = discrete_reference(model.linear, vc.structure, p.reference, p.time, 10)
    sim = p.simulation
    plant = Plant(p.system, method=sim.method, rtol=sim.rtol, atol=sim.atol)
    x0, y0 = np.array(sim.initial_state), np.array(sim.initial_compensator)
    r = simulate(weak, plant, ref, K, x0, y0, reset_every=0)
    assert not r.complete and r.exit_kind == "inverse" and isinstance(r.error, InverseError)
    assert r.chart_exit is ChartExit.NEWTON
    assert r.error.step == 0
    # the same step with the real Newton iteration succeeds and stays inside the chart
    xi0 = np.concatenate([x0, y0])
    v0 = ref.v[0] + K @ (model.phi(xi0) - ref.z[0])
    xi1 = model.step(xi0, v0)
    assert np.allclose(model.phi(xi1), model.linear.step(model.phi(xi0), v0), atol=1e-12)
    assert abs(xi1[3]) > 0.1  # speed ≠ 0


def test_singular_feedback_names_the_boundary_factor(unicycle_run):
    # straight into the loop (no pre-run check) at zero speed: ψ divides by the speed
    p, vc, model, K = unicycle_run
    from flatdisc.control.reference import discrete_reference

    ref = discrete_reference(model.linear, vc.structure, p.reference, p.time, 5)
    plant = Plant(p.system)
    r = simulate(model, plant, ref, K, np.array(p.simulation.initial_state), np.zeros(1), reset_every=0)
    assert not r.complete and r.exit_kind == "boundary" and r.error.step == 0
    assert type(r.error) is ChartError and "chart boundary speed = 0" in str(r.error)
    assert r.chart_exit is ChartExit.FEEDBACK_SINGULAR
    assert tracking_verdict(r).verdict == "chart_exit"
