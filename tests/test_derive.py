"""Deriving certificates from flat outputs (dynamic extension), verified before use."""

from __future__ import annotations

import json

import numpy as np
import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.certificate.derive import derive
from flatdisc.cli import bundled_example
from flatdisc.config import from_dict
from flatdisc.studies.experiment import run_experiment, summary

from .conftest import PVTOL, UNICYCLE


def test_seed_from_its_flat_outputs(seed_problem):
    x1, x2, x3, x4 = seed_problem.system.states
    d = derive(seed_problem.system, [x1 - x2**2, x4])
    assert d.chains == (3, 2) and d.prolongations == 1
    vc = d.certificate
    assert vc.kappa == (3, 2) and len(vc.certificate.compensator_states) == 1
    (y,) = vc.certificate.compensator_states
    # the compensator is the paper's: y = u2 and the same coordinates
    assert sp.simplify(vc.certificate.feedback[1] - y) == 0
    assert [
        sp.expand(a - b.subs(seed_problem.certificate.compensator_states[0], y))
        for a, b in zip(vc.phi, seed_problem.certificate.coordinates)
    ] == [0] * 5


def test_derived_run_matches_the_hand_written_certificate(seed_problem):
    derived = fd.load(bundled_example("seed_flat_outputs"))
    assert derived.derived
    a = summary(run_experiment(derived, progress=False))
    b = summary(run_experiment(seed_problem, progress=False))
    for key in ("relative_error_max", "tracking_error_final", "tracking_error_rms", "flatness_residual_max"):
        assert np.allclose(a[key], b[key], rtol=1e-6, atol=1e-12), key
    assert np.allclose(a["closed_loop_eigenvalues"], b["closed_loop_eigenvalues"])


def test_diwold_is_static(diwold_problem):
    x1, x2 = diwold_problem.system.states
    d = derive(diwold_problem.system, [x1 / (1 + x2)])
    assert d.chains == (2,) and d.prolongations == 0
    assert sp.simplify(d.certificate.certificate.feedback[0] - sp.Symbol("v", real=True) / (1 + x2)) == 0


def test_unicycle_from_position():
    problem = from_dict(UNICYCLE)
    px, py, th = problem.system.states
    d = derive(problem.system, [px, py])
    assert d.chains == (2, 2) and d.prolongations == 1
    (y,) = d.certificate.certificate.compensator_states
    assert [str(b) for b in d.certificate.chart_boundary] == [str(y)]


def test_pvtol_with_symbolic_epsilon():
    problem = from_dict({**PVTOL, "parameters": {"eps": "symbolic"}})
    x, z, th = problem.system.states[:3]
    (eps,) = problem.system.parameters
    d = derive(problem.system, [x - eps * sp.sin(th), z + eps * sp.cos(th)])
    assert d.chains == (4, 4) and d.prolongations == 2
    assert eps.is_positive and any(e.has(eps) for e in d.certificate.phi)


def test_non_flat_candidates_are_refused():
    problem = from_dict(UNICYCLE)
    px, py, th = problem.system.states
    with pytest.raises(fd.FlatnessError) as info:
        derive(problem.system, [px, th])
    msg = str(info.value)
    assert "decoupling matrix" in msg and "rank 2" in msg and "(1, 1)" in msg


def test_input_dependent_outputs_are_an_input_error():
    problem = from_dict(UNICYCLE)
    px, py, _ = problem.system.states
    V = problem.system.inputs[0]
    with pytest.raises(fd.ConfigError, match="depends on the inputs"):
        derive(problem.system, [px + V, py])


@pytest.mark.slow
def test_cli_derive_writes_a_config_check_and_run_accept(tmp_path, cli):
    out = tmp_path / "derived.toml"
    code, stdout, err = cli("derive", str(bundled_example("seed_flat_outputs")), "--json", "--write", str(out))
    assert code == 0, err
    rep = json.loads(stdout)
    assert rep["chains"] == [3, 2] and rep["compensator_states"] == ["y"] and rep["verified"]
    code, stdout, err = cli("check", str(out), "--json")
    assert code == 0 and json.loads(stdout)["controllability_indices"] == [3, 2]
    code, stdout, err = cli("run", str(out), "--out", str(tmp_path / "run"), "--json")
    assert code == 0 and json.loads(stdout)["complete"]


def test_cli_refusals(tmp_path, cli):
    text = bundled_example("seed_flat_outputs").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('flat_outputs = ["x1 - x2**2", "x4"]', 'flat_outputs = ["x1", "x4"]'))
    code, _, err = cli("derive", str(bad))
    assert code == 3 and "FlatnessError" in err and "decoupling matrix" in err
    bad.write_text(text.replace('flat_outputs = ["x1 - x2**2", "x4"]', 'flat_outputs = ["x1 + u1", "x4"]'))
    code, _, err = cli("derive", str(bad))
    assert code == 2 and "depends on the inputs" in err
