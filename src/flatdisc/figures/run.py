"""The paper's four-panel figure (seed-paper.tex Fig. 4) of a closed-loop run:
(a) x[k] and x(kh), (b) u, (c) ‖x[k] − x(kh)‖/‖x(kh)‖ with the resets, (d) flat outputs
and references. Sized for a two-column paper (7.16 in wide), 8 pt text."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..simulation.closed_loop import ClosedLoopResult
from .render import render_png

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _tex(latex: str) -> str:
    """``$latex$`` when matplotlib's mathtext can render it, else the plain text."""
    from matplotlib.mathtext import MathTextParser

    try:
        MathTextParser("path").parse(f"${latex}$")
    except ValueError:
        return latex.replace("$", "")
    return f"${latex}$"


def _unit(units: Sequence[str] | None, i: int) -> str:
    return f" [{units[i]}]" if units and units[i] else ""


def figure_png(
    result: ClosedLoopResult,
    *,
    title: str,
    state_names: Sequence[str],
    input_names: Sequence[str],
    flat_names: Sequence[str],
    state_units: Sequence[str] | None = None,
    input_units: Sequence[str] | None = None,
    dpi: int = 200,
) -> bytes:
    """The figure as PNG bytes (nothing is written here)."""
    from matplotlib import rcParams
    from matplotlib.lines import Line2D

    def draw(fig: Figure) -> None:
        axes = fig.subplots(2, 2)
        t = result.t
        colors = rcParams["axes.prop_cycle"].by_key()["color"]

        ax = axes[0, 0]
        handles = []
        for i, name in enumerate(state_names):
            c = colors[i % len(colors)]
            ax.plot(t, result.x_plant[:, i], color=c)
            ax.plot(t, result.x_model[:, i], ".", ms=2.5, color=c)
            handles.append(Line2D([], [], color=c, label=_tex(name) + _unit(state_units, i)))
        handles += [
            Line2D([], [], color="k", label="plant $x(kh)$"),
            Line2D([], [], color="k", ls="", marker=".", ms=3, label="model $x[k]$"),
        ]
        ax.set_title("(a) model states $x[k]$ and plant states $x(kh)$")
        ax.set_xlabel("time $t$ [s]")
        unit = _unit(state_units, 0) if state_units and len(set(state_units)) == 1 else ""
        ax.set_ylabel(f"state{unit}")
        ax.legend(handles=handles, ncol=3, loc="best", fontsize=6)

        ax = axes[0, 1]
        tu = t[: len(result.u)]
        for i, name in enumerate(input_names):
            ax.step(tu, result.u[:, i], where="post", label=_tex(name) + _unit(input_units, i))
        ax.set_title("(b) zero-order-hold input $u[k] = \\psi(x[k], y[k], v[k])$")
        ax.set_xlabel("time $t$ [s]")
        ax.set_ylabel("input")
        ax.legend(loc="best")

        ax = axes[1, 0]
        err = np.maximum(result.relative_error, 1e-17)
        ax.semilogy(t[1:], err[1:], color=colors[0], label="$\\|x[k]-x(kh)\\| / \\|x(kh)\\|$")
        for j, k in enumerate(result.resets):
            ax.axvline(t[k] if k < len(t) else k, color="0.6", ls=":", lw=0.8, label="model reset" if j == 0 else None)
        ax.set_title("(c) relative model error")
        ax.set_xlabel("time $t$ [s]")
        ax.set_ylabel("relative error [–]")
        ax.legend(loc="best")

        ax = axes[1, 1]
        for i, name in enumerate(flat_names):
            c = colors[i % len(colors)]
            ax.plot(t, result.flat_plant[:, i], color=c, label=f"$\\varphi_{i + 1}$ = {_tex(name)}")
            ax.plot(t, result.flat_ref[:, i], "--", color=c, label=f"$\\varphi^*_{i + 1}$ (reference)")
        ax.set_title("(d) flat outputs of the plant and references")
        ax.set_xlabel("time $t$ [s]")
        ax.set_ylabel("flat output")
        ax.legend(loc="best")

        status = "" if result.complete else "  —  INCOMPLETE: left the chart"
        fig.suptitle(title + status)

    return render_png(draw, figsize=(7.16, 5.2), dpi=dpi)
