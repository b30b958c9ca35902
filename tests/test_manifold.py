"""States on manifolds (issue 13): the manifold blocks, verification on the manifold, the
given inverse, Φ⁻¹ onto the manifold, and the flat scheme keeping the state on it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

import flatdisc as fd
from flatdisc.certificate.verify import verify
from flatdisc.config import load
from flatdisc.config.loader import from_dict
from flatdisc.config.reader import read_toml
from flatdisc.errors import ConfigError, FlatnessError
from flatdisc.maps import Alpha, Exact
from flatdisc.model.manifold import Manifold, StateSpace
from flatdisc.scheme.lifted import DiscreteModel

ROOT = Path(__file__).resolve().parents[1]
QUAD = ROOT / "examples" / "quadrotor.toml"
S1 = ROOT / "examples" / "unicycle_s1.toml"


def _edited(path: Path, old: str, new: str, tmp_path: Path) -> Path:
    text = path.read_text()
    assert old in text, old
    out = tmp_path / path.name
    out.write_text(text.replace(old, new))
    return out


@pytest.fixture(scope="module")
def quad():
    problem = load(QUAD)
    vc = verify(problem.system, problem.certificate)
    model = DiscreteModel.build(vc, problem.map, problem.h, operating_point=problem.system.operating_point)
    return problem, vc, model


def _random_rotations(rng, count: int, min_r33: float = 0.3) -> np.ndarray:
    out = []
    while len(out) < count:
        R = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        if R[2, 2] > min_r33:
            out.append(R.reshape(9))
    return np.array(out)


def _random_states(rng, count: int) -> np.ndarray:
    """Random points ξ = (r, v, R, ω, T, Td) of the quadrotor's manifold, T > 0."""
    R = _random_rotations(rng, count)
    r, v, w = (rng.uniform(-1, 1, (count, 3)) for _ in range(3))
    T = rng.uniform(0.1, 0.5, (count, 1))
    Td = rng.uniform(-0.5, 0.5, (count, 1))
    return np.hstack([r, v, R, w, T, Td])


# ---------------------------------------------------------------- the manifold blocks


@pytest.mark.parametrize("kind", ["SO3", "S1", "S2", "S3"])
def test_parametrization_lands_on_the_manifold(kind):
    k = {"SO3": 9, "S1": 2, "S2": 3, "S3": 4}[kind]
    block = Manifold(kind, sp.symbols(f"q1:{k + 1}", real=True))
    _, P = block.parametrization()
    for c in block.constraints():
        assert sp.cancel(sp.together(c.xreplace(P))) == 0
    if kind == "SO3":
        R = sp.Matrix(3, 3, [P[q] for q in block.states])
        assert sp.cancel(sp.together(R.det())) == 1


@pytest.mark.parametrize("kind", ["SO3", "S2", "S3"])
def test_projection_retraction_and_tangent_basis(kind):
    rng = np.random.default_rng(1)
    k = {"SO3": 9, "S2": 3, "S3": 4}[kind]
    block = Manifold(kind, sp.symbols(f"q1:{k + 1}", real=True))
    q = block.project(rng.normal(size=(50, k)))
    assert block.defect(q).max() < 1e-14
    T = block.tangent_basis(q)
    eta = rng.normal(size=(50, block.dim))
    assert block.defect(block.retract(q, eta)).max() < 1e-14
    # the retraction's derivative at 0 is the tangent basis (central differences, O(ε²))
    eps = 1e-5
    d = (block.retract(q, eps * eta) - block.retract(q, -eps * eta)) / (2 * eps)
    assert np.abs(d - np.einsum("bij,bj->bi", T, eta)).max() < 1e-8
    if kind == "SO3":
        # T spans the tangent space: RᵀṘ skew for every column, and the columns independent
        R = q.reshape(-1, 3, 3)
        for j in range(3):
            Om = np.swapaxes(R, -1, -2) @ T[:, :, j].reshape(-1, 3, 3)
            assert np.abs(Om + np.swapaxes(Om, -1, -2)).max() < 1e-14
    else:
        assert np.abs(np.einsum("bi,bij->bj", q, T)).max() < 1e-14
        assert np.abs(np.swapaxes(T, -1, -2) @ T - np.eye(block.dim)).max() < 1e-14
    assert np.linalg.matrix_rank(T[0]) == block.dim


def test_so3_exponential_step_is_the_matrix_exponential():
    rng = np.random.default_rng(2)
    block = Manifold("SO3", sp.symbols("q1:10", real=True))
    for _ in range(10):
        R = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        w = rng.normal(size=3)
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        step = block.exp_step(R.reshape(9), (R @ W).reshape(9), 0.1).reshape(3, 3)
        assert np.abs(step - R @ expm(0.1 * W)).max() < 1e-14


def test_state_space_counts_dimensions_on_the_manifold(quad):
    problem, vc, model = quad
    assert problem.system.n == 18 and problem.system.dim == 12
    assert (model.n_xi, model.n_z) == (20, 14)
    assert vc.kappa == (4, 4, 4, 2)
    space = StateSpace(vc.xi, problem.system.manifolds)
    assert (space.N, space.dim) == (20, 14)


# ---------------------------------------------------------------- verification on SO(3)


def test_quadrotor_certificate_verifies_on_so3(quad):
    _, vc, _ = quad
    assert vc.method == "symbolic" or vc.method.startswith("numeric")
    assert [str(e) for e in vc.flat_outputs] == ["rx", "ry", "rz", "atan2(-R12, R22)"]
    A = np.array(vc.A.subs({p: 1 for p in vc.system.parameters}), dtype=float)
    assert A.shape == (14, 14) and np.array_equal(A, np.diag(_chain_mask((4, 4, 4, 2)), 1))


def _chain_mask(kappa) -> np.ndarray:
    mask = np.zeros(13)
    i = 0
    for k in kappa:
        mask[i : i + k - 1] = 1
        i += k
    return mask


def test_quadrotor_certificate_refused_when_a_sign_is_flipped(tmp_path):
    bad = _edited(QUAD, '"Jx*wxdot - (Jy - Jz)*wy*wz"', '"Jx*wxdot + (Jy - Jz)*wy*wz"', tmp_path)
    problem = load(bad)
    with pytest.raises(FlatnessError, match=r"z12"):
        verify(problem.system, problem.certificate)


def test_a_vector_field_that_leaves_so3_is_refused(tmp_path):
    bad = _edited(QUAD, '"R12*wz - R13*wy", "R13*wx - R11*wz"', '"R12*wz + R13*wy", "R13*wx - R11*wz"', tmp_path)
    problem = load(bad)
    with pytest.raises(FlatnessError, match=r"(?s)not tangent.*RᵀR − I\)\[1,1\]"):
        verify(problem.system, problem.certificate)


def test_a_certificate_that_holds_only_off_the_manifold_is_refused(tmp_path):
    # S¹ unicycle with c' = −s·om replaced by c' = −s·om·(c² + s²)²: the same on S¹, so still verified;
    # but c' = −s·om + (c² + s² − 1)·V·s … is also the same on S¹ — and c' = −s·om·c²… is not
    ok = _edited(S1, '"-s*om", "c*om"', '"-s*om*(c**2 + s**2)**2", "c*om"', tmp_path)
    problem = load(ok)
    verify(problem.system, problem.certificate)  # equal on S¹: verified on the manifold
    bad = _edited(S1, '"-s*om", "c*om"', '"-s*om*c**2", "c*om"', tmp_path)
    problem = load(bad)
    with pytest.raises(FlatnessError):
        verify(problem.system, problem.certificate)


def test_a_wrong_inverse_is_refused(tmp_path):
    bad = _edited(S1, '"z2/speed_of_z", "z4/speed_of_z"', '"z4/speed_of_z", "z2/speed_of_z"', tmp_path)
    problem = load(bad)
    with pytest.raises(FlatnessError, match=r"(?s)inverse fails.*Φ2\(Φ⁻¹\(z\)\) − z2"):
        verify(problem.system, problem.certificate)
    off = _edited(S1, '"z2/speed_of_z", "z4/speed_of_z"', '"z2", "z4/speed_of_z"', tmp_path)
    problem = load(off)
    with pytest.raises(FlatnessError, match=r"leaves the manifold"):
        verify(problem.system, problem.certificate)


# ---------------------------------------------------------------- Φ⁻¹ onto the manifold


def test_inverse_of_phi_is_the_identity_on_random_points_of_so3(quad):
    _, _, model = quad
    rng = np.random.default_rng(3)
    xi = _random_states(rng, 200)
    back = model.inverse(model.phi(xi))
    assert np.abs(back - xi).max() < 1e-12
    space = model.coords.space
    assert space.defect(back).max() < 1e-14 and space.det_defect(back).max() < 1e-14
    # and Φ∘Φ⁻¹ = id at random coordinates (yaw inside (−π, π), thrust direction upwards)
    z = model.phi(xi) + rng.normal(scale=0.1, size=(200, 14))
    z[:, 12] = np.angle(np.exp(1j * z[:, 12]))  # the yaw chart is (−π, π]
    assert np.abs(model.phi(model.inverse(z)) - z).max() < 1e-12


def test_flat_steps_stay_on_so3_over_ten_thousand_steps(quad):
    problem, vc, model = quad
    # 32 quadrotors regulated to hover by v = K(z − z₀) on the model alone: 10⁴ F_h steps
    from flatdisc.control.gain import tracking_gain

    K = tracking_gain(problem.controller, model.linear.A_h, model.linear.B_h)
    rng = np.random.default_rng(4)
    R = np.array([Rotation.from_rotvec(rng.normal(scale=0.2, size=3)).as_matrix().reshape(9) for _ in range(32)])
    xi = np.hstack([rng.normal(scale=0.2, size=(32, 6)), R, rng.normal(scale=0.2, size=(32, 3))])
    xi = np.hstack([xi, np.full((32, 1), 0.27), np.zeros((32, 1))])
    z0 = model.phi(np.array(problem.system.operating_point))
    space = model.coords.space
    worst = 0.0
    for _ in range(10_000):
        v = (model.phi(xi) - z0) @ np.asarray(K).T
        xi = model.step(xi, v)
        worst = max(worst, float(space.defect(xi).max()), float(space.det_defect(xi).max()))
    assert worst <= 1e-13
    assert np.abs(model.phi(xi) - z0).max() < 1e-6  # and they did converge to hover


def test_initial_state_off_so3_is_refused_and_near_it_projected(tmp_path):
    data, source = read_toml(QUAD)
    data["simulation"]["initial_state"][6] = 1.001  # R11 off by 1e-3
    with pytest.raises(ConfigError, match=r"\[simulation\] initial_state.*SO3 block.*not on the manifold"):
        from_dict(data, source=source)
    data["simulation"]["initial_state"][6] = 0.9950041652780258 + 1e-9
    problem = from_dict(data, source=source)
    x0 = np.array(problem.simulation.initial_state)
    assert StateSpace(problem.system.states, problem.system.manifolds).defect(x0) < 1e-15


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (('kind = "S1"', 'kind = "SO2"'), r"kind 'SO2' is not one of SO3, S1, S2, S3"),
        (('states = ["c", "s"] }', 'states = ["c", "q"] }'), r"'q' is not a state"),
        (('"speed*c", "py", "speed*s"]', '"speed*c", "py", "speed*s", "c"]'), r"d \+ r = 3 \+ 1"),
        (("speed_of_z = ", "px = "), r"'px' is already a declared symbol"),
        (('"z1", "z3", "z2/speed_of_z"', '"px", "z3", "z2/speed_of_z"'), r"inverse\[0\].*unknown name 'px'"),
    ],
)
def test_config_errors_of_manifold_models(edit, message, tmp_path):
    path = _edited(S1, *edit, tmp_path)
    with pytest.raises((ConfigError, FlatnessError), match=message):
        problem = load(path)
        verify(problem.system, problem.certificate)


def test_an_inverse_on_another_branch_is_refused(tmp_path):
    path = _edited(
        S1, "operating_point = [1.1, 0.0, 0.0, 1.0, 0.5]", "operating_point = [1.1, 0.0, 0.0, 1.0, -0.5]", tmp_path
    )
    with pytest.raises(ConfigError, match=r"not the branch of Φ⁻¹ through the operating point"):
        fd.run(path, progress=False)


# ---------------------------------------------------------------- S¹ against the angle


def test_heading_on_s1_reproduces_the_angle_model():
    """The unicycle with its heading as (c, s) on S¹ and with the angle θ are one system: the
    same closed loop, the same plant trajectory (to the ODE tolerance)."""
    angle = fd.run(ROOT / "examples" / "unicycle.toml", progress=False)
    circle = fd.run(S1, progress=False)
    th = np.array(angle.states)[2]
    c, s = np.array(circle.states)[2], np.array(circle.states)[3]
    assert np.abs(np.array(angle.states)[:2] - np.array(circle.states)[:2]).max() < 1e-8
    assert np.abs(np.cos(th) - c).max() < 1e-8 and np.abs(np.sin(th) - s).max() < 1e-8


def test_newton_on_s1_equals_the_closed_form_and_stays_on_the_circle(tmp_path):
    text = S1.read_text()
    text = re.sub(r"^(inverse|speed_of_z) = .*$|^\[definitions\]$", "", text, flags=re.M)
    path = tmp_path / "newton.toml"
    path.write_text(text)
    problem = load(path)
    vc = verify(problem.system, problem.certificate)
    newton = DiscreteModel.build(vc, Alpha(0.0), 0.05, operating_point=problem.system.operating_point)
    closed_problem = load(S1)
    closed_vc = verify(closed_problem.system, closed_problem.certificate)
    closed = DiscreteModel.build(closed_vc, Exact(), 0.05, operating_point=closed_problem.system.operating_point)
    assert newton.inverse.method == "newton" and closed.inverse.method == "closed-form"
    rng = np.random.default_rng(5)
    ang = rng.uniform(-np.pi, np.pi, 100)
    xi = np.column_stack(
        [rng.normal(size=100), rng.normal(size=100), np.cos(ang), np.sin(ang), rng.uniform(0.3, 2, 100)]
    )
    z = newton.phi(xi) + rng.normal(scale=0.02, size=(100, 4))
    a = newton.inverse(z, xi)
    b = closed.inverse(z)
    assert np.abs(a - b).max() < 1e-12
    assert np.abs(np.hypot(a[:, 2], a[:, 3]) - 1).max() < 1e-15


def test_sweep_projects_box_samples_onto_the_manifold():
    result = fd.sweep(S1, samples=8, radius=0.05, progress=False)
    x0 = np.asarray(result.x0)
    assert np.abs(np.hypot(x0[:, 2], x0[:, 3]) - 1).max() < 1e-15
    assert np.ptp(x0[:, 2]) > 1e-3  # the box did move the heading
    off = x0.copy()
    off[3, 2] += 1e-3
    with pytest.raises(ConfigError, match=r"initial state 3 is off the state manifold"):
        fd.sweep(S1, initial_states=off, progress=False)


def test_planning_and_derivation_say_they_do_not_support_manifolds_yet(quad, tmp_path):
    _, _, model = quad
    with pytest.raises(ConfigError, match=r"planning on manifold models is not supported yet"):
        fd.plan(model, model.certificate.system.operating_point, model.certificate.system.operating_point, 100)
    data, source = read_toml(S1)
    data["plan"] = {"steps": 10}
    with pytest.raises(ConfigError, match=r"\[plan\] is not supported for states on a manifold"):
        from_dict(data, source=source)
    data, source = read_toml(S1)
    lin = data["linearization"]
    data["linearization"] = {"flat_outputs": ["px", "py"]}
    data.pop("definitions")
    assert lin
    with pytest.raises(ConfigError, match=r"cannot be derived from flat outputs for states on a manifold"):
        from_dict(data, source=source)


def test_the_readme_manifold_example_is_a_passing_doctest(monkeypatch):
    import doctest

    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## States on manifolds") : readme.index("\n## Python")]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    test = doctest.DocTestParser().get_doctest(match.group(1), {}, "README.md[manifold]", str(ROOT / "README.md"), 0)
    assert len(test.examples) >= 10
    monkeypatch.chdir(ROOT)
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert runner.failures == 0 and runner.tries == len(test.examples)


@pytest.mark.slow
def test_so3_kinematics_chart_boundary_is_the_rotations_by_pi():
    """R' = R ω̂ with the Cayley coordinates s = vee(R − Rᵀ)/(1 + tr R) as flat output: the
    chart is SO(3) without the rotations by π, 1 + tr R = 0; the bordered/tangent Jacobian's
    other factors vanish only there on SO(3) (decided on the quaternion covering)."""
    problem = load(ROOT / "tests" / "data" / "so3_kinematics.toml")
    vc = verify(problem.system, problem.certificate)
    R11, R22, R33 = sp.symbols("R11 R22 R33", real=True)
    assert len(vc.chart_boundary) == 1 and sp.expand(vc.chart_boundary[0] - (R11 + R22 + R33 + 1)) == 0


def test_derive_refuses_a_manifold_model_at_once():
    result = __import__("subprocess").run(
        ["flatdisc", "derive", str(QUAD)], capture_output=True, text=True, timeout=60, check=False
    )
    assert result.returncode == 2
    assert "not supported for states on a manifold" in result.stderr
