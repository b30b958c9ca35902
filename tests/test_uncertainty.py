"""Model–plant mismatch in ``flatdisc sweep`` (the ``[uncertainty]`` table).

The test case is tests/data/double_integrator_gain.toml: x'' = b·u, the controller built for
the nominal b₀ = 1 (u = v/b₀), explicit Euler on the linear side, K = (k1, k2) = (−4, −4),
the model reset to the plant every step. The loop is then the state feedback
u[k] = K x(kh)/b₀ on the exact zero-order-hold discretization of the true plant,

    x((k+1)h) = A_d x(kh) + b B_d u[k],   A_d = [[1, h], [0, 1]],   B_d = (h²/2, h),

so x⁺ = M(g) x with M(g) = A_d + g B_d K, g = b/b₀. Jury's test on λ² − Tλ + D
(T = 2 + g(h²k1/2 + hk2), D = 1 + g(hk2 − h²k1/2)): 1 − T + D = −g h² k1 > 0 ⇔ g > 0,
1 + T + D = 4 + 2 g h k2 > 0 ⇔ g < 2/(h|k2|), and |D| < 1 holds in between: the loop is
stable exactly for 0 < b < 2 b₀/(h|k2|) = 5. With an input delay of one sample the state is
(x, u[k−1]) and the closed-loop matrix [[A_d, g B_d], [K/b₀, 0]]; its interval is found by
bisection on the spectral radius.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.config.uncertainty import Distribution, draw_static, sample_rng
from flatdisc.examples_path import bundled_example
from flatdisc.studies.monte_carlo import wilson_interval

DATA = Path(__file__).parent / "data"
DI = DATA / "double_integrator_gain.toml"
H, K1, K2, B0 = 0.1, -4.0, -4.0, 1.0
AD = np.array([[1.0, H], [0.0, 1.0]])
BD = np.array([H * H / 2, H])
K = np.array([K1, K2])


def _rho(b: float, delay: int) -> float:
    """The spectral radius of the true sampled closed loop (with the delayed input as state)."""
    g = b / B0
    if delay == 0:
        return float(max(abs(np.linalg.eigvals(AD + g * np.outer(BD, K)))))
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2], M[2, :2] = AD, g * BD, K / B0
    return float(max(abs(np.linalg.eigvals(M))))


def _edge(lo: float, hi: float, delay: int) -> float:
    """The gain where the spectral radius crosses 1 between a stable lo and an unstable hi."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rho(mid, delay) < 1 else (lo, mid)
    return 0.5 * (lo + hi)


def _with(problem, **changes):
    return dataclasses.replace(problem, uncertainty=dataclasses.replace(problem.uncertainty, **changes))


@pytest.fixture(scope="module")
def di():
    return fd.load(DI)


def test_hand_interval_is_the_jury_interval():
    """The closed form 0 < b < 2b₀/(h|k2|) is the interval of spectral radius < 1."""
    upper = 2 * B0 / (H * abs(K2))
    assert upper == pytest.approx(5.0)
    assert _edge(4.0, 6.0, 0) == pytest.approx(upper, abs=1e-9)
    assert _rho(-1e-3, 0) > 1 > _rho(1e-3, 0)


def _classified(result, delay: int, lower: float, upper: float, band: float):
    b = result.parameters["b"]
    converged = np.array(result.verdict) == "converged"
    inside = (b > lower) & (b < upper)
    wrong = converged != inside
    near = np.minimum(abs(b - lower), abs(b - upper)) < band
    return b, converged, inside, wrong, near


def test_mismatch_sweep_finds_the_stability_interval(di):
    """b uniform on [−1, 9]: the sweep's converged samples are those with 0 < b < 5; the
    few misclassified ones (slow decay or growth within the horizon) lie within 0.25 of
    an end."""
    res = fd.sweep(di, samples=400, check=0, progress=False)
    b, converged, inside, wrong, near = _classified(res, 0, 0.0, 5.0, 0.25)
    assert inside.sum() > 100 and (~inside).sum() > 100 and (b < 0).sum() > 10  # both sides of both ends
    assert not (wrong & ~near).any(), b[wrong & ~near]
    assert wrong.sum() <= 0.02 * len(b)
    # the observed boundary: the largest converged b and the smallest diverged b above it
    assert 4.9 < b[converged].max() < 5.1 and 4.95 < b[(~converged) & (b > 2.5)].min() < 5.1
    d = res.to_dict()
    assert d["failure_influence"]["ranking"][0]["quantity"] == "b"
    assert d["verdicts"]["converged"] == converged.sum() == d["success"]["converged"]
    lo, hi = d["success"]["confidence_interval_95"]
    assert lo < converged.mean() < hi
    assert d["uncertainty"]["seed"] == 3  # the table's seed


def test_input_delay_of_one_sample_shrinks_the_interval(di):
    """d = 1: the plant receives u[k − 1]; the interval of the augmented loop is (0, 2.354…)."""
    upper = _edge(1.0, 4.0, 1)
    assert 2.3 < upper < 2.4 and _rho(1e-3, 1) < 1 < _rho(-1e-3, 1)
    problem = _with(di, input_delay=1, parameters=(("b", Distribution("uniform", low=-0.5, high=4.5)),))
    res = fd.sweep(problem, samples=300, check=0, progress=False)
    b, converged, inside, wrong, near = _classified(res, 1, 0.0, upper, 0.2)
    assert inside.sum() > 50 and (b > upper + 0.2).sum() > 50
    assert not (wrong & ~near).any(), b[wrong & ~near]
    # b in (2.354, 5) converges without the delay and diverges with it
    assert (~converged[(b > upper + 0.2) & (b < 4.8)]).all()


def test_delay_and_noise_are_those_of_the_hand_loop(di):
    """The recorded sample's plant states are the recurrence x⁺ = A_d x + b B_d (u[k − d] + w[k]),
    u[k] = K x(kh)/b₀ (u[0] for k < d), w the sample's own noise stream: to rounding."""
    seed, d, std = 11, 2, 0.05
    problem = _with(di, input_delay=d, input_noise=(std,), seed=seed)
    res = fd.sweep(problem, samples=4, check=2, progress=False)
    steps = res.batch.steps
    for i in (0, 1):
        b = res.parameters["b"][i]
        w = std * sample_rng(seed, i, 1).standard_normal((steps, 1))[:, 0]
        x = np.array(res.x0[i], dtype=float)
        us, xs = [], [x]
        for k in range(min(steps, res.batch.steps_completed[i])):
            us.append(K @ x / B0)
            held = us[k - d] if k >= d else us[0]
            x = AD @ x + b * BD * (held + w[k])
            xs.append(x)
        traj = res.batch.trajectories[i]
        np.testing.assert_allclose(traj, np.array(xs)[: len(traj)], rtol=1e-9, atol=1e-9)


def test_nominal_parameters_reproduce_run():
    """A plant whose parameters are drawn at their nominal values (zero width, std 0) and
    initial state radius 0 is the plant of `run`: the same trajectory and tracking errors
    to rounding (PVTOL, ε a parameter; RK4 plant with run's substeps)."""
    problem = fd.load(bundled_example("pvtol"))
    sim = dataclasses.replace(problem.simulation, integrator="rk4", substeps=8, horizon=5.0)
    eps = dict((p.name, v) for p, v in problem.system.parameters.items())["eps"]
    table = {"parameters": {"eps": {"mean": eps, "std": 0.0}}, "initial_state": {"radius": 0.0}}
    problem = dataclasses.replace(problem, simulation=sim)
    run = fd.run(problem, progress=False)
    res = fd.sweep(problem, samples=3, substeps=8, check=1, progress=False, uncertainty=table)
    rs = run.to_dict()
    assert res.parameters["eps"].tolist() == [eps] * 3
    for i in range(3):
        np.testing.assert_allclose(res.tracking_error_final[i], rs["tracking_error_final"], rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(res.tracking_error_max[i], rs["tracking_error_max"], rtol=1e-9, atol=1e-13)
        assert res.verdict[i] == rs["verdict"] == "converged"
    np.testing.assert_allclose(res.batch.trajectories[0], run.closed_loop.x_plant, rtol=1e-10, atol=1e-12)


def test_draws_do_not_depend_on_chunking(di):
    """The same seed gives the same per-sample results, bit for bit, for chunk sizes 3, 7
    and the default, with parameters, initial states, a delay and input noise drawn; and
    sample i's draws do not depend on the number of samples."""
    problem = _with(
        di,
        input_delay=1,
        input_noise=(0.02,),
        parameters=(("b", Distribution("truncated_normal", mean=2.0, std=1.5, low=0.1, high=6.0)),),
        initial_state=None,
    )
    runs = [fd.sweep(problem, samples=23, radius=0.1, check=0, progress=False, chunk_size=c) for c in (3, 7, 8192)]
    first = runs[0]
    for other in runs[1:]:
        assert other.verdict == first.verdict and other.status == first.status
        for key in ("tracking_error_final", "tracking_error_max", "relative_error_max", "x0"):
            assert np.array_equal(getattr(other, key), getattr(first, key)), key
        assert np.array_equal(other.parameters["b"], first.parameters["b"])
        assert _without_residual(other.table()) == _without_residual(first.table())
    more = fd.sweep(problem, samples=30, radius=0.1, check=0, progress=False, chunk_size=7)
    assert np.array_equal(more.parameters["b"][:23], first.parameters["b"])
    assert np.array_equal(more.tracking_error_max[:23], first.tracking_error_max)
    assert len(set(first.verdict)) == 2  # both outcomes occur: the comparison is not vacuous


def _without_residual(table: str) -> list[list[str]]:
    """sweep.csv without its flatness residual column: the one figure that a sample left
    running alone in its chunk (after the others stopped) computes with (1, ·) products, which
    may round differently (simulation/sweep.py's docstring)."""
    rows = [line.split(",") for line in table.splitlines()]
    j = rows[0].index("flatness_residual_max")
    return [r[:j] + r[j + 1 :] for r in rows]


def test_distributions():
    """Uniform, normal and truncated normal draws: support and moments; std 0 is the mean."""
    rng = np.random.default_rng(0)
    tn = Distribution("truncated_normal", mean=1.0, std=1.0, low=1.5, high=2.0)  # both ends above the mean
    vals = np.array([tn.draw(rng) for _ in range(4000)])
    assert vals.min() >= 1.5 and vals.max() <= 2.0
    # the mean of N(1, 1) truncated to [1.5, 2]: μ + σ(φ(a) − φ(b))/(Φ(b) − Φ(a)), a = 0.5, b = 1
    from scipy.stats import norm

    expect = 1.0 + (norm.pdf(0.5) - norm.pdf(1.0)) / (norm.cdf(1.0) - norm.cdf(0.5))
    assert vals.mean() == pytest.approx(expect, abs=0.01)
    nv = np.array([Distribution("normal", mean=2.0, std=0.5).draw(rng) for _ in range(4000)])
    assert nv.mean() == pytest.approx(2.0, abs=0.05) and nv.std() == pytest.approx(0.5, abs=0.05)
    assert Distribution("normal", mean=2.0, std=0.0).draw(rng) == 2.0
    assert Distribution("uniform", low=3.0, high=3.0).draw(rng) == 3.0


def test_wilson_interval_closed_forms():
    """k = 0: [0, z²/(n + z²)]; k = n: [n/(n + z²), 1]; symmetric about ½ for k = n/2."""
    z2 = 1.959963984540054**2
    assert wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)))
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + z2), 1.0))
    lo, hi = wilson_interval(50, 100)
    assert lo + hi == pytest.approx(1.0) and hi - lo == pytest.approx(2 * 1.959963984540054 * 0.5 / np.sqrt(100 + z2))


def test_static_draws_are_per_index(di):
    """draw_static of the indices (5, 2) is rows 5 and 2 of the draw of range(8)."""
    spec = di.uncertainty
    p, x0, y0 = draw_static(spec, 4, range(8), [1.0, 0.0], [], 0.1)
    q, x1, _ = draw_static(spec, 4, [5, 2], [1.0, 0.0], [], 0.1)
    assert np.array_equal(q, p[[5, 2]]) and np.array_equal(x1, x0[[5, 2]]) and y0.shape == (8, 0)


BAD = [
    ({"parameters": {"c": {"low": 0, "high": 1}}}, r"\[uncertainty.parameters\] c: unknown parameter"),
    ({"parameters": {"b": {"low": 2, "high": 1}}}, r"\[uncertainty.parameters\] b: low 2 exceeds high 1"),
    ({"parameters": {"b": {"mean": 1, "std": -0.1}}}, r"\[uncertainty.parameters\] b: std must be non-negative"),
    ({"parameters": {"b": {"mean": 1}}}, r"\[uncertainty.parameters\] b: keys \['mean'\] name no distribution"),
    ({"parameters": {"b": {"mean": 1, "sd": 1}}}, r"\[uncertainty.parameters\] b: unknown key 'sd'"),
    ({"parameters": {"b": {"low": 0, "high": "1"}}}, r"\[uncertainty.parameters\] b: high must be a finite number"),
    ({"parameters": {"b": "wide"}}, r"\[uncertainty.parameters\] b: expected a number or a table"),
    (
        {"parameters": {"b": {"mean": 3, "std": 0, "low": 0, "high": 1}}},
        r"\[uncertainty.parameters\] b: std 0 puts every draw at the mean 3",
    ),
    ({"input_delay": 1.5}, r"\[uncertainty\] input_delay: expected a non-negative integer"),
    ({"input_delay": -1}, r"\[uncertainty\] input_delay: expected a non-negative integer"),
    ({"input_delay": True}, r"\[uncertainty\] input_delay: expected a non-negative integer"),
    ({"input_noise": [0.1, 0.2]}, r"\[uncertainty\] input_noise: has 2 entries, expected 1"),
    ({"input_noise": [-0.1]}, r"\[uncertainty\] input_noise: std must be non-negative"),
    ({"seed": -3}, r"\[uncertainty\] seed: expected a non-negative integer"),
    ({"delay": 1}, r"\[uncertainty\] delay: unknown key"),
    ({"initial_state": {"x3": {"low": 0, "high": 1}}}, r"\[uncertainty.initial_state\] x3: unknown key"),
    ({"initial_state": {"radius": -0.1}}, r"\[uncertainty.initial_state\] radius: must be non-negative"),
    ({"initial_state": {"radius": [0.1]}}, r"\[uncertainty.initial_state\] radius: has 1 entries, expected 2"),
    ({"initial_state": {"x1": {"low": 1, "high": 0}}}, r"\[uncertainty.initial_state\] x1: low 1 exceeds high 0"),
    ({"initial_compensator": {"y": 0.1}}, r"\[uncertainty.initial_compensator\] y: unknown key"),
    ({"parameters": {"b": {"low": 0, "high": 1e400}}}, r"\[uncertainty.parameters\] b"),
    ({"parameters": [1, 2]}, r"\[uncertainty\] parameters: expected a table"),
]


@pytest.mark.parametrize(("table", "match"), BAD)
def test_malformed_uncertainty_is_a_located_config_error(table, match):
    import tomllib

    data = tomllib.loads(DI.read_text())
    data["uncertainty"] = table
    with pytest.raises(fd.ConfigError, match=r"double_integrator_gain\.toml: " + match):
        fd.config.from_dict(data, source=str(DI))


def test_symbolic_parameter_is_refused():
    import tomllib

    data = tomllib.loads(DI.read_text())
    data["parameters"] = {"b": "symbolic"}
    data["uncertainty"] = {"parameters": {"b": {"low": 0.5, "high": 1.5}}}
    with pytest.raises(fd.ConfigError, match=r"\[uncertainty.parameters\] b: the parameter is symbolic"):
        fd.config.from_dict(data, source="cfg")


def test_api_arguments(di, tmp_path):
    """uncertainty=False is the nominal plant; a dict is parsed like the table (its errors
    located at 'uncertainty argument'); the files include failures.png and the drawn columns."""
    nominal = fd.sweep(di, samples=5, check=0, progress=False, uncertainty=False)
    assert nominal.parameters == {} and set(nominal.verdict) == {"converged"}
    with pytest.raises(fd.ConfigError, match=r"uncertainty argument: \[uncertainty.parameters\] q: unknown parameter"):
        fd.sweep(di, samples=5, progress=False, uncertainty={"parameters": {"q": 1.0}})
    res = fd.sweep(di, samples=40, check=0, progress=False, seed=1)
    paths = res.write(tmp_path)
    assert (tmp_path / "failures.png").read_bytes()[:4] == b"\x89PNG" and tmp_path / "failures.png" in paths
    header, first = (tmp_path / "sweep.csv").read_text().splitlines()[:2]
    cols = dict(zip(header.split(","), first.split(","), strict=True))
    assert float(cols["param_b"]) == res.parameters["b"][0] and cols["verdict"] == res.verdict[0]
    assert res.to_dict()["uncertainty"]["seed"] == 1  # seed= wins over the table's


def test_seed_example_delay_and_noise_without_parameters():
    """A table without parameters (the seed example has none): per-sample initial states,
    delay and noise; noise of std 0 and no noise are the same loop."""
    table = {"input_delay": 1, "input_noise": [0.01, 0.01], "initial_state": {"radius": 0.02}}
    res = fd.sweep(None, samples=4, check=1, progress=False, uncertainty=table)
    quiet = fd.sweep(None, samples=4, check=1, progress=False, uncertainty={**table, "input_noise": [0.0, 0.0]})
    without = {k: v for k, v in table.items() if k != "input_noise"}
    none = fd.sweep(None, samples=4, check=0, progress=False, uncertainty=without)
    assert res.parameters == {} and res.batch.parameters.shape == (4, 0)
    assert np.array_equal(res.x0, quiet.x0) and not np.array_equal(res.tracking_error_max, quiet.tracking_error_max)
    acc = res.to_dict()["integrator"]["accuracy"]
    assert acc["same_outcome"] and acc["max_plant_state_difference"] < 1e-6  # RK4 vs solve_ivp, same delay and noise
    assert np.array_equal(none.tracking_error_max, quiet.tracking_error_max)


def test_cli_text_and_no_uncertainty(tmp_path, capsys):
    import json

    from flatdisc import cli

    out = tmp_path / "o"
    assert cli.main(["sweep", str(DI), "--samples", "30", "--check", "0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "success rate" in text and "95% Wilson interval" in text and "failure predicted by: b" in text
    assert (out / "failures.png").exists() and json.loads((out / "sweep.json").read_text())["uncertainty"]["seed"] == 3
    assert cli.main(["sweep", str(DI), "--samples", "5", "--check", "0", "--no-uncertainty", "--out", str(out)]) == 0
    data = json.loads((out / "sweep.json").read_text())
    assert data["uncertainty"] is None and data["verdicts"]["converged"] == 5 and not (out / "failures.png").exists()
    capsys.readouterr()


def test_solve_ivp_plant_takes_the_drawn_parameters(di):
    """integrator="solve_ivp": the per-sample solve_ivp plant with p as arguments gives the
    batched RK4's verdicts (RK4 is exact for x'' = b u with u held) and errors to its tolerance."""
    rk4 = fd.sweep(di, samples=12, check=0, progress=False)
    ivp = fd.sweep(di, samples=12, integrator="solve_ivp", progress=False)
    assert ivp.verdict == rk4.verdict and np.array_equal(ivp.parameters["b"], rk4.parameters["b"])
    ok = np.array(rk4.status) == "complete"
    np.testing.assert_allclose(ivp.tracking_error_max[ok], rk4.tracking_error_max[ok], rtol=1e-7, atol=1e-9)


def test_given_initial_states_with_uncertainty(di):
    """Given initial states: the parameters are still drawn per sample index; an
    [uncertainty] initial_state table with them is refused."""
    states = np.array([[1.0, 0.0], [0.5, 0.0], [0.2, 0.1]])
    with pytest.raises(fd.ConfigError, match="exclude each other"):
        fd.sweep(di, initial_states=states, check=0, progress=False)
    res = fd.sweep(_with(di, initial_state=None), initial_states=states, check=0, progress=False)
    box = fd.sweep(di, samples=3, check=0, progress=False)
    assert np.array_equal(res.x0, states) and np.array_equal(res.parameters["b"], box.parameters["b"])
