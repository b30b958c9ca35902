"""The compiled batch loop of the fused Newton kernel (flatdisc.scheme.newton_jit, Numba):

    for each sample:  ξ⁺ = Φ⁻¹(A_h Φ(ξ) + B_h v) by damped Newton from ξ

must accept exactly the samples the NumPy batch accepts, with the same ξ⁺ to rounding
(checked also against the identity Φ(ξ⁺) = A_h Φ(ξ) + B_h v, not only against the other
generated path), leave the rest to PhiInverse (the same final ξ⁺, ok and codes through
step_masked), and be out of the way entirely with FLATDISC_NO_NUMBA=1.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

import flatdisc as fd  # noqa: E402
from flatdisc.cli import bundled_example  # noqa: E402
from flatdisc.scheme import jit, newton_jit  # noqa: E402

from .helpers import chart_points  # noqa: E402

AIRCRAFT = Path(__file__).parent / "data" / "aircraft3d.toml"
RTOL = 1e-12
SINGULAR = {6: [(3, 0.0), (4, np.pi / 2)], 8: [(6, 0.0), (4, np.pi / 2)]}  # aircraft3d, crane: (index, value)


@pytest.fixture(scope="module", params=["aircraft3d", "crane"])
def model(request) -> fd.DiscreteModel:
    if not jit.available():
        pytest.skip("Numba disabled (FLATDISC_NO_NUMBA)")
    problem = fd.load(AIRCRAFT if request.param == "aircraft3d" else bundled_example(request.param))
    vc = fd.verify(problem.system, problem.certificate)
    model = fd.discretize(vc, problem.map, problem.h)
    kern = model.scheme.kernel().newton
    assert newton_jit.compiled(kern) is not None, newton_jit.failure(kern)  # compiled now: batches take it
    return model


def _numpy_batch(kern, xi, v) -> tuple[np.ndarray, np.ndarray]:
    """The NumPy batched iteration of the same kernel (the compiled hook switched off)."""
    with newton_jit.numpy_only():
        return kern.batch(xi, v)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(np.abs(a - b) <= RTOL * (1 + np.abs(b))))


def test_compiled_batch_equals_numpy_batch_in_the_chart(model):
    xi, v = chart_points(model, 500, 0.05, seed=1)
    kern = model.scheme.kernel().newton
    out, ok = kern.batch(xi, v)  # compiled
    ref, ref_ok = _numpy_batch(kern, xi, v)
    assert ok.all() and ref_ok.all()
    assert _close(out, ref)
    # the mathematics, not only the other path: Φ(ξ⁺) = A_h Φ(ξ) + B_h v to the Newton tolerance
    w = model.linear.step(model.phi(xi), v)
    assert np.all(np.abs(model.phi(out) - w).max(axis=-1) <= 1e-12 * (1 + np.abs(w).max(axis=-1)))
    # broadcast batch shapes, as the NumPy batch
    out2, ok2 = kern.batch(xi[:4, None, :], v[None, :3, :])
    ref2, ref_ok2 = _numpy_batch(kern, xi[:4, None, :], v[None, :3, :])
    assert out2.shape == (4, 3, model.n_xi) and ok2.shape == (4, 3)
    assert np.array_equal(ok2, ref_ok2) and _close(out2[ok2], ref2[ref_ok2])


def test_rejections_are_the_numpy_batchs_and_phi_inverse_decides_them(model):
    """Far from the operating point and at singular DΦ (domain errors and divisions by zero
    give NaN/inf in compiled code): the same samples rejected as by the NumPy batch, NaN
    there, and step_masked gives PhiInverse's ξ⁺, ok and codes sample by sample."""
    xi, v = chart_points(model, 300, 0.5, seed=3)
    v = v * 50.0
    for (k, value), rows in zip(SINGULAR[model.n_xi], (slice(0, None, 5), slice(2, None, 7)), strict=True):
        xi[rows, k] = value
    kern = model.scheme.kernel().newton
    out, ok = kern.batch(xi, v)
    ref, ref_ok = _numpy_batch(kern, xi, v)
    assert (~ok).any() and ok.any()
    assert np.array_equal(ok, ref_ok)
    assert np.isnan(out[~ok]).all() and _close(out[ok], ref[ok])
    w = model.linear.step(model.phi(xi), v)
    ph_out, ph_ok, ph_code = model.inverse.solve(w, xi)  # PhiInverse alone, guess ξ
    st_out, st_ok, st_code = model.step_masked(xi, v)
    assert np.array_equal(st_ok, ph_ok) and np.array_equal(st_code, ph_code)
    assert not (ok & ~ph_ok).any()  # the kernel never accepts a sample PhiInverse rejects
    assert np.isnan(st_out[~st_ok]).all() and _close(st_out[st_ok], ph_out[ph_ok])


def test_non_contiguous_and_read_only_inputs(model):
    xi, v = chart_points(model, 50, 0.05, seed=4)
    kern = model.scheme.kernel().newton
    out, ok = kern.batch(xi, v)
    xf = np.asfortranarray(xi)
    vr = v.copy()
    vr.flags.writeable = False
    out2, ok2 = kern.batch(xf, vr)
    assert np.array_equal(ok, ok2) and np.array_equal(out, out2)


class _Fake:
    """Stands in for a compiled loop: counts its calls, writes a marker."""

    calls = 0

    def __init__(self, kernel) -> None:
        self.compile_s = 0.0

    def __call__(self, X, V, out, ok) -> None:
        _Fake.calls += 1
        out[...] = 7.0
        ok[...] = True


class _StubKernel:
    n, m = 2, 1


def test_compiles_once_the_work_would_have_paid_for_it(monkeypatch):
    if not jit.available():
        pytest.skip("Numba disabled (FLATDISC_NO_NUMBA)")
    monkeypatch.setattr(newton_jit, "CompiledNewton", _Fake)
    monkeypatch.setattr(newton_jit, "JIT_AFTER", 3000)
    monkeypatch.setattr(newton_jit, "CALL_COST", 500)
    kern = _StubKernel()
    X, V = np.zeros((1000, 2)), np.zeros((1000, 1))
    out, ok = np.zeros((1000, 2)), np.zeros(1000, dtype=bool)
    assert not newton_jit.run(kern, X, V, out, ok)  # work 1500 < 3000: the NumPy batch
    assert (out == 0.0).all() and not ok.any()
    assert newton_jit.run(kern, X, V, out, ok)  # work 3000: compiled, and used from now on
    assert newton_jit.run(kern, X[:1], V[:1], out[:1], ok[:1])
    assert _Fake.calls == 2 and (out == 7.0).all() and ok.all()


def test_flatdisc_no_numba_takes_the_numpy_batch(no_numba, monkeypatch):
    assert not jit.available()
    problem = fd.load(AIRCRAFT)
    model = fd.discretize(fd.verify(problem.system, problem.certificate), problem.map, problem.h)
    kern = model.scheme.kernel().newton
    monkeypatch.setattr(newton_jit, "JIT_AFTER", 0)  # would compile at once if Numba were on
    xi, v = chart_points(model, 200, 0.05, seed=5)
    X, V = xi.copy(), v.copy()
    out, ok = np.full((200, 6), -1.0), np.zeros(200, dtype=bool)
    assert not newton_jit.run(kern, X, V, out, ok) and (out == -1.0).all()
    assert newton_jit.compiled(kern) is None
    a, a_ok = kern.batch(xi, v)
    b, b_ok = _numpy_batch(kern, xi, v)
    assert np.array_equal(a_ok, b_ok) and np.array_equal(a, b)  # bit for bit the NumPy batch
