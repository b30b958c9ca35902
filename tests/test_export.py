"""`flatdisc export --lang c`: the generated C99 agrees with the Python model to 1e-12,
reports leaving the chart with a code (never NaN), and builds with only libm."""

from __future__ import annotations

import argparse
import ctypes
import shutil
import subprocess

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.chart_exit import ChartExit
from flatdisc.commands import export as export_cmd
from flatdisc.export import ERROR_CODES, c_sources, write_c

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
DP = ctypes.POINTER(ctypes.c_double)


class CModel:
    """The exported functions through ctypes, on 1-D float arrays."""

    def __init__(self, lib: ctypes.CDLL, n: int, m: int, nu: int, has_control: bool) -> None:
        self.lib, self.n, self.m, self.nu = lib, n, m, nu
        for name in ("flatdisc_step", "flatdisc_feedback", "flatdisc_phi_inverse"):
            getattr(lib, name).argtypes = [DP, DP, DP]
            getattr(lib, name).restype = ctypes.c_int
        for name in ("flatdisc_phi", "flatdisc_flat_outputs"):
            getattr(lib, name).argtypes = [DP, DP]
            getattr(lib, name).restype = None
        if has_control:
            lib.flatdisc_control.argtypes = [DP, DP, DP, DP]
            lib.flatdisc_control.restype = None
        lib.flatdisc_strerror.argtypes = [ctypes.c_int]
        lib.flatdisc_strerror.restype = ctypes.c_char_p

    @staticmethod
    def _p(a: np.ndarray):
        return a.ctypes.data_as(DP)

    def call(self, name: str, out_size: int, *args: np.ndarray, fill: float = 12345.0):
        args = [np.ascontiguousarray(a, dtype=float) for a in args]
        out = np.full(out_size, fill)
        code = getattr(self.lib, name)(*(self._p(a) for a in args), self._p(out))
        return code, out


def _build(model, tmp_path, name, K=None) -> CModel:
    folder = tmp_path / name
    write_c(model, folder, K=K)
    lib = folder / "libflatdisc_model.so"
    subprocess.run(
        [CC, *FLAGS, "-shared", "-fPIC", "-o", str(lib), str(folder / "flatdisc_model.c"), "-lm"],
        check=True,
        capture_output=True,
    )
    return CModel(ctypes.CDLL(str(lib)), model.n_xi, model.n_v, model.n_u, K is not None)


def _close(c: np.ndarray, py: np.ndarray, tol: float = 1e-12) -> bool:
    return bool(np.all(np.abs(c - py) <= tol * (1 + np.abs(py))))


@pytest.fixture(scope="module")
def seed(seed_problem, seed_vc, tmp_path_factory):
    model = fd.discretize(seed_vc, seed_problem.map, seed_problem.h)
    K = np.array(seed_problem.controller.gain, dtype=float)
    return model, K, _build(model, tmp_path_factory.mktemp("c"), "seed", K)


def test_seed_matches_python_on_random_points(seed):
    model, K, c = seed
    assert model.inverse.method == "closed-form"
    rng = np.random.default_rng(1)
    center = np.array([0.5, 0.2, 0.1, 0.2, 0.0])
    xi = center + rng.uniform(-0.3, 0.3, size=(400, 5))
    v = rng.uniform(-1.0, 1.0, size=(400, 2))
    py_next, py_ok, _ = model.step_masked(xi, v)
    py_u, u_ok, _ = model.feedback_masked(xi, v)
    assert py_ok.sum() > 300
    for i in range(len(xi)):
        code, out = c.call("flatdisc_step", 5, xi[i], v[i])
        assert (code == 0) == bool(py_ok[i])
        if code == 0:
            assert _close(out, py_next[i]), (xi[i], v[i], out, py_next[i])
        _, z = c.call("flatdisc_phi", 5, xi[i])
        assert _close(z, model.phi(xi[i]))
        _, flat = c.call("flatdisc_flat_outputs", 2, xi[i])
        assert _close(flat, model.flat_outputs(xi[i]))
        code, u = c.call("flatdisc_feedback", 2, xi[i], v[i])
        assert code == 0 and u_ok[i] and _close(u, py_u[i])
        z_ref, v_ref = rng.normal(size=5), rng.normal(size=2)
        c.lib.flatdisc_control(*(c._p(a) for a in (z, z_ref, v_ref)), c._p(vc := np.zeros(2)))
        assert _close(vc, v_ref + K @ (z - z_ref))


def test_seed_inverse_round_trip(seed):
    model, _, c = seed
    xi = np.array([0.45, 0.25, 0.05, 0.3, 0.1])
    z = model.phi(xi)
    code, back = c.call("flatdisc_phi_inverse", 5, z, np.zeros(5))
    assert code == 0 and _close(back, xi)


def test_leaving_the_chart_returns_a_code_and_writes_nothing(seed):
    model, _, c = seed
    # a negative discriminant: (1 + z3)^2 < 4 z4 z5
    z = np.array([0.0, 0.0, 0.0, 1.0, 1.0])
    _, ok, py_code = model.inverse.solve(z[None])
    assert not ok[0] and py_code[0] == ChartExit.DISCRIMINANT
    code, out = c.call("flatdisc_phi_inverse", 5, z, np.zeros(5))
    assert code == ERROR_CODES["FLATDISC_ERR_DISCRIMINANT"][0] == py_code[0]
    assert np.all(out == 12345.0)
    assert b"discriminant" in c.lib.flatdisc_strerror(code)
    # the feedback is singular on 1 + x3 − x4 y = 0
    xi = np.array([0.5, 0.2, -0.5, 1.0, 0.5])
    with pytest.raises(fd.ChartError):
        model.feedback(xi, np.zeros(2))
    code, u = c.call("flatdisc_feedback", 2, xi, np.zeros(2))
    assert code == ERROR_CODES["FLATDISC_ERR_FEEDBACK_SINGULAR"][0] and np.all(u == 12345.0)
    # a step that leaves the chart: Python's step refuses it, C returns nonzero
    xi = np.array([0.5, 0.2, 0.1, 0.2, 0.0])
    v = np.array([0.0, 40.0])  # (1 + w3)² − 4 w4 w5 = 1.21 − 0.04 v2 < 0
    _, ok, _ = model.step_masked(xi, v)
    code, out = c.call("flatdisc_step", 5, xi, v)
    assert not ok and code != 0 and np.all(out == 12345.0)


def test_error_codes_and_texts_are_the_chart_exits(seed):
    """The C codes and flatdisc_strerror texts are generated from ChartExit (one encoding)."""
    _, _, c = seed
    for kind in ChartExit:
        assert ERROR_CODES[kind.c_name] == (int(kind), kind.message)
        assert c.lib.flatdisc_strerror(int(kind)).decode() == kind.message


def test_newton_inverse_unicycle(unicycle_problem, tmp_path):
    vc = fd.verify(unicycle_problem.system, unicycle_problem.certificate)
    model = fd.discretize(vc, unicycle_problem.map, unicycle_problem.h, inverse="newton")
    c = _build(model, tmp_path, "unicycle")
    assert "FLATDISC_CLOSED_FORM_INVERSE 0" in (tmp_path / "unicycle" / "flatdisc_model.h").read_text()
    rng = np.random.default_rng(2)
    xi = np.array([0.0, 0.0, 0.3, 1.0]) + rng.uniform(-0.5, 0.5, size=(200, 4))
    v = rng.uniform(-2.0, 2.0, size=(200, 2))
    py_next, ok, _ = model.step_masked(xi, v)
    assert ok.all()
    for i in range(len(xi)):
        code, out = c.call("flatdisc_step", 4, xi[i], v[i])
        assert code == 0 and _close(out, py_next[i]), (out, py_next[i])
    # Newton needs a guess: NULL is refused with a code
    code = c.lib.flatdisc_phi_inverse(c._p(model.phi(xi[0])), None, c._p(np.zeros(4)))
    assert code == ERROR_CODES["FLATDISC_ERR_NO_GUESS"][0]
    # ξ = 0 (speed zero) is on the chart boundary: det DΦ = ξ
    z, guess = np.array([0.0, 0.1, 0.0, 0.1]), np.array([0.0, 0.0, 0.3, 0.0])
    _, ok, py_code = model.inverse.solve(z[None], guess[None])
    assert not ok[0] and py_code[0] == ChartExit.NEWTON_SINGULAR
    assert "singular" in model.inverse.explain(py_code[0], z, guess)
    code, out = c.call("flatdisc_phi_inverse", 4, z, guess)
    assert code == ERROR_CODES["FLATDISC_ERR_NEWTON_SINGULAR"][0] == py_code[0] and np.all(out == 12345.0)


def test_harness_with_only_libm(seed, tmp_path):
    """A plain C program using the header's macros, linked with -lm only, runs ten steps
    of the model and prints them; they equal the Python model's steps."""
    model, _, _ = seed
    write_c(model, tmp_path)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "flatdisc_model.h"\n'
        "int main(void) {\n"
        "  double xi[FLATDISC_NXI] = {0.5, 0.2, 0.1, 0.2, 0.0}, nxt[FLATDISC_NXI], v[FLATDISC_NV] = {0.1, -0.2};\n"
        "  double u[FLATDISC_NU];\n"
        '  printf("%d %d %d %.17g\\n", FLATDISC_NXI, FLATDISC_NV, FLATDISC_NU, FLATDISC_H);\n'
        "  for (int k = 0; k < 10; ++k) {\n"
        "    if (flatdisc_feedback(xi, v, u) != FLATDISC_OK) return 2;\n"
        "    int rc = flatdisc_step(xi, v, nxt);\n"
        '    if (rc != FLATDISC_OK) { printf("%s\\n", flatdisc_strerror(rc)); return 1; }\n'
        '    for (int i = 0; i < FLATDISC_NXI; ++i) { xi[i] = nxt[i]; printf("%.17g ", xi[i]); }\n'
        '    printf("\\n");\n'
        "  }\n  return 0;\n}\n"
    )
    exe = tmp_path / "harness"
    subprocess.run(
        [CC, *FLAGS, "-o", str(exe), str(tmp_path / "main.c"), str(tmp_path / "flatdisc_model.c"), "-lm"],
        check=True,
        capture_output=True,
    )
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.splitlines()
    nxi, nv, nu, h = lines[0].split()
    assert (int(nxi), int(nv), int(nu), float(h)) == (5, 2, 2, 0.05)
    xi = np.array([0.5, 0.2, 0.1, 0.2, 0.0])
    for line in lines[1:]:
        xi = model.step(xi, np.array([0.1, -0.2]))
        assert _close(np.array(line.split(), dtype=float), xi)


def test_export_command(tmp_path, capsys):
    args = argparse.Namespace(config=None, lang="c", out=tmp_path, inverse="auto", allow_unstable=False)
    assert export_cmd.run(args) == 0
    header = (tmp_path / "flatdisc_model.h").read_text()
    for text in (
        "#define FLATDISC_NXI 5",
        "#define FLATDISC_NV 2",
        "#define FLATDISC_NU 2",
        "int flatdisc_step(const double xi[], const double v[], double xi_next[]);",
        "void flatdisc_phi(const double xi[], double z[]);",
        "int flatdisc_feedback(const double xi[], const double v[], double u[]);",
    ):
        assert text in header
    source = (tmp_path / "flatdisc_model.c").read_text()
    assert "#include <math.h>" in source and "pow(" not in source
    assert "wrote" in capsys.readouterr().out


def test_export_without_controller(diwold_problem, diwold_vc):
    model = fd.discretize(diwold_vc, diwold_problem.map, diwold_problem.h)
    files = c_sources(model)
    assert "FLATDISC_HAS_CONTROL 0" in files["flatdisc_model.h"]
    assert "flatdisc_control" not in files["flatdisc_model.c"]


def test_expression_without_a_c99_form_is_a_config_error():
    """|asin(tanh x1 / 2)| in Φ: SymPy's derivative (DΦ, used by the C Newton) has re/im
    parts that C99 cannot write; the export refuses with one typed line, while the Python
    model evaluates it (SymPy's lambdify) and equals SymPy."""
    import sympy as sp

    x1, x2 = fd.symbols(["x1", "x2"])
    (u,), (v,) = fd.symbols(["u"]), fd.symbols(["v"])
    H = sp.Abs(sp.asin(sp.tanh(x1) / 2))
    z2 = x2 + H
    system = fd.ContinuousSystem(
        states=(x1, x2), inputs=(u,), dynamics=(z2, (2 + sp.sin(x1)) * u - sp.diff(H, x1) * z2), name="abs-asin"
    )
    cert = fd.Certificate((), (v,), (), (v / (2 + sp.sin(x1)),), (x1, z2))
    model = fd.discretize(fd.verify(system, cert), fd.Alpha(0.0), 0.05, inverse="newton")
    slope = sp.diff(H, x1).subs(x1, sp.Float(0.3, precision=53)).evalf(30)
    assert abs(model.jacobian(np.array([0.3, 0.2]))[1, 0] - float(slope)) <= 1e-12 * abs(float(slope))
    with pytest.raises(fd.ConfigError, match="cannot be written in C99"):
        c_sources(model)


def test_header_names_the_map_in_words_not_its_repr(tmp_path):
    """The C header comment says which scheme it is, in ASCII words, never a Python repr."""
    import flatdisc as fd
    from flatdisc.examples_path import bundled_example
    from flatdisc.export.c import write_c
    from flatdisc.maps.names import ascii_scheme_name

    problem = fd.load(bundled_example("seed"))
    vc = fd.verify(problem.system, problem.certificate)
    for dmap in (fd.Alpha(0.5), fd.Exact()):
        model = fd.discretize(vc, dmap, h=0.05)
        paths = write_c(model, tmp_path / type(dmap).__name__)
        header = next(p for p in paths if str(p).endswith(".h")).read_text()
        assert ascii_scheme_name(dmap) in header
        assert repr(dmap) not in header
        assert header.isascii()
