"""The paper's four-panel figure (seed-paper.tex Fig. 4) of a closed-loop run:
(a) x[k] and x(kh), one axis per unit group of the states (so a state in rad is not
flattened by one in m), (b) u with the model resets marked, (c) ‖x[k] − x(kh)‖/‖x(kh)‖
with the resets, (d) flat outputs and references. Sized for a two-column paper (7.16 in
wide), 8 pt text; (a) takes the left column, (b)–(d) are stacked on the right.

A model with manifold states (a :class:`ManifoldView` given) gets its own figure
(:func:`_draw_manifold`; the code path of the others is not touched): the Euclidean states
by unit group as before, each SO(3) block as its Z-X-Y roll, pitch and yaw angles
(:func:`~.labels.zxy_angles`, not the 9 entries of R), each S¹ block as its angle
atan2(s, c), the references of the flat outputs that are states or these angles drawn in
their panels; on the right one panel per input unit (thrust, torques), the relative model
error, the manifold defect (log axis) and the tracking error (log axis)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..model.manifold import StateSpace
from ..simulation.closed_loop import ClosedLoopResult
from .labels import ATTITUDE_CONVENTION, ATTITUDE_NAMES, ATTITUDE_SHORT, circle_angle, unit_groups, zxy_angles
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
LEGEND_EXPRESSION_MAX = 40  # characters of a flat output's LaTeX shown in a legend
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
    manifold: ManifoldView | None = None,
) -> bytes:
    """The figure as PNG bytes (nothing is written here); ``manifold``: the figure of a
    model with manifold states (see the module docstring)."""
    if manifold is not None:
        draw, size = _draw_manifold(
            result, title, state_names, input_names, flat_names, state_units, input_units, manifold
        )
        return render_png(draw, figsize=size, dpi=dpi, layout=MANIFOLD_LAYOUT)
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
    manifold: ManifoldView | None = None,
) -> Figure:
    """The same figure as :func:`figure_png`, as a matplotlib Figure (Agg canvas, no pyplot)."""
    if manifold is not None:
        draw, size = _draw_manifold(
            result, title, state_names, input_names, flat_names, state_units, input_units, manifold
        )
        return render_figure(draw, figsize=size, layout=MANIFOLD_LAYOUT)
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
            named = f" = {_tex(name)}" if len(str(name)) <= LEGEND_EXPRESSION_MAX else ""  # no overflow
            ax.plot(t, result.flat_plant[:, i], color=c, label=f"$\\varphi_{i + 1}$" + named)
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


# -- models with manifold states --------------------------------------------------------------


@dataclass(frozen=True)
class ManifoldView:
    """What the run figure of a manifold model needs beyond the signals: the plant's state
    space (its blocks and their indices in x) and, per flat output, what it is in the
    figure's panels: ``("state", i)`` (the state xᵢ), ``("SO3", b, a)`` (angle a of
    :func:`~.labels.zxy_angles` of block b: 0 roll, 1 pitch, 2 yaw), ``("S1", b)`` (the
    angle of S¹ block b), or None (drawn in a panel of its own)."""

    space: StateSpace
    flat_match: tuple[tuple | None, ...]


MANIFOLD_LAYOUT = FixedLayout(left=0.06, right=0.1, bottom=0.38, top=0.55, wspace=0.12, hspace=0.5, grid=(1, 2))
"""The manifold figure's margins (inches): two columns of stacked panels."""

LEFT_GAP = 0.1
"""Inches between the stacked state panels (no title, x tick labels hidden but on the last)."""

RIGHT_GAP = 0.32
"""Inches between the stacked panels on the right (a title line each)."""

PANEL_HEIGHT = 1.12
"""Inches per right-hand panel: the figure grows with the count of input units."""

LEFT_PANEL_HEIGHT = 0.95
"""The least height (inches) of a state panel: many blocks make the figure taller."""

DEFECT_FLOOR = 1e-17
"""Defects and errors below this (exact zeros) are drawn at it on the log axes."""

DEFECT_WINDOWS = 200
"""The defect curves show the largest defect of each of about this many windows of samples
(a defect at rounding level jumps between 0 and a few ε from step to step)."""


def defect_window(samples: int) -> int:
    """Samples per window of the defect curves: the smallest of 1, 2, 5, 10, 20, 50, … that
    makes at most :data:`DEFECT_WINDOWS` windows."""
    w, steps = 1, (2, 2.5, 2)  # 1 → 2 → 5 → 10 → 20 → …
    i = 0
    while samples / w > DEFECT_WINDOWS:
        w = int(round(w * steps[i % 3]))
        i += 1
    return w


def window_max(t: np.ndarray, values: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """(t at the end of each window, the largest finite value in it) for consecutive windows
    of ``window`` samples (the last one may be shorter); NaN for a window without one."""
    v = np.asarray(values, dtype=float)
    if window <= 1 or len(v) == 0:
        return np.asarray(t, dtype=float), v
    starts = np.arange(0, len(v), window)
    ends = np.minimum(starts + window, len(v))
    finite = np.where(np.isfinite(v), v, -np.inf)
    top = np.maximum.reduceat(finite, starts)
    return np.asarray(t, dtype=float)[ends - 1], np.where(np.isfinite(top), top, np.nan)


def _power_of_ten(values: np.ndarray) -> int:
    """The exponent e of a factor 10ᵉ that brings the largest |value| into [1, 10) when it is
    below 10⁻² or at least 10⁴ (0 otherwise): tiny torques get "[10⁻⁵ N m]", not an offset
    text over the title."""
    v = np.abs(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    top = float(v.max()) if v.size else 0.0
    if top == 0.0 or 1e-2 <= top < 1e4:
        return 0
    return int(np.floor(np.log10(top)))


def _scaled_unit(unit: str, e: int) -> str:
    """`` [10ᵉ unit]`` (or `` [unit]``, or nothing)."""
    if e == 0:
        return _bracket(unit)
    return f" [$10^{{{e}}}$ {unit_text(unit)}]" if unit else f" [$\\times 10^{{{e}}}$]"


def attitude_angles(x: np.ndarray, space: StateSpace, block: int) -> np.ndarray:
    """The angles a block is drawn by, shape (samples, count): (roll, pitch, yaw) of an SO3
    block (:func:`~.labels.zxy_angles`), θ of an S¹ block; pitch, yaw and θ unwrapped along
    the samples (continuous curves: they equal the principal values modulo 2π)."""
    b, idx = space.blocks[block], space.block_index[block]
    q = np.asarray(x, dtype=float)[:, idx]
    if b.kind == "SO3":
        a = zxy_angles(q)
        a[:, 1:] = _unwrap(a[:, 1:])
        return a
    return _unwrap(circle_angle(q)[:, None])


def _unwrap(a: np.ndarray) -> np.ndarray:
    """np.unwrap along the samples, leaving non-finite entries where they are."""
    out = np.array(a, dtype=float, copy=True)
    for j in range(out.shape[1]):
        ok = np.isfinite(out[:, j])
        if ok.any():
            out[ok, j] = np.unwrap(out[ok, j])
    return out


def near_turn(angle: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``angle`` + 2π·n at each sample, n the whole number of turns that brings it nearest to
    ``target`` (the same angle, drawn continuous beside an unwrapped curve)."""
    a = np.asarray(angle, dtype=float)
    with np.errstate(invalid="ignore"):
        turns = np.round((np.asarray(target, dtype=float) - a) / (2 * np.pi))
    return a + 2 * np.pi * np.where(np.isfinite(turns), turns, 0.0)


def _log_decades(ax: Axes, decades: float = 2.0) -> None:
    """A log axis spanning at least ``decades`` decades (a nearly constant curve otherwise
    gets a range too narrow for one labelled tick)."""
    lo, hi = ax.get_ylim()
    if lo > 0 and hi > 0 and np.log10(hi / lo) < decades:
        mid = np.sqrt(lo * hi)
        ax.set_ylim(mid / 10 ** (decades / 2), mid * 10 ** (decades / 2))


def _panels(space: StateSpace, units: Sequence[str] | None, n: int) -> list[tuple[str, object]]:
    """The state panels in the order of the states: ("euclidean", (unit, indices)) per
    unit group of the Euclidean states, ("block", b) for an SO3 or S¹ block, ("entries", b)
    for an S² or S³ block (its entries, unit 1)."""
    in_block = {int(i) for idx in space.block_index for i in idx}
    free = [i for i in range(n) if i not in in_block]
    sub_units = [units[i] if units and i < len(units) else "" for i in free] if units else None
    items: list[tuple[int, tuple[str, object]]] = []
    for unit, pos in unit_groups(sub_units, len(free)) if free else []:
        idx = [free[p] for p in pos]
        items.append((idx[0], ("euclidean", (unit, idx))))
    for b, (blk, idx) in enumerate(zip(space.blocks, space.block_index, strict=True)):
        items.append((int(idx[0]), ("block" if blk.kind in ("SO3", "S1") else "entries", b)))
    return [item for _, item in sorted(items, key=lambda t: t[0])]


def _draw_manifold(
    result: ClosedLoopResult,
    title: str,
    state_names: Sequence[str],
    input_names: Sequence[str],
    flat_names: Sequence[str],
    state_units: Sequence[str] | None,
    input_units: Sequence[str] | None,
    view: ManifoldView,
) -> tuple[Callable[[Figure], None], tuple[float, float]]:
    """The drawing function and the size (inches) of a manifold model's run figure."""
    from matplotlib import rcParams
    from matplotlib.lines import Line2D

    space = view.space
    n = result.x_plant.shape[1]
    panels = _panels(space, state_units, n)
    unmatched = [i for i, m in enumerate(view.flat_match) if m is None]
    in_groups = unit_groups(input_units, len(input_names))
    if len(in_groups) > 3:  # many units: one panel, the units in the legend
        in_groups = [("", list(range(len(input_names))))]
    left_rows = len(panels) + (1 if unmatched else 0)
    right_rows = len(in_groups) + 3
    margins = MANIFOLD_LAYOUT.top + MANIFOLD_LAYOUT.bottom
    height = max(
        margins + PANEL_HEIGHT * right_rows + RIGHT_GAP * (right_rows - 1),
        margins + LEFT_PANEL_HEIGHT * left_rows + LEFT_GAP * (left_rows - 1),
    )
    size = (FIGSIZE[0], max(FIGSIZE[1], height))

    def flat_unit(i: int) -> str:
        m = view.flat_match[i] if i < len(view.flat_match) else None
        if m is None:
            return ""
        if m[0] == "state":
            return state_units[m[1]] if state_units and m[1] < len(state_units) else ""
        return "rad"

    def draw(fig: Figure) -> None:
        gs = fig.add_gridspec(1, 2, width_ratios=(1.0, 1.0))
        left = gs[0, 0].subgridspec(left_rows, 1, hspace=MANIFOLD_LAYOUT.stacked_hspace(left_rows, LEFT_GAP, size[1]))
        right = gs[0, 1].subgridspec(
            right_rows, 1, hspace=MANIFOLD_LAYOUT.stacked_hspace(right_rows, RIGHT_GAP, size[1])
        )
        t = result.t
        colors = rcParams["axes.prop_cycle"].by_key()["color"]
        every = max(1, int(np.ceil(len(t) / MAX_MARKERS)))
        ref_handle = Line2D([], [], color="k", ls="--", lw=0.8, label="reference $\\varphi^*$")
        first = None
        left_axes = []

        def curves(ax, plant, model, name, c, gid):
            (ln,) = ax.plot(t, plant, color=c, lw=1.0, gid=f"{gid}-plant")
            ax.plot(
                t, model, ls="", marker="o", ms=2.5, mfc="none", mew=0.6, color=c, markevery=every, gid=f"{gid}-model"
            )
            return Line2D([], [], color=c, label=name)

        def reference(ax, i, c, near=None):
            """φᵢ*; an angle's reference shifted by whole turns to the drawn (unwrapped) angle."""
            ref = result.flat_ref[:, i]
            if near is not None:
                ref = near_turn(ref, near)
            ax.plot(t, ref, "--", color=c, lw=0.8, gid=f"reference-{i + 1}")

        for kind, what in panels:
            ax = fig.add_subplot(left[len(left_axes), 0], sharex=first)
            first = first or ax
            left_axes.append(ax)
            handles, refs = [], False
            if kind == "euclidean":
                unit, idx = what
                for j, i in enumerate(idx):
                    c = colors[j % len(colors)]
                    handles.append(
                        curves(ax, result.x_plant[:, i], result.x_model[:, i], _tex(state_names[i]), c, f"state-{i}")
                    )
                    for f, m in enumerate(view.flat_match):
                        if m == ("state", i):
                            reference(ax, f, c)
                            refs = True
                ax.set_ylabel(", ".join(_tex(state_names[i]) for i in idx) if len(idx) <= 3 else "states")
                ax.yaxis.label.set_text(ax.get_ylabel() + _bracket(unit))
            elif kind == "block":
                b = what
                blk = space.blocks[b]
                plant, model = attitude_angles(result.x_plant, space, b), attitude_angles(result.x_model, space, b)
                if blk.kind == "SO3":
                    for a in range(3):
                        c = colors[a % len(colors)]
                        handles.append(
                            curves(
                                ax, plant[:, a], model[:, a], ATTITUDE_SHORT[a], c, f"attitude{b}-{ATTITUDE_NAMES[a]}"
                            )
                        )
                        for f, m in enumerate(view.flat_match):
                            if m == ("SO3", b, a):
                                reference(ax, f, c, near=plant[:, a])
                                refs = True
                    ax.set_ylabel(f"{ATTITUDE_CONVENTION} angles of $R$ [rad]")
                else:
                    cs, sn = (_tex(state_names[int(i)]) for i in space.block_index[b])
                    c = colors[0]
                    handles.append(
                        curves(ax, plant[:, 0], model[:, 0], f"$\\theta$ = atan2({sn}, {cs})", c, f"angle{b}")
                    )
                    for f, m in enumerate(view.flat_match):
                        if m == ("S1", b):
                            reference(ax, f, c, near=plant[:, 0])
                            refs = True
                    ax.set_ylabel("angle $\\theta$ [rad]")
            else:  # an S² or S³ block: its entries
                idx = space.block_index[what]
                for j, i in enumerate(idx):
                    c = colors[j % len(colors)]
                    handles.append(
                        curves(
                            ax, result.x_plant[:, i], result.x_model[:, i], _tex(state_names[int(i)]), c, f"state-{i}"
                        )
                    )
                ax.set_ylabel(f"{ {'S2': 'S²', 'S3': 'S³'}[space.blocks[what].kind] } entries [1]")
            _legend_on_top(ax, handles + ([ref_handle] if refs else []))
        if unmatched:
            ax = fig.add_subplot(left[len(left_axes), 0], sharex=first)
            first = first or ax
            left_axes.append(ax)
            for j, i in enumerate(unmatched):
                c = colors[j % len(colors)]
                # a long expression would overflow the legend: then the symbol alone
                named = f" = {_tex(flat_names[i])}" if len(str(flat_names[i])) <= LEGEND_EXPRESSION_MAX else ""
                ax.plot(t, result.flat_plant[:, i], color=c, label=f"$\\varphi_{{{i + 1}}}$" + named)
                reference(ax, i, c)
            ax.set_ylabel("flat output")
            _legend_on_top(ax, ax.get_legend_handles_labels()[0] + [ref_handle])
        left_axes[0].set_title("(a) plant $x(kh)$ (lines), model $x[k]$ (markers), references (dashed)")
        for ax in left_axes[:-1]:
            ax.tick_params(labelbottom=False)
        left_axes[-1].set_xlabel("time $t$ [s]")

        right_axes = []
        tu = t[: len(result.u)]
        letters = iter("bcdefghij")
        for g, (unit, idx) in enumerate(in_groups):
            ax = fig.add_subplot(right[g, 0], sharex=first)
            right_axes.append(ax)
            e = _power_of_ten(result.u[:, idx]) if len(result.u) else 0
            for j, i in enumerate(idx):
                lab = _tex(input_names[i]) + (_unit(input_units, i) if not unit and input_units else "")
                ax.step(tu, result.u[:, i] / 10.0**e, where="post", color=colors[j % len(colors)], label=lab)
            names = ", ".join(_tex(input_names[i]) for i in idx)
            ax.set_ylabel((names if len(idx) <= 3 else "input") + _scaled_unit(unit, e))
            _mark_resets(ax, t, result.resets, label=g == 0)
            ax.set_title(
                f"({next(letters)}) zero-order-hold input {names}"
                if len(in_groups) > 1
                else f"({next(letters)}) zero-order-hold input $u[k]$"
            )
            _legend_on_top(ax)

        ax = fig.add_subplot(right[len(in_groups), 0], sharex=first)
        right_axes.append(ax)
        err = np.maximum(result.relative_error, DEFECT_FLOOR)
        ax.semilogy(t[1:], err[1:], color=colors[0], label="$\\|x[k]-x(kh)\\| / \\|x(kh)\\|$")
        _mark_resets(ax, t, result.resets, label=True)
        ax.set_title(f"({next(letters)}) relative model error")
        ax.set_ylabel("relative error [–]")
        _log_decades(ax)
        _legend_on_top(ax, log=True)

        ax = fig.add_subplot(right[len(in_groups) + 1, 0], sharex=first)
        right_axes.append(ax)
        only_so3 = all(b.kind == "SO3" for b in space.blocks)
        no_so3 = not any(b.kind == "SO3" for b in space.blocks)
        window = defect_window(len(t))
        tw, steps = window_max(t[1:], space.defect(result.x_model[1:]), window)
        ax.semilogy(
            tw,
            np.maximum(steps, DEFECT_FLOOR),
            color=colors[0],
            lw=0.9,
            label="model: $F_h$ steps $x[k]$",
            gid="defect-model",
        )
        tw, plant = window_max(t, space.defect(result.x_plant), window)
        ax.semilogy(
            tw, np.maximum(plant, DEFECT_FLOOR), color=colors[1], lw=0.9, label="plant $x(kh)$", gid="defect-plant"
        )
        eps = float(np.finfo(float).eps)
        ax.axhline(eps, color="0.5", lw=0.6, ls="-.", label="$\\varepsilon$ (double)", zorder=0)
        lo, hi = ax.get_ylim()
        ax.set_ylim(min(lo, eps / 4), hi)
        span = f", max per {window * (t[1] - t[0]):.3g} s" if window > 1 and len(t) > 1 else ""
        ax.set_title(f"({next(letters)}) manifold defect{span}")
        what = "$\\|R^TR-I\\|_F$" if only_so3 else "$|\\|q\\| - 1|$" if no_so3 else "defect"
        ax.set_ylabel(what + " [–]")
        _log_decades(ax)
        _legend_on_top(ax, log=True)

        ax = fig.add_subplot(right[len(in_groups) + 2, 0], sharex=first)
        right_axes.append(ax)
        diff = result.flat_plant - result.flat_ref
        for i, m in enumerate(view.flat_match):  # an angle's error modulo whole turns
            if m is not None and m[0] != "state" and i < diff.shape[1]:
                diff[:, i] = np.angle(np.exp(1j * diff[:, i]))
        track = np.maximum(np.abs(diff), DEFECT_FLOOR)
        for i in range(track.shape[1]):
            u = flat_unit(i)
            ax.semilogy(
                t, track[:, i], color=colors[i % len(colors)], lw=0.8, label=f"$\\varphi_{{{i + 1}}}$" + _bracket(u)
            )
        ax.set_title(f"({next(letters)}) tracking error $|\\varphi(x(kh)) - \\varphi^*(kh)|$")
        ax.set_ylabel("tracking error")
        _log_decades(ax)
        _legend_on_top(ax, log=True)
        for ax in right_axes[:-1]:
            ax.tick_params(labelbottom=False)
        right_axes[-1].set_xlabel("time $t$ [s]")
        fig.align_ylabels(left_axes)
        fig.align_ylabels(right_axes)

        status = "" if result.complete else "  —  INCOMPLETE: left the chart"
        fit_width(fig.suptitle(literal(title) + status))

    return draw, size
