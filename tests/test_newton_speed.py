"""The fused Newton kernel of the lifted step (flatdisc.scheme.kernel.NewtonKernel):

    z = Φ(ξ);  w = A_h z + B_h v;  ξ⁺ = Φ⁻¹(w) by damped Newton from the guess ξ

must give what PhiInverse gives (the reference iteration, same rule of
flatdisc.scheme.tolerances) to rounding, on one point and on a batch, leave every sample it
does not decide to PhiInverse (so the chart-exit codes are PhiInverse's), and leave the
F_h steps of every shipped example with a Newton inverse unchanged to rounding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.chart_exit import ChartExit
from flatdisc.cli import bundled_example
from flatdisc.errors import ChartError
from flatdisc.scheme.inverse import PhiInverse
from flatdisc.scheme.kernel import _Elimination

from .helpers import chart_points

AIRCRAFT = Path(__file__).parent / "data" / "aircraft3d.toml"
NEWTON_EXAMPLES = ["crane", "kincar", "pvtol", "trailer", "unicycle"]
RTOL = 1e-12
SINGULAR = {6: [(3, 0.0), (4, np.pi / 2)], 8: [(6, 0.0), (4, np.pi / 2)]}  # aircraft3d, crane: (index, value)


def _model(name: str) -> fd.DiscreteModel:
    problem = fd.load(AIRCRAFT if name == "aircraft3d" else bundled_example(name))
    vc = fd.verify(problem.system, problem.certificate)
    return fd.discretize(vc, problem.map, problem.h)


@pytest.fixture(scope="module", params=["aircraft3d", "crane"])
def model(request) -> fd.DiscreteModel:
    return _model(request.param)


def _reference(model: fd.DiscreteModel, xi: np.ndarray, v: np.ndarray):
    """PhiInverse's Newton iteration from the guess ξ at w = A_h Φ(ξ) + B_h v."""
    w = model.linear.step(model.phi(xi), v)
    return model.inverse.solve(w, xi)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(np.abs(a - b) <= RTOL * (1 + np.abs(b))))


def test_the_examples_take_the_fused_newton_kernel(model):
    assert model.inverse.method == "newton"
    assert model.scheme.kernel().newton is not None


def test_fused_batch_equals_phi_inverse_to_rounding(model):
    xi, v = chart_points(model, 400, 0.05, seed=1)
    ref, ref_ok, ref_code = _reference(model, xi, v)
    out, ok = model.scheme.kernel().newton.batch(xi, v)
    assert ref_ok.all() and ok.all()  # near the operating point: all decided by the kernel
    assert _close(out, ref)
    # and Φ(ξ⁺) = A_h Φ(ξ) + B_h v to the Newton tolerance
    w = model.linear.step(model.phi(xi), v)
    assert np.all(np.abs(model.phi(out) - w).max(axis=-1) <= 1e-12 * (1 + np.abs(w).max(axis=-1)))


def test_fused_point_equals_phi_inverse_to_rounding(model):
    xi, v = chart_points(model, 30, 0.05, seed=2)
    kern = model.scheme.kernel().newton
    for x, u in zip(xi, v, strict=True):
        fast = kern.point(x, u)
        ref, ok, code = _reference(model, x, u)
        assert fast is not None and bool(ok) and code == ChartExit.OK
        assert _close(fast, ref)
        assert _close(model.step(x, u), ref)


def test_codes_on_failures_are_phi_inverses(model):
    """Far from the operating point many samples leave the chart: step_masked gives the
    same codes as PhiInverse sample by sample, and the same ξ⁺ where it succeeds."""
    xi, v = chart_points(model, 300, 0.5, seed=3)
    v = v * 50.0
    # singular DΦ at the guess: zero airspeed / zero rope force, a vertical path / rope
    for (k, value), rows in zip(SINGULAR[model.n_xi], (slice(0, None, 5), slice(2, None, 7)), strict=True):
        xi[rows, k] = value
    ref, ref_ok, ref_code = _reference(model, xi, v)
    out, ok, code = model.step_masked(xi, v)
    assert (~ref_ok).any() and ref_ok.any()  # the case tests failures and successes
    assert np.array_equal(code, ref_code) and np.array_equal(ok, ref_ok)
    assert np.isnan(out[~ok]).all() and _close(out[ok], ref[ok])
    # the kernel itself never accepts a sample PhiInverse rejects
    _, fused_ok = model.scheme.kernel().newton.batch(xi, v)
    assert not (fused_ok & ~ref_ok).any()
    # one point: the same code in the ChartError
    i = int(np.flatnonzero(~ref_ok)[0])
    with pytest.raises(ChartError) as err:
        model.step(xi[i], v[i])
    assert err.value.code == ChartExit(int(ref_code[i]))


def test_the_kernel_reads_the_inverses_limits(model):
    """A PhiInverse with one iteration allowed: the kernel built for it stops as it does."""
    inv = model.inverse
    one = model.with_inverse(PhiInverse(inv.phi_fn, inv.jac_fn, model.z_syms, None, maxiter=1))
    xi, v = chart_points(model, 200, 0.05, seed=4)
    ref, ref_ok, ref_code = _reference(one, xi, v)
    out, ok, code = one.step_masked(xi, v)
    assert np.array_equal(code, ref_code) and (code == ChartExit.NEWTON).any()
    assert _close(out[ok], ref[ok])


def test_sparse_elimination_inverts_to_rounding():
    """The straight-line Gauss–Jordan inverse of a sparse pattern equals numpy's inverse."""
    rng = np.random.default_rng(5)
    n = 7
    mask = rng.uniform(size=(n, n)) < 0.45
    np.fill_diagonal(mask, True)
    J0 = np.where(mask, rng.normal(size=(n, n)), 0.0)
    pattern = {(i, j): f"_j{i}_{j}" for i in range(n) for j in range(n) if mask[i, j]}
    elim = _Elimination(pattern, J0, n)
    for seed in range(5):
        J = np.where(mask, np.random.default_rng(seed).normal(size=(n, n)), 0.0) + 3 * np.eye(n)
        env = {name: float(J[i, j]) for (i, j), name in pattern.items()}
        exec("\n".join(elim.lines), {}, env)  # our own generated arithmetic
        inv = np.zeros((n, n))
        for (i, j), name in elim.inverse.items():
            inv[i, j] = env[name] if name in env else float(name)
        assert np.allclose(inv @ J, np.eye(n), atol=1e-10)


@pytest.mark.parametrize("name", NEWTON_EXAMPLES)
def test_shipped_newton_examples_step_unchanged(name):
    """40 steps of F_h with the fused kernel (one point and a batch of 3) against
    PhiInverse's iteration from the same states: the same states to rounding."""
    model = _model(name)
    assert model.inverse.method == "newton"
    rng = np.random.default_rng(6)
    op = np.array(model.operating_point, dtype=float)
    xi = op + 0.01 * rng.uniform(-1, 1, size=(3, model.n_xi))
    point = xi[0].copy()
    for _ in range(40):
        v = rng.uniform(-0.2, 0.2, size=(3, model.n_v))
        ref, ok, _ = _reference(model, xi, v)
        assert ok.all()
        out, ok2, _ = model.step_masked(xi, v)
        assert ok2.all() and _close(out, ref)
        ref_point = _reference(model, point, v[0])[0]
        point = model.step(point, v[0])
        assert _close(point, ref_point)
        xi = ref
