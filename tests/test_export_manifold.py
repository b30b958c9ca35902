"""`flatdisc export --lang c` for models on manifolds (issue 13): ξ holds ambient
coordinates (n_xi entries), z = Φ(ξ) the n_z < n_xi coordinates of the state manifold.

The exported step z = Φ(ξ), w = A_h z + B_h v, ξ⁺ = Φ⁻¹(w) equals the Python model's
step (DiscreteModel.step_masked) to rounding at random points of the manifold, for the
user-given closed-form Φ⁻¹ and for Newton on the manifold (tangent coordinates and a
retraction); 10⁴ C steps keep the state on the manifold (‖RᵀR − I‖_F, |‖q‖ − 1| ≤ 1e-13
after every step); a chart exit returns the code Python gives.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import flatdisc as fd
from flatdisc.api._export import build
from flatdisc.chart_exit import ChartExit
from flatdisc.export import c_sources, write_c

ROOT = Path(__file__).resolve().parents[1]
CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = [pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine"), pytest.mark.slow]
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
DP = ctypes.POINTER(ctypes.c_double)
REL = 1e-13  # C against Python: |c − py| ≤ REL·(1 + |py|) entrywise
DEFECT = 1e-13  # ‖RᵀR − I‖_F and |‖q‖ − 1| after every C step


class CModel:
    """The exported functions through ctypes, on 1-D float arrays."""

    def __init__(self, lib: ctypes.CDLL, model: fd.DiscreteModel) -> None:
        self.lib, self.model = lib, model
        for name in ("flatdisc_step", "flatdisc_feedback", "flatdisc_phi_inverse"):
            getattr(lib, name).argtypes = [DP, DP, DP]
            getattr(lib, name).restype = ctypes.c_int
        for name in ("flatdisc_phi", "flatdisc_phi_jacobian", "flatdisc_flat_outputs"):
            getattr(lib, name).argtypes = [DP, DP]
            getattr(lib, name).restype = None
        lib.flatdisc_control.argtypes = [DP, DP, DP, DP]
        lib.flatdisc_control.restype = None

    @staticmethod
    def p(a: np.ndarray):
        return a.ctypes.data_as(DP)

    def call(self, name: str, out_size: int, *args: np.ndarray | None, fill: float = 12345.0):
        """(return value, output) of ``flatdisc_<name>(args…, out)``; None passes NULL."""
        arrays = [None if a is None else np.ascontiguousarray(a, dtype=float) for a in args]
        out = np.full(out_size, fill)
        code = getattr(self.lib, f"flatdisc_{name}")(*(None if a is None else self.p(a) for a in arrays), self.p(out))
        return code, out

    def step(self, xi: np.ndarray, v: np.ndarray) -> tuple[int, np.ndarray]:
        return self.call("step", self.model.n_xi, xi, v)


def _compile(model: fd.DiscreteModel, K: np.ndarray, folder: Path) -> CModel:
    write_c(model, folder, K=K)
    lib = folder / "libflatdisc_model.so"
    subprocess.run(
        [CC, *FLAGS, "-shared", "-fPIC", "-o", str(lib), str(folder / "flatdisc_model.c"), "-lm"],
        check=True,
        capture_output=True,
    )
    return CModel(ctypes.CDLL(str(lib)), model)


def _rel(c: np.ndarray, py: np.ndarray) -> float:
    """max |c − py| / (1 + |py|)."""
    return float(np.max(np.abs(c - py) / (1.0 + np.abs(py))))


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """name → (problem, K, {"closed-form": (model, C), "newton": (model, C)}) for the two
    manifold examples: the closed form is the user-given [linearization] inverse, Newton the
    iteration on the manifold (``inverse="newton"``)."""
    out = {}
    for name in ("quadrotor", "unicycle_s1"):
        problem = fd.load(ROOT / "examples" / f"{name}.toml")
        model, K = build(problem)
        newton = fd.discretize(
            model.certificate, problem.map, problem.h, operating_point=model.operating_point, inverse="newton"
        )
        assert (model.inverse.method, newton.inverse.method) == ("closed-form", "newton")
        assert model.n_z < model.n_xi
        folder = tmp_path_factory.mktemp(name)
        pair = {kind: (m, _compile(m, K, folder / kind)) for kind, m in (("closed-form", model), ("newton", newton))}
        out[name] = (problem, K, pair)
    return out


def _random_points(name: str, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(ξ, v): random points of the state manifold and random new inputs. Quadrotor:
    ξ = (r, v, R, ω, T, Td) with R a random rotation (R33 > 0.3: inside the chart of the
    closed form), T ∈ [0.1, 0.5] N; unicycle: (px, py, cos θ, sin θ, speed ∈ [0.2, 1])."""
    if name == "quadrotor":
        R = []
        while len(R) < count:
            M = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
            if M[2, 2] > 0.3:
                R.append(M.reshape(9))
        xi = np.hstack(
            [
                rng.uniform(-1, 1, (count, 6)),
                np.array(R),
                rng.uniform(-1, 1, (count, 3)),
                rng.uniform(0.1, 0.5, (count, 1)),
                rng.uniform(-0.5, 0.5, (count, 1)),
            ]
        )
        return xi, rng.uniform(-1, 1, (count, 4))
    th = rng.uniform(-np.pi, np.pi, count)
    xi = np.column_stack(
        [rng.uniform(-1, 1, count), rng.uniform(-1, 1, count), np.cos(th), np.sin(th), rng.uniform(0.2, 1.0, count)]
    )
    return xi, rng.uniform(-1, 1, (count, 2))


def _defect(model: fd.DiscreteModel, xi: np.ndarray) -> float:
    space = model.coords.space
    return max(float(space.defect(xi)), float(space.det_defect(xi)))


CASES = [(name, kind) for name in ("quadrotor", "unicycle_s1") for kind in ("closed-form", "newton")]


@pytest.mark.parametrize(("name", "kind"), CASES)
def test_c_step_matches_python_on_the_manifold(models, name, kind):
    """At 200 random points of the manifold with random v: the C step returns Python's
    code and, where OK, Python's ξ⁺ to 1e-13 relative; Φ, DΦ, the flat outputs and ψ too."""
    _, _, pair = models[name]
    model, c = pair[kind]
    xi, v = _random_points(name, np.random.default_rng(11), 200)
    py_next, py_ok, py_code = model.step_masked(xi, v)
    py_u, u_ok, _ = model.feedback_masked(xi, v)
    assert py_ok.sum() >= 190
    worst = 0.0
    for i in range(len(xi)):
        code, out = c.step(xi[i], v[i])
        assert code == py_code[i], (i, code, py_code[i])
        if code == 0:
            worst = max(worst, _rel(out, py_next[i]))
            assert _defect(model, out) <= DEFECT
        else:
            assert np.all(out == 12345.0)
        _, z = c.call("phi", model.n_z, xi[i])
        assert _rel(z, model.phi(xi[i])) <= REL
        _, J = c.call("phi_jacobian", model.n_z * model.n_xi, xi[i])
        assert _rel(J, model.jacobian(xi[i]).reshape(-1)) <= REL
        _, y = c.call("flat_outputs", len(model.certificate.flat_outputs), xi[i])
        assert _rel(y, model.flat_outputs(xi[i])) <= REL
        code, u = c.call("feedback", model.n_u, xi[i], v[i])
        assert code == 0 and u_ok[i] and _rel(u, py_u[i]) <= REL
    assert worst <= REL


@pytest.mark.parametrize(("name", "kind"), CASES)
def test_c_inverse_round_trip_on_the_manifold(models, name, kind):
    """Φ⁻¹(Φ(ξ)) = ξ in C at random points of the manifold (Newton from a guess off by
    a rotation of 0.05 rad and 0.05 elsewhere; the iterates stay on M)."""
    _, _, pair = models[name]
    model, c = pair[kind]
    rng = np.random.default_rng(12)
    xi, _ = _random_points(name, rng, 50)
    space = model.coords.space
    for i in range(len(xi)):
        guess = space.retract(xi[i], rng.uniform(-0.05, 0.05, model.n_z)) if kind == "newton" else None
        code, back = c.call("phi_inverse", model.n_xi, model.phi(xi[i]), guess)
        assert code == 0 and _rel(back, xi[i]) <= 1e-12, (i, code)
        assert _defect(model, back) <= DEFECT


def test_quadrotor_ten_thousand_closed_loop_c_steps_stay_on_so3(models):
    """10⁴ C steps of the closed loop v = K(z − z₀) (flatdisc_control) from a tilted,
    spinning state to hover, for each inverse: ‖RᵀR − I‖_F and |det R − 1| ≤ 1e-13
    after every step, the C trajectory equal to Python's (1e-10) and at hover at the end."""
    problem, K, pair = models["quadrotor"]
    x0 = np.array(problem.system.operating_point, dtype=float)
    rng = np.random.default_rng(13)
    start = x0.copy()
    start[:6] = rng.normal(scale=0.2, size=6)
    start[6:15] = Rotation.from_rotvec([0.3, -0.2, 0.25]).as_matrix().reshape(9)
    start[15:18] = [0.5, -0.4, 1.0]
    v_ref = np.zeros(4)
    for kind in ("closed-form", "newton"):
        model, c = pair[kind]
        z0 = np.ascontiguousarray(model.phi(x0))
        xi, py = start.copy(), start.copy()
        z, v, nxt = np.zeros(model.n_z), np.zeros(4), np.zeros(model.n_xi)
        worst, gap = 0.0, 0.0
        for k in range(10_000):
            c.lib.flatdisc_phi(c.p(xi), c.p(z))
            c.lib.flatdisc_control(c.p(z), c.p(z0), c.p(v_ref), c.p(v))
            assert c.lib.flatdisc_step(c.p(xi), c.p(v), c.p(nxt)) == 0, k
            xi[:] = nxt
            R = xi[6:15].reshape(3, 3)
            worst = max(worst, float(np.linalg.norm(R.T @ R - np.eye(3))), abs(float(np.linalg.det(R)) - 1.0))
            if k < 300:  # Python's trajectory alongside (the transient)
                py = model.step(py, (model.phi(py) - z0) @ K.T)
                gap = max(gap, _rel(xi, py))
        assert worst <= DEFECT, (kind, worst)
        assert gap <= 1e-10, (kind, gap)
        assert np.abs(model.phi(xi) - z0).max() < 1e-6, kind


def test_unicycle_ten_thousand_turning_c_steps_stay_on_s1(models):
    """10⁴ C steps turning at ω = 0.5 rad/s (v rotates the velocity (z2, z4), with the
    h ω²/2 correction that keeps the speed): 2500 rad of heading; |‖(c, s)‖ − 1| ≤ 1e-13
    after every step, for each inverse, and the C trajectory equal to Python's (1e-10)."""
    problem, _, pair = models["unicycle_s1"]
    h, om = problem.h, 0.5
    for kind in ("closed-form", "newton"):
        model, c = pair[kind]
        xi = np.array([0.0, 0.0, 1.0, 0.0, 0.5])
        py = xi.copy()
        z, v, nxt = np.zeros(model.n_z), np.zeros(2), np.zeros(model.n_xi)
        worst, gap = 0.0, 0.0
        for k in range(10_000):
            c.lib.flatdisc_phi(c.p(xi), c.p(z))
            v[:] = om * np.array([-z[3], z[1]]) - 0.5 * h * om**2 * np.array([z[1], z[3]])
            assert c.lib.flatdisc_step(c.p(xi), c.p(v), c.p(nxt)) == 0, k
            xi[:] = nxt
            worst = max(worst, abs(float(np.hypot(xi[2], xi[3])) - 1.0))
            if k < 300:
                zp = model.phi(py)
                py = model.step(py, om * np.array([-zp[3], zp[1]]) - 0.5 * h * om**2 * np.array([zp[1], zp[3]]))
                gap = max(gap, _rel(xi, py))
        assert worst <= DEFECT, (kind, worst)
        assert gap <= 1e-10, (kind, gap)
        assert abs(xi[4] - 0.5) < 1e-3, kind  # the speed kept, the heading turned


def test_quadrotor_chart_exits_return_pythons_codes(models):
    """Closed form: z11 = −g (no vertical thrust: the guard z11 + g ≠ 0) and a step across
    the yaw chart's cut at ±π (Φ(Φ⁻¹(w)) = w fails: another branch of atan2) return the
    codes Python gives and leave the output untouched; Newton on SO(3) meets the same
    cut and returns Python's code too."""
    problem, _, pair = models["quadrotor"]
    model, c = pair["closed-form"]
    z = model.phi(np.array(problem.system.operating_point, dtype=float))
    z[2] = 0.3  # a horizontal acceleration
    z[10] = -9.81 + 1e-13  # |z11 + g| ≤ DENOMINATOR_MIN
    _, ok, py_code = model.inverse.solve(z[None])
    assert not ok[0] and py_code[0] == ChartExit.SINGULAR_INVERSE
    code, out = c.call("phi_inverse", model.n_xi, z, None)
    assert code == py_code[0] and np.all(out == 12345.0)
    for z3, z11 in ((0.3, -9.81), (0.0, -9.81)):  # exactly −g: guards that are 0/0 or ∞/∞ (NaN)
        z[2], z[10] = z3, z11
        _, ok, py_code = model.inverse.solve(z[None])
        code, out = c.call("phi_inverse", model.n_xi, z, None)
        assert not ok[0] and code == py_code[0] != 0 and np.all(out == 12345.0), (z3, code, py_code)
    # yaw ψ = π − 0.002 turning at 1 rad/s: w13 = ψ + h·ψ' > π, atan2 comes back near −π
    xi = np.array(problem.system.operating_point, dtype=float)
    psi = np.pi - 0.002
    xi[6:15] = Rotation.from_euler("z", psi).as_matrix().reshape(9)
    xi[17] = 1.0
    assert abs(model.phi(xi)[12] - psi) < 1e-12
    v = np.zeros(4)
    _, ok, py_code = model.step_masked(xi, v)
    assert not ok and py_code == ChartExit.BRANCH
    code, out = c.step(xi, v)
    assert code == py_code and np.all(out == 12345.0)
    # Newton on SO(3) from the same state also meets the cut (no point of M has yaw > π)
    newton, cn = pair["newton"]
    _, ok, py_code = newton.step_masked(xi, v)
    code, out = cn.step(xi, v)
    assert not ok and code == py_code != 0 and np.all(out == 12345.0)


def test_unicycle_chart_exits_return_pythons_codes(models):
    """Speed driven to zero in one step (w2 = w4 = 0): the closed form's denominator
    √(z2² + z4²) vanishes (a chart exit); Newton on S¹ lands on speed 0 in one step (a
    preimage on the chart boundary), and a following step from there meets a singular
    DΦ·T. C returns Python's code (and where OK Python's ξ⁺). Newton needs a guess: NULL
    is refused with FLATDISC_ERR_NO_GUESS, as in Python."""
    problem, _, pair = models["unicycle_s1"]
    xi = np.array([0.0, 0.0, 1.0, 0.0, 0.5])
    v = np.array([-0.5 / problem.h, 0.0])
    model, c = pair["closed-form"]
    assert np.abs(model.linear.step(model.phi(xi), v)[[1, 3]]).max() == 0.0
    _, ok, py_code = model.step_masked(xi, v)
    code, out = c.step(xi, v)
    assert not ok and code == py_code == ChartExit.SINGULAR_INVERSE and np.all(out == 12345.0)
    model, c = pair["newton"]
    py, ok, py_code = model.step_masked(xi, v)
    code, out = c.step(xi, v)
    assert ok and code == 0 and _rel(out, py) <= REL and abs(out[4]) <= 1e-15
    _, ok, py_code = model.step_masked(out, np.array([0.0, 1.0]))  # from speed 0
    code, out2 = c.step(out, np.array([0.0, 1.0]))
    assert not ok and code == py_code == ChartExit.NEWTON_SINGULAR and np.all(out2 == 12345.0)
    model, c = pair["newton"]
    z = model.phi(xi)
    _, ok, py_code = model.inverse.solve(z[None])
    code, _ = c.call("phi_inverse", model.n_xi, z, None)
    assert not ok[0] and code == py_code[0] == ChartExit.NO_GUESS


def test_header_dimensions_and_a_harness_on_the_manifold(models, tmp_path):
    """FLATDISC_NZ (= n_z, the manifold's dimension) sizes z, A_h, B_h and K, FLATDISC_NXI
    the ambient ξ; a plain C program built on the macros (linked with -lm only) runs 50
    closed-loop steps from the operating point tilted by 0.2 rad, equal to Python's."""
    problem, K, pair = models["quadrotor"]
    model, _ = pair["closed-form"]
    header = c_sources(model, K=K)["flatdisc_model.h"]
    for text in (
        "#define FLATDISC_NXI 20",
        "#define FLATDISC_NZ 14",
        "extern const double flatdisc_A_h[FLATDISC_NZ][FLATDISC_NZ];",
        "extern const double flatdisc_B_h[FLATDISC_NZ][FLATDISC_NV];",
        "extern const double flatdisc_K[FLATDISC_NV][FLATDISC_NZ];",
        "SO3 (R11, R12, R13, R21, R22, R23, R31, R32, R33)",
    ):
        assert text in header, text
    write_c(model, tmp_path, K=K)
    x0 = np.array(problem.system.operating_point, dtype=float)
    start = x0.copy()
    start[6:15] = Rotation.from_rotvec([0.2, 0.0, 0.0]).as_matrix().reshape(9)
    init = ", ".join(repr(float(c)) for c in start)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "flatdisc_model.h"\n'
        "int main(void) {\n"
        f"  double xi[FLATDISC_NXI] = {{{init}}}, xi0[FLATDISC_NXI] = {{{', '.join(map(repr, x0.tolist()))}}};\n"
        "  double nxt[FLATDISC_NXI], z[FLATDISC_NZ], z0[FLATDISC_NZ], v[FLATDISC_NV], v0[FLATDISC_NV] = {0};\n"
        "  flatdisc_phi(xi0, z0);\n"
        "  for (int k = 0; k < 50; ++k) {\n"
        "    flatdisc_phi(xi, z);\n"
        "    flatdisc_control(z, z0, v0, v);\n"
        "    int rc = flatdisc_step(xi, v, nxt);\n"
        '    if (rc != FLATDISC_OK) { printf("%s\\n", flatdisc_strerror(rc)); return 1; }\n'
        "    for (int i = 0; i < FLATDISC_NXI; ++i) xi[i] = nxt[i];\n"
        "  }\n"
        '  for (int i = 0; i < FLATDISC_NXI; ++i) printf("%.17g ", xi[i]);\n'
        "  return 0;\n}\n"
    )
    exe = tmp_path / "harness"
    subprocess.run(
        [CC, *FLAGS, "-o", str(exe), str(tmp_path / "main.c"), str(tmp_path / "flatdisc_model.c"), "-lm"],
        check=True,
        capture_output=True,
    )
    out = np.array(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split(), dtype=float)
    z0, py = model.phi(x0), start
    for _ in range(50):
        py = model.step(py, (model.phi(py) - z0) @ K.T)
    assert _rel(out, py) <= 1e-12


def test_manifold_helpers_of_every_kind_equal_the_state_space(tmp_path):
    """The generated tangent basis, retraction and projection of a state space with an
    SO(3), an S¹, an S² and an S³ block between Euclidean entries (non-contiguous blocks)
    equal StateSpace.tangent, .retract(ξ, −t d) and .project to rounding; retracted points
    lie on M; a block with det R < 0 is refused (0), as documented."""
    import sympy as sp

    from flatdisc.export.c import emit_manifold_helpers
    from flatdisc.export.c_printer import template
    from flatdisc.model.manifold import Manifold, StateSpace

    xi = sp.symbols("e1 r1:10 e2 c1:3 s1:4 e3 q1:5", real=True)
    blocks = [
        Manifold("SO3", xi[1:10]),
        Manifold("S1", xi[11:13]),
        Manifold("S2", xi[13:16]),
        Manifold("S3", xi[17:21]),
    ]
    space = StateSpace(xi, blocks)
    n, d = space.N, space.dim
    assert (n, d) == (21, 12)
    lines = [
        "#include <math.h>",
        "#include <stddef.h>",
        *template("helpers.c"),
        *emit_manifold_helpers(space),
        "void t_basis(const double x[], double T[]) { tangent_basis(x, T); }",
        "void t_retract(const double x[], const double d[], double t, double out[]) { manifold_retract(x, d, t, out); }",
        "int t_project(double x[]) { return manifold_project(x); }",
        "double t_max_abs(const double a[], int k) { return max_abs(a, k); }",
    ]
    (tmp_path / "m.c").write_text("\n".join(lines) + "\n")
    so = tmp_path / "libm_helpers.so"
    subprocess.run([CC, *FLAGS, "-shared", "-fPIC", "-o", str(so), str(tmp_path / "m.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    lib.t_basis.argtypes = [DP, DP]
    lib.t_retract.argtypes = [DP, DP, ctypes.c_double, DP]
    lib.t_project.argtypes = [DP]
    lib.t_project.restype = ctypes.c_int
    rng = np.random.default_rng(14)
    p = CModel.p
    for _ in range(50):
        x = space.project(rng.normal(size=n))
        T = np.zeros(n * d)
        lib.t_basis(p(x), p(T))
        assert np.abs(T.reshape(n, d) - space.tangent(x)).max() <= 1e-15
        dd, t = rng.normal(size=d), float(rng.uniform(0.1, 2.0))
        out = np.zeros(n)
        lib.t_retract(p(x), p(dd), t, p(out))
        ref = space.retract(x, -(t * dd))
        assert np.abs(out - ref).max() <= 1e-14 and float(space.defect(out)) <= 1e-14
        off = x + rng.normal(scale=1e-3, size=n)  # near M: projected as Python projects
        y = off.copy()
        assert lib.t_project(p(y)) == 1
        assert np.abs(y - space.project(off)).max() <= 1e-14 and float(space.defect(y)) <= 1e-15
    y = space.project(rng.normal(size=n))
    y[1:10] = -y[1:10]  # det R = −1
    assert lib.t_project(p(y)) == 0
