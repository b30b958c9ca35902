"""The fixed-step RK4 plant (``[simulation] plant = { method = "rk4", substeps = S }``):
its order in the substep, its self-check against solve_ivp, and the run and plan it drives
against the solve_ivp plant."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.errors import ConfigError, PlantError
from flatdisc.io.limits import MAX_RUN_SUBSTEPS, MAX_SUBSTEPS
from flatdisc.model.system import ContinuousSystem
from flatdisc.simulation.batched_plant import BatchedPlant
from flatdisc.simulation.plant import CHECK_ATOL, CHECK_RTOL, CHECK_SOLVER, RK4Plant, check_intervals
from flatdisc.studies.experiment import run_experiment, summary
from flatdisc.studies.plan import run_plan

SEED = bundled_example("seed").read_text()
SEED_PLANT = 'plant = { method = "RK45", rtol = 1e-10, atol = 1e-12 }'


def _seed_with(plant: str) -> str:
    assert SEED.count(SEED_PLANT) == 1
    return SEED.replace(SEED_PLANT, f"plant = {plant}")


def _known() -> ContinuousSystem:
    """x1' = x1², x2' = u·x2: x1(t) = x1(0)/(1 − x1(0) t), x2(t) = x2(0) e^{u t}."""
    x1, x2, u = sp.symbols("x1 x2 u", real=True)
    return ContinuousSystem((x1, x2), (u,), (x1**2, u * x2))


def _exact(x0: np.ndarray, u: float, t: float) -> np.ndarray:
    return np.array([x0[0] / (1.0 - x0[0] * t), x0[1] * math.exp(u * t)])


def test_rk4_is_order_four_in_the_substep():
    """The error over one interval h falls by 2⁴ = 16 each time the substeps double (the
    ratio tends to 16 from below as dt·|∂f/∂x| shrinks; errors far above rounding)."""
    x0, u, h = np.array([0.8, 1.0]), np.array([1.5]), 0.5
    exact = _exact(x0, 1.5, h)
    errors = [np.abs(RK4Plant(_known(), substeps=s).advance(x0, u, 0.0, h) - exact).max() for s in (8, 16, 32, 64)]
    ratios = [a / b for a, b in zip(errors, errors[1:], strict=False)]
    assert all(15.0 < q < 17.0 for q in ratios), ratios
    assert ratios == sorted(ratios)  # approaching 16
    assert 1e-11 < errors[-1] < 1e-9


def test_scalar_fused_numpy_paths_agree():
    """One sample (the fused scalar step), the unfused scalar step and the batched NumPy code
    (:class:`BatchedPlant`) compute the same RK4 to rounding."""
    x0, u, h = np.array([0.8, 1.0]), np.array([1.5]), 0.5
    plant = RK4Plant(_known(), substeps=8)
    fused = plant.advance(x0, u, 0.0, h)
    batch, ok = BatchedPlant(_known(), substeps=8).advance(np.array([x0, x0]), np.array([u, u]), h)
    assert ok.all()
    np.testing.assert_allclose(batch, np.array([fused, fused]), rtol=1e-15, atol=0)
    plant._interval = None  # the loop over the generated vector field
    np.testing.assert_allclose(plant.advance(x0, u, 0.0, h), fused, rtol=1e-15, atol=0)
    out, ok, errs = plant.advance_batch(np.array([x0, x0]), np.array([u, u]), 0.0, h)
    np.testing.assert_allclose(out, batch, rtol=1e-15, atol=0)
    assert ok.all() and errs == [None, None]


def test_blow_up_and_domain_error_are_plant_errors():
    x1, u = sp.symbols("x1 u", real=True)
    # x1' = x1²  from 1 over [0, 2): the solution 1/(1 − t) leaves every bound at t = 1
    with pytest.raises(PlantError, match="blew up"):
        RK4Plant(_known(), substeps=64).advance(np.array([1.0, 1.0]), np.array([0.0]), 0.0, 2.0)
    # sqrt of a negative state: the scalar code raises, the NumPy code yields NaN
    root = ContinuousSystem((x1,), (u,), (sp.sqrt(x1) + u,))
    with pytest.raises(PlantError):
        RK4Plant(root, substeps=4).advance(np.array([-1.0]), np.array([0.0]), 0.0, 0.1)
    out, ok, errs = RK4Plant(root, substeps=4).advance_batch(np.array([[-1.0]]), np.array([[0.0]]), 0.0, 0.1)
    assert not ok[0] and isinstance(errs[0], PlantError) and np.isnan(out).all()


@pytest.fixture(scope="module")
def seed_runs(tmp_path_factory):
    """The seed example run with the solve_ivp plant (as shipped) and the RK4 plant (16 substeps)."""
    folder = tmp_path_factory.mktemp("rk4")
    (folder / "rk4.toml").write_text(_seed_with('{ method = "rk4", substeps = 16 }'))
    ref = run_experiment(fd.load(bundled_example("seed")), progress=False)
    rk4 = run_experiment(fd.load(folder / "rk4.toml"), progress=False)
    return ref, rk4


def test_accuracy_check_is_the_real_difference_from_solve_ivp(seed_runs):
    """Each reported number is max_i |x_rk4,i − x_ref,i| / max_i |x_ref,i| with x_rk4 the run's
    own x((k+1)h) (= one RK4 interval from x(kh) under u[k]) and x_ref an independent
    solve_ivp from x(kh) under u[k]."""
    _, exp = seed_runs
    r, check = exp.result, exp.accuracy_check
    steps = r.steps
    assert [row["interval"] for row in check["intervals"]] == [0, steps // 2, steps - 1] == check_intervals(steps)
    f = sp.lambdify([*exp.problem.system.states, *exp.problem.system.inputs], list(exp.problem.system.dynamics))
    plant = RK4Plant(exp.problem.system, substeps=16)
    h = exp.problem.h
    for row in check["intervals"]:
        k = row["interval"]
        u = r.u[k]
        # the run's x((k+1)h) is one RK4 interval of length h (the loop's call) from x(kh)
        np.testing.assert_array_equal(
            plant.advance_batch(r.x_plant[k][None], u[None], k * h, h)[0][0], r.x_plant[k + 1]
        )
        sol = solve_ivp(
            lambda _t, s, u=u: f(*s, *u), (k * h, (k + 1) * h), r.x_plant[k], method=CHECK_SOLVER,
            rtol=CHECK_RTOL, atol=CHECK_ATOL,
        )  # fmt: skip
        ref = sol.y[:, -1]
        mine = np.abs(r.x_plant[k + 1] - ref).max() / np.abs(ref).max()
        # the same solver at the same tolerances: the same number up to the rounding of f
        assert row["max_relative_difference"] == pytest.approx(mine, rel=1e-6, abs=1e-17)
        # and RK45 at rtol 1e-13 agrees within the references' own errors
        tight = solve_ivp(lambda _t, s, u=u: f(*s, *u), (k * h, (k + 1) * h), r.x_plant[k], rtol=1e-13, atol=1e-15)
        other = np.abs(r.x_plant[k + 1] - tight.y[:, -1]).max() / np.abs(tight.y[:, -1]).max()
        assert abs(other - row["max_relative_difference"]) < 1e-12
    assert check["max_relative_difference"] == max(row["max_relative_difference"] for row in check["intervals"])


def test_accuracy_check_sees_a_coarse_rk4():
    """With one substep over a long interval the check reports the RK4 error itself: the
    known solution's difference, to the reference's tolerance."""
    x0, u, h = np.array([0.8, 1.0]), np.array([1.5]), 0.5
    plant = RK4Plant(_known(), substeps=1)
    x = np.array([x0, plant.advance(x0, u, 0.0, h)])
    check = plant.accuracy_check(x, np.array([u]), h, [0])
    exact = _exact(x0, 1.5, h)
    true = np.abs(x[1] - exact).max() / np.abs(exact).max()
    assert true > 1e-4
    assert check["intervals"][0]["max_relative_difference"] == pytest.approx(true, rel=1e-6)


def test_rk4_run_matches_the_solve_ivp_run(seed_runs):
    """Same verdict, tracking errors within 1e-9 of the solve_ivp run (RK45, rtol 1e-10)."""
    ref, rk4 = seed_runs
    a, b = summary(ref), summary(rk4)
    assert a["verdict"] == b["verdict"] == "converged" and a["complete"] and b["complete"]
    for key in ("tracking_error_final", "tracking_error_max", "tracking_error_rms"):
        np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rk4.result.x_plant, ref.result.x_plant, rtol=0, atol=1e-9)
    assert b["plant"]["method"] == "rk4" and b["plant"]["substeps"] == 16
    assert b["plant"]["accuracy_check"]["max_relative_difference"] < 1e-12
    assert "accuracy_check" not in a["plant"] and a["plant"]["method"] == "RK45"


def test_cli_run_reports_the_check(cli, write, tmp_path):
    config = write(_seed_with('{ method = "rk4", substeps = 8 }'))
    code, out, _ = cli("run", config, "--out", tmp_path / "out")
    assert code == 0
    summ = json.loads((tmp_path / "out" / "summary.json").read_text())
    check = summ["plant"]["accuracy_check"]
    assert [r["interval"] for r in check["intervals"]] == [0, 100, 199]
    assert "plant: RK4, 8 substeps" in out and "k=0:" in out and "k=199:" in out


def test_plan_validation_with_the_rk4_plant(write):
    """plan's open loop and tracking on the RK4 plant agree with the solve_ivp plant's."""
    ref = run_plan(fd.load(bundled_example("seed")))
    rk4 = run_plan(fd.load(write(_seed_with('{ method = "rk4", substeps = 16 }'))))
    assert ref.open_loop.complete and rk4.open_loop.complete
    np.testing.assert_allclose(rk4.open_loop.x, ref.open_loop.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rk4.tracking.x_plant, ref.tracking.x_plant, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "plant, match",
    [
        ('{ method = "rk4", substeps = 0 }', "positive integer"),
        ('{ method = "rk4", substeps = -3 }', "positive integer"),
        ('{ method = "rk4", substeps = 2.5 }', "positive integer"),
        ('{ method = "rk4", substeps = true }', "positive integer"),
        ('{ method = "rk4", substeps = "16" }', "positive integer"),
        (f'{{ method = "rk4", substeps = {MAX_SUBSTEPS + 1} }}', "MAX_SUBSTEPS"),
        ('{ method = "rk4", substeps = 16, rtol = 1e-10 }', "unknown key"),
        ('{ method = "rk4", step = 16 }', "unknown key"),
        ('{ method = "RK45", substeps = 16 }', "unknown key"),
        ('{ method = "rk5" }', "unknown plant method"),
    ],
)
def test_plant_table_is_validated(write, plant, match):
    with pytest.raises(ConfigError, match=match):
        fd.load(write(_seed_with(plant)))


def test_run_substeps_limit(write):
    """steps × substeps beyond MAX_RUN_SUBSTEPS is refused before any work (200,000 steps × 300)."""
    text = _seed_with('{ method = "rk4", substeps = 300 }').replace("horizon = 10.0\n", "horizon = 10000.0\n", 1)
    assert 200_000 * 300 > MAX_RUN_SUBSTEPS
    with pytest.raises(ConfigError, match="MAX_RUN_SUBSTEPS"):
        fd.load(write(text))
    fd.load(write(text.replace("substeps = 300", "substeps = 16")))  # 3.2·10⁶: within


def test_plant_table_accepts_rk4(write):
    for text, substeps in (
        ('{ method = "rk4" }', 16),
        (f'{{ method = "rk4", substeps = {MAX_SUBSTEPS} }}', MAX_SUBSTEPS),
    ):
        sim = fd.load(write(_seed_with(text))).simulation
        assert (sim.integrator, sim.substeps) == ("rk4", substeps)
    sim = fd.load(bundled_example("seed")).simulation
    assert (sim.integrator, sim.method) == ("solve_ivp", "RK45")  # the default and the reference
