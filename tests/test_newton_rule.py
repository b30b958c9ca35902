"""One Newton rule for Φ⁻¹ (flatdisc.scheme.tolerances), three implementations: the
batched NumPy iteration, the one-point float iteration and the exported C. At the stall
threshold they must agree: an iterate without a descent step is accepted when its residual
is within STALL_FACTOR·tol·(1 + ‖z‖∞) and is a NEWTON chart exit above it.

The stall is made exact: Φ(ξ) = (ξ₁ + ξ₁³, ξ₂) with the "Jacobian" −DΦ, so the Newton
direction ξ + t·DΦ⁻¹r is an ascent direction: ‖r(t)‖∞ = (1 + t)‖r‖∞ + O(‖r‖²) for every
step length t, no line-search step descends, and the outcome is decided by the residual
of the guess alone, which the test places at a chosen multiple f of tol·(1 + ‖z‖∞).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import numpy as np
import pytest
import sympy as sp

from flatdisc.chart_exit import ChartExit
from flatdisc.errors import ChartError
from flatdisc.export.c import newton_source
from flatdisc.scheme.codegen import VectorFunction
from flatdisc.scheme.inverse import PhiInverse
from flatdisc.scheme.tolerances import NEWTON_TOL, STALL_FACTOR

CC = shutil.which("cc") or shutil.which("gcc")
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
DP = ctypes.POINTER(ctypes.c_double)

X = sp.symbols("x1 x2")
Z = sp.symbols("z1 z2")
PHI = [X[0] + X[0] ** 3, X[1]]
ASCENT = [-(1 + 3 * X[0] ** 2), sp.Integer(0), sp.Integer(0), sp.Integer(-1)]  # −DΦ, row-major
POINT = np.array([0.3, -0.2])
# multiples of tol·(1 + ‖z‖∞) for the residual of the guess: below/above the stall
# threshold (1 % either side, far beyond rounding), and between the former C (10) and
# Python (100) factors
FACTORS = [0.5 * STALL_FACTOR, 0.99 * STALL_FACTOR, 1.01 * STALL_FACTOR, 1.5 * STALL_FACTOR, 5.0]


@pytest.fixture(scope="module")
def stalling() -> PhiInverse:
    return PhiInverse(VectorFunction([X], PHI, name="phi"), VectorFunction([X], ASCENT, name="jac"), Z, None)


def _case(inverse: PhiInverse, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """(z, guess) with ‖Φ(guess) − z‖∞ = factor·tol·(1 + ‖z‖∞) (to rounding)."""
    z = inverse.phi_fn(POINT)
    delta = factor * NEWTON_TOL * (1 + np.abs(z).max())
    return z + np.array([0.0, delta]), POINT.copy()


def _expected(inverse: PhiInverse, z: np.ndarray, guess: np.ndarray) -> ChartExit:
    norm = np.abs(inverse.phi_fn(guess) - z).max()
    scale = 1 + np.abs(z).max()
    assert norm > NEWTON_TOL * scale  # not converged at once: the line search runs
    return ChartExit.OK if norm <= STALL_FACTOR * NEWTON_TOL * scale else ChartExit.NEWTON


@pytest.mark.parametrize("factor", FACTORS)
def test_batched_and_one_point_newton_agree_at_the_stall_threshold(stalling, factor):
    z, guess = _case(stalling, factor)
    expected = _expected(stalling, z, guess)
    assert (expected is ChartExit.OK) == (factor <= STALL_FACTOR)
    # the one-point float path runs (it is not handed to the batch path) ...
    point = stalling._newton_point(z, guess)
    assert point is not None
    xi_p, ok_p, code_p, stalled_p = point
    # ... and agrees with the batched iteration on a batch holding the same sample twice
    xi_b, ok_b, code_b = stalling.solve(np.stack([z, z]), np.stack([guess, guess]))
    assert int(code_p) == expected and code_b.tolist() == [expected, expected]
    assert bool(ok_p) == bool(ok_b[0]) == (expected is ChartExit.OK)
    if expected is ChartExit.OK:
        # accepted without a step; the polishing steps (same ascent direction) are refused
        assert np.array_equal(xi_p, guess) and np.array_equal(xi_b[0], guess)
    else:
        assert bool(stalled_p) and np.isnan(xi_p).all() and np.isnan(xi_b).all()
        text = stalling.explain(code_b[0], z, guess)
        assert text == "Newton's method for Φ⁻¹ did not converge (no descent step)"
        assert stalling.reasons(code_b, np.stack([z, z]), np.stack([guess, guess])).tolist() == [text, text]


def test_a_stalled_newton_raises_a_chart_error_with_its_code(stalling):
    z, guess = _case(stalling, 1.5 * STALL_FACTOR)
    with pytest.raises(ChartError, match="no descent step") as err:
        stalling(z, guess)
    assert err.value.code is ChartExit.NEWTON
    located = err.value.located(step=3, time=0.15)
    assert located.code is ChartExit.NEWTON and located.step == 3 and "no descent step" in str(located)


def test_newton_without_a_guess_is_the_no_guess_exit(stalling):
    """As the exported C's NULL guess: a NO_GUESS code per sample, a ChartError with it."""
    z = np.zeros((3, 2))
    xi, ok, code = stalling.solve(z)
    assert not ok.any() and np.isnan(xi).all() and (code == ChartExit.NO_GUESS).all()
    with pytest.raises(ChartError, match="needs a guess") as err:
        stalling(z[0])
    assert err.value.code is ChartExit.NO_GUESS


def test_iteration_limit_is_a_newton_exit_with_its_own_message():
    """Newton's correct DΦ but one iteration allowed from far away: NEWTON, not stalled."""
    inverse = PhiInverse(
        VectorFunction([X], PHI, name="phi"),
        VectorFunction([X], [1 + 3 * X[0] ** 2, sp.Integer(0), sp.Integer(0), sp.Integer(1)], name="jac"),
        Z,
        None,
        maxiter=1,
    )
    z = inverse.phi_fn(np.array([1.5, 0.0]))
    xi, ok, code = inverse.solve(z, np.zeros(2))
    assert not ok and code == ChartExit.NEWTON
    assert inverse.explain(code, z, np.zeros(2)) == "Newton's method for Φ⁻¹ did not converge in 1 iterations"


@pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
def test_exported_c_newton_agrees_at_the_stall_threshold(stalling, tmp_path):
    """The exported iteration (the same C the model export writes) for this Φ and −DΦ:
    the same accept/refuse decision as Python on both sides of the threshold, and the
    same ξ where it accepts."""
    src = tmp_path / "newton.c"
    src.write_text(newton_source(PHI, ASCENT, X))
    lib_path = tmp_path / "libnewton.so"
    subprocess.run(
        [CC, *FLAGS, "-shared", "-fPIC", "-o", str(lib_path), str(src), "-lm"], check=True, capture_output=True
    )
    lib = ctypes.CDLL(str(lib_path))
    lib.flatdisc_phi_inverse.argtypes = [DP, DP, DP]
    lib.flatdisc_phi_inverse.restype = ctypes.c_int
    for factor in FACTORS:
        z, guess = _case(stalling, factor)
        _, _, py_code = stalling.solve(z, guess)
        out = np.full(2, 12345.0)
        code = lib.flatdisc_phi_inverse(*(np.ascontiguousarray(a).ctypes.data_as(DP) for a in (z, guess, out)))
        assert code == int(py_code) == _expected(stalling, z, guess), factor
        if code == ChartExit.OK:
            assert np.array_equal(out, guess)
        else:
            assert np.all(out == 12345.0)  # nothing written on failure
