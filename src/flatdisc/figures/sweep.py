"""The histograms of ``flatdisc sweep`` (``sweep.png``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..simulation.sweep import COMPLETE, SweepResult
from .render import render_figure, render_png
from .text import fit_width, literal, shorten

if TYPE_CHECKING:
    from matplotlib.figure import Figure


FIGSIZE = (7.16, 2.6)
RC = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8}


def histogram_png(result: SweepResult, name: str, dpi: int = 150) -> bytes:
    """The histograms of :func:`histogram_figure` as PNG bytes."""
    return render_png(_draw(result, name), figsize=FIGSIZE, dpi=dpi, rc=RC)


def histogram_figure(result: SweepResult, name: str) -> Figure:
    """The histograms as a matplotlib Figure (Agg canvas, no pyplot)."""
    return render_figure(_draw(result, name), figsize=FIGSIZE, rc=RC)


def _draw(result: SweepResult, name: str) -> Callable[[Figure], None]:
    """Two histograms over the samples, on logarithmic bins: the final tracking error
    maxᵢ |φᵢ − φᵢ*| (max over the flat outputs) and the max relative model error
    ‖x[k] − x(kh)‖/‖x(kh)‖, complete samples only; exits are counted in the title."""
    r = result
    ok = np.array([s == COMPLETE for s in r.status], dtype=bool)
    counts = r.counts()
    data = [
        (r.tracking_error_final.max(axis=1)[ok], r"final tracking error $\max_i |\varphi_i - \varphi_i^*|$"),
        (r.relative_error_max[ok], r"max relative model error $\|x[k]-x(kh)\|/\|x(kh)\|$"),
    ]

    def draw(fig: Figure) -> None:
        from matplotlib.ticker import MaxNLocator  # matplotlib only when a figure is drawn

        axes = fig.subplots(1, 2)
        for ax, (vals, label) in zip(axes, data, strict=True):
            vals = vals[vals > 0]
            if vals.size:
                lo, hi = np.log10(vals.min()), np.log10(vals.max())
                if hi - lo < 1e-9:
                    lo, hi = lo - 0.5, hi + 0.5
                if hi - lo >= 1:
                    ax.hist(vals, bins=np.logspace(lo, hi, 30), color="C0")
                    ax.set_xscale("log")
                else:  # under a decade a log axis labels its crowded minor ticks: linear, scaled by 10^e
                    e = int(np.floor(hi))
                    ax.hist(vals / 10.0**e, bins=30, color="C0")
                    ax.xaxis.set_major_locator(MaxNLocator(5))
                    label = label + "\n" + rf"[$\times 10^{{{e}}}$]"  # its own line: the label fills the panel
            else:
                ax.text(0.5, 0.5, "no complete samples", ha="center", va="center", transform=ax.transAxes)
            ax.set_xlabel(label)
            ax.set_ylabel("samples")
        title = fig.suptitle(
            literal(
                f"{shorten(name)}: {r.count} samples, {counts['complete']} complete, "
                f"{counts['chart_exit']} left the chart, {counts['plant_failure']} plant failures"
            ),
            fontsize=8,
        )
        fit_width(title)

    return draw


#: at most this many samples (the first by index) are drawn as points of the failure figure
MAX_POINTS = 20000
#: verdict → (colour, marker, label) of the failure figure
_STYLE = {
    "converged": ("C0", "o", "converged"),
    "diverged": ("C3", "x", "diverged"),
    "chart_exit": ("C1", "^", "chart exit"),
}


def failures_png(result: SweepResult, name: str, quantities: list[tuple[str, np.ndarray]], dpi: int = 150) -> bytes:
    """The failure figure of :func:`failures_figure` as PNG bytes."""
    return render_png(_draw_failures(result, name, quantities), figsize=(4.8, 3.8), dpi=dpi, rc=RC)


def failures_figure(result: SweepResult, name: str, quantities: list[tuple[str, np.ndarray]]) -> Figure:
    """The failure figure as a matplotlib Figure (Agg canvas, no pyplot)."""
    return render_figure(_draw_failures(result, name, quantities), figsize=(4.8, 3.8), rc=RC)


def _draw_failures(
    result: SweepResult, name: str, quantities: list[tuple[str, np.ndarray]]
) -> Callable[[Figure], None]:
    """The samples over the two drawn quantities that predict failure best (``quantities``,
    most influential first), one marker per verdict; over one quantity, the counts per
    verdict in bins of it (stacked); with none, a note."""
    verdict = np.array(result.verdict, dtype=object)
    N = len(verdict)
    shown = min(N, MAX_POINTS)

    def draw(fig: Figure) -> None:
        ax = fig.subplots(1, 1)
        if len(quantities) >= 2:
            (xl, xv), (yl, yv) = quantities[:2]
            for key, (colour, marker, label) in _STYLE.items():
                sel = np.flatnonzero(verdict[:shown] == key)
                if sel.size:
                    ax.scatter(
                        xv[sel],
                        yv[sel],
                        s=6 if key == "converged" else 10,
                        c=colour,
                        marker=marker,
                        linewidths=0.6,
                        label=f"{label} ({int((verdict == key).sum())})",
                    )
            ax.set_xlabel(literal(shorten(xl)))
            ax.set_ylabel(literal(shorten(yl)))
        elif quantities:
            (xl, xv) = quantities[0]
            bins = np.linspace(float(xv.min()), float(xv.max()), 41)
            data = [(xv[verdict == key], style) for key, style in _STYLE.items()]
            data = [(v, st) for v, st in data if v.size]
            ax.hist(
                [v for v, _ in data],
                bins=bins,
                stacked=True,
                color=[st[0] for _, st in data],
                label=[f"{st[2]} ({v.size})" for v, st in data],
            )
            ax.set_xlabel(literal(shorten(xl)))
            ax.set_ylabel("samples")
        else:
            ax.text(0.5, 0.5, "no drawn quantity varies", ha="center", va="center", transform=ax.transAxes)
        if quantities:
            ax.legend(loc="best", fontsize=7, framealpha=0.8)
        note = f" (first {shown:,} shown)" if len(quantities) >= 2 and shown < N else ""
        title = fig.suptitle(literal(f"{shorten(name)}: verdicts of {N:,} samples{note}"), fontsize=8)
        fit_width(title)

    return draw
