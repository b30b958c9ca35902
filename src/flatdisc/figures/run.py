"""The paper's four-panel figure (seed-paper.tex Fig. 4) of a closed-loop run:
(a) x[k] and x(kh), one axis per unit group of the states (so a state in rad is not
flattened by one in m), (b) u with the model resets marked, (c) ‖x[k] − x(kh)‖/‖x(kh)‖
with the resets, (d) flat outputs and references. Sized for a two-column paper (7.16 in
wide), 8 pt text; (a) takes the left column, (b)–(d) are stacked on the right."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..simulation.closed_loop import ClosedLoopResult
from .labels import unit_groups
from .render import FixedLayout, render_figure, render_png
from .text import fit_width, literal, tex, unit_text

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

MAX_MARKERS = 40
"""At most this many model markers per curve: the plant is the line they are compared with."""

MAX_RESET_LINES = 80
"""Above this many resets (e.g. a reset every step) the vertical lines would fill the panel;
the title states the schedule instead."""


_tex = tex
"""``$latex$`` when mathtext parses it, else literal text (:func:`.text.tex`)."""


def _unit(units: Sequence[str] | None, i: int) -> str:
    return f" [{unit_text(units[i])}]" if units and i < len(units) and units[i] else ""


def _bracket(unit: str) -> str:
    """`` [unit]`` (the unit as literal text), or nothing for no unit."""
    return f" [{unit_text(unit)}]" if unit else ""


def _mark_resets(ax: Axes, t: np.ndarray, resets: Sequence[int], *, label: bool) -> None:
    """Light vertical lines at the reset instants, labelled once "model reset"."""
    if not resets or len(resets) > MAX_RESET_LINES:
        return
    for j, k in enumerate(resets):
        ax.axvline(
            t[k] if k < len(t) else k,
            color="0.7",
            ls=":",
            lw=0.7,
            label="model reset" if j == 0 and label else None,
            zorder=0,
        )


def _legend_on_top(ax: Axes, handles: Sequence[object] | None = None, *, log: bool = False) -> None:
    """The legend in one row in headroom added above the data (no entry covers a curve):
    the y range grows by a third (by a third of the decades on a log axis)."""
    lo, hi = ax.get_ylim()
    if log:
        ax.set_ylim(lo, hi * (hi / lo) ** 0.45)
    else:
        ax.set_ylim(lo, hi + 0.45 * (hi - lo))
    if handles is None:
        handles = ax.get_legend_handles_labels()[0]
    ax.legend(
        handles=handles,
        loc="upper center",
        ncol=max(1, min(6, len(handles))),
        fontsize=6,
        framealpha=0.7,
        borderaxespad=0.2,
        handlelength=1.5,
        columnspacing=1.0,
    )


FIGSIZE = (7.16, 5.6)

LAYOUT = FixedLayout(left=0.06, right=0.1, bottom=0.38, top=0.55, wspace=0.12, hspace=0.5, grid=(3, 2))
"""The run figure's margins and padding (inches): faster to draw than the constrained layout."""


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
    draw = _draw(result, title, state_names, input_names, flat_names, state_units, input_units)
    return render_png(draw, figsize=FIGSIZE, dpi=dpi, layout=LAYOUT)


def run_figure(
    result: ClosedLoopResult,
    *,
    title: str,
    state_names: Sequence[str],
    input_names: Sequence[str],
    flat_names: Sequence[str],
    state_units: Sequence[str] | None = None,
    input_units: Sequence[str] | None = None,
) -> Figure:
    """The same figure as :func:`figure_png`, as a matplotlib Figure (Agg canvas, no pyplot)."""
    draw = _draw(result, title, state_names, input_names, flat_names, state_units, input_units)
    return render_figure(draw, figsize=FIGSIZE, layout=LAYOUT)


def _draw(
    result: ClosedLoopResult,
    title: str,
    state_names: Sequence[str],
    input_names: Sequence[str],
    flat_names: Sequence[str],
    state_units: Sequence[str] | None,
    input_units: Sequence[str] | None,
) -> Callable[[Figure], None]:
    from matplotlib import rcParams
    from matplotlib.lines import Line2D

    groups = unit_groups(state_units, len(state_names))

    def draw(fig: Figure) -> None:
        gs = fig.add_gridspec(3, 2, width_ratios=(0.92, 1.08))  # (b)–(d): room for a legend of long names
        left = gs[:, 0].subgridspec(len(groups), 1, hspace=LAYOUT.stacked_hspace(len(groups), 0.3, FIGSIZE[1]))
        t = result.t
        colors = rcParams["axes.prop_cycle"].by_key()["color"]
        every = max(1, int(np.ceil(len(t) / MAX_MARKERS)))

        first = None
        for g, (unit, idx) in enumerate(groups):
            ax = fig.add_subplot(left[g, 0], sharex=first)
            first = first or ax
            handles = []
            for j, i in enumerate(idx):
                c = colors[j % len(colors)]
                ax.plot(t, result.x_plant[:, i], color=c, lw=1.0)
                ax.plot(
                    t, result.x_model[:, i], ls="", marker="o", ms=2.5, mfc="none", mew=0.6, color=c, markevery=every
                )
                handles.append(Line2D([], [], color=c, label=_tex(state_names[i])))
            if g == 0:
                ax.set_title("(a) model states $x[k]$ (markers) and plant states $x(kh)$ (lines)")
            ax.set_ylabel(("state" if len(groups) == 1 else "states") + _bracket(unit))
            _legend_on_top(ax, handles)
            if g < len(groups) - 1:
                ax.tick_params(labelbottom=False)
            else:
                ax.set_xlabel("time $t$ [s]")

        ax = fig.add_subplot(gs[0, 1], sharex=first)
        tu = t[: len(result.u)]
        in_groups = unit_groups(input_units, len(input_names))
        axes_u = [ax] if len(in_groups) == 1 else [ax, ax.twinx()] if len(in_groups) == 2 else [ax]
        lines = []
        for g, (_u, idx) in enumerate(in_groups):
            a = axes_u[min(g, len(axes_u) - 1)]
            for i in idx:
                lab = _tex(input_names[i]) + ("" if len(axes_u) == len(in_groups) else _unit(input_units, i))
                (ln,) = a.step(tu, result.u[:, i], where="post", color=colors[i % len(colors)], label=lab)
                lines.append(ln)
        if len(axes_u) == len(in_groups):
            for a, (unit, idx) in zip(axes_u, in_groups, strict=False):
                names = ", ".join(_tex(input_names[i]) for i in idx) if len(axes_u) == 2 else "input"
                a.set_ylabel(names + _bracket(unit))
        else:
            ax.set_ylabel("input")
        _mark_resets(ax, t, result.resets, label=True)
        handles = lines + [h for h in ax.get_legend_handles_labels()[0] if h not in lines]
        ax.set_title("(b) zero-order-hold input $u[k] = \\psi(x[k], y[k], v[k])$")
        for a in axes_u[1:]:
            lo, hi = a.get_ylim()
            a.set_ylim(lo, hi + 0.45 * (hi - lo))
        _legend_on_top(ax, handles)

        ax = fig.add_subplot(gs[1, 1], sharex=first)
        err = np.maximum(result.relative_error, 1e-17)
        ax.semilogy(t[1:], err[1:], color=colors[0], label="$\\|x[k]-x(kh)\\| / \\|x(kh)\\|$")
        _mark_resets(ax, t, result.resets, label=True)
        ax.set_title("(c) relative model error")
        ax.set_ylabel("relative error [–]")
        _legend_on_top(ax, log=True)

        ax = fig.add_subplot(gs[2, 1], sharex=first)
        for i, name in enumerate(flat_names):
            c = colors[i % len(colors)]
            ax.plot(t, result.flat_plant[:, i], color=c, label=f"$\\varphi_{i + 1}$ = {_tex(name)}")
            ax.plot(t, result.flat_ref[:, i], "--", color=c, lw=0.8)
        handles = ax.get_legend_handles_labels()[0] + [
            Line2D([], [], color="k", ls="--", lw=0.8, label="reference $\\varphi^*$")
        ]
        ax.set_title("(d) flat outputs of the plant and their references")
        ax.set_xlabel("time $t$ [s]")
        ax.set_ylabel("flat output")
        _legend_on_top(ax, handles)

        status = "" if result.complete else "  —  INCOMPLETE: left the chart"
        fit_width(fig.suptitle(literal(title) + status))

    return draw
