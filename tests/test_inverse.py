"""Φ⁻¹ to rounding: closed-form quadratic roots stay cancellation-free where b changes
sign (and as a → 0), compared with high-precision roots; Newton's Φ⁻¹ is polished to
rounding, so the flatness identity Φ(F_h(ξ, v)) = A_hΦ(ξ) + B_h v holds to a few ulps at
every step and does not accumulate along long runs."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import mpmath
import numpy as np
import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.config import from_dict
from flatdisc.export import write_c
from flatdisc.maps import Exact
from flatdisc.scheme.codegen import VectorFunction
from flatdisc.scheme.inverse import PhiInverse, solve_closed_form

EPS = np.finfo(float).eps

# x1' = x2² + x1·x2, x2' = u with Φ = (x1, x2² + x1·x2): z1' = z2, z2' = v. The root for x2
# is that of x2² + z1·x2 − z2 = 0 (b = z1), the branch (−z1 + √(z1² + 4z2))/2 through
# the operating point (0.5, 0.3); det DΦ = 2x2 + x1 = √(z1² + 4z2).
QUAD = {
    "name": "quadratic-chart",
    "system": {
        "states": ["x1", "x2"],
        "inputs": ["u"],
        "dynamics": ["x2**2 + x1*x2", "u"],
        "operating_point": [0.5, 0.3],
    },
    "linearization": {
        "compensator_states": [],
        "new_inputs": ["v"],
        "compensator_dynamics": [],
        "feedback": ["(v - x2*(x2**2 + x1*x2))/(2*x2 + x1)"],
        "coordinates": ["x1", "x2**2 + x1*x2"],
    },
    "discretization": {"map": "exact", "h": 0.05},
}


@pytest.fixture(scope="module")
def quad_model() -> fd.DiscreteModel:
    problem = from_dict(QUAD)
    model = fd.discretize(fd.verify(problem.system, problem.certificate), Exact(), 0.05)
    assert model.inverse.method == "closed-form"
    return model


def mp_branch(a, b, c, eps: int) -> float:
    """(−b + ε√(b² − 4ac))/(2a) (or −c/b at a = 0) for float inputs, in the textbook form
    at 800 digits: enough that even the cancellation at |4ac| ≈ 1e-300·b² leaves ≫ 16."""
    with mpmath.workdps(800):
        a, b, c = mpmath.mpf(a), mpmath.mpf(b), mpmath.mpf(c)
        if a == 0:
            return float(-c / b)
        return float((-b + eps * mpmath.sqrt(b * b - 4 * a * c)) / (2 * a))


def sign_change_points() -> np.ndarray:
    """z = (z1, z2) with b = z1 on both sides of 0, down to z1 = ±1e-300 and 0, and
    z2 from 1e-11 (where the fixed form cancelled to a ChartError) to 1."""
    z1 = [-0.5, -0.1, -1e-3, -1e-9, -1e-300, 0.0, 1e-300, 1e-9, 1e-3, 0.1, 0.5]
    z2 = [1e-11, 1e-9, 1e-6, 1e-3, 0.3, 1.0]
    return np.array([(a, b) for a in z1 for b in z2])


def assert_root_to_rounding(xi: np.ndarray, z: np.ndarray) -> None:
    for (x1, x2), (z1, z2) in zip(xi, z, strict=True):
        assert x1 == z1
        exact = mp_branch(1.0, z1, -z2, +1)
        assert abs(x2 - exact) <= 4 * EPS * abs(exact), (z1, z2, x2, exact)


def test_quadratic_root_across_the_sign_of_b(quad_model):
    """Batched (NumPy) and one-point (math) code: the root to a few ulps of the high-precision
    root, the round trip to rounding, and no ChartError at these regular points."""
    z = sign_change_points()
    xi, ok, code = quad_model.inverse.solve(z)
    assert ok.all(), code[~ok]
    assert_root_to_rounding(xi, z)
    single = np.array([quad_model.inverse(p) for p in z])
    assert_root_to_rounding(single, z)
    res = np.abs(quad_model.phi(xi) - z).max(axis=-1)
    assert np.all(res <= 4 * EPS * (1 + np.abs(z).max(axis=-1)))


def test_the_reported_case(quad_model):
    """z = (−0.5, z2), z2 → 1e-11: the fixed form 2z2/(z1 + √Δ) cancelled (1.7e-9 error at
    z2 = 1e-9, then a ChartError with det DΦ = 0.5); the root is ≈ 0.5 + z2/0.5."""
    for z2 in (1e-6, 1e-9, 1e-11, 1e-13):
        xi = quad_model.inverse(np.array([-0.5, z2]))
        assert abs(xi[1] - mp_branch(1.0, -0.5, -z2, +1)) <= 2 * EPS
        det = np.linalg.det(quad_model.jacobian(xi))  # 2x2 + x1 = √Δ ≈ 0.5: a regular point
        assert abs(det - np.sqrt(0.25 + 4 * z2)) <= 1e-12


def test_step_kernel_across_the_sign_of_b(quad_model):
    """The fused step (one point and batch) from states whose image w1 = z1 + h·z2
    changes sign: Φ(F_h(ξ, v)) = A_hΦ(ξ) + B_h v to rounding, F_h to the high-precision root."""
    zs = np.array([(a, b) for a in np.linspace(-0.05, 0.05, 41) for b in (1e-9, 1e-5, 1e-2)])
    xi = quad_model.inverse(zs)
    v = np.zeros((len(xi), 1))
    w = quad_model.linear.step(quad_model.phi(xi), v)
    batch = quad_model.step(xi, v)
    single = np.array([quad_model.step(x, np.zeros(1)) for x in xi])
    for out in (batch, single):
        assert np.all(np.abs(quad_model.phi(out) - w).max(axis=-1) <= 8 * EPS * (1 + np.abs(w).max(axis=-1)))
        exact = np.array([mp_branch(1.0, a, -b, +1) for a, b in w])
        assert np.all(np.abs(out[:, 1] - exact) <= 1e-14 * np.abs(exact))


def test_quadratic_with_vanishing_leading_coefficient():
    """Φ = (x1, x2, x1·x3² + x2·x3): a = z1 → 0 and b = z2 of either sign. The branch
    through (0.5, 0.5, 0.3) is ε = +1; where ε·b > 0 it stays finite as a → 0 (→ z3/z2),
    where ε·b < 0 it grows like −b/a and a = 0 is the chart boundary."""
    x = sp.symbols("x1:4", real=True)
    z = sp.symbols("z1:4", real=True)
    phi = [x[0], x[1], x[0] * x[2] ** 2 + x[1] * x[2]]
    closed = solve_closed_form(phi, x, z, (0.5, 0.5, 0.3))
    assert closed is not None
    inverse = PhiInverse(
        VectorFunction([x], phi, name="phi"),
        VectorFunction([x], list(sp.Matrix(phi).jacobian(x)), name="dphi"),
        z,
        closed,
    )
    pts = []
    for a in (0.5, 1e-3, 1e-9, 1e-20, 1e-300, 0.0, -1e-20, -1e-9):
        for b in (0.5, 1e-6, -1e-6, -0.5):
            c = 0.2 if b > 0 else 1e-7  # Δ = b² + 4a·c > 0 where the root is real
            # for b < 0 the root is ≈ −b/a: large a only (Φ's own rounding at ξ3 ≈ 1e9
            # exceeds the round-trip tolerance 1e-8·(1 + ‖z‖∞): a state far off any trajectory)
            if b * b + 4 * a * c > 0 and (b > 0 or abs(a) >= 1e-3):
                pts.append((a, b, c))
    pts = np.array(pts)
    for xi in (inverse(pts), np.array([inverse(p) for p in pts])):
        for (a, b, c), root in zip(pts, xi[:, 2], strict=True):
            exact = mp_branch(a, b, -c, +1)
            assert abs(root - exact) <= 4 * EPS * abs(exact), (a, b, c, root, exact)
    with pytest.raises(fd.ChartError, match="singular closed-form inverse"):
        inverse(np.array([0.0, -0.5, 1e-7]))  # ε·b < 0 at a = 0: the root is at infinity


CC = shutil.which("cc") or shutil.which("gcc")
DP = ctypes.POINTER(ctypes.c_double)


def compile_c(model: fd.DiscreteModel, folder) -> ctypes.CDLL:
    """The exported C model as a shared library, with flatdisc_phi_inverse and flatdisc_step."""
    write_c(model, folder)
    lib_path = folder / "libmodel.so"
    subprocess.run(
        [CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-shared", "-fPIC"]
        + ["-o", str(lib_path), str(folder / "flatdisc_model.c"), "-lm"],
        check=True,
        capture_output=True,
    )
    lib = ctypes.CDLL(str(lib_path))
    for name in ("flatdisc_phi_inverse", "flatdisc_step"):
        getattr(lib, name).argtypes = [DP, DP, DP]
        getattr(lib, name).restype = ctypes.c_int
    return lib


def c_call(fn, a: np.ndarray | None, b: np.ndarray | None, size: int) -> tuple[int, np.ndarray]:
    args = [None if x is None else np.ascontiguousarray(x, dtype=float) for x in (a, b)]
    out = np.empty(size)
    code = fn(*(None if x is None else x.ctypes.data_as(DP) for x in args), out.ctypes.data_as(DP))
    return code, out


@pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
def test_exported_c_root_across_the_sign_of_b(quad_model, tmp_path):
    """The exported C evaluates the same per-point cancellation-free form."""
    lib = compile_c(quad_model, tmp_path)
    z = sign_change_points()
    out = np.empty_like(z)
    for i, p in enumerate(z):
        code, out[i] = c_call(lib.flatdisc_phi_inverse, p, None, 2)
        assert code == 0, (p, code)
    assert_root_to_rounding(out, z)


# -- Newton ---------------------------------------------------------------------------------


def newton_run(path, h: float, steps: int, seed: int = 0):
    """ξ_k along F_h (exact map, Newton Φ⁻¹) from the example's operating point with
    smooth random v_k; returns the model, the states, the inputs and the images
    w_k = A_hΦ(ξ_k) + B_h v_k."""
    problem = fd.load(path)
    vc = fd.verify(problem.system, problem.certificate)
    model = fd.discretize(vc, Exact(), h)
    assert model.inverse.method == "newton"
    rng = np.random.default_rng(seed)
    t = h * np.arange(steps)
    v = 0.3 * np.sin(np.outer(t, rng.uniform(0.2, 1.0, model.n_v)) + rng.uniform(0, 6, model.n_v))
    xi = np.empty((steps + 1, model.n_xi))
    xi[0] = model.operating_point
    w = np.empty((steps, model.n_xi))
    for k in range(steps):
        w[k] = model.linear.step(model.phi(xi[k]), v[k])
        xi[k + 1] = model.step(xi[k], v[k])
    return model, xi, v, w


@pytest.mark.parametrize(
    "path, h, steps",
    [(bundled_example("unicycle"), 0.00625, 1500), (bundled_example("pvtol"), 0.02, 400)],
    ids=["unicycle", "pvtol"],
)
def test_newton_flatness_identity_to_rounding_along_many_steps(path, h, steps):
    """Per step ‖Φ(F_h(ξ, v)) − w‖∞ ≤ a few ulps·(1 + ‖w‖∞) (it was up to 1e-13·(1 + ‖w‖∞),
    and accumulated to 6e-10); Φ(ξ_k) then follows the linear recursion z_{k+1} =
    A_h z_k + B_h v_k to rounding, and the batched Newton agrees with the one-point one."""
    model, xi, v, w = newton_run(path, h, steps)
    scale = 1 + np.abs(w).max(axis=-1)
    res = np.abs(model.phi(xi[1:]) - w).max(axis=-1)
    assert np.all(res <= 4 * EPS * scale), res.max() / EPS
    z = model.phi(xi[0])
    drift = 0.0
    for k in range(steps):
        z = model.linear.step(z, v[k])
        drift = max(drift, np.abs(model.phi(xi[k + 1]) - z).max())
    assert drift <= 1e-12
    batch, ok, _ = model.inverse.solve(w, xi[:-1])
    assert ok.all()
    assert np.all(np.abs(model.phi(batch) - w).max(axis=-1) <= 4 * EPS * scale)
    assert np.abs(batch - xi[1:]).max() <= 1e-13


def test_polishing_does_not_move_an_exact_preimage():
    """From ξ with Φ(ξ) = z already at rounding, Φ⁻¹(z) stays at ξ (no drift)."""
    model, xi, _, _ = newton_run(bundled_example("unicycle"), 0.05, 5)
    for p in xi:
        z = model.phi(p)
        assert np.abs(model.inverse(z, p) - p).max() <= 4 * EPS * (1 + np.abs(p).max())
        single = model.inverse(z, p + 1e-3)
        assert np.abs(model.phi(single) - z).max() <= 4 * EPS * (1 + np.abs(z).max())
        assert np.abs(single - p).max() <= 1e-14


@pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
def test_exported_c_newton_is_polished(tmp_path):
    """The exported C Newton Φ⁻¹ polishes too: its steps satisfy the flatness identity to
    a few ulps along a long unicycle run, as the Python model's do."""
    model, xi, v, w = newton_run(bundled_example("unicycle"), 0.00625, 400)
    lib = compile_c(model, tmp_path)
    for k in range(len(v)):
        code, out = c_call(lib.flatdisc_step, xi[k], v[k], model.n_xi)
        assert code == 0
        assert np.abs(model.phi(out) - w[k]).max() <= 4 * EPS * (1 + np.abs(w[k]).max())
