"""The sweep's compiled loop (Numba, :mod:`flatdisc.simulation.compiled_loop`) against the
batched NumPy loop, which is the reference: per-sample figures of merit equal to rounding,
the identity Φ(F_h(ξ, v)) = A_hΦ(ξ) + B_h v to rounding along every compiled loop, the NumPy
loop's status, step, reason and chart-exit code for every sample that stops, the typed
refusal of a forced compiled loop on a case it does not support, and the NumPy path where
Numba is disabled."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import flatdisc as fd
from flatdisc import cli
from flatdisc.errors import ConfigError
from flatdisc.io.files import json_text
from flatdisc.scheme import jit
from flatdisc.simulation import compiled_loop
from flatdisc.studies.monte_carlo import run_study, study_summary, study_table

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
DATA = Path(__file__).resolve().parent / "data"

MERITS = (
    "tracking_error_final",
    "relative_error_max",
    "tracking_error_max",
    "tracking_error_initial",
    "tracking_error_window_max",
    "tracking_error_previous_window_max",
)


def _pair(problem, **kw):
    """The same sweep by the NumPy loop and by the compiled loop."""
    a = run_study(problem, progress=False, loop="numpy", **kw).result
    b = run_study(problem, progress=False, loop="compiled", **kw).result
    return a, b


def _same_outcomes(a, b) -> None:
    assert b.status == a.status
    assert b.reason == a.reason
    np.testing.assert_array_equal(b.steps_completed, a.steps_completed)
    np.testing.assert_array_equal(b.exit_step, a.exit_step)
    np.testing.assert_array_equal(b.chart_exit, a.chart_exit)
    assert b.verdict == a.verdict
    assert sorted(b.errors) == sorted(a.errors)


@pytest.mark.parametrize("name", ["seed", "diwold"])  # two closed-form inverses (ξ of 5 and 2 entries)
def test_compiled_loop_gives_the_numpy_figures_of_merit(name):
    pytest.importorskip("numba")
    problem = fd.load(EXAMPLES / f"{name}.toml")
    a, b = _pair(problem, samples=301, seed=4, radius=0.05, check=2)  # odd: a last pair of one sample
    assert b.loop["kind"] == "compiled" and a.loop["kind"] == "numpy"
    assert b.loop["samples_compiled"] == 299  # every sample but the two checked ones
    _same_outcomes(a, b)
    assert b.counts()["complete"] == 301
    for key in MERITS:  # tracking and model errors to rounding of the states they are differences of
        x, y = getattr(a, key), getattr(b, key)
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-13, err_msg=key)
    # the flatness residual is rounding itself: ‖Φ(ξ[k+1]) − (A_hΦ(ξ[k]) + B_h v[k])‖∞ ≈ 0
    assert b.flatness_residual_max.max() <= 1e-13 and a.flatness_residual_max.max() <= 1e-13
    # the checked samples ran in the NumPy loop: their signals and the solve_ivp check are its own
    assert sorted(b.signals) == [0, 1]
    for i in (0, 1):
        np.testing.assert_array_equal(b.trajectories[i], a.trajectories[i])
        assert b.tracking_error_final[i].tolist() == a.tracking_error_final[i].tolist()


def test_a_sample_that_stops_gets_the_numpy_loops_status_step_and_code():
    pytest.importorskip("numba")
    problem = fd.load(EXAMPLES / "seed.toml")
    # radius 1 around the seed example's initial state: chart exits and plant failures
    a, b = _pair(problem, samples=120, seed=3, radius=1.0, check=0)
    counts = a.counts()
    assert counts["chart_exit"] > 0 and counts["complete"] > 0
    _same_outcomes(a, b)
    assert b.loop["stopped_in_compiled_loop"] == 120 - counts["complete"]
    for i, e in a.errors.items():  # the located errors of the NumPy loop, step and time included
        f = b.errors[i]
        assert (type(f), f.step, f.time, str(f)) == (type(e), e.step, e.time, str(e))
        assert getattr(f, "code", None) == getattr(e, "code", None)
    stopped = [i for i, s in enumerate(a.status) if s != "complete"]
    for key in MERITS:  # the stopped samples are the NumPy loop's, bit for bit
        np.testing.assert_array_equal(getattr(b, key)[stopped], getattr(a, key)[stopped])


def test_forcing_the_compiled_loop_on_an_unsupported_case_is_a_config_error():
    pytest.importorskip("numba")
    with pytest.raises(ConfigError, match="Newton"):
        fd.sweep(EXAMPLES / "unicycle.toml", samples=4, check=0, progress=False, loop="compiled")
    with pytest.raises(ConfigError, match="solve_ivp"):
        fd.sweep(samples=2, integrator="solve_ivp", progress=False, loop="compiled")
    with pytest.raises(ConfigError, match="manifold"):
        fd.sweep(EXAMPLES / "unicycle_s1.toml", samples=2, check=0, progress=False, loop="compiled")
    with pytest.raises(ConfigError, match="loop must be"):
        fd.sweep(samples=2, progress=False, loop="fast")
    # auto falls back silently
    res = fd.sweep(EXAMPLES / "unicycle.toml", samples=4, check=0, progress=False, loop="auto")
    assert res.to_dict()["loop"] == {"kind": "numpy"}


def test_uncertainty_parameters_delay_and_noise_compiled():
    """[uncertainty] with a drawn plant gain b, an input delay of 2 samples and input noise:
    the plant of sample i gets u_i[k − 2] + w_i[k] and b_i in both loops; gains b beyond the
    stability edge make the plant blow up (plant failures, the NumPy loop's steps)."""
    pytest.importorskip("numba")
    from flatdisc.config.uncertainty import Distribution

    di = fd.load(DATA / "double_integrator_gain.toml")
    spec = dataclasses.replace(
        di.uncertainty,
        input_delay=2,
        input_noise=(0.02,),
        parameters=(("b", Distribution("uniform", low=0.1, high=6.0)),),
        initial_state=None,
    )
    problem = dataclasses.replace(di, uncertainty=spec)
    a, b = _pair(problem, samples=101, radius=0.1, check=1, chunk_size=16)  # several chunks, several binds
    assert b.loop["kind"] == "compiled"
    counts = a.counts()
    assert counts["complete"] > 0 and counts["plant_failure"] > 0
    _same_outcomes(a, b)
    np.testing.assert_array_equal(b.parameters, a.parameters)
    for key in MERITS:
        np.testing.assert_allclose(getattr(b, key), getattr(a, key), rtol=1e-9, atol=1e-13, err_msg=key)
    np.testing.assert_array_equal(b.trajectories[0], a.trajectories[0])  # the checked sample: NumPy's


def test_auto_compiles_large_sweeps_only(monkeypatch):
    pytest.importorskip("numba")
    small = fd.sweep(samples=5, check=1, progress=False)  # 1,000 sample-steps
    assert small.to_dict()["loop"] == {"kind": "numpy"}
    monkeypatch.setattr(compiled_loop, "AUTO_MIN_SAMPLE_STEPS", 1000)
    large = fd.sweep(samples=5, check=1, progress=False)
    assert large.to_dict()["loop"]["kind"] == "compiled"
    assert large.status == small.status


def test_without_numba_every_loop_is_the_numpy_one_bit_for_bit(no_numba, monkeypatch):
    assert not jit.available()
    monkeypatch.setattr(compiled_loop, "AUTO_MIN_SAMPLE_STEPS", 0)
    problem = fd.load(EXAMPLES / "seed.toml")
    kw = {"samples": 40, "seed": 3, "radius": 1.0, "check": 1, "progress": False}
    auto, numpy_ = run_study(problem, loop="auto", **kw), run_study(problem, loop="numpy", **kw)
    assert auto.result.loop == {"kind": "numpy"}
    assert study_table(auto) == study_table(numpy_)
    a, b = study_summary(auto), study_summary(numpy_)
    a.pop("timings_seconds"), b.pop("timings_seconds")
    assert json_text(a) == json_text(b)
    with pytest.raises(ConfigError, match="disabled"):
        run_study(problem, loop="compiled", **kw)


def test_the_command_says_which_loop_ran(tmp_path, capsys):
    pytest.importorskip("numba")
    out = tmp_path / "out"
    assert cli.main(["sweep", "--samples", "9", "--check", "1", "--loop", "compiled", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "loop: compiled (Numba), 8 samples, 1 run by the NumPy loop" in text
    data = json.loads((out / "sweep.json").read_text())
    assert data["loop"] == {
        "kind": "compiled",
        "samples_compiled": 8,
        "samples_rerun_numpy": 1,
        "stopped_in_compiled_loop": 0,
    }
    assert cli.main(["sweep", "--samples", "3", "--check", "0", "--loop", "numpy", "--out", str(out)]) == 0
    assert "loop:" not in capsys.readouterr().out
    assert json.loads((out / "sweep.json").read_text())["loop"] == {"kind": "numpy"}


def test_a_sweep_tracks_the_plan_of_a_config_whose_reference_is_its_plan():
    """[reference] plan = true (the kinematic car): the sweep's references are the plan's, as
    `flatdisc run`'s (it raised a TypeError); the Newton inverse runs the NumPy loop."""
    res = fd.sweep(EXAMPLES / "kincar.toml", samples=3, radius=0.01, check=0, progress=False)
    assert res.status == ["complete"] * 3 and res.verdict == ["converged"] * 3
    assert res.to_dict()["loop"] == {"kind": "numpy"}


def test_a_cluster_runs_the_numpy_loop():
    """The workers of a distributed sweep run the NumPy loop: forcing the compiled one there
    is refused before any cluster is started."""
    pytest.importorskip("distributed")
    with pytest.raises(ConfigError, match="in this process only"):
        fd.sweep(samples=4, check=0, progress=False, scheduler="local:1", loop="compiled")
