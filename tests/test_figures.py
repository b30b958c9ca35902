"""The figures are drawn without pyplot and without switching the caller's backend."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = r"""
import sys
from types import SimpleNamespace

import matplotlib
import numpy as np

matplotlib.use("svg")  # the caller's choice, which the library must leave alone
from flatdisc.figures.comparison import convergence_png, tracking_png

h = np.array([0.1, 0.05, 0.025])
png = convergence_png([("first order", list(zip(h, h))), ("second order", list(zip(h, h**2)))], "t")
t = np.linspace(0.0, 1.0, 11)
run = SimpleNamespace(t=t, flat_plant=np.c_[np.exp(-t)], flat_ref=np.zeros((11, 1)))
png2 = tracking_png([("a", run), ("missing", None)], ["y"], "t")
assert png[:8] == png2[:8] == b"\x89PNG\r\n\x1a\n"
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
print("ok")
"""


def test_figures_leave_backend_and_pyplot_alone():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def _repr_like(text: str) -> bool:
    """A Python repr such as ``Alpha(alpha=0.0)`` or ``Exact()``."""
    import re

    return re.search(r"\b[A-Z]\w*\((\w+=|\))", text) is not None


def test_scheme_and_reset_names_are_readable():
    from flatdisc.figures.labels import reset_text
    from flatdisc.maps import Alpha, Exact
    from flatdisc.maps.names import scheme_name

    names = [scheme_name(m) for m in (Alpha(0.0), Alpha(0.5), Alpha(1.0), Alpha(0.3), Exact())]
    assert not any(_repr_like(n) for n in names)
    assert len(set(names)) == len(names)  # every map named differently
    assert "0.3" in names[3]
    # never / every step / every N steps, with N·h in seconds
    assert "no" in reset_text(0, 0.05) and "0" not in reset_text(0, 0.05)
    assert "every step" in reset_text(1, 0.05)
    assert "20 steps" in reset_text(20, 0.05) and "1 s" in reset_text(20, 0.05)


def test_run_figure_title_and_one_axis_per_unit_group(seed_problem, monkeypatch, tmp_path):
    """The run figure's title has no repr; states with units m, m/s, rad get one axis each
    (labelled with the unit), model markers ≤ MAX_MARKERS, resets marked in panel (b)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from flatdisc.figures import run as run_fig
    from flatdisc.studies import experiment

    captured = {}

    def capture(draw, *, figsize, dpi=200, rc=None, layout=None):
        fig = Figure(figsize=figsize, layout="constrained")
        FigureCanvasAgg(fig)
        draw(fig)
        captured["fig"] = fig
        return b""

    def capture_title(result, *, title, **kw):
        captured["title"] = title
        return b""

    monkeypatch.setattr(run_fig, "render_png", capture)
    exp = experiment.run_experiment(seed_problem, progress=False)
    units = ["m", "m/s", "rad", "m"]
    n = len(units)
    run_fig.figure_png(
        exp.result,
        title="t",
        state_names=[f"x_{i + 1}" for i in range(n)],
        input_names=["u_1", "u_2"],
        flat_names=["a", "b"],
        state_units=units,
        input_units=["N", "N"],
    )
    fig = captured["fig"]
    labels = [ax.get_ylabel() for ax in fig.axes]
    for unit in ("m", "m/s", "rad"):
        # exactly one state axis per unit group
        assert sum(lab.startswith("state") and lab.endswith(f"[{unit}]") for lab in labels) == 1
    first = next(ax for ax in fig.axes if ax.get_ylabel().endswith("[m]"))
    # both m states on the m axis: a plant line and a model-marker curve each
    assert len(first.lines) == 4
    markers = [line for line in first.lines if line.get_marker() == "o"]
    assert len(markers) == 2
    assert all(len(line.get_xdata()[:: line.get_markevery()]) <= run_fig.MAX_MARKERS for line in markers)
    panel_b = next(ax for ax in fig.axes if ax.get_title().startswith("(b)"))
    assert panel_b.get_ylabel().endswith("[N]")
    resets = [line for line in panel_b.lines if line.get_label() == "model reset"]
    assert len(resets) == 1 and len(exp.result.resets) > 0

    monkeypatch.setattr(run_fig, "figure_png", capture_title)  # write_outputs imports it when drawing
    experiment.write_outputs(exp, tmp_path)
    assert not _repr_like(captured["title"]) and "every 0" not in captured["title"]


def test_convergence_marks_errors_at_the_reference_accuracy_hollow(monkeypatch):
    """A fourth-order curve whose finest error is within the floor factor of the exact
    scheme's error: that point (and only it) is drawn hollow, as not fitted."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from flatdisc.figures import comparison

    figs = []

    def capture(draw, *, figsize, dpi=200, rc=None):
        fig = Figure(figsize=figsize, layout="constrained")
        FigureCanvasAgg(fig)
        draw(fig)
        figs.append(fig)
        return b""

    monkeypatch.setattr(comparison, "render_png", capture)
    h = [0.1, 0.05, 0.025]
    floors = [(x, 1e-15) for x in h]
    rk4 = [(x, max(x**4, 2e-15)) for x in h]  # 1e-4, 6.25e-6, 3.9e-7: none at the floor
    noisy = [(0.1, 1e-4), (0.05, 6.25e-6), (0.025, 2e-15)]
    comparison.convergence_png([("exact", floors), ("rk4", rk4), ("noisy", noisy)], "t", floors=floors)
    hollow = [ln for ln in figs[0].axes[0].lines if ln.get_marker() == "o" and ln.get_markerfacecolor() == "none"]
    assert len(hollow) == 1 and list(hollow[0].get_xdata()) == [0.025]
