"""`flatdisc run`: the paper's experiment, every map, chart exits, atomic outputs, gains."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.control.gain import closed_loop_eigenvalues, tracking_gain
from flatdisc.control.spec import ControllerSpec
from flatdisc.maps import Alpha, Exact
from flatdisc.studies.experiment import run_experiment, summary

SEED = bundled_example("seed").read_text()
MAPS = [Alpha(0.0), Alpha(0.5), Alpha(1.0), Exact()]


@pytest.fixture(scope="module")
def runs(seed_problem):
    return {repr(m): run_experiment(dataclasses.replace(seed_problem, map=m), progress=False) for m in MAPS}


def test_seed_run_converges(runs):
    exp = runs[repr(Alpha(0.0))]
    r = exp.result
    assert r.complete and r.steps == 200
    err = np.abs(r.flat_plant - r.flat_ref)
    # tracking errors shrink from the initial offset to a small fraction of it
    assert err[-1].max() < 0.05 * err[0].max()
    assert np.abs(r.flat_plant[-20:] - r.flat_ref[-20:]).max() < 1e-2


@pytest.mark.parametrize("dmap", MAPS, ids=repr)
def test_every_map_tracks_and_keeps_the_identity(runs, dmap):
    exp = runs[repr(dmap)]
    s = summary(exp)
    assert s["complete"] and s["flatness_residual_max"] <= 1e-10
    assert max(s["tracking_error_final"]) < 1e-2
    # the eigenvalues reported are those of A_h + B_h K for this map
    eig = np.linalg.eigvals(exp.model.linear.A_h + exp.model.linear.B_h @ exp.K)
    got = np.array([complex(a, b) for a, b in s["closed_loop_eigenvalues"]])
    assert np.allclose(np.sort_complex(eig), np.sort_complex(got))


def test_relative_error_resets_to_zero(runs):
    r = runs[repr(Alpha(0.0))].result
    assert r.resets == list(range(20, 201, 20))
    # right after a reset the model and plant agree, so the next error is one step's error
    assert all(r.relative_error[k + 1] < 0.2 * r.relative_error[k] for k in r.resets[:-1])


def test_changing_h_and_reset_changes_results(seed_problem, runs):
    base = summary(runs[repr(Alpha(0.0))])
    other = dataclasses.replace(
        seed_problem, h=0.025, simulation=dataclasses.replace(seed_problem.simulation, reset_every=0)
    )
    s = summary(run_experiment(other, progress=False))
    assert s["steps"] == 400 and s["reset_every"] == 0
    assert s["relative_error_max"] != base["relative_error_max"]
    assert not np.allclose(s["A_h"], base["A_h"])


def test_pole_placement_and_lqr_gains(seed_problem, seed_model):
    A_h, B_h = seed_model.linear.A_h, seed_model.linear.B_h
    poles = (0.8, 0.82, 0.84, 0.86, 0.88)
    K = tracking_gain(ControllerSpec(poles=tuple(map(complex, poles))), A_h, B_h)
    assert np.allclose(np.sort(closed_loop_eigenvalues(A_h, B_h, K).real), poles, atol=1e-8)
    Q, R = tuple(map(tuple, np.eye(5))), tuple(map(tuple, np.eye(2)))
    K = tracking_gain(ControllerSpec(lqr=(Q, R)), A_h, B_h)
    assert np.abs(closed_loop_eigenvalues(A_h, B_h, K)).max() < 1
    # the discrete Riccati equation holds for the gain (flatdisc's K is minus python-control's)
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(A_h, B_h, np.eye(5), np.eye(2))
    assert np.allclose(-K, np.linalg.solve(np.eye(2) + B_h.T @ P @ B_h, B_h.T @ P @ A_h), atol=1e-8)


def test_unstable_gain_is_refused(tmp_path, cli, write):
    text = SEED.replace(
        "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]", "gain = [[1, 0, 0, 0, 0], [0, 0, 0, 1, 0]]"
    )
    code, _, err = cli("run", str(write(text)), "--out", str(tmp_path / "out"))
    assert code == 3 and "UnstableGainError" in err and "not Schur stable" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_chart_exit_writes_an_incomplete_finite_summary(tmp_path, cli, write):
    # a Schur-stable gain (spectral radius ≈ 0.976) that still drives the model off the chart
    text = SEED.replace("initial_state = [0.5, 0.2, 0.1, 0.2]", "initial_state = [0.5, 0.2, -0.5, 1.0]").replace(
        "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]", "gain = [[-20, -20, -20, 0, 0], [0, 0, 0, -20, -20]]"
    )
    out = tmp_path / "out"
    code, _, err = cli("run", str(write(text)), "--out", str(out))
    assert code == 3 and "ChartError" in err and "step" in err and "negative discriminant" in err
    summ = json.loads((out / "summary.json").read_text())
    assert summ["complete"] is False and summ["steps_completed"] < summ["steps"]
    assert summ["spectral_radius"] < 1
    for name in ("summary.json", "trajectory.csv"):
        text = (out / name).read_text()
        assert not re.search(r"\b(nan|inf|infinity)\b", text, re.IGNORECASE)
    rows = list(csv.reader((out / "trajectory.csv").open()))
    assert len(rows) == summ["steps_completed"] + 2  # header + samples 0..K
    assert (out / "figure.png").stat().st_size > 10_000


@pytest.mark.slow
def test_plant_blow_up_is_reported_as_a_refusal(tmp_path, cli, write):
    text = SEED.replace(
        "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]",
        "poles = [0.05, 0.1, 0.15, 0.2, 0.25]",
    )
    out = tmp_path / "out"
    code, _, err = cli("run", str(write(text)), "--out", str(out))
    assert code == 3 and "PlantError" in err
    assert json.loads((out / "summary.json").read_text())["complete"] is False


@pytest.mark.slow
def test_run_json_and_files(tmp_path, cli):
    out = tmp_path / "out"
    code, stdout, err = cli("run", "--out", str(out), "--json")
    assert code == 0, err
    summ = json.loads(stdout)
    keys = {
        "name",
        "h",
        "horizon",
        "steps",
        "reset_every",
        "scheme",
        "A_h",
        "B_h",
        "K",
        "closed_loop_eigenvalues",
        "flatness_residual_max",
        "relative_error_max",
        "tracking_error_final",
        "tracking_error_max",
        "model_error_max_abs",
        "complete",
        "verdict",
        "verdict_reason",
        "convergence",
    }
    assert keys <= set(summ) and summ == json.loads((out / "summary.json").read_text())
    assert summ["verdict"] == "converged"
    rows = list(csv.reader((out / "trajectory.csv").open()))
    assert rows[0][:4] == ["k", "t", "x1_model", "x2_model"] and len(rows) == 202
    # the summary's figures are computed from the recorded trajectory
    rel = [float(r[rows[0].index("relative_error")]) for r in rows[1:]]
    assert math.isclose(max(rel), summ["relative_error_max"], rel_tol=1e-12)


def test_interrupted_write_leaves_no_half_file(tmp_path, monkeypatch):
    from flatdisc.io import files as io

    target = tmp_path / "summary.json"
    target.write_text('{"old": true}')

    def boom(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(io.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        io.atomic_write_text(target, '{"new": ' + "1" * 100000 + "}")
    assert target.read_text() == '{"old": true}'
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_missing_sections_exit_2(tmp_path, cli, write):
    text = SEED.split("[reference]")[0]
    code, _, err = cli("run", str(write(text)), "--out", str(tmp_path / "o"))
    assert code == 2 and "[reference]" in err


def test_horizon_must_be_a_multiple_of_h(tmp_path, cli, write):
    code, _, err = cli(
        "run",
        str(write(SEED.replace("horizon = 10.0", "horizon = 10.01"))),
        "--out",
        str(tmp_path / "o"),
    )
    assert code == 2 and "multiple" in err


def test_diwold_run_converges(diwold_problem):
    exp = run_experiment(diwold_problem, progress=False)
    s = summary(exp)
    assert s["complete"] and max(s["tracking_error_final"]) < 1e-2


def test_chart_error_carries_step_and_time():
    err = fd.ChartError("reason", state=[1.0, 2.0]).located(step=3, time=0.15)
    assert err.step == 3 and "step 3" in str(err) and "t = 0.15 s" in str(err)
