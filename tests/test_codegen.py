"""Generated numerics of the forms that were printed wrongly (issue 10 §1): a power in a
denominator lost its parentheses (v/x**2 became v/x*x) in the NumPy, scalar and C code.
Each value is compared with SymPy's for the same expression; plus domain errors of the
scalar path, and an end-to-end run of x' = x²·u whose model error is second order in h."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.cli import main
from flatdisc.config import from_dict
from flatdisc.scheme.codegen import VectorFunction

from .test_codegen_property import CC, CModels, call


def scalar_system(dynamics: str, feedback: str, point: float) -> dict:
    """x' = dynamics(x, u), z = x, u = feedback(x, v)."""
    return {
        "name": "scalar",
        "system": {"states": ["x"], "inputs": ["u"], "dynamics": [dynamics], "operating_point": [point]},
        "linearization": {
            "compensator_states": [],
            "new_inputs": ["v"],
            "compensator_dynamics": [],
            "feedback": [feedback],
            "coordinates": ["x"],
        },
        "discretization": {"map": "alpha", "alpha": 0.0, "h": 0.05},
    }


# python-control's kinematic car: θ' = (V/b)·tan δ; flat output the rear axle (x, y),
# the speed s prolonged; δ = atan(b·ω/s) with ω = (w2 cos θ − w1 sin θ)/s
CAR = {
    "name": "kinematic-car",
    "parameters": {"b": 3.0},
    "system": {
        "states": ["x", "y", "th"],
        "inputs": ["V", "delta"],
        "dynamics": ["V*cos(th)", "V*sin(th)", "V/b*tan(delta)"],
        "operating_point": [0.0, 0.0, 0.3, 2.0],
    },
    "linearization": {
        "compensator_states": ["s"],
        "new_inputs": ["w1", "w2"],
        "compensator_dynamics": ["w1*cos(th) + w2*sin(th)"],
        "feedback": ["s", "atan(b*(w2*cos(th) - w1*sin(th))/s**2)"],
        "coordinates": ["x", "s*cos(th)", "y", "s*sin(th)"],
    },
    "discretization": {"map": "alpha", "alpha": 0.0, "h": 0.05},
}

# (config, ξ, v) for each form of the issue
CASES = {
    "v/x**2": (scalar_system("x**2*u", "v/x**2", 2.0), [2.0], [1.0]),
    "v/(x + 2)**3": (scalar_system("(x + 2)**3*u", "v/(x + 2)**3", 0.5), [0.5], [1.0]),
    "v*(x + 4)**-3": (scalar_system("(x + 4)**3*u", "v*(x + 4)**-3", 0.5), [0.5], [-1.5]),
    "v*(3 + cos(x))**3/(2 + sin(x))**2": (
        scalar_system("(2 + sin(x))**2/(3 + cos(x))**3*u", "v*(3 + cos(x))**3/(2 + sin(x))**2", 0.7),
        [0.7],
        [1.0],
    ),
    "kinematic car": (CAR, [0.1, 0.2, 0.3, 2.0], [0.4, 0.7]),
    # π (M_PI is not C99), an integer beyond long long (2**64) and a cube root (C99's cbrt)
    "constants": (
        scalar_system("(1 + x**2/2**64)*(2 + sin(pi*x))*u", "v/((1 + x**2/2**64)*(2 + sin(pi*x)))", 0.3),
        [0.3],
        [2.0],
    ),
    "cube root": (scalar_system("u/x**(1/3)", "v*x**(1/3)", 8.0), [8.0], [1.5]),
}


def sympy_value(vc: fd.VerifiedCertificate, expr: sp.Expr, xi, v) -> float:
    subs = {**dict(zip(vc.xi, xi, strict=True)), **dict(zip(vc.v, v, strict=True))}
    subs = {k: sp.Float(val, precision=53) for k, val in subs.items()}
    return float(expr.subs(vc.system.parameter_values()).evalf(30, subs=subs))


@pytest.fixture(scope="module")
def models():
    out = {}
    for name, (config, xi, v) in CASES.items():
        problem = from_dict(config)
        vc = fd.verify(problem.system, problem.certificate)
        out[name] = (vc, fd.discretize(vc, problem.map, problem.h), np.array(xi), np.array(v))
    return out


def _close(a, b, rel: float = 1e-12) -> bool:
    return bool(np.all(np.abs(np.asarray(a) - np.asarray(b)) <= rel * np.abs(np.asarray(b)) + 1e-300))


@pytest.mark.parametrize("name", list(CASES))
def test_feedback_equals_sympy(models, name):
    vc, model, xi, v = models[name]
    want = [sympy_value(vc, e, xi, v) for e in vc.psi]
    assert _close(model.feedback(xi, v), want)  # scalar path
    assert _close(model.feedback(xi[None], v[None])[0], want)  # NumPy path
    assert _close(model.psi_fn(np.stack([xi, xi]), np.stack([v, v])), [want, want])


def test_minimal_case_is_a_quarter(models):
    """u = v/x² at x = 2, v = 1: SymPy's value, which is 1/4 (the code gave 1.0)."""
    vc, model, xi, v = models["v/x**2"]
    assert sympy_value(vc, vc.psi[0], xi, v) == 0.25
    assert model.feedback(xi, v)[0] == 0.25


def test_car_jacobian_equals_sympy(models):
    """DΦ of the car's coordinates (x, s cos θ, y, s sin θ), both paths."""
    vc, model, xi, v = models["kinematic car"]
    D = sp.Matrix(vc.phi).jacobian(vc.xi)
    want = [sympy_value(vc, e, xi, v) for e in D]
    assert _close(model.jacobian(xi).reshape(-1), want)
    assert _close(model.jacobian(xi[None]).reshape(-1), want)


def test_cube_root_of_a_negative_number_is_not_real(models):
    """SymPy's x^(1/3) is the principal (complex) root for x < 0: the feedback there is
    refused (not a real number), not replaced by the real cube root."""
    vc, model, _, v = models["cube root"]
    assert not sp.sympify(vc.psi[0]).subs({vc.xi[0]: -8, vc.v[0]: 1}).is_real
    with pytest.raises(fd.ChartError):
        model.feedback(np.array([-8.0]), v)


@pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
def test_c_export_of_each_case_equals_sympy(models, tmp_path):
    names = list(CASES)
    lib = CModels([models[n][1] for n in names], tmp_path)
    for k, name in enumerate(names):
        vc, model, xi, v = models[name]
        feedback = lib.fn(k, "flatdisc_feedback", 3, True)
        code, u = call(feedback, model.n_u, xi, v)
        assert code == 0, name
        assert _close(u, [sympy_value(vc, e, xi, v) for e in vc.psi]), name
        jac = lib.fn(k, "flatdisc_phi_jacobian", 2, False)
        _, J = call(jac, model.n_xi**2, xi)
        assert _close(J, [sympy_value(vc, e, xi, v) for e in sp.Matrix(vc.phi).jacobian(vc.xi)]), name
    # the cube root of a negative number: an error code, the output untouched
    k = names.index("cube root")
    code, u = call(lib.fn(k, "flatdisc_feedback", 3, True), 1, np.array([-8.0]), np.array([1.5]))
    assert code != 0 and u[0] == 12345.0


X = fd.symbols(["x"])[0]


@pytest.mark.parametrize(
    ("expr", "x"),
    [
        (sp.log(X), -1.0),
        (sp.sqrt(X), -1.0),
        (1 / sp.sqrt(X), -1.0),
        (sp.asin(X), 2.0),
        (sp.acos(X), -2.0),
        (1 / X, 0.0),
        (X**-2, 0.0),
        (X ** sp.Rational(3, 2), -1.0),
        (X ** sp.Rational(1, 3), -8.0),
        (sp.exp(X), 1000.0),
    ],
    ids=str,
)
def test_scalar_path_gives_way_on_domain_errors(expr, x):
    """Where the math code raises or turns complex, ``scalar`` returns None and the call
    falls back to the array path, which gives NaN or ±inf like NumPy; elsewhere both
    equal SymPy's value."""
    f = VectorFunction([[X]], [expr])
    assert f.scalar([x]) is None
    out = f(np.array([x]))
    assert out.shape == (1,) and not np.isfinite(out[0])
    y = 0.37  # inside every domain
    want = float(expr.evalf(30, subs={X: sp.Float(y, precision=53)}))
    assert _close(f.scalar([y]), [want]) and _close(f(np.array([[y]]))[0], [want])


def test_floats_are_printed_exactly():
    """A double in an expression keeps all its digits (repr), in both paths."""
    c = 0.1 + 0.2  # 0.30000000000000004
    f = VectorFunction([[X]], [sp.Float(c) * X + sp.Float(1 / 3)])
    assert f.scalar([1.0]) == (c + 1 / 3,)
    assert f(np.array([[1.0]]))[0, 0] == c + 1 / 3


@pytest.mark.slow
def test_run_end_to_end_model_error_is_second_order(tmp_path, capsys):
    """`flatdisc run` on x' = x²·u with u = v/x² (the issue's minimal case): the model
    predicts the plant (held u, RK45) with a one-step error O(h²) — halving h divides it
    by about 4 — and the loop tracks; before the fix the relative model error was ~100 %."""
    errors = {}
    for h in (0.04, 0.02):
        config = tmp_path / f"xsq-{h}.toml"
        config.write_text(
            'name = "x-squared-u"\n[system]\nstates = ["x"]\ninputs = ["u"]\ndynamics = ["x**2*u"]\n'
            'operating_point = [2.0]\n[linearization]\ncompensator_states = []\nnew_inputs = ["v"]\n'
            'compensator_dynamics = []\nfeedback = ["v/x**2"]\ncoordinates = ["x"]\n'
            f'[discretization]\nmap = "alpha"\nalpha = 0.0\nh = {h}\n'
            '[reference]\nflat_outputs = ["2 + 0.5*sin(t)"]\n[controller]\npoles = [0.8]\n'
            "[simulation]\nhorizon = 2.0\ninitial_state = [2.0]\ninitial_compensator = []\nreset_every = 1\n"
        )
        out = tmp_path / f"out-{h}"
        assert main(["run", str(config), "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["steps_completed"] == summary["steps"]
        errors[h] = summary["model_error_max_abs"]
        assert summary["relative_error_max"] < 0.01
    capsys.readouterr()
    ratio = errors[0.04] / errors[0.02]
    assert math.isfinite(ratio) and 3.0 < ratio < 5.0, errors
