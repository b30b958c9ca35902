"""python-control views of the discrete model: the NonlinearIOSystem ξ⁺ = F_h(ξ, v),
η = L_h Φ(ξ) reproduces the model's steps, and ss(A_h, B_h, L_h, 0, dt=h) is its linear pair."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import flatdisc as fd

control = pytest.importorskip("control")

K = 25  # steps


@pytest.fixture(scope="module")
def seed_mid(seed_vc) -> fd.DiscreteModel:
    """Midpoint rule: L_h ≠ L, so the outputs tell the discrete flat outputs apart."""
    return fd.discretize(seed_vc, fd.Alpha(0.5), 0.05)


@pytest.fixture(scope="module")
def unicycle_mid(unicycle_problem) -> fd.DiscreteModel:
    vc = fd.verify(unicycle_problem.system, unicycle_problem.certificate)
    return fd.discretize(vc, fd.Alpha(0.5), 0.05)


CASES = {
    # (model fixture, ξ0, input signal v[k] as a function of k)
    "seed": ("seed_mid", [0.5, 0.2, 0.1, 0.2, 0.0], lambda k: [0.1 * np.cos(0.3 * k), -0.2 + 0.01 * k]),
    "unicycle": ("unicycle_mid", [0.0, 0.0, 0.3, 1.0], lambda k: [0.2 * np.sin(0.2 * k), 0.1]),
}


def _stepped(model: fd.DiscreteModel, xi0, V: np.ndarray) -> np.ndarray:
    """ξ[0 … K] by stepping the model with v[0 … K−1]."""
    xs = [np.asarray(xi0, dtype=float)]
    for k in range(V.shape[0] - 1):
        xs.append(model.step(xs[-1], V[k]))
    return np.array(xs)


@pytest.mark.parametrize("case", sorted(CASES))
def test_nonlinear_response_equals_stepping_the_model(case, request):
    name, xi0, vk = CASES[case]
    model = request.getfixturevalue(name)
    sys_ = model.to_control()
    vc = model.certificate
    assert sys_.isdtime() and sys_.dt == model.h
    assert sys_.state_labels == [str(s) for s in vc.xi]
    assert sys_.input_labels == [str(s) for s in vc.v]
    assert sys_.output_labels == [f"eta{i + 1}" for i in range(model.linear.structure.L.shape[0])]

    T = np.arange(K + 1) * model.h
    V = np.array([vk(k) for k in range(K + 1)])
    resp = control.input_output_response(sys_, T, V.T, np.asarray(xi0, dtype=float))
    xs = _stepped(model, xi0, V)
    np.testing.assert_allclose(resp.states.T, xs, rtol=1e-12, atol=1e-12)
    # the outputs are the discrete flat outputs L_h Φ(ξ[k]) (not the continuous L Φ for α ≠ 0)
    eta = model.discrete_flat_outputs(xs)
    np.testing.assert_allclose(resp.outputs.T, eta, rtol=1e-12, atol=1e-12)
    assert not np.allclose(eta, model.flat_outputs(xs))

    # the same outputs from the linear system started at z[0] = Φ(ξ[0]) (Φ∘F_h = A_h Φ + B_h v)
    lin = control.input_output_response(model.linear_system(), T, V.T, model.phi(np.asarray(xi0, dtype=float)))
    np.testing.assert_allclose(lin.outputs.T, eta, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lin.states.T, model.phi(xs), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("case", sorted(CASES))
def test_linear_system_is_the_discrete_pair(case, request):
    model = request.getfixturevalue(CASES[case][0])
    lin = model.linear_system()
    L_h = model.linear.structure.L
    np.testing.assert_array_equal(lin.A, model.linear.A_h)
    np.testing.assert_array_equal(lin.B, model.linear.B_h)
    np.testing.assert_array_equal(lin.C, L_h)
    np.testing.assert_array_equal(lin.D, np.zeros((L_h.shape[0], model.n_v)))
    assert lin.dt == model.h
    assert lin.input_labels == [str(s) for s in model.certificate.v]
    assert lin.output_labels == model.to_control().output_labels
    assert lin.state_labels == [f"z{i + 1}" for i in range(model.n_xi)]
    # the flat-output map: C z = L_h Φ(ξ) at a point
    xi = np.asarray(CASES[case][1], dtype=float)
    np.testing.assert_allclose(lin.C @ model.phi(xi), model.discrete_flat_outputs(xi), rtol=1e-14, atol=1e-14)
    # LinearScheme.to_control without names: v1 … vm
    assert model.linear.to_control().input_labels == [f"v{i + 1}" for i in range(model.n_v)]


def test_interconnect_by_names_equals_stepping_the_closed_loop(seed_mid):
    """The named signals connect with python-control's ``interconnect``: the model in feedback
    with a static gain v = −G η (η the discrete flat outputs) responds as the loop
    ξ[k+1] = F_h(ξ[k], −G L_h Φ(ξ[k])) stepped by hand."""
    plant = seed_mid.to_control(name="plant")
    assert plant.name == "plant" and seed_mid.linear_system(name="lin").name == "lin"
    G = np.array([[0.3, 0.0], [0.0, 0.2]])
    gain = control.ss([], [], [], -G, dt=seed_mid.h, inputs=plant.output_labels, outputs=plant.input_labels, name="k")
    loop = control.interconnect(
        [plant, gain], inplist=[], outlist=plant.output_labels, inputs=[], outputs=plant.output_labels, dt=seed_mid.h
    )
    xi0 = np.array([0.5, 0.2, 0.1, 0.2, 0.0])
    T = np.arange(K + 1) * seed_mid.h
    resp = control.input_output_response(loop, T, np.zeros((0, K + 1)), xi0)
    xs = [xi0]
    for _ in range(K):
        xs.append(seed_mid.step(xs[-1], -G @ seed_mid.discrete_flat_outputs(xs[-1])))
    np.testing.assert_allclose(resp.outputs.T, seed_mid.discrete_flat_outputs(np.array(xs)), rtol=1e-12, atol=1e-12)


def test_importing_flatdisc_does_not_import_control():
    code = "import sys, flatdisc; print('control' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_readme_interop_example_runs(monkeypatch):
    """README's "python-control interop" example (a plain block, not a doctest) runs and its asserts hold."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    section = readme[readme.index("### python-control interop") :]
    block = re.search(r"```py\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(root)
    exec(compile(block, "README.md[python-control interop]", "exec"), {})
