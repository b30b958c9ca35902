"""`analyze` never contradicts itself (issue 10 §4), retries fibre points (§7), analyses
the original system's Euler map without a certificate (§6), and turns numerical-library
failures into typed errors."""

from __future__ import annotations

import json
import random
from pathlib import Path
from types import SimpleNamespace

import mpmath
import numpy as np
import pytest
import sympy as sp

from flatdisc import cli
from flatdisc.analysis import (
    DiscreteSystem,
    analyze_file,
    check_continuous_flat_output,
    check_discrete_flat_output,
    discretize_problem,
    forward_flatness,
)
from flatdisc.analysis.generic import Backend, NumericalError
from flatdisc.analysis.report import _verdict
from flatdisc.config import load
from flatdisc.errors import RefusalError

from .helpers import same_expressions

DATA = Path(__file__).parent / "data"
FLEX = DATA / "flexjoint.toml"
PVTOL_PC = DATA / "pvtol_pc.toml"


@pytest.mark.slow
def test_flexjoint_flat_scheme_verdict_and_check_agree():
    """At h = 0.01 the shifts of L_h·Φ = q1 are O(h^j)-close: double precision reads the
    ranks wrongly, the escalation decides both the test and the check, and they agree."""
    rep = analyze_file(FLEX)
    assert rep["verdict"] == "flat" and rep["flat"] is True
    assert rep["dimensions"] == [1, 2, 3, 4] and rep["static_feedback_linearizable"]
    assert same_expressions(rep["flat_output"], ["q1"])  # L_h·Φ of a single chain is its head
    chk = rep["flat_output_check"]
    # x from (y, …, y⁺⁺⁺) and u from y⁺⁺⁺⁺: order 4, one new independent row per shift
    assert chk["is_flat_output"] and chk["decided"] and chk["order"] == 4
    assert chk["ranks"] == [1, 2, 3, 4, 5]
    assert chk["rank_margins"]["arithmetic"].startswith("mpmath")
    assert any(h.startswith("float64") for h in chk["rank_margins"]["not_clear_cut"])
    assert rep["undecided_reasons"] == []
    cont = rep["continuous_flat_output_check"]
    assert cont["is_flat_output"] and cont["order"] == 4


def test_flexjoint_flat_output_check_in_double_precision_alone_is_not_trusted():
    """The same check at 16 digits: its margins are not clear-cut, so it says undecided
    instead of a false 'fails'."""
    problem = load(FLEX)
    ds = discretize_problem(problem, "flat")
    (q1,) = ds.known_flat_output
    chk = check_discrete_flat_output(ds, [q1], precision=16)
    assert not chk.decided or chk.is_flat_output
    adaptive = check_discrete_flat_output(ds, [q1])
    assert adaptive.is_flat_output and adaptive.decided


@pytest.mark.slow
def test_python_control_pvtol_flat_scheme_consistent():
    rep = analyze_file(PVTOL_PC)
    assert rep["verdict"] == "flat" and rep["dimensions"] == [2, 4, 6, 8]
    assert rep["flat_output_check"]["is_flat_output"] and rep["flat_output_check"]["decided"]


def _test(flat: bool, clear: bool = True):
    return SimpleNamespace(
        flat=flat,
        clear_cut=clear,
        ranks={"arithmetic": "x", "smallest_kept_singular_value": 1e-7, "largest_dropped_singular_value": 1e-9},
    )


def _check(ok: bool, decided: bool = True):
    margins = {"arithmetic": "x", "smallest_kept_singular_value": 1e-7, "largest_dropped_singular_value": 1e-9}
    return {"is_flat_output": ok, "decided": decided, "output": ["y"], "reason": "r", "rank_margins": margins}


@pytest.mark.parametrize(
    ("flat", "clear", "check", "candidate", "expected"),
    [
        (True, True, _check(True), None, "flat"),
        (False, True, None, _check(False), "not flat"),
        (True, True, _check(False), None, "undecided"),  # the verdict's own flat output fails
        (False, True, _check(True), None, "undecided"),  # a flat output passes a 'not flat'
        (False, True, None, _check(True), "undecided"),  # a passing candidate proves flatness
        (False, False, None, None, "undecided"),  # the test stayed not clear-cut
        (False, False, None, _check(True), "flat"),  # …but a clear-cut passing candidate decides
        (True, True, _check(True, decided=False), None, "flat"),  # an unclear check that agrees
    ],
)
def test_verdict_never_contradicts_its_checks(flat, clear, check, candidate, expected):
    report = {}
    if check is not None:
        report["flat_output_check"] = check
    if candidate is not None:
        report["candidate_check"] = candidate
    out = _verdict(report, _test(flat, clear))
    assert out["verdict"] == expected
    if expected == "undecided":
        assert out["flat"] is None and out["undecided_reasons"]
        assert all("contradiction" in r or "not clear-cut" in r for r in out["undecided_reasons"])


def _retry_system() -> DiscreteSystem:
    # found by drawing random polynomial maps: at seed 0 the first base trajectory has a
    # fibre that Newton's method cannot reach; y = x1 + x2 is a flat output (y⁺ depends
    # on x alone, and (y, y⁺, y⁺⁺) determine x and u)
    x1, x2, u = sp.symbols("x1 x2 u", real=True)
    f = (u * x2 - x1**2 * x2 + x1 * x2**2, -u * x2 + x1 * x2**2)
    return DiscreteSystem((x1, x2), (u,), f, name="polynomial")


def test_fibre_failure_retries_other_base_trajectories():
    ds = _retry_system()
    first = forward_flatness(ds, seed=0)
    assert any("could not be reached" in note for note in first.notes)
    verdicts = {forward_flatness(ds, seed=s).dimensions for s in range(4)}
    assert verdicts == {(1, 2)} and first.flat and first.static_feedback_linearizable
    x1, x2 = ds.states
    chk = check_discrete_flat_output(ds, [x1 + x2])
    assert chk.is_flat_output and chk.order == 2


def test_mpmath_solve_factors_once_and_matches_exact_rationals():
    rng = random.Random(3)
    n, k = 6, 4
    A = sp.Matrix(n, n, lambda i, j: sp.Rational(rng.randint(-99, 99), rng.randint(1, 50)))
    B = sp.Matrix(n, k, lambda i, j: sp.Rational(rng.randint(-99, 99), rng.randint(1, 50)))
    exact = A.LUsolve(B)
    bk = Backend(40)
    with bk.context():
        X = bk.solve(bk.asarray(np.array(A.tolist(), dtype=object)), bk.asarray(np.array(B.tolist(), dtype=object)))
        x0 = bk.solve(bk.asarray(np.array(A.tolist(), dtype=object)), bk.asarray(np.array(B[:, 0].T.tolist()[0])))
        err = max(abs(X[i, j] - mpmath.mpf(sp.N(exact[i, j], 50))) for i in range(n) for j in range(k))
        err0 = max(abs(x0[i] - X[i, 0]) for i in range(n))
    assert err < mpmath.mpf(10) ** -34 * max(1, float(max(abs(e) for e in exact)))
    assert err0 == 0


def test_singular_mpmath_solve_raises_zero_division():
    bk = Backend(40)
    with bk.context(), pytest.raises(ZeroDivisionError):
        bk.solve(bk.asarray(np.array([[1, 2], [2, 4]])), bk.asarray(np.array([1, 1])))


def test_svd_without_convergence_is_a_typed_error(monkeypatch):
    def no_convergence(*args, **kwargs):
        raise RuntimeError("svd: no convergence to an eigenvalue after 120 iterations")

    monkeypatch.setattr(mpmath, "svd_r", no_convergence)
    with pytest.raises(NumericalError, match="singular value decomposition failed") as info:
        Backend(40).svd(np.array([[1.0, 2.0], [3.0, 4.0]], dtype=object))
    assert isinstance(info.value, RefusalError)


def test_euler_of_the_original_system_needs_no_certificate(tmp_path, capsys):
    text = FLEX.read_text()
    start, end = text.index("[linearization]"), text.index("[discretization]")
    bare = text[:start] + text[end : text.index("[reference]")]
    path = tmp_path / "flex_bare.toml"
    path.write_text(bare)
    code = cli.main(["analyze", str(path), "--scheme", "euler", "--system", "original", "--candidate", "q1", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    rep = json.loads(out)
    assert rep["scheme"] == "euler of the original system" and rep["system"] == "original"
    # Euler keeps the chain q1⁺ = q1 + h w1, w1⁺ = w1 + h(…q2…), q2⁺ = q2 + h w2, w2⁺ = w2 + h(…u…)
    assert rep["verdict"] == "flat" and rep["dimensions"] == [1, 2, 3, 4]
    assert rep["candidate_check"]["is_flat_output"]
    assert rep["seconds"] >= rep["seconds_discretize"]
    # the flat scheme still needs the certificate
    assert cli.main(["analyze", str(path)]) == 2


def test_continuous_check_stops_at_the_order_it_needs():
    problem = load(FLEX)
    q1, q2, w1, w2 = problem.system.states
    chk = check_continuous_flat_output(problem.system, [q1])
    assert chk.is_flat_output and chk.order == 4 and chk.ranks == (1, 2, 3, 4, 5)
    # w2 is not a flat output: its derivative already contains u, so the chain is too short
    bad = check_continuous_flat_output(problem.system, [w2])
    assert not bad.is_flat_output


def test_numerical_library_failure_is_one_typed_line(monkeypatch, capsys):
    import flatdisc.analysis.report as report

    def singular(*args, **kwargs):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(report, "forward_flatness", singular)
    code = cli.main(["analyze", str(FLEX)])
    _, err = capsys.readouterr()
    assert code == RefusalError.exit_code
    assert err.count("\n") == 1 and "NumericalError" in err and "Singular matrix" in err
