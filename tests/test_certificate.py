"""Certificate verification: the identity DΦ·F = AΦ + Bv, A and B, chains, flat
outputs, chart boundary; refusals that name the failing components."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.certificate.linear import controllability_indices, flat_structure

from .helpers import brunovsky, same_expressions


def test_seed_certificate(seed_vc):
    A, B = brunovsky((3, 2))
    assert np.array_equal(np.array(seed_vc.A, dtype=float), A)
    assert np.array_equal(np.array(seed_vc.B, dtype=float), B)
    assert seed_vc.kappa == (3, 2)
    x1, x2, x3, x4 = seed_vc.system.states
    (y,) = seed_vc.certificate.compensator_states
    assert [sp.expand(a - b) for a, b in zip(seed_vc.flat_outputs, (x1 - x2**2, x4))] == [0, 0]
    assert any(
        sp.expand(c - (1 + x3 - x4 * y)) == 0 or sp.expand(c + (1 + x3 - x4 * y)) == 0 for c in seed_vc.chart_boundary
    )
    assert seed_vc.method == "symbolic"


def test_diwold_certificate(diwold_vc):
    assert diwold_vc.kappa == (2,)
    x1, x2 = diwold_vc.system.states
    assert sp.simplify(diwold_vc.flat_outputs[0] - x1 / (1 + x2)) == 0
    assert [sp.expand(c) for c in diwold_vc.chart_boundary] == [x2 + 1]


def test_changed_coordinate_fails_naming_z1(seed_problem):
    c = seed_problem.certificate
    x1, x2 = seed_problem.system.states[:2]
    bad = dataclasses.replace(c, coordinates=(x1 - 2 * x2**2, *c.coordinates[1:]))
    with pytest.raises(fd.FlatnessError) as info:
        fd.verify(seed_problem.system, bad)
    msg = str(info.value)
    assert "z1 = x1 - 2*x2**2" in msg and "z2" not in msg


def test_paper_printed_feedback_fails_in_z3_and_z5(seed_problem):
    c = seed_problem.certificate
    x1, x2, x3, x4 = seed_problem.system.states
    (y,) = c.compensator_states
    v1, v2 = c.new_inputs
    printed = (y * v1 + v2 - (1 + x3) * y**3) / (1 + x3 - x4 * y)  # seed-paper.tex, two signs flipped
    with pytest.raises(fd.FlatnessError) as info:
        fd.verify(seed_problem.system, dataclasses.replace(c, compensator_dynamics=(printed,)))
    msg = str(info.value)
    assert "z3 = " in msg and "z5 = " in msg and "z1 = " not in msg and "z4 = " not in msg


def test_catalog_unicycle_and_pvtol_verify(unicycle_problem, pvtol_problem):
    uni = fd.verify(unicycle_problem.system, unicycle_problem.certificate)
    assert uni.kappa == (2, 2)
    assert same_expressions(uni.flat_outputs, ["px", "py"])
    assert same_expressions(uni.chart_boundary, ["xi"])
    pv = fd.verify(pvtol_problem.system, pvtol_problem.certificate)
    assert pv.kappa == (4, 4)
    assert "k1" in [str(c) for c in pv.chart_boundary]


def test_symbolic_parameter_is_kept_symbolic(pvtol_problem):
    from flatdisc.config import from_dict
    from tests.conftest import PVTOL

    data = {**PVTOL, "parameters": {"eps": "symbolic"}}
    problem = from_dict(data, source="pvtol-symbolic")
    vc = fd.verify(problem.system, problem.certificate)
    assert vc.kappa == (4, 4)
    eps = next(iter(problem.system.parameters))
    assert eps.is_positive and any(e.has(eps) for e in vc.flat_outputs)
    with pytest.raises(fd.ConfigError, match="symbolic"):
        fd.discretize(vc, problem.map, problem.h)


def test_uncontrollable_pair_is_refused():
    with pytest.raises(fd.FlatnessError, match="not controllable"):
        controllability_indices(np.zeros((2, 2)), np.array([[1.0], [0.0]]))


@pytest.mark.parametrize("kappa", [(1,), (3,), (3, 2), (2, 2, 1), (4, 1, 3)])
def test_controllability_indices_of_brunovsky_forms(kappa):
    A, B = brunovsky(kappa)
    s = flat_structure(A, B)
    assert s.kappa == kappa
    heads = np.cumsum((0, *kappa[:-1]))
    assert np.allclose(s.L, np.eye(sum(kappa))[heads])


def test_flat_structure_is_invariant_under_a_change_of_basis():
    rng = np.random.default_rng(3)
    A, B = brunovsky((3, 2))
    T = rng.normal(size=(5, 5)) + 3 * np.eye(5)
    s = flat_structure(T @ A @ np.linalg.inv(T), T @ B)
    assert s.kappa == (3, 2)
    # the flat outputs of the transformed pair are those of the original, up to scale
    rows = s.L @ T
    heads = np.eye(5)[[0, 3]]
    for r, e in zip(rows, heads):
        assert np.allclose(r / r[np.argmax(np.abs(e))], e, atol=1e-10)
