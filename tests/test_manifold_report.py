"""How `check` and `run` present a model with manifold states: the check report names the
blocks and counts the dimension on the manifold; the run summary states the manifold
defect of the model's F_h steps, of the state the model held and of the plant; the run
figure draws an SO(3) block as Z-X-Y angles and an S¹ block as its angle, equal to the
angles computed independently (SciPy's Rotation, atan2); Euclidean models are unchanged."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.figures.labels import zxy_angles
from flatdisc.figures.run import ManifoldView, run_figure, window_max
from flatdisc.model.manifold import Manifold, StateSpace
from flatdisc.simulation.closed_loop import ClosedLoopResult
from flatdisc.studies.experiment import figure_labels

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def s1_run() -> fd.RunResult:
    """The S¹ unicycle's run (400 steps, about a second)."""
    return fd.run(bundled_example("unicycle_s1"), progress=False)


def _lines(fig) -> dict[str, np.ndarray]:
    """The figure's curves that carry a gid: gid → y data."""
    return {ln.get_gid(): np.asarray(ln.get_ydata(), dtype=float) for ax in fig.axes for ln in ax.lines if ln.get_gid()}


def _same_angle(a: np.ndarray, b: np.ndarray) -> float:
    """The largest difference of two angle arrays modulo 2π."""
    d = np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b))))
    return float(np.abs(d).max())


# -- check --------------------------------------------------------------------------------


def test_check_names_the_blocks_and_counts_the_dimension_on_the_manifold(cli):
    res = fd.check(bundled_example("unicycle_s1"), progress=False)
    system = res.problem.system
    m = res.to_dict()["state_manifold"]
    assert [b["kind"] for b in m["blocks"]] == ["S1"] and m["blocks"][0]["states"] == ["c", "s"]
    # dimension counted on M: n − Σ (k − d) over the blocks, and with the compensator Σ κ = dim z
    assert m["ambient_entries"] == system.n == 4
    assert m["constraints"] == sum(b.ambient_dim - b.dim for b in system.manifolds) == 1
    assert m["dim"] == system.dim == m["ambient_entries"] - m["constraints"] == 3
    assert m["extended_dim"] == sum(res.kappa) == len(res.certificate.phi) == 4
    # the product's factors cover the states once, in order, and their dimensions add up to dim
    assert [s for f in m["factors"] for s in f["states"]] == [str(s) for s in system.states]
    dims = [len(f["states"]) if f["factor"].startswith("R") else 1 for f in m["factors"]]
    assert sum(dims) == m["dim"] and m["product"] == "R² × S¹"
    assert res.to_dict()["inverse"]["verified"] is True
    code, out, _ = cli("check", bundled_example("unicycle_s1"))
    assert code == 0
    assert "state manifold R² × S¹, dimension 3 = 4 ambient entries − 1 constraint" in out
    assert "4 = chains (2, 2)" in out and "F tangent to M" in out and "given inverse Φ⁻¹" in out
    code, out, _ = cli("check", bundled_example("unicycle_s1"), "--json")
    assert json.loads(out)["state_manifold"]["dim"] == 3


def test_quadrotor_product_is_r3_r3_so3_r3():
    """The dimension count of the issue: 12 = 18 − 6 on R³ × R³ × SO(3) × R³, without
    verifying (the factors come from the states, their units and the blocks)."""
    from flatdisc.studies.report import manifold_factors

    p = fd.load(bundled_example("quadrotor"))
    factors = manifold_factors(p.system.states, p.system.manifolds, p.state_units)
    assert " × ".join(f for f, _ in factors) == "R³ × R³ × SO(3) × R³"
    assert p.system.dim == 18 - 6 == 12


def test_euclidean_models_report_no_manifold_keys(seed_problem):
    res = fd.check(seed_problem, progress=False)
    assert not {"state_manifold", "manifold_verification", "inverse"} & set(res.to_dict())
    assert "state manifold" not in res.text() and "state manifold" not in repr(res)


# -- run: summary, printout, trajectory ---------------------------------------------------------


def test_run_summary_states_the_manifold_defects(s1_run, tmp_path, cli):
    r = s1_run.closed_loop
    summ = s1_run.to_dict()["manifold"]
    assert summ["blocks"] == [{"kind": "S1", "states": ["c", "s"]}]

    def off_circle(x):  # |‖(c, s)‖ − 1|, computed here
        return np.abs(np.hypot(x[:, 2], x[:, 3]) - 1.0)

    steps = off_circle(r.x_model[1:]).max()
    ulp = 4e-16  # |‖q‖ − 1| carries the rounding of the norm itself
    assert summ["model_steps"]["defect_max"] == pytest.approx(steps, abs=ulp)
    assert summ["model_steps"]["defect_max"] <= 1e-13  # the flat scheme's steps stay on S¹
    assert summ["plant"]["defect_max"] == pytest.approx(off_circle(r.x_plant).max(), abs=ulp)
    held = r.x_model.copy()
    held[r.resets] = r.x_plant[r.resets]
    assert summ["model_state"]["defect_max"] == pytest.approx(off_circle(held).max(), abs=ulp)
    assert "det_defect_max" not in summ["plant"]  # no SO(3) block
    code, out, _ = cli("run", bundled_example("unicycle_s1"), "--out", tmp_path, "--no-figure")
    assert code == 0 and "manifold defect" in out and "model steps F_h" in out
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["manifold"]["model_steps"]["defect_max"] <= 1e-13


def test_trajectory_columns_are_the_angle_and_the_defects(s1_run):
    rows = list(csv.DictReader(io.StringIO(s1_run.trajectory_csv())))
    for row in rows[:: max(1, len(rows) // 20)]:
        for who in ("model", "plant"):
            c, s = float(row[f"c_{who}"]), float(row[f"s_{who}"])
            assert float(row[f"angle_{who}"]) == pytest.approx(np.arctan2(s, c), abs=1e-15)
            assert float(row[f"manifold_defect_{who}"]) == pytest.approx(abs(np.hypot(c, s) - 1), abs=4e-16)


def test_euclidean_runs_keep_their_summary_and_figure_labels(seed_problem):
    res = fd.run(seed_problem, progress=False)
    assert "manifold" not in res.to_dict()
    assert "manifold" not in figure_labels(res.experiment)  # the figure_png call of the others is unchanged


# -- the figure ---------------------------------------------------------------------------------


def test_s1_figure_draws_the_angle_atan2_s_c(s1_run):
    fig = s1_run.plot()
    lines = _lines(fig)
    r = s1_run.closed_loop
    for who, x in (("plant", r.x_plant), ("model", r.x_model)):
        drawn = lines[f"angle0-{who}"]
        assert _same_angle(drawn, np.arctan2(x[:, 3], x[:, 2])) < 1e-12
        assert np.abs(np.diff(drawn)).max() < np.pi  # unwrapped: a continuous curve
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert any("angle" in lab and "rad" in lab for lab in labels)
    assert not any(lab.startswith("states [1]") for lab in labels)  # c and s are not drawn as entries


def _rotation_run(samples: int = 120) -> tuple[ClosedLoopResult, ManifoldView]:
    """A closed-loop record of a rigid body turning through large angles (yaw past ±π), the
    state (r, R row-major, ω); the model slightly off the plant."""
    t = np.linspace(0.0, 6.0, samples)
    rot = Rotation.from_rotvec(np.c_[0.4 * np.sin(t), 0.3 * np.cos(0.7 * t), 1.3 * t])
    R = rot.as_matrix().reshape(-1, 9)
    r = np.c_[np.cos(t), np.sin(t), 0.1 * t]
    w = np.c_[np.sin(t), np.cos(t), t]
    x_plant = np.hstack([r, R, w])
    x_model = x_plant.copy()
    x_model[:, 3:12] = (rot * Rotation.from_rotvec([1e-3, -2e-3, 1e-3])).as_matrix().reshape(-1, 9)
    flat = np.c_[r, zxy_angles(R)[:, 2]]
    result = ClosedLoopResult(
        t=t,
        x_model=x_model,
        x_plant=x_plant,
        y=np.zeros((samples, 0)),
        u=np.c_[0.3 + 0.0 * t, 1e-5 * np.sin(t), 1e-5 * np.cos(t), 2e-6 * t][:-1],
        v=np.zeros((samples - 1, 4)),
        z=np.zeros((samples, 4)),
        z_ref=np.zeros((samples, 4)),
        flat_plant=flat,
        flat_ref=flat + 1e-3,
        relative_error=np.full(samples, 1e-4),
        residual=np.full(samples - 1, 1e-15),
        resets=[30, 60, 90],
    )
    names = ["rx", "ry", "rz", *(f"R{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)), "wx", "wy", "wz"]
    import sympy as sp

    symbols = sp.symbols(names)
    space = StateSpace(symbols, [Manifold("SO3", symbols[3:12])])
    view = ManifoldView(space, (("state", 0), ("state", 1), ("state", 2), ("SO3", 0, 2)))
    return result, view


def test_so3_figure_draws_zxy_angles_equal_to_scipy():
    result, view = _rotation_run()
    names = [str(s) for s in view.space.xi]
    fig = run_figure(
        result,
        title="rigid body",
        state_names=names,
        input_names=["f", "tx", "ty", "tz"],
        flat_names=["rx", "ry", "rz", r"\psi"],
        state_units=["m"] * 3 + ["1"] * 9 + ["rad/s"] * 3,
        input_units=["N", "N m", "N m", "N m"],
        manifold=view,
    )
    lines = _lines(fig)
    for who, x in (("plant", result.x_plant), ("model", result.x_model)):
        # SciPy's intrinsic Z-X-Y Euler angles: R = Rz(ψ)·Rx(φ)·Ry(θ) → (ψ, φ, θ)
        yaw, roll, pitch = Rotation.from_matrix(x[:, 3:12].reshape(-1, 3, 3)).as_euler("ZXY").T
        assert _same_angle(lines[f"attitude0-roll-{who}"], roll) < 1e-12
        assert _same_angle(lines[f"attitude0-pitch-{who}"], pitch) < 1e-12
        assert _same_angle(lines[f"attitude0-yaw-{who}"], yaw) < 1e-12
    assert np.abs(np.diff(lines["attitude0-yaw-plant"])).max() < np.pi  # yaw past ±π unwrapped
    # the yaw flat output's reference is drawn in the attitude panel, by whole turns next to ψ
    assert _same_angle(lines["reference-4"], result.flat_ref[:, 3]) < 1e-12
    assert np.abs(lines["reference-4"] - lines["attitude0-yaw-plant"]).max() < 0.01
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert any("Z-X-Y" in lab and "rad" in lab for lab in labels)
    assert any("10^{-5}" in lab and "N m" in lab for lab in labels)  # torques scaled, with their unit
    # the defect panel: windowed maxima of ‖RᵀR − I‖_F of the F_h steps (k ≥ 1) and the plant
    d = view.space.defect(result.x_model[1:])
    assert lines["defect-model"].max() == pytest.approx(max(d.max(), 1e-17))
    fig.savefig(io.BytesIO(), format="png")  # it renders


def test_window_max_takes_the_largest_of_each_window():
    t = np.arange(7.0)
    tw, top = window_max(t, np.array([1.0, 5.0, 2.0, np.nan, 3.0, 0.0, 9.0]), 3)
    assert tw.tolist() == [2.0, 5.0, 6.0] and top.tolist() == [5.0, 3.0, 9.0]


@pytest.mark.slow
def test_quadrotor_run_stays_on_so3_and_draws_its_attitude(tmp_path):
    """The quadrotor (2000 steps, ~7 s): every F_h step on SO(3) to rounding, the plant's own
    drift reported apart, the figure's attitude = SciPy's Z-X-Y angles."""
    res = fd.run(bundled_example("quadrotor"), progress=False)
    m = res.to_dict()["manifold"]
    r = res.closed_loop
    R = r.x_model[1:, 6:15].reshape(-1, 3, 3)
    E = np.swapaxes(R, 1, 2) @ R - np.eye(3)
    assert m["model_steps"]["defect_max"] == pytest.approx(np.sqrt((E**2).sum(axis=(1, 2))).max(), rel=1e-12)
    assert m["model_steps"]["defect_max"] <= 1e-13
    assert m["model_steps"]["det_defect_max"] == pytest.approx(np.abs(np.linalg.det(R) - 1).max(), abs=1e-18)
    assert m["model_steps"]["det_defect_max"] <= 1e-13
    assert m["plant"]["defect_max"] is not None and m["plant"]["defect_max"] < 1e-10
    lines = _lines(res.plot())
    yaw, roll, pitch = Rotation.from_matrix(r.x_plant[:, 6:15].reshape(-1, 3, 3)).as_euler("ZXY").T
    assert _same_angle(lines["attitude0-roll-plant"], roll) < 1e-12
    assert _same_angle(lines["attitude0-pitch-plant"], pitch) < 1e-12
    assert _same_angle(lines["attitude0-yaw-plant"], yaw) < 1e-12
    # ψ = atan2(−R12, R22) is the flat output φ4: the Z-X-Y yaw is the same angle
    assert _same_angle(lines["attitude0-yaw-plant"], r.flat_plant[:, 3]) < 1e-12
    res.write(tmp_path)
    assert (tmp_path / "figure.png").stat().st_size > 0


@pytest.mark.parametrize("samples", [1, 2, 50])
def test_figure_of_every_block_kind_renders_also_for_short_and_broken_runs(samples):
    """S¹, S², S³ and SO(3) blocks side by side; one sample (no step), two, and a run whose
    last model state is NaN (a blow-up): the figure is drawn, the S² and S³ blocks as their
    entries."""
    import sympy as sp

    names = [
        "px",
        "c",
        "s",
        "n1",
        "n2",
        "n3",
        "qw",
        "qx",
        "qy",
        "qz",
        *(f"R{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)),
    ]
    sy = sp.symbols(names)
    blocks = [Manifold("S1", sy[1:3]), Manifold("S2", sy[3:6]), Manifold("S3", sy[6:10]), Manifold("SO3", sy[10:19])]
    space = StateSpace(sy, blocks)
    t = np.linspace(0.0, 1.0, samples)
    x = np.zeros((samples, 19))
    x[:, 0], x[:, 1], x[:, 2], x[:, 5], x[:, 6] = t, np.cos(5 * t), np.sin(5 * t), 1.0, 1.0
    x[:, [10, 14, 18]] = 1.0
    xm = x.copy()
    if samples > 2:
        xm[-1] = np.nan
    result = ClosedLoopResult(
        t=t,
        x_model=xm,
        x_plant=x,
        y=np.zeros((samples, 0)),
        u=np.ones((samples - 1, 2)),
        v=np.zeros((samples - 1, 2)),
        z=np.zeros((samples, 2)),
        z_ref=np.zeros((samples, 2)),
        flat_plant=np.c_[t, np.arctan2(x[:, 2], x[:, 1])],
        flat_ref=np.c_[t, 5 * t],
        relative_error=np.zeros(samples),
        residual=np.zeros(samples - 1),
        complete=samples <= 2,
    )
    fig = run_figure(
        result,
        title="every block",
        state_names=names,
        input_names=["a", "b"],
        flat_names=["px", r"\theta"],
        state_units=["m"] + ["1"] * 18,
        manifold=ManifoldView(space, (("state", 0), ("S1", 0))),
    )
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert any(lab.startswith("S² entries") for lab in labels) and any(lab.startswith("S³ entries") for lab in labels)
    assert _same_angle(_lines(fig)["angle0-plant"], 5 * t) < 1e-12
    fig.savefig(io.BytesIO(), format="png")
