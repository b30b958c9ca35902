"""`flatdisc sweep`: the batched closed loop equals the loop of `flatdisc run` sample by
sample, records chart exits without stopping the others, and writes its outputs."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest

import flatdisc.cli as cli
from flatdisc.chart_exit import ChartExit
from flatdisc.commands import sweep as sweep_cmd
from flatdisc.control.controller import TrackingController
from flatdisc.errors import ConfigError
from flatdisc.simulation.batched_plant import BatchedPlant
from flatdisc.simulation.plant import Plant
from flatdisc.simulation.sweep import box_samples, plant_for, sweep
from flatdisc.studies.experiment import run_experiment, summary
from flatdisc.studies.monte_carlo import read_initial_states, run_study

NOMINAL = [0.5, 0.2, 0.1, 0.2]
LEAVES_AT_STEP_3 = [1.0928321254519813, 0.5374286024916538, 0.08264216653550532, 0.10715407570973749]
SINGULAR_AT_START = [0.5, 0.2, -1.0, 0.2]  # 1 + x3 − x4 y = 0 with y = 0
STATES = np.array([NOMINAL, LEAVES_AT_STEP_3, SINGULAR_AT_START, [0.45, 0.22, 0.12, 0.18]])


@pytest.fixture(scope="module")
def nominal(seed_problem):
    return run_experiment(seed_problem, progress=False)


def _sweep(exp, x0, *, integrator="rk4", substeps=4, record=()):
    p = exp.problem
    sim = p.simulation
    plant = plant_for(p.system, integrator, substeps=substeps, method=sim.method, rtol=sim.rtol, atol=sim.atol)
    controller = TrackingController(exp.K, exp.reference)
    y0 = np.array(sim.initial_compensator)
    return sweep(exp.model, plant, controller, x0, y0, reset_every=sim.reset_every, record=record)


@pytest.fixture(scope="module")
def exact(nominal):
    return _sweep(nominal, STATES, integrator="solve_ivp", record=range(len(STATES)))


def test_solve_ivp_sweep_equals_run_sample_by_sample(seed_problem, nominal, exact):
    for i, x0 in enumerate(STATES):
        sim = dataclasses.replace(seed_problem.simulation, initial_state=tuple(x0))
        try:
            exp = run_experiment(dataclasses.replace(seed_problem, simulation=sim), progress=False) if i else nominal
        except ConfigError as exc:
            # `run` refuses an initial state on the chart boundary before the first step
            assert "chart boundary" in str(exc) and exact.status[i] == "chart_exit" and exact.exit_step[i] == 0
            continue
        s, r = summary(exp), exp.result
        assert exact.steps_completed[i] == r.steps
        # equal to rounding (the batched products z @ Kᵀ may round differently from K @ z)
        np.testing.assert_allclose(exact.trajectories[i], r.x_plant, rtol=1e-12, atol=1e-14)
        assert np.allclose(exact.tracking_error_final[i], s["tracking_error_final"], rtol=1e-12, atol=1e-15)
        assert np.isclose(exact.relative_error_max[i], s["relative_error_max"], rtol=1e-12, atol=1e-15)
        if r.complete:
            assert exact.status[i] == "complete" and exact.exit_step[i] == -1
        else:
            assert exact.status[i] == "chart_exit"
            # `run` explains the exit (boundary reached or Φ⁻¹ failed) around the sweep's reason
            assert exact.exit_step[i] == r.error.step and exact.reason[i] in r.error.reason


def test_run_is_the_one_sample_loop(nominal):
    """`run` and a B = 1 sweep with the solve_ivp plant are one loop: the same signals, bitwise."""
    sim = nominal.problem.simulation
    one = _sweep(nominal, np.array([sim.initial_state]), integrator="solve_ivp", record=[0])
    r, sig = nominal.result, one.signals[0]
    assert one.status == ["complete"] and one.steps_completed[0] == r.steps == one.steps
    for key in ("x_model", "x_plant", "y", "z", "u", "v"):
        np.testing.assert_array_equal(np.array(getattr(sig, key)), getattr(r, key))
    assert sig.resets == r.resets
    np.testing.assert_array_equal(one.tracking_error_final[0], np.abs(r.flat_plant[-1] - r.flat_ref[-1]))
    assert one.relative_error_max[0] == r.relative_error.max()
    assert one.flatness_residual_max[0] == r.residual.max()


def test_chart_exits_are_recorded_and_do_not_stop_the_others(exact):
    assert exact.status == ["complete", "chart_exit", "chart_exit", "complete"]
    assert exact.exit_step[1] == 3 and "negative discriminant" in exact.reason[1]
    assert exact.exit_step[2] == 0 and "ψ is singular" in exact.reason[2]
    assert exact.counts() == {"complete": 2, "chart_exit": 2, "plant_failure": 0, "model_blow_up": 0}
    assert exact.chart_exit.tolist() == [
        ChartExit.OK,
        ChartExit.DISCRIMINANT,
        ChartExit.FEEDBACK_SINGULAR,
        ChartExit.OK,
    ]
    assert exact.exit_time(1) == pytest.approx(0.15)
    assert np.isfinite(exact.tracking_error_final).all()


def test_batched_equals_one_at_a_time(nominal):
    batch = _sweep(nominal, STATES)
    for i, x0 in enumerate(STATES):
        one = _sweep(nominal, x0[None])
        assert one.status[0] == batch.status[i] and one.steps_completed[0] == batch.steps_completed[i]
        np.testing.assert_allclose(one.tracking_error_final[0], batch.tracking_error_final[i], rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(one.relative_error_max[0], batch.relative_error_max[i], rtol=1e-13, atol=1e-16)


def test_rk4_plant_matches_solve_ivp(nominal, exact):
    rk4 = _sweep(nominal, STATES, substeps=4, record=range(len(STATES)))
    assert rk4.status == exact.status and np.array_equal(rk4.steps_completed, exact.steps_completed)
    for i in range(len(STATES)):
        assert np.abs(rk4.trajectories[i] - exact.trajectories[i]).max() < 1e-9
    assert np.abs(rk4.tracking_error_final - exact.tracking_error_final).max() < 1e-9


def test_batched_plant_is_fourth_order(seed_problem):
    """One interval, u held: the RK4 error falls by about 2⁴ per halving of dt."""
    system = seed_problem.system
    x0, u = np.array([0.5, 0.2, 0.1, 0.2]), np.array([0.3, -0.4])
    ref = Plant(system, rtol=1e-13, atol=1e-14).advance(x0, u, 0.0, 0.2)
    errs = [
        np.abs(BatchedPlant(system, substeps=s).advance(x0[None], u[None], 0.2)[0][0] - ref).max() for s in (1, 2, 4)
    ]
    assert errs[0] / errs[1] > 10 and errs[1] / errs[2] > 10


def test_box_samples_are_reproducible_and_inside_the_box():
    a = box_samples(NOMINAL, 0.05, 500, seed=3)
    assert np.array_equal(a, box_samples(NOMINAL, 0.05, 500, seed=3))
    assert not np.array_equal(a, box_samples(NOMINAL, 0.05, 500, seed=4))
    assert a.shape == (500, 4) and np.all(np.abs(a - NOMINAL) <= 0.05)


def test_initial_state_file_formats(tmp_path):
    names, comp = ["x1", "x2", "x3", "x4"], ["y"]
    f = tmp_path / "a.csv"
    f.write_text("# comment\n0.5, 0.2, 0.1, 0.2\n\n0.4,0.2,0.1,0.2\n")
    assert read_initial_states(f, 4, 1, names, comp).tolist() == [[0.5, 0.2, 0.1, 0.2], [0.4, 0.2, 0.1, 0.2]]
    f.write_text("y,x4,x3,x2,x1\n0.01,0.2,0.1,0.2,0.5\n")
    assert read_initial_states(f, 4, 1, names, comp).tolist() == [[0.5, 0.2, 0.1, 0.2, 0.01]]
    for bad in ("x1,x2,q,x4\n1,2,3,4\n", "1,2,3\n", "1,2,3,4\n1,2,3,4,5\n", "1,2,x,4\n", "", "1,2,3,nan\n"):
        f.write_text(bad)
        with pytest.raises(ConfigError):
            read_initial_states(f, 4, 1, names, comp)


def test_study_reports_the_integrator_accuracy(seed_problem):
    study = run_study(seed_problem, samples=5, seed=1, radius=0.05, check=1, progress=False)
    acc = study.accuracy
    assert acc["checked_samples"] == [0] and acc["same_outcome"]
    assert acc["max_plant_state_difference"] < 1e-9
    study = run_study(seed_problem, samples=3, integrator="solve_ivp", progress=False)
    assert study.accuracy is None and study.result.integrator["method"] == "solve_ivp"


def _args(**kw):
    base = dict(
        config=None,
        initial_states=None,
        samples=None,
        seed=0,
        radius=0.05,
        integrator="rk4",
        substeps=4,
        check=1,
        out=None,
        json=False,
        allow_unstable=False,
    )
    base.update(kw)
    return argparse.Namespace(**base)


@pytest.mark.slow
def test_sweep_command_writes_outputs(tmp_path, capsys):
    states = tmp_path / "x0.csv"
    states.write_text("x1,x2,x3,x4\n" + "\n".join(",".join(map(repr, row.tolist())) for row in STATES) + "\n")
    out = tmp_path / "out"
    assert sweep_cmd.run(_args(initial_states=states, out=out)) == 0
    text = capsys.readouterr().out
    assert "2 complete, 2 left the chart" in text and "RK4" in text
    data = json.loads((out / "sweep.json").read_text())
    assert data["samples"] == 4 and data["counts"]["chart_exit"] == 2
    assert [p["status"] for p in data["per_sample"]] == ["complete", "chart_exit", "chart_exit", "complete"]
    assert [p["chart_exit"] for p in data["per_sample"]] == [None, "discriminant", "feedback_singular", None]
    assert data["per_sample"][1]["exit_step"] == 3 and data["integrator"]["accuracy"]["checked_samples"] == [0]
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[0].startswith("index,status,steps_completed")
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_sweep_cli_exit_codes(tmp_path, monkeypatch, capsys):
    assert "sweep" in cli.COMMANDS
    out = tmp_path / "o"
    assert cli.main(["sweep", "--samples", "8", "--seed", "2", "--check", "0", "--out", str(out)]) == 0
    assert json.loads((out / "sweep.json").read_text())["initial_states"] == {
        "kind": "box",
        "center": NOMINAL,
        "radius": 0.05,
        "seed": 2,
        "samples": 8,
    }
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2\n")
    assert cli.main(["sweep", "--initial-states", str(bad), "--out", str(out)]) == 2
    assert cli.main(["sweep", "--samples", "0", "--out", str(out)]) == 2
    assert cli.main(["sweep", "--out", str(out)]) == 2  # neither --samples nor --initial-states
    capsys.readouterr()


def test_point_and_batch_paths_agree(seed_model, unicycle_problem):
    """The scalar (B = 1) and batched generated code give the same steps: bitwise for the
    seed example (only + − × ÷ √), to rounding for the Newton inverse of the unicycle."""
    import flatdisc as fd

    rng = np.random.default_rng(5)
    xi = np.array([0.5, 0.2, 0.1, 0.2, 0.0]) + rng.uniform(-0.05, 0.05, size=(50, 5))
    v = rng.uniform(-0.5, 0.5, size=(50, 2))
    batch = seed_model.step(xi, v)
    assert np.array_equal(np.array([seed_model.step(a, b) for a, b in zip(xi, v)]), batch)
    assert np.array_equal(np.array([seed_model.feedback(a, b) for a, b in zip(xi, v)]), seed_model.feedback(xi, v))
    vc = fd.verify(unicycle_problem.system, unicycle_problem.certificate)
    model = fd.discretize(vc, unicycle_problem.map, unicycle_problem.h, inverse="newton")
    xi = np.array([0.0, 0.0, 0.3, 1.0]) + rng.uniform(-0.3, 0.3, size=(50, 4))
    v = rng.uniform(-1.0, 1.0, size=(50, 2))
    np.testing.assert_allclose(
        np.array([model.step(a, b) for a, b in zip(xi, v)]), model.step(xi, v), rtol=1e-12, atol=1e-13
    )
    with pytest.raises(fd.ChartError, match="singular DΦ"):
        model.inverse(np.array([0.0, 0.1, 0.0, 0.1]), np.array([0.0, 0.0, 0.3, 0.0]))
