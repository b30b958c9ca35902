"""Difference flatness of discrete-time systems: the forward-flatness test on systems with
known answers, the all-h certificate, flat-output checks and construction."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import sympy as sp

from flatdisc.analysis import (
    DiscreteSystem,
    analyze_problem,
    check_continuous_flat_output,
    check_discrete_flat_output,
    construct_flat_output,
    discretize_problem,
    forward_flatness,
    step_certificate,
    symbolic_linear_scheme,
)
from flatdisc.analysis.symbolic_linear import symbolic_flat_output_rows
from flatdisc.cli import bundled_example
from flatdisc.config import from_dict, load
from flatdisc.errors import RefusalError
from flatdisc.maps import Alpha, Exact


def symbolic_h(name: str, **changes):
    data = tomllib.loads(bundled_example(name).read_text())
    data["parameters"] = {**data.get("parameters", {}), "h": "symbolic"}
    data["discretization"].pop("h")
    data["discretization"].update(changes)
    return from_dict(data, source=name)


def linear(A, B, name="linear"):
    A, B = sp.Matrix(A), sp.Matrix(B)
    n, m = B.shape
    x = sp.symbols(f"x1:{n + 1}", real=True)
    u = sp.symbols(f"u1:{m + 1}", real=True)
    return DiscreteSystem(x, u, tuple(A * sp.Matrix(x) + B * sp.Matrix(u)), name=name)


def same_function_up_to_reparametrization(a: sp.Expr, b: sp.Expr, states) -> bool:
    """da ∧ db = 0: a is a function of b (checked exactly: the 2 × n Jacobian has rank 1)."""
    J = sp.Matrix([a, b]).jacobian(states)
    return all(sp.simplify(J[:, [i, j]].det()) == 0 for i in range(len(states)) for j in range(i + 1, len(states)))


# --- linear systems -----------------------------------------------------------------


def test_linear_controllable_is_flat_and_sfl_with_controllability_dimensions():
    res = forward_flatness(linear([[1, 1, 0], [0, 1, 1], [0, 0, 1]], [[0], [0], [1]]))
    assert res.flat and res.static_feedback_linearizable
    assert res.dimensions == (1, 2, 3)  # dim span{B, AB, …}
    two = forward_flatness(linear([[0, 1, 0], [0, 0, 0], [1, 0, 2]], [[0, 0], [1, 0], [0, 1]]))
    assert two.flat and two.static_feedback_linearizable and two.dimensions == (2, 3)


def test_linear_uncontrollable_stalls():
    res = forward_flatness(linear([[1, 0], [0, 2]], [[1], [0]]))
    assert not res.flat and not res.static_feedback_linearizable
    assert res.dimensions == (1, 1)  # D_2 = D_1: stalled below n = 2


# --- the acceptance cases -----------------------------------------------------------


@pytest.mark.parametrize("system", ["extended", "original"])
def test_diwold_euler_is_not_flat_for_every_h(system):
    problem = symbolic_h("diwold")
    ds = discretize_problem(problem, "euler", system=system)
    res = forward_flatness(ds)
    assert not res.flat and res.dimensions == (0,)
    assert res.delta_dimensions == (1,) and res.projectable_dimensions == (0,)
    cert = step_certificate(ds, problem.h)
    assert cert is not None and cert.exceptional == ()
    assert "every h > 0" in cert.statement and "not forward flat" in cert.statement
    obstruction = sp.sympify(cert.obstruction, locals={"h": problem.h, **{s.name: s for s in ds.states}})
    assert sp.Poly(sp.numer(sp.together(obstruction)), problem.h).monoms()[-1][0] == 4  # ∝ h⁴


def test_diwold_flat_scheme_symbolic_h():
    problem = symbolic_h("diwold")
    ds = discretize_problem(problem, "flat")
    x1, x2 = ds.states
    h = problem.h
    # the lifted scheme written back in the state: Euler plus an h² correction (CATALOG §2, in v)
    (v,) = ds.inputs
    expected = ((x1 / (1 + x2) + h * x2) * (1 + x2 + h * v), x2 + h * v)
    assert all(sp.simplify(a - b) == 0 for a, b in zip(ds.map, expected, strict=True))
    res = forward_flatness(ds)
    assert res.flat and res.static_feedback_linearizable and res.dimensions == (1, 2)
    built = construct_flat_output(ds, res.dimensions)
    assert built is not None and built.chains == (2,)
    assert same_function_up_to_reparametrization(built.output[0], x1 / (1 + x2), ds.states)
    # γ and the input map reproduce the state and input from the shifts of y
    y = built.output[0]
    step = dict(zip(ds.states, ds.map, strict=True))
    pt = {x1: sp.Rational(3, 10), x2: sp.Rational(1, 5), v: sp.Rational(-2, 7), h: sp.Rational(1, 10)}
    y0 = y.subs(pt)
    y1 = y.subs(step, simultaneous=True).subs(pt)
    y2 = y.subs(step, simultaneous=True).subs(step, simultaneous=True).subs(pt)
    s0, s1, s2 = built.shift_symbols[0]
    vals = {s0: y0, s1: y1, s2: y2, h: pt[h]}
    assert [sp.simplify(g.subs(vals)) for g in built.gamma] == [pt[x1], pt[x2]]
    assert sp.simplify(built.input_map[0].subs(vals)) == pt[v]


def test_implicit_euler_flat_scheme_has_the_shifted_flat_output():
    problem = symbolic_h("diwold", alpha=1.0)
    ds = discretize_problem(problem, "flat")
    x1, x2 = ds.states
    res = forward_flatness(ds)
    assert res.flat and res.static_feedback_linearizable
    (known,) = ds.known_flat_output
    assert sp.simplify(known - (x1 / (1 + x2) - problem.h * x2)) == 0
    assert check_discrete_flat_output(ds, [known]).is_flat_output


def test_seed_schemes(seed_problem, seed_vc):
    flat = forward_flatness(discretize_problem(seed_problem, "flat", vc=seed_vc))
    assert flat.flat and flat.static_feedback_linearizable and flat.dimensions == (2, 4, 5)
    euler_ext = forward_flatness(discretize_problem(seed_problem, "euler", system="extended", vc=seed_vc))
    assert not euler_ext.flat and euler_ext.dimensions == (2, 3, 3)
    assert euler_ext.projectable_dimensions[0] == euler_ext.delta_dimensions[0]  # Δ₀ projectable, Δ₁ not
    euler_orig = forward_flatness(discretize_problem(seed_problem, "euler", system="original", vc=seed_vc))
    assert not euler_orig.flat and euler_orig.dimensions == (1, 2, 2)
    for system in ("extended", "original"):
        rk4 = forward_flatness(discretize_problem(seed_problem, "rk4", system=system, vc=seed_vc))
        assert not rk4.flat and rk4.dimensions == (0,)


def test_discrete_example_is_not_flat():
    x1, x2, x3, u1, u2 = sp.symbols("x1 x2 x3 u1 u2", real=True)
    res = forward_flatness(DiscreteSystem((x1, x2, x3), (u1, u2), (u1, u2, x3 + x1 * u2 + x2 * u1)))
    assert not res.flat and res.dimensions == (0,) and res.projectable_dimensions == (0,)


def test_unicycle_euler_is_flat_but_not_sfl(unicycle_problem):
    ds = discretize_problem(unicycle_problem, "euler", system="original")
    res = forward_flatness(ds)
    assert res.flat and not res.static_feedback_linearizable
    assert res.dimensions == (1, 3) and res.projectable_dimensions == (1, 3) and res.delta_dimensions == (2, 3)
    px, py, th = ds.states
    assert check_discrete_flat_output(ds, [px, py]).is_flat_output
    assert not check_discrete_flat_output(ds, [px, th]).is_flat_output


def test_unicycle_extended_euler_and_flat_scheme_are_sfl(unicycle_problem):
    for scheme in ("euler", "flat"):
        res = forward_flatness(discretize_problem(unicycle_problem, scheme))
        assert res.flat and res.static_feedback_linearizable and res.dimensions == (2, 4)


def test_pvtol_euler_loses_flatness(pvtol_problem):
    res = forward_flatness(discretize_problem(pvtol_problem, "euler", system="original"))
    assert not res.flat and res.dimensions == (0,)


@pytest.mark.slow
def test_rk4_obstruction_below_double_precision_is_resolved():
    # at h = 0.05 RK4 of Diwold's extended system misses flatness by O(h⁵): double precision
    # cannot tell, the 40-digit rerun can
    problem = load(bundled_example("diwold"))
    res = forward_flatness(discretize_problem(problem, "rk4", system="extended"))
    assert not res.flat and res.dimensions == (0,)
    assert res.ranks["arithmetic"].startswith("mpmath")


def test_refuses_dependent_inputs():
    x1, x2, u1, u2 = sp.symbols("x1 x2 u1 u2", real=True)
    with pytest.raises(RefusalError, match="inputs are not independent"):
        forward_flatness(DiscreteSystem((x1, x2), (u1, u2), (x1 + u1 + u2, x2 + 2 * (u1 + u2))))


def test_verdict_does_not_depend_on_the_seed(seed_problem, seed_vc):
    ds = discretize_problem(seed_problem, "euler", system="extended", vc=seed_vc)
    assert {forward_flatness(ds, seed=s).dimensions for s in (1, 2)} == {(2, 3, 3)}


# --- flat outputs ---------------------------------------------------------------------


def test_continuous_candidate_check(seed_problem):
    x1, x2, x3, x4 = seed_problem.system.states
    ok = check_continuous_flat_output(seed_problem.system, [x1 - x2**2, x4])
    assert ok.is_flat_output and ok.order == 3 and ok.ranks == (2, 4, 6, 8)
    assert not check_continuous_flat_output(seed_problem.system, [x1, x4]).is_flat_output


def test_continuous_check_of_the_unicycle(unicycle_problem):
    px, py, th = unicycle_problem.system.states
    assert check_continuous_flat_output(unicycle_problem.system, [px, py]).is_flat_output
    bad = check_continuous_flat_output(unicycle_problem.system, [px, px + th])
    assert not bad.is_flat_output


def test_discrete_candidate_rank_conditions(seed_problem, seed_vc):
    ds = discretize_problem(seed_problem, "flat", vc=seed_vc)
    x1, x2, x3, x4, y = ds.states
    chk = check_discrete_flat_output(ds, [x1 - x2**2, x4])
    assert chk.is_flat_output and chk.ranks == (2, 4, 6, 8) and chk.order == 3
    dep = check_discrete_flat_output(ds, [x4, 2 * x4])
    assert not dep.is_flat_output and "dependent" in dep.reason


def test_candidate_with_forward_shifted_inputs():
    # x⁺ = u: y = u is a flat output only through its shift structure; y = x is one too
    x, u, u1 = sp.symbols("x u u_1", real=True)
    ds = DiscreteSystem((x,), (u,), (u,))
    assert check_discrete_flat_output(ds, [x]).is_flat_output
    chk = check_discrete_flat_output(ds, [x + u1], input_shifts=[(u1,)])
    assert not chk.is_flat_output  # y = x + u⁺ and its shifts never give back x and u


def test_construction_on_a_linear_system():
    ds = linear([[1, 1], [0, 1]], [[0], [1]])
    res = forward_flatness(ds)
    ds = DiscreteSystem(
        ds.states,
        ds.inputs,
        ds.map,
        inverse=(ds.states[0] - ds.states[1], ds.states[1]),
        inverse_inputs=(sp.Integer(0),),
    )
    built = construct_flat_output(ds, res.dimensions)
    assert built is not None and built.chains == (2,)
    assert same_function_up_to_reparametrization(built.output[0], ds.states[0], ds.states)


# --- the linear scheme with symbolic h -------------------------------------------------


def test_symbolic_linear_schemes_and_their_flat_outputs():
    h = sp.Symbol("h", positive=True)
    A, B = sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([[0], [1]])
    Ah, Bh = symbolic_linear_scheme(A, B, h, Exact())
    assert Ah == sp.Matrix([[1, h], [0, 1]]) and Bh == sp.Matrix([[h**2 / 2], [h]])
    rows, kappa = symbolic_flat_output_rows(Ah, Bh)
    assert kappa == (2,) and sp.simplify(rows[0, 1] + h / 2) == 0  # z1 − (h/2) z2 (DESIGN §1)
    Ah, Bh = symbolic_linear_scheme(A, B, h, Alpha(1.0))
    rows, _ = symbolic_flat_output_rows(Ah, Bh)
    assert sp.simplify(rows[0, 1] + h) == 0  # implicit Euler: z1 − h z2
    num = symbolic_linear_scheme(A, B, sp.Rational(1, 20), Alpha(0.5))[0]
    assert np.allclose(np.array(num, dtype=float), [[1, 0.05], [0, 1]])


def test_report_pvtol_euler(pvtol_problem):
    rep = analyze_problem(pvtol_problem, scheme="euler", system="original")
    assert rep["flat"] is False and rep["dimensions"] == [0] and rep["flat_output"] is None
    assert rep["continuous_flat_output_check"]["is_flat_output"] is True
    assert rep["seconds"] >= 0  # the time is reported; its size is a benchmark's business, not a unit test's


def test_random_points_are_reported_and_reproducible():
    x1, x2, u = sp.symbols("x1 x2 u", real=True)
    ds = DiscreteSystem((x1, x2), (u,), (x2, u))
    a, b = forward_flatness(ds, seed=7), forward_flatness(ds, seed=7)
    assert a.point == b.point and a.seed == 7 and all("/" in c or c.lstrip("-").isdigit() for c in a.point)
