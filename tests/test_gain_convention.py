"""python-control's gain convention: a gain K_c of u = u_d − K_c(x − x_d) from ``control.place``
or ``control.dlqr``, passed as is, gives flatdisc's K = −K_c and the same closed loop."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from flatdisc.cli import bundled_example
from flatdisc.config import from_dict
from flatdisc.control.controller import TrackingController
from flatdisc.control.gain import closed_loop_eigenvalues, tracking_gain
from flatdisc.control.reference import discrete_reference
from flatdisc.control.spec import ControllerSpec
from flatdisc.errors import ConfigError
from flatdisc.studies.experiment import prepare, run_experiment

control = pytest.importorskip("control")

POLES = [0.8, 0.82, 0.84, complex(0.86, 0.05), complex(0.86, -0.05)]
Q, R = np.diag([1.0, 2.0, 3.0, 4.0, 5.0]), np.diag([0.5, 2.0])


@pytest.fixture(scope="module")
def seed_data() -> dict:
    with open(bundled_example("seed"), "rb") as fh:
        data = tomllib.load(fh)
    data["simulation"]["horizon"] = 1.0  # 20 steps: the loop is compared sample by sample
    return data


def _with_controller(data: dict, controller: dict):
    new = copy.deepcopy(data)
    new["controller"] = controller
    return from_dict(new, source="seed")


def _AB(problem):
    _, model, _, _ = prepare(problem, allow_unstable=True)
    return model.linear.A_h, model.linear.B_h


def test_place_gain_in_python_control_convention_equals_poles(seed_data):
    by_poles = _with_controller(
        seed_data, {"poles": [[p.real, p.imag] if isinstance(p, complex) else p for p in POLES]}
    )
    A_h, B_h = _AB(by_poles)
    Kc = control.place(A_h, B_h, POLES)
    by_gain = _with_controller(seed_data, {"gain": np.asarray(Kc).tolist(), "convention": "python-control"})
    K = tracking_gain(by_gain.controller, A_h, B_h)
    assert np.array_equal(K, -np.asarray(Kc))
    assert np.array_equal(K, tracking_gain(by_poles.controller, A_h, B_h))
    # the eigenvalues of A_h + B_h K are the requested poles (to rounding)
    eig = np.sort_complex(closed_loop_eigenvalues(A_h, B_h, K))
    assert np.allclose(eig, np.sort_complex(np.array(POLES)), atol=1e-10)
    # and the closed loops on the plant are the same, sample by sample
    a, b = run_experiment(by_gain, progress=False), run_experiment(by_poles, progress=False)
    assert np.array_equal(a.result.u, b.result.u) and np.array_equal(a.result.x_plant, b.result.x_plant)


def test_dlqr_gain_in_python_control_convention_equals_lqr(seed_data):
    by_lqr = _with_controller(seed_data, {"lqr": {"Q": Q.tolist(), "R": R.tolist()}})
    A_h, B_h = _AB(by_lqr)
    Kc, S, _ = control.dlqr(A_h, B_h, Q, R)
    by_gain = _with_controller(seed_data, {"gain": np.asarray(Kc).tolist(), "convention": "python-control"})
    K = tracking_gain(by_gain.controller, A_h, B_h)
    assert np.array_equal(K, tracking_gain(by_lqr.controller, A_h, B_h))
    # K_c = (R + BᵀSB)⁻¹ BᵀSA with S the discrete Riccati solution: flatdisc's K is its negative
    assert np.allclose(-K, np.linalg.solve(R + B_h.T @ S @ B_h, B_h.T @ S @ A_h), atol=1e-10)
    a, b = run_experiment(by_gain, progress=False), run_experiment(by_lqr, progress=False)
    assert np.array_equal(a.result.u, b.result.u)


def test_python_api_takes_python_control_results_as_is(seed_data):
    problem = _with_controller(seed_data, {"lqr": {"Q": Q.tolist(), "R": R.tolist()}})
    A_h, B_h = _AB(problem)
    expected = tracking_gain(problem.controller, A_h, B_h)
    # the whole (K, S, E) tuple of dlqr, or its K
    for result in (control.dlqr(A_h, B_h, Q, R), control.dlqr(A_h, B_h, Q, R)[0]):
        spec = ControllerSpec.from_control(result)
        assert spec.convention == "python-control"
        assert np.array_equal(tracking_gain(spec, A_h, B_h), expected)
    Kc = control.place(A_h, B_h, POLES)
    vc, model, _, _ = prepare(problem)
    ref = discrete_reference(model.linear, vc.structure, problem.reference, problem.time, 4)
    ctl = TrackingController.from_control(Kc, ref)
    assert np.array_equal(ctl.K, -np.asarray(Kc)) and np.array_equal(ctl.K_control, np.asarray(Kc))
    z = ref.z[1] + 0.01
    # v = v* + K(z − z*) is python-control's u = u_d − K_c(x − x_d)
    assert np.allclose(ctl.output(1, z), ref.v[1] - np.asarray(Kc) @ (z - ref.z[1]), rtol=0, atol=1e-15)


def test_default_convention_is_flatdisc_and_unknown_ones_are_refused(seed_data):
    K = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]
    problem = _with_controller(seed_data, {"gain": K})
    assert problem.controller.convention == "flatdisc"
    flipped = _with_controller(seed_data, {"gain": K, "convention": "python-control"})
    A_h, B_h = _AB(problem)
    assert np.array_equal(tracking_gain(flipped.controller, A_h, B_h), -tracking_gain(problem.controller, A_h, B_h))
    with pytest.raises(ConfigError, match=r"convention.*'flatdisc', 'python-control'"):
        _with_controller(seed_data, {"gain": K, "convention": "matlab"})
    with pytest.raises(ConfigError, match="'flatdisc', 'python-control'"):
        ControllerSpec(gain=((1.0,),), convention="control")
