"""The Python API (flatdisc.check, run, compare, analyze, derive, sweep, export_code):
each result's to_dict() is what the command prints with --json or writes as its JSON file,
write() writes the command's files, plot() is a matplotlib Figure, repr is short, and the
run's python-control view holds the same arrays."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.cli import bundled_example

DIWOLD = bundled_example("diwold")
TIMING_KEYS = {"timings_seconds", "seconds", "seconds_discretize", "step_seconds"}


def _untimed(value):
    """A JSON object without its wall-clock entries."""
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [_untimed(v) for v in value]
    return value


def _short_repr(obj, name: str) -> str:
    text = repr(obj)
    assert text.startswith(f"<flatdisc.{type(obj).__name__} {name!r}>")
    assert len(text.splitlines()) <= 6 and len(text) < 800
    assert "array(" not in text and "Matrix(" not in text
    return text


def _balanced(latex: str) -> bool:
    depth = 0
    for ch in latex.replace(r"\{", "").replace(r"\}", ""):
        depth += {"{": 1, "}": -1}.get(ch, 0)
        if depth < 0:
            return False
    return depth == 0 and latex.count(r"\left") == latex.count(r"\right")


@pytest.fixture(scope="module")
def diwold_run():
    return fd.run(DIWOLD, progress=False)


def test_check_is_the_cli_report_and_its_certificate_in_latex(cli, diwold_problem):
    result = fd.check(DIWOLD, progress=False)
    code, out, _ = cli("check", DIWOLD, "--json")
    assert code == 0 and result.to_dict() == json.loads(out)
    assert fd.check(diwold_problem, progress=False).to_dict() == result.to_dict()  # a loaded Problem
    assert "certificate verified" in _short_repr(result, "diwold")
    for latex in (result._repr_latex_(), result.certificate._repr_latex_()):
        assert latex.startswith("$$\\begin{aligned}") and latex.endswith("\\end{aligned}$$") and _balanced(latex)
        for phi in result.certificate.phi:
            assert sp.latex(phi) in latex
        for psi in result.certificate.psi:
            assert sp.latex(psi) in latex
    # the report's A_h, B_h are the exact discretization's to rounding (α = 0: I + hA, hB)
    A, B = result.certificate.numeric_AB()
    h = diwold_problem.h
    assert np.allclose(result.A_h, np.eye(len(A)) + h * A) and np.allclose(result.B_h, h * B)


def test_run_is_the_cli_summary_and_writes_its_files(cli, diwold_run, tmp_path):
    result = diwold_run
    paths = result.write(tmp_path / "api")
    assert [p.name for p in paths] == ["summary.json", "trajectory.csv", "figure.png"]
    written = json.loads((tmp_path / "api" / "summary.json").read_text())
    assert written == result.to_dict()  # to_dict is summary.json, timings included
    code, out, _ = cli("run", DIWOLD, "--json", "--out", tmp_path / "cli")
    assert code == 0 and _untimed(json.loads(out)) == _untimed(result.to_dict())
    assert (tmp_path / "cli" / "trajectory.csv").read_text() == (tmp_path / "api" / "trajectory.csv").read_text()
    assert result.verdict == "converged" and result.complete and result.error is None
    result.raise_for_verdict()  # converged: nothing raised
    text = _short_repr(result, "diwold")
    assert "converged" in text


def test_run_signals_follow_python_control_and_to_control_holds_them(diwold_run, diwold_vc):
    r = diwold_run
    K = len(r.time) - 1
    n, m = r.problem.system.n, r.problem.system.m
    assert r.states.shape == (n, K + 1) and r.inputs.shape == (m, K + 1) and r.outputs.shape == (1, K + 1)
    assert np.all(np.isnan(r.inputs[:, -1])) and np.all(np.isfinite(r.inputs[:, :-1]))
    # the outputs are the flat outputs φ of the recorded states (x(kh), y[k])
    phi = sp.lambdify(diwold_vc.xi, list(diwold_vc.flat_outputs), "numpy")
    assert np.allclose(np.array(phi(*r.states)), r.outputs, rtol=1e-13, atol=1e-15)
    # the zero-order hold: u[k] = ψ(x[k], v[k]) on the model state (the plant's at a reset)
    psi = sp.lambdify((*diwold_vc.xi, *diwold_vc.v), list(diwold_vc.psi), "numpy")
    cl = r.closed_loop
    x = cl.x_model.copy()
    x[cl.resets] = cl.x_plant[cl.resets]
    assert np.allclose(np.array(psi(*x[:-1].T, *cl.v.T)), r.inputs[:, :-1], rtol=1e-12, atol=1e-14)
    resp = r.to_control()
    assert np.array_equal(resp.time, r.time)
    assert np.array_equal(resp.states, r.states)
    assert np.array_equal(resp.outputs, r.outputs)
    assert np.array_equal(resp.inputs, r.inputs, equal_nan=True)
    assert resp.state_labels == ["x1", "x2"] and resp.input_labels == ["u"] and resp.output_labels == ["phi1"]


def test_run_plot_is_the_four_panel_figure(diwold_run):
    from matplotlib.figure import Figure

    fig = diwold_run.plot()
    assert isinstance(fig, Figure)
    titles = [ax.get_title() for ax in fig.axes]
    for panel in ("(a)", "(b)", "(c)", "(d)"):
        assert sum(t.startswith(panel) for t in titles) == 1
    assert "matplotlib.pyplot" not in sys.modules or fig.canvas.manager is None  # not a pyplot figure


def test_sweep_is_the_cli_sweep_json(cli, tmp_path):
    result = fd.sweep(DIWOLD, samples=3, check=1, progress=False)
    code, out, _ = cli("sweep", DIWOLD, "--samples", "3", "--check", "1", "--json", "--out", tmp_path / "cli")
    assert code == 0 and _untimed(json.loads(out)) == _untimed(result.to_dict())
    result.write(tmp_path / "api")
    assert (tmp_path / "cli" / "sweep.csv").read_text() == (tmp_path / "api" / "sweep.csv").read_text()
    assert json.loads((tmp_path / "api" / "sweep.json").read_text()) == result.to_dict()
    assert result.x0.shape == (3, 2) and result.tracking_error_final.shape == (3, 1)
    # the same initial states given as an array give the same closed loops
    again = fd.sweep(DIWOLD, initial_states=result.x0, check=0, progress=False)
    assert np.array_equal(again.tracking_error_final, result.tracking_error_final)
    assert again.status == result.status
    fig = result.plot()
    assert len(fig.axes) == 2 and all(ax.get_ylabel() == "samples" for ax in fig.axes)
    assert "3 closed loops" in _short_repr(result, "diwold")


@pytest.mark.slow
def test_compare_is_the_cli_compare_json(cli, tmp_path):
    result = fd.compare(DIWOLD, levels=2, progress=False)
    code, out, _ = cli("compare", DIWOLD, "--levels", "2", "--json", "--out", tmp_path / "cli")
    assert code == 0 and _untimed(json.loads(out)) == _untimed(result.to_dict())
    result.write(tmp_path / "api")
    assert _untimed(json.loads((tmp_path / "api" / "compare.json").read_text())) == _untimed(result.to_dict())
    # errors of flat α = 0 fall like h (first order): halving h about halves the error
    e = result.errors("flat-alpha-0")
    assert e.shape == (2, 2) and 1.6 < e[0, 1] / e[1, 1] < 2.5
    fig = result.plot()
    assert len(fig.axes) == 1 and fig.axes[0].get_xscale() == "log" and fig.axes[0].get_yscale() == "log"
    assert len(result.plot("tracking").axes) == 1  # one flat output
    with pytest.raises(fd.InputError):
        result.plot("bode")
    with pytest.raises(fd.InputError):
        result.errors("heun")
    assert "flat-alpha-0 1.00 (1)" in _short_repr(result, "diwold")


def test_analyze_is_the_cli_report(cli, diwold_problem):
    result = fd.analyze(DIWOLD, scheme="euler", progress=False)
    code, out, _ = cli("analyze", DIWOLD, "--scheme", "euler", "--json")
    assert code == 0 and _untimed(json.loads(out)) == _untimed(result.to_dict())
    assert result.verdict == "not flat"  # Diwold: explicit Euler of a flat system that is not difference flat
    flat = fd.analyze(diwold_problem, progress=False)  # the lifted scheme, from a loaded Problem
    assert flat.flat and flat.dimensions[-1] == diwold_problem.system.n
    assert "not flat" in _short_repr(result, "diwold")


def test_derive_is_the_cli_report(cli):
    result = fd.derive(DIWOLD, progress=False)
    code, out, _ = cli("derive", DIWOLD, "--json")
    assert code == 0 and json.loads(out) == result.to_dict()
    # the derived certificate verifies: DΦ·F = AΦ + Bv with the derived chains
    vc = fd.verify(result.problem.system, result.certificate.certificate)
    assert vc.kappa == result.chains
    assert sp.latex(result.certificate.phi[0]) in result._repr_latex_()
    _short_repr(result, "diwold")


def test_export_code_writes_the_cli_files(cli, tmp_path):
    result = fd.export_code(DIWOLD)
    code, _, _ = cli("export", DIWOLD, "--lang", "c", "--out", tmp_path / "cli")
    assert code == 0
    paths = result.write(tmp_path / "api")
    for p in paths:
        assert p.read_text() == (tmp_path / "cli" / p.name).read_text()
    assert result.to_dict()["files"] == ["flatdisc_model.h", "flatdisc_model.c"]
    _short_repr(result, "diwold")


def test_bad_input_raises_typed_errors(tmp_path):
    with pytest.raises(fd.ConfigError):
        fd.check(tmp_path / "missing.toml", progress=False)
    with pytest.raises(fd.ConfigError):
        fd.check(42, progress=False)  # type: ignore[arg-type]
    with pytest.raises(fd.ConfigError):
        fd.run(bundled_example("discrete_nonflat"), progress=False)
    with pytest.raises(fd.ConfigError):
        fd.sweep(DIWOLD, samples=0)
    with pytest.raises(fd.ConfigError):
        fd.sweep(DIWOLD)  # neither samples nor initial states
    with pytest.raises(fd.ConfigError):
        fd.sweep(DIWOLD, initial_states=np.zeros((2, 5)))
    with pytest.raises(fd.InputError):
        fd.compare(DIWOLD, levels=1)
    with pytest.raises(fd.ConfigError):
        fd.export_code(DIWOLD, inverse="bisection")
    with pytest.raises(fd.ConfigError):
        fd.export_code(DIWOLD, lang="rust")


def test_import_stays_light():
    code = "import sys, flatdisc; assert 'matplotlib' not in sys.modules and 'control' not in sys.modules, 'heavy'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_readme_api_example_runs(tmp_path, monkeypatch):
    """README's "Every command as a function" block (a plain block) runs and its asserts hold."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    section = readme[readme.index("### Every command as a function") :]
    block = re.search(r"```py\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    block = block.replace('"examples/', f'"{root}/examples/')
    exec(compile(block, "README.md[api]", "exec"), {})
    assert json.loads((tmp_path / "flatdisc-out" / "summary.json").read_text())["verdict"] == "converged"


def test_a_run_that_leaves_the_chart_is_returned_and_raised_on_request(write):
    seed = bundled_example("seed").read_text()
    text = seed.replace("initial_state = [0.5, 0.2, 0.1, 0.2]", "initial_state = [0.5, 0.2, -0.5, 1.0]").replace(
        "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]", "gain = [[-20, -20, -20, 0, 0], [0, 0, 0, -20, -20]]"
    )
    result = fd.run(write(text), progress=False)
    assert not result.complete and isinstance(result.error, fd.ChartError)
    K = result.to_dict()["steps_completed"]
    assert K < result.to_dict()["steps"] and result.states.shape == (5, K + 1) and result.inputs.shape == (2, K + 1)
    assert result.to_control().success is False
    assert "stopped: ChartError" in _short_repr(result, "seed-example")
    with pytest.raises(fd.ChartError):
        result.raise_for_verdict()
    unstable = seed.replace(
        "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]", "gain = [[1, 0, 0, 0, 0], [0, 0, 0, 1, 0]]"
    )
    with pytest.raises(fd.UnstableGainError):
        fd.run(write(unstable, "unstable.toml"), progress=False)
