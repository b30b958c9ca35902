"""The two classical flat systems whose certificate check needs sin² + cos² = 1
(CATALOG §6): the planar crane with hoisting and the kinematic car with one trailer.
Each verifies symbolically, has the expected chains and flat outputs, and a short
closed-loop run from a perturbed initial state converges to its reference."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.studies.experiment import run_experiment, summary


def _names(problem):
    return {str(s): s for s in (*problem.system.states, *problem.system.parameters)}


@pytest.fixture(scope="module")
def crane():
    problem = fd.load(bundled_example("crane"))
    return problem, fd.verify(problem.system, problem.certificate)


@pytest.fixture(scope="module")
def trailer():
    problem = fd.load(bundled_example("trailer"))
    return problem, fd.verify(problem.system, problem.certificate)


def test_crane_verifies_with_the_load_position_as_flat_output(crane):
    crane, vc = crane
    assert vc.kappa == (4, 4) and vc.method == "symbolic"
    s = _names(crane)
    want = (s["D"] + s["R"] * sp.sin(s["th"]), s["R"] * sp.cos(s["th"]))
    assert [sp.simplify(a - b) for a, b in zip(vc.flat_outputs, want, strict=True)] == [0, 0]
    # the Brunovsky pair: z1' = z2, …, z4' = w1 and z5' = z6, …, z8' = w2
    A, B = vc.numeric_AB()
    assert np.array_equal(A, np.diag([1, 1, 1, 0, 1, 1, 1], k=1)) and B[3, 0] == 1 and B[7, 1] == 1
    assert {str(c) for c in vc.chart_boundary} >= {"k1", "cos(th)"}


def test_trailer_verifies_with_the_trailer_axle_as_flat_output(trailer):
    trailer, vc = trailer
    assert vc.kappa == (3, 3) and vc.method == "symbolic"
    s = _names(trailer)
    want = (s["x"] - s["d1"] * sp.cos(s["th1"]), s["y"] - s["d1"] * sp.sin(s["th1"]))
    assert [sp.simplify(a - b) for a, b in zip(vc.flat_outputs, want, strict=True)] == [0, 0]
    assert set(vc.chart_boundary) == {trailer.certificate.compensator_states[0], sp.cos(s["th0"] - s["th1"])}


def test_certificates_reproduce_the_physics(crane, trailer):
    """Crane: along the closed loop the load accelerates as (−k1 sin θ, g − k1 cos θ), k1 the
    rope force per unit mass. Trailer: the axle moves as P' = s (cos θ1, sin θ1)."""
    problem, vc = crane
    s = _names(problem)
    k1 = problem.certificate.compensator_states[0]
    for flat, acc in zip(vc.flat_outputs, (-k1 * sp.sin(s["th"]), s["g"] - k1 * sp.cos(s["th"])), strict=True):
        vel = (sp.Matrix([flat]).jacobian(vc.xi) * sp.Matrix(vc.F))[0]
        second = (sp.Matrix([vel]).jacobian(vc.xi) * sp.Matrix(vc.F))[0]
        assert sp.simplify(sp.expand_trig(second - acc)) == 0
    problem, tr = trailer
    t = _names(problem)
    speed = problem.certificate.compensator_states[0]
    for flat, vel in zip(tr.flat_outputs, (speed * sp.cos(t["th1"]), speed * sp.sin(t["th1"])), strict=True):
        got = (sp.Matrix([flat]).jacobian(tr.xi) * sp.Matrix(tr.F))[0]
        assert sp.simplify(sp.expand_trig(got - vel)) == 0


@pytest.mark.slow
@pytest.mark.parametrize("name,horizon", [("crane", 6.0), ("trailer", 8.0)])
def test_short_run_converges(name, horizon):
    problem = fd.load(bundled_example(name))
    problem = dataclasses.replace(problem, simulation=dataclasses.replace(problem.simulation, horizon=horizon))
    s = summary(run_experiment(problem, progress=False))
    assert s["complete"], s.get("error")
    assert s["flatness_residual_max"] <= 1e-10
    assert s["spectral_radius"] < 1
    # the initial offsets (5 cm for the crane, 14 cm for the trailer) are reduced 25-fold or more
    assert max(s["tracking_error_final"]) < 2e-3
    assert s["verdict"] == "converged"
