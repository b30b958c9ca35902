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
                    label = rf"{label} [$\times 10^{{{e}}}$]"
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
