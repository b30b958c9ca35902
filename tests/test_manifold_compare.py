"""Baselines on manifolds and `flatdisc compare`'s manifold-defect column.

The mathematics: Lie–Euler R⁺ = R·exp(hω̂) keeps SO(3) (and the spheres) to rounding;
explicit Euler of Ṙ = Rω̂ with a constant body rate multiplies RᵀR by (I + hω̂)ᵀ(I + hω̂) =
I + h²(|ω|²I − ωωᵀ) per step, so ‖R_NᵀR_N − I‖_F = √2((1 + h²|ω|²)^N − 1) exactly; RK4's
step polynomial P has |P(iθ)|² = 1 − θ⁶/72 + θ⁸/576 (θ = h|ω|), so its defect grows like
h⁵ over a fixed horizon for a constant rate and like h⁴ for a varying one.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import sympy as sp

import flatdisc as fd
from flatdisc.model.manifold import Manifold, StateSpace, hat
from flatdisc.scheme.baselines import EulerScheme, LieEulerScheme, RK4Scheme
from flatdisc.scheme.codegen import VectorFunction
from flatdisc.studies.compare import SCHEMES, SchemeResult, compare, fit_growth, scheme_table
from flatdisc.studies.comparison import comparison_csv, markdown_table, write_comparison
from flatdisc.studies.experiment import prepare

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
R_SYMS = sp.symbols("R11 R12 R13 R21 R22 R23 R31 R32 R33")
W_SYMS = sp.symbols("w1 w2 w3")


def _hat(w: np.ndarray) -> np.ndarray:
    return np.array(hat(list(w)).tolist(), dtype=float)


@pytest.fixture(scope="module")
def attitude():
    """Ṙ = R ω̂ with the body rate ω as the input: F, and the state space SO(3)."""
    F = VectorFunction([R_SYMS, W_SYMS], list(sp.Matrix(3, 3, R_SYMS) * hat(W_SYMS)), name="F")
    return F, StateSpace(R_SYMS, [Manifold("SO3", R_SYMS)])


def _rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    out = []
    for _ in range(n):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        out.append((Q * np.sign(np.linalg.det(Q))).reshape(-1))
    return np.array(out)


def test_lie_euler_step_is_R_times_expm(attitude):
    F, space = attitude
    rng = np.random.default_rng(1)
    h = 0.05
    R0, w = _rotations(rng, 20), 3 * rng.normal(size=(20, 3))
    scheme = LieEulerScheme(F, h, space)
    batch = scheme.step(R0, w)
    for R, om, got in zip(R0, w, batch, strict=True):
        want = R.reshape(3, 3) @ scipy.linalg.expm(h * _hat(om))
        assert np.abs(got.reshape(3, 3) - want).max() < 1e-15 * 8
        assert np.abs(scheme.step(R, om) - got).max() < 1e-15  # one point = the batch
    # the same map as the state space's exponential step (there without the increment form)
    assert np.abs(batch - space.exp_step(R0, F(R0, w), h)).max() < 1e-15 * 8
    assert scheme.order == 1 and scheme.inverse is None and scheme.name == "lie-euler"


def test_lie_euler_on_a_euclidean_space_is_euler():
    x, u = sp.symbols("x1 x2"), sp.symbols("u1:2")
    F = VectorFunction([x, u], [x[1], -sp.sin(x[0]) + u[0]], name="F")
    xi, v = np.array([[0.3, -0.2], [1.0, 2.0]]), np.array([[0.5], [-1.0]])
    le = LieEulerScheme(F, 0.1, StateSpace(x, ())).step(xi, v)
    assert np.array_equal(le, EulerScheme(F, 0.1).step(xi, v))


@pytest.mark.parametrize("rate", ["slow-constant", "fast-constant", "random"])
def test_lie_euler_keeps_SO3_to_rounding_over_1e4_steps(attitude, rate):
    F, space = attitude
    rng = np.random.default_rng(2)
    scheme = LieEulerScheme(F, 0.01, space)
    xi = np.eye(3).reshape(-1)
    worst = 0.0
    for _ in range(10_000):
        om = {"slow-constant": np.array([0.3, 0.2, 0.1]), "fast-constant": np.array([3.0, 2.0, 1.0])}.get(rate)
        xi = scheme.step(xi, 3 * rng.normal(size=3) if om is None else om)
        worst = max(worst, float(space.defect(xi)), float(space.det_defect(xi)))
    assert worst <= 1e-13


@pytest.mark.parametrize("kind", ["S1", "S2"])
def test_lie_euler_keeps_a_sphere_to_rounding_over_1e4_steps(kind):
    q = sp.symbols("q1:4")[: 2 if kind == "S1" else 3]
    u = sp.symbols("u1:2")
    # q' = u·(e₃ × q) on S², u·J q (a rotation) on S¹: a field tangent to the sphere
    field = [-u[0] * q[1], u[0] * q[0]] + ([0] if kind == "S2" else [])
    F = VectorFunction([q, u], field, name="F")
    space = StateSpace(q, [Manifold(kind, q)])
    scheme = LieEulerScheme(F, 0.01, space)
    xi = np.array([1.0, 0.0] if kind == "S1" else [0.6, 0.0, 0.8])
    worst = 0.0
    for _ in range(10_000):
        xi = scheme.step(xi, np.array([0.05]))  # a slow constant rate: the worst case for biased rounding
        worst = max(worst, float(space.defect(xi)))
    assert worst <= 1e-13
    if kind == "S1":  # on S¹ the great-circle step is the exact rotation: the angle after N steps is N·h·u
        angle = 10_000 * 0.01 * 0.05
        assert np.abs(xi - [np.cos(angle), np.sin(angle)]).max() < 1e-12


@pytest.mark.parametrize(("h", "N"), [(0.1, 20), (0.05, 40), (0.01, 1000), (0.002, 3000)])
def test_ambient_euler_defect_is_the_closed_form(attitude, h, N):
    """R_N = R₀(I + hω̂)^N: R_NᵀR_N = (I + h²(|ω|²I − ωωᵀ))^N, eigenvalues 1 (along ω) and
    (1 + h²|ω|²)^N twice: ‖RᵀR − I‖_F = √2((1 + h²|ω|²)^N − 1), det R = (1 + h²|ω|²)^(N/2)·…"""
    F, space = attitude
    om = np.array([1.0, 2.0, 0.5])
    R0 = _rotations(np.random.default_rng(3), 1)[0]
    scheme = EulerScheme(F, h)
    xi = R0
    for _ in range(N):
        xi = scheme.step(xi, om)
    growth = (1 + h**2 * (om @ om)) ** N
    assert float(space.defect(xi)) == pytest.approx(np.sqrt(2) * (growth - 1), rel=1e-11)
    # det(I + hω̂) = 1 + h²|ω|² (the eigenvalues 1, 1 ± ih|ω|)
    assert float(np.linalg.det(xi.reshape(3, 3))) == pytest.approx(growth, rel=1e-12)


def test_rk4_defect_for_a_constant_rate_is_its_stability_polynomial(attitude):
    """RK4 of Ṙ = Rω̂ is R⁺ = R·P(hω̂), P(W) = I + W + W²/2 + W³/6 + W⁴/24; on the plane ⊥ ω,
    PᵀP = |P(iθ)|² = 1 − θ⁶/72 + θ⁸/576: ‖R_NᵀR_N − I‖_F = √2 |(1 − θ⁶/72 + θ⁸/576)^N − 1|."""
    F, space = attitude
    om = np.array([3.0, -2.0, 6.0])  # |ω| = 7
    for h, N in ((0.05, 50), (0.02, 100)):
        th = h * np.linalg.norm(om)
        xi = np.eye(3).reshape(-1)
        scheme = RK4Scheme(F, h)
        for _ in range(N):
            xi = scheme.step(xi, om)
        want = np.sqrt(2) * abs((1 - th**6 / 72 + th**8 / 576) ** N - 1)
        assert float(space.defect(xi)) == pytest.approx(want, rel=1e-8)


def test_rk4_defect_grows_like_h4_for_a_varying_rate():
    """The free rigid body (R, ω), Ṙ = Rω̂, Jω̇ = Jω × ω with J = diag(1, 2, 3): ω varies, the
    defect of RK4 over [0, 4] is O(h⁴) (fitted slope ≈ 4); Euler's O(h)."""
    J = sp.diag(1, 2, 3)
    W = sp.Matrix(W_SYMS)
    field = list(sp.Matrix(3, 3, R_SYMS) * hat(W_SYMS)) + list(J.inv() * (J * W).cross(W))
    u = sp.symbols("u1:2")
    F = VectorFunction([R_SYMS + W_SYMS, u], field, name="F")
    space = StateSpace(R_SYMS + W_SYMS, [Manifold("SO3", R_SYMS)])
    x0 = np.r_[np.eye(3).reshape(-1), 1.0, 0.5, 2.0]
    slopes = {}
    for cls, hs in ((RK4Scheme, (0.02, 0.01, 0.005)), (EulerScheme, (0.004, 0.002, 0.001))):
        points = []
        for h in hs:
            scheme, x = cls(F, h), x0.copy()
            for _ in range(int(round(4 / h))):
                x = scheme.step(x, np.zeros(1))
            points.append((h, float(space.defect(x))))
        slopes[cls.name] = fit_growth(points)
    assert slopes["rk4"] == pytest.approx(4.0, abs=0.25)
    assert slopes["euler"] == pytest.approx(1.0, abs=0.1)


def test_fit_growth_leaves_out_rounding():
    hs = [0.1, 0.05, 0.025, 0.0125]
    assert fit_growth([(h, 3.0 * h) for h in hs]) == pytest.approx(1.0, abs=1e-12)
    assert fit_growth([(0.1, 1e-6), (0.05, 3e-8), (0.025, 5e-14), (0.0125, 8e-14)]) == pytest.approx(
        np.log2(1e-6 / 3e-8), abs=1e-12
    )  # the two points at rounding are left out
    assert fit_growth([(0.1, 1e-14), (0.05, 2e-14)]) is None
    assert fit_growth([(0.1, None), (0.05, 1e-3)]) is None


# -- the comparison on the unicycle with its heading on S¹ ---------------------------------


def _study(path: Path, levels: int = 3):
    problem = fd.load(path)
    vc, model, _, _ = prepare(problem, allow_unstable=True)
    return problem, model, compare(problem, vc, model, levels=levels)


@pytest.fixture(scope="module")
def unicycle():
    return _study(EXAMPLES / "unicycle_s1.toml")


@pytest.fixture(scope="module")
def unicycle_varying_rate(tmp_path_factory):
    """The same unicycle tracking a circle at a varying angular rate 0.5 + 0.3 cos t, over
    5 s: RK4's defect then grows like h⁴, not h⁵."""
    text = (EXAMPLES / "unicycle_s1.toml").read_text()
    text = text.replace(
        'flat_outputs = ["cos(0.5*t)", "sin(0.5*t)"]',
        'flat_outputs = ["cos(0.5*t + 0.3*sin(t))", "sin(0.5*t + 0.3*sin(t))"]',
    ).replace("horizon = 20.0", "horizon = 5.0")
    assert "0.3*sin(t)" in text and "horizon = 5.0" in text
    path = tmp_path_factory.mktemp("varying") / "unicycle_varying.toml"
    path.write_text(text)
    return _study(path, levels=4)


def test_compare_on_a_manifold_model_adds_lie_euler(unicycle):
    _, model, res = unicycle
    assert [n for n, _, _ in scheme_table(model)] == [n for n, _, _ in SCHEMES] + ["lie-euler"]
    assert list(res) == [n for n, _, _ in SCHEMES] + ["lie-euler"]
    le = res["lie-euler"]
    assert le.order == pytest.approx(1.0, abs=0.1)
    assert le.tracking_complete


def test_defect_column_flat_and_lie_euler_at_rounding_euler_and_rk4_drift(unicycle):
    _, _, res = unicycle
    for name in ("flat-alpha-0", "flat-alpha-0.5", "flat-alpha-1", "flat-exact", "lie-euler"):
        d = res[name].defect
        assert d.max is not None and d.max <= 1e-13, name
        assert d.slope_h is None  # nothing above rounding to fit
    assert res["euler"].defect.max > 1e-8
    assert res["rk4"].defect.max > 1e-13
    # the closed loop: the flat schemes' predictions are on S¹ to rounding (Φ⁻¹ rebuilds the
    # heading, whatever the plant state a reset gave it); Euler's are not
    for name in ("flat-alpha-0", "flat-exact"):
        assert res[name].defect.tracking <= 1e-13
    assert res["euler"].defect.tracking > 1e-8
    # between resets the flat and Lie–Euler steps add nothing above rounding; Euler's add ~h²ω² per step
    for name in ("flat-alpha-0", "flat-exact", "lie-euler"):
        assert res[name].defect.tracking_growth <= 1e-13, name
    assert res["euler"].defect.tracking_growth > 1e-8
    # Lie–Euler's predictions carry the plant's drift the resets hand it: R·Q has R's defect
    le = res["lie-euler"].defect
    assert le.tracking <= le.tracking_plant + 1e-13
    assert le.tracking_plant < 1e-10  # the plant (DOP853) stays on S¹ to its tolerance


def test_defect_growth_slopes_on_the_circle(unicycle):
    """Euler: T·h·ω² (slope 1 in h and in t). RK4 on the circle (a constant heading rate
    ω = 0.5 rad/s): |P(iθ)|² − 1 = −θ⁶/72 + …, slope 5 in h."""
    _, _, res = unicycle
    eu, rk = res["euler"].defect, res["rk4"].defect
    assert eu.slope_h == pytest.approx(1.0, abs=0.1)
    assert eu.slope_t == pytest.approx(1.0, abs=0.1)
    assert rk.slope_h == pytest.approx(5.0, abs=0.3)
    # Euler's defect on S¹ under a constant rate: |q_N| = (1 + h²ω²)^(N/2) — at T = 20 s, h = 0.05
    h, d, _ = eu.by_h[0]
    assert d == pytest.approx((1 + h**2 * 0.25) ** (20 / h / 2) - 1, rel=0.05)


def test_rk4_defect_slope_near_4_for_a_varying_rate(unicycle_varying_rate):
    _, _, res = unicycle_varying_rate
    assert res["euler"].defect.slope_h == pytest.approx(1.0, abs=0.1)
    assert res["rk4"].defect.slope_h == pytest.approx(4.0, abs=0.35)
    assert max(res[n].defect.max for n in ("flat-alpha-0", "flat-exact", "lie-euler")) <= 1e-13


def test_outputs_carry_the_defect(unicycle, tmp_path):
    problem, _, res = unicycle
    data = write_comparison(tmp_path, problem.name, res, {"h": problem.h}, ["px", "py"])
    on_disk = json.loads((tmp_path / "compare.json").read_text())
    assert on_disk == json.loads(json.dumps(data))
    for s in on_disk["schemes"]:
        md = s["manifold_defect"]
        assert md["max"] == res[s["scheme"]].defect.max
        assert len(md["by_h"]) == 3 and len(md["by_t_at_h"]) == 5
        assert md["det_max"] is None  # S¹ has no determinant
    assert (tmp_path / "defect.png").stat().st_size > 0
    table = markdown_table(res)
    assert "max \\|‖q‖ − 1\\| (open loop)" in table and "fitted slope in h" in table
    header = table.splitlines()[0]
    rows = [line for line in table.splitlines() if line.startswith("| flat-") or line.startswith("| lie-")]
    assert all(r.count(" | ") == header.count(" | ") for r in rows)  # the escaped pipes split no cell
    csv = comparison_csv(res)
    assert "defect_max" in csv.splitlines()[0] and "defect_slope_h" in csv.splitlines()[0]


def test_euclidean_models_keep_their_scheme_list():
    from flatdisc.cli import bundled_example

    _, model, _, _ = prepare(fd.load(bundled_example("seed")))
    assert scheme_table(model) is SCHEMES
    assert "manifold_defect" not in SchemeResult("euler", 1).as_dict()


def test_manifold_verdicts_decide_or_say_why(monkeypatch):
    from flatdisc.api._compare import manifold_verdicts

    manifold_report = pytest.importorskip("flatdisc.analysis.manifold_report")

    problem = fd.load(EXAMPLES / "unicycle_s1.toml")
    vc, _, _, _ = prepare(problem, allow_unstable=True)
    verdict = manifold_verdicts(problem, vc)
    flat, detail = verdict("flat-alpha-0")
    assert flat is True or detail["decision"] == "not decided"

    def broken(*args, **kwargs):
        raise fd.ConfigError("no chart today")

    monkeypatch.setattr(manifold_report, "discretize_manifold", broken, raising=False)
    flat, detail = manifold_verdicts(problem, vc)("lie-euler")
    assert flat is None and detail == {"decision": "not decided", "reason": "ConfigError: no chart today"}


@pytest.mark.slow
def test_cli_compare_on_the_unicycle(capsys, tmp_path):
    from flatdisc.cli import main

    code = main(["compare", str(EXAMPLES / "unicycle_s1.toml"), "--out", str(tmp_path), "--levels", "2", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    data = json.loads(out)
    names = [s["scheme"] for s in data["schemes"]]
    assert names[-1] == "lie-euler"
    by = {s["scheme"]: s for s in data["schemes"]}
    assert by["flat-exact"]["manifold_defect"]["max"] <= 1e-13
    assert by["euler"]["manifold_defect"]["max"] > 1e-8
    assert "manifold_defect_measured_on" in data
    for s in data["schemes"]:  # a verdict, or the reason there is none
        assert s["flat"] is not None or s["flatness_test"].get("decision") == "not decided"


@pytest.mark.slow
def test_quadrotor_defects():
    """The quadrotor on SO(3) (two levels of h): the flat schemes and Lie–Euler at rounding,
    ambient Euler drifting with slope 1 in h."""
    _, _, res = _study(EXAMPLES / "quadrotor.toml", levels=2)
    for name in ("flat-alpha-0", "flat-alpha-0.5", "flat-alpha-1", "flat-exact", "lie-euler"):
        assert res[name].defect.max <= 1e-13 and res[name].defect.det_max <= 1e-13, name
    eu = res["euler"].defect
    assert eu.max > 1e-8 and eu.det_max > 1e-8
    assert eu.slope_h == pytest.approx(1.0, abs=0.1)
