"""The figures of ``flatdisc compare``: ``convergence.png`` (global error against h on
log-log axes, with reference slopes 1, 2, 4), ``tracking.png`` (tracking error of each
flat output over time, one curve per scheme) and, for a model with manifold states,
``defect.png`` (the manifold defect along each scheme's open-loop run). Legends sit
outside the axes."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..simulation.closed_loop import ClosedLoopResult
from .render import render_figure, render_png
from .text import fit_width, literal
from .text import tex as _tex

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_STYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1)))
"""Line styles cycled with the colours: schemes whose curves coincide stay distinguishable."""


CONVERGENCE_FIGSIZE = (6.0, 3.4)


def convergence_png(
    curves: Sequence[tuple[str, Sequence[tuple[float, float | None]]]],
    title: str,
    *,
    floors: Sequence[tuple[float, float | None]] | None = None,
    floor_factor: float = 3.0,
) -> bytes:
    """:func:`convergence_figure` as PNG bytes."""
    return render_png(_convergence_draw(curves, title, floors, floor_factor), figsize=CONVERGENCE_FIGSIZE)


def convergence_figure(
    curves: Sequence[tuple[str, Sequence[tuple[float, float | None]]]],
    title: str,
    *,
    floors: Sequence[tuple[float, float | None]] | None = None,
    floor_factor: float = 3.0,
) -> Figure:
    """The convergence plot as a matplotlib Figure (Agg canvas, no pyplot)."""
    return render_figure(_convergence_draw(curves, title, floors, floor_factor), figsize=CONVERGENCE_FIGSIZE)


def _convergence_draw(
    curves: Sequence[tuple[str, Sequence[tuple[float, float | None]]]],
    title: str,
    floors: Sequence[tuple[float, float | None]] | None,
    floor_factor: float,
) -> Callable[[Figure], None]:
    """One curve per (label, [(h, error), …]); points with no or zero error are left out;
    dotted/dashed reference lines of slope 1, 2, 4 through 10⁻³ at the largest h. With
    ``floors`` (the reference's accuracy at each h: the exact scheme's errors), a point
    within ``floor_factor`` of it is drawn hollow: it is rounding, not the method's order,
    and was left out of the fitted order."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FixedLocator, NullLocator

    floor = {h: f for h, f in (floors or []) if f is not None}

    def draw(fig: Figure) -> None:
        ax = fig.subplots()
        hs_all: set[float] = set()
        any_hollow = False
        for j, (label, errors) in enumerate(curves):
            pts = [(h, e) for h, e in errors if e is not None and e > 0]
            if not pts:
                continue
            hs, errs = np.array(pts).T
            hs_all.update(hs)
            (line,) = ax.loglog(hs, errs, ls=_STYLES[j % len(_STYLES)], label=literal(label))
            at_floor = np.array([h in floor and e <= floor_factor * floor[h] for h, e in pts])
            if errors is floors:  # the reference's own curve
                at_floor[:] = False
            c = line.get_color()
            ax.loglog(hs[~at_floor], errs[~at_floor], "o", ms=3, color=c)
            if at_floor.any():
                any_hollow = True
                ax.loglog(hs[at_floor], errs[at_floor], "o", ms=3, mfc="none", color=c)
        if hs_all:
            h = np.array(sorted(hs_all))
            for p, ls in ((1, ":"), (2, "--"), (4, "-.")):
                ax.loglog(h, 1e-3 * (h / h[-1]) ** p, ls, color="0.6", lw=0.7, label=f"slope {p}")
            ax.xaxis.set_major_locator(FixedLocator(h))
            ax.xaxis.set_minor_locator(NullLocator())
            ax.set_xticklabels([f"{x:g}" for x in h])
        handles = ax.get_legend_handles_labels()[0]
        if any_hollow:
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="",
                    marker="o",
                    ms=3,
                    mfc="none",
                    color="k",
                    label="at the reference's accuracy\n(not fitted)",
                )
            )
        ax.set_xlabel("step $h$ [s]")
        ax.set_ylabel(r"global error $\max_k \|\xi_k - \xi(kh)\|_\infty$")
        fit_width(ax.set_title(literal(title)))
        ax.legend(
            handles=handles,
            fontsize=6,
            loc="center left",
            bbox_to_anchor=(1.02, 0.5),
            title="scheme (fitted order, theory)",
            title_fontsize=6,
        )

    return draw


def tracking_png(runs: Sequence[tuple[str, ClosedLoopResult | None]], flat_names: Sequence[str], title: str) -> bytes:
    """:func:`tracking_figure` as PNG bytes."""
    return render_png(_tracking_draw(runs, flat_names, title), figsize=_tracking_size(len(flat_names)))


def tracking_figure(
    runs: Sequence[tuple[str, ClosedLoopResult | None]], flat_names: Sequence[str], title: str
) -> Figure:
    """The tracking-error plot as a matplotlib Figure (Agg canvas, no pyplot)."""
    return render_figure(_tracking_draw(runs, flat_names, title), figsize=_tracking_size(len(flat_names)))


def _tracking_size(m: int) -> tuple[float, float]:
    return (max(3.6 * m, 5.0), 3.2)


def _tracking_draw(
    runs: Sequence[tuple[str, ClosedLoopResult | None]], flat_names: Sequence[str], title: str
) -> Callable[[Figure], None]:
    """|φᵢ(t) − φᵢ*(t)| on a log scale, one panel per flat output (``flat_names``: LaTeX),
    one curve per (label, run), one shared legend below the panels; a run that is None is
    left out."""
    m = len(flat_names)

    def draw(fig: Figure) -> None:
        axes = fig.subplots(1, m, squeeze=False, sharex=True)
        for i, ax in enumerate(axes[0]):
            for j, (label, out) in enumerate(runs):
                if out is None:
                    continue
                err = np.maximum(np.abs(out.flat_plant[:, i] - out.flat_ref[:, i]), 1e-17)
                ax.semilogy(out.t, err, ls=_STYLES[j % len(_STYLES)], label=literal(label))
            ax.set_xlabel("time $t$ [s]")
            ax.set_ylabel(rf"$|\varphi_{i + 1} - \varphi^*_{i + 1}|$")
            ax.set_title(rf"$\varphi_{i + 1}$ = {_tex(flat_names[i])}")
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=min(3, max(1, len(labels))), fontsize=6)
        fit_width(fig.suptitle(literal(f"{title}: tracking error of the flat outputs")))

    return draw


DEFECT_FIGSIZE = (6.0, 3.4)
DEFECT_FLOOR = 1e-17
"""Defects below this (exact zeros included) are drawn at it, so a log axis can show them."""


def defect_png(curves: Sequence[tuple[str, tuple[np.ndarray, np.ndarray]]], measure: str, title: str) -> bytes:
    """:func:`defect_figure` as PNG bytes."""
    return render_png(_defect_draw(curves, measure, title), figsize=DEFECT_FIGSIZE)


def defect_figure(curves: Sequence[tuple[str, tuple[np.ndarray, np.ndarray]]], measure: str, title: str) -> Figure:
    """The defect plot as a matplotlib Figure (Agg canvas, no pyplot)."""
    return render_figure(_defect_draw(curves, measure, title), figsize=DEFECT_FIGSIZE)


def _defect_draw(
    curves: Sequence[tuple[str, tuple[np.ndarray, np.ndarray]]], measure: str, title: str
) -> Callable[[Figure], None]:
    """One curve per (label, (t, d)): the defect d(t) (``measure``, e.g. ‖RᵀR − I‖_F) on a
    log scale, values below :data:`DEFECT_FLOOR` drawn at it; a grey line at 1e-13 marks
    rounding."""

    def draw(fig: Figure) -> None:
        ax = fig.subplots()
        for j, (label, (t, d)) in enumerate(curves):
            ax.semilogy(t, np.maximum(d, DEFECT_FLOOR), ls=_STYLES[j % len(_STYLES)], lw=0.9, label=literal(label))
        ax.axhline(1e-13, color="0.6", lw=0.7, ls=":", label="1e-13")
        ax.set_xlabel("time $t$ [s]")
        # the norms as mathtext (a literal "_F" would print as an underscore)
        parts = [literal(p) for p in measure.split("‖RᵀR − I‖_F")]
        ax.set_ylabel("defect " + r"$\Vert R^{\top}R - I\Vert_F$".join(parts))
        fit_width(ax.set_title(literal(title)))
        ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5), title="scheme", title_fontsize=6)

    return draw
