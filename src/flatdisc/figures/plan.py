"""The figure of a point-to-point plan: (a) the path in the flat-output plane (x–y for a
vehicle; the flat outputs over time when there is one), the plan with the open-loop plant
under zero-order hold and the tracked plant; (b) the states, one axis per unit group, and
(c) the inputs u, with their bounds. Sized for a two-column paper (7.16 in wide)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..planning.plan import Plan
from .labels import unit_groups
from .render import render_figure, render_png
from .run import MAX_MARKERS, _bracket, _legend_on_top
from .text import fit_width, literal
from .text import tex as _tex

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FIGSIZE = (7.16, 4.6)


def _bound_lines(ax: Axes, p: Plan, name: str, color: str) -> bool:
    """Dashed horizontal lines at the bounds of signal ``name``; True if any drawn."""
    drawn = False
    for b in p.spec.bounds:
        if b.name != name:
            continue
        for val in (b.lower, b.upper):
            if np.isfinite(val):
                ax.axhline(val, color=color, ls="--", lw=0.8, alpha=0.8)
                drawn = True
    return drawn


def _figsize(p: Plan, kw: dict) -> tuple[float, float]:
    """Taller with more unit groups (≈ 1.05 in per panel of the right column)."""
    units = list(kw.get("state_units") or [""] * p.n_x) + [""] * (p.xi.shape[1] - p.n_x)
    rows = len(unit_groups(units, p.xi.shape[1])) + len(unit_groups(kw.get("input_units"), p.u.shape[1]))
    return FIGSIZE[0], max(FIGSIZE[1], 1.05 * rows + 0.5)


def plan_figure_png(p: Plan, **kw: object) -> bytes:
    """The figure as PNG bytes (keywords as :func:`plan_figure`)."""
    return render_png(_draw(p, **kw), figsize=_figsize(p, kw), dpi=200)  # type: ignore[arg-type]


def plan_figure(p: Plan, **kw: object) -> Figure:
    """The plan's figure as a matplotlib Figure (Agg canvas, no pyplot)."""
    return render_figure(_draw(p, **kw), figsize=_figsize(p, kw))  # type: ignore[arg-type]


def _draw(
    p: Plan,
    *,
    title: str,
    state_names: Sequence[str],
    input_names: Sequence[str],
    flat_names: Sequence[str],
    open_loop: np.ndarray | None = None,
    tracked: np.ndarray | None = None,
    open_loop_flat: np.ndarray | None = None,
    tracked_flat: np.ndarray | None = None,
    state_units: Sequence[str] | None = None,
    input_units: Sequence[str] | None = None,
) -> Callable[[Figure], None]:
    from matplotlib import rcParams
    from matplotlib.lines import Line2D

    n_x = p.n_x
    units = list(state_units or [""] * n_x) + [""] * (len(state_names) - n_x)
    groups = unit_groups(units, len(state_names))
    keys = [*p.names["x"], *p.names["y"]]  # the plain names the bounds use
    in_groups = unit_groups(input_units, len(input_names))

    def draw(fig: Figure) -> None:
        colors = rcParams["axes.prop_cycle"].by_key()["color"]
        gs = fig.add_gridspec(len(groups) + len(in_groups), 2, width_ratios=(1.0, 1.25))
        t = p.t
        every = max(1, int(np.ceil(len(t) / MAX_MARKERS)))

        ax = fig.add_subplot(gs[:, 0])
        if p.flat.shape[1] >= 2:
            ax.plot(p.flat[:, 0], p.flat[:, 1], color="k", lw=1.2, label="plan")
            ax.plot(
                p.flat[:, 0], p.flat[:, 1], ls="", marker="o", ms=2.5, mfc="none", mew=0.6, color="k", markevery=every
            )
            if open_loop_flat is not None:
                ax.plot(
                    open_loop_flat[:, 0],
                    open_loop_flat[:, 1],
                    color=colors[1],
                    ls="--",
                    label="plant, open loop (ZOH of u)",
                )
            if tracked_flat is not None:
                ax.plot(
                    tracked_flat[:, 0],
                    tracked_flat[:, 1],
                    color=colors[2],
                    ls=":",
                    lw=1.4,
                    label="plant, tracking the plan",
                )
            ax.plot(*p.flat[0, :2], marker="s", color=colors[0], ls="", label="start")
            ax.plot(*p.flat[-1, :2], marker="*", ms=9, color=colors[3], ls="", label="goal")
            ax.set_xlabel(f"$\\varphi_1$ = {_tex(flat_names[0])}")
            ax.set_ylabel(f"$\\varphi_2$ = {_tex(flat_names[1])}")
            ax.set_title("(a) path in the flat-output plane")
            if p.flat.shape[1] > 2:
                ax.set_title("(a) path in the plane of the first two flat outputs")
        else:
            ax.plot(t, p.flat[:, 0], color="k", label="plan")
            if open_loop_flat is not None:
                ax.plot(
                    t[: len(open_loop_flat)],
                    open_loop_flat[:, 0],
                    color=colors[1],
                    ls="--",
                    label="plant, open loop (ZOH of u)",
                )
            if tracked_flat is not None:
                ax.plot(
                    t[: len(tracked_flat)],
                    tracked_flat[:, 0],
                    color=colors[2],
                    ls=":",
                    label="plant, tracking the plan",
                )
            ax.set_xlabel("time $t$ [s]")
            ax.set_ylabel(f"$\\varphi_1$ = {_tex(flat_names[0])}")
            ax.set_title("(a) flat output")
        ax.legend(fontsize=6, loc="best", framealpha=0.7)

        first = None
        for g, (unit, idx) in enumerate(groups):
            a = fig.add_subplot(gs[g, 1], sharex=first)
            first = first or a
            handles = []
            for j, i in enumerate(idx):
                c = colors[j % len(colors)]
                a.plot(t, p.xi[:, i], ls="", marker="o", ms=2.5, mfc="none", mew=0.6, color=c, markevery=every)
                a.plot(t, p.xi[:, i], color=c, lw=0.6, alpha=0.5)
                if open_loop is not None and i < n_x:
                    a.plot(t[: len(open_loop)], open_loop[:, i], color=c, ls="--", lw=0.9)
                _bound_lines(a, p, keys[i], c)
                handles.append(Line2D([], [], color=c, marker="o", mfc="none", ms=3, label=_tex(state_names[i])))
            if g == 0:
                a.set_title("(b) planned states (markers), plant in open loop (dashed)")
            a.set_ylabel(("state" if len(idx) == 1 else "states") + _bracket(unit))
            a.tick_params(labelbottom=False)
            _legend_on_top(a, handles)

        for g, (unit, idx) in enumerate(in_groups):
            a = fig.add_subplot(gs[len(groups) + g, 1], sharex=first)
            tu = t[: len(p.u)]
            for j, i in enumerate(idx):
                c = colors[j % len(colors)]
                a.step(tu, p.u[:, i], where="post", color=c, label=_tex(input_names[i]))
                _bound_lines(a, p, p.names["u"][i], c)
            if g == 0:
                bounded = any(b.name in p.names["u"] for b in p.spec.bounds)
                a.set_title("(c) planned inputs $u[k]$ (zero-order hold)" + (", bounds dashed" if bounded else ""))
            a.set_ylabel(("input" if len(idx) == 1 else "inputs") + _bracket(unit))
            if g < len(in_groups) - 1:
                a.tick_params(labelbottom=False)
            else:
                a.set_xlabel("time $t$ [s]")
            _legend_on_top(a)
        fit_width(fig.suptitle(literal(title), fontsize=8))

    return draw
