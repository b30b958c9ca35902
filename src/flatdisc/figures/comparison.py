"""The figures of ``flatdisc compare``: ``convergence.png`` (global error against h on
log-log axes, with reference slopes 1, 2, 4) and ``tracking.png`` (tracking error of each
flat output over time, one curve per scheme)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..simulation.closed_loop import ClosedLoopResult
from .render import render_png

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def convergence_png(curves: Sequence[tuple[str, Sequence[tuple[float, float | None]]]], title: str) -> bytes:
    """One curve per (label, [(h, error), …]); points with no or zero error are left out;
    dotted/dashed reference lines of slope 1, 2, 4 through 10⁻³ at the largest h."""
    from matplotlib.ticker import FixedLocator, NullLocator

    def draw(fig: Figure) -> None:
        ax = fig.subplots()
        hs_all: set[float] = set()
        for label, errors in curves:
            pts = [(h, e) for h, e in errors if e is not None and e > 0]
            if not pts:
                continue
            hs, errs = np.array(pts).T
            hs_all.update(hs)
            ax.loglog(hs, errs, "o-", ms=3, label=label)
        if hs_all:
            h = np.array(sorted(hs_all))
            for p, ls in ((1, ":"), (2, "--"), (4, "-.")):
                ax.loglog(h, 1e-3 * (h / h[-1]) ** p, ls, color="0.5", lw=0.8, label=f"slope {p}")
            ax.xaxis.set_major_locator(FixedLocator(h))
            ax.xaxis.set_minor_locator(NullLocator())
            ax.set_xticklabels([f"{x:g}" for x in h])
        ax.set_xlabel("step $h$ [s]")
        ax.set_ylabel(r"global error $\max_k \|\xi_k - \xi(kh)\|_\infty$")
        ax.set_title(title)
        ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))

    return render_png(draw, figsize=(4.6, 3.4))


def tracking_png(runs: Sequence[tuple[str, ClosedLoopResult | None]], flat_names: Sequence[str], title: str) -> bytes:
    """|φᵢ(t) − φᵢ*(t)| on a log scale, one panel per flat output, one curve per (label, run);
    a run that is None is left out."""
    m = len(flat_names)

    def draw(fig: Figure) -> None:
        axes = fig.subplots(1, m, squeeze=False)
        for i, ax in enumerate(axes[0]):
            for label, out in runs:
                if out is None:
                    continue
                err = np.maximum(np.abs(out.flat_plant[:, i] - out.flat_ref[:, i]), 1e-17)
                ax.semilogy(out.t, err, label=label)
            ax.set_xlabel("time $t$ [s]")
            ax.set_ylabel(rf"$|\varphi_{i + 1} - \varphi^*_{i + 1}|$")
            ax.set_title(f"{title}: {flat_names[i]}")
            ax.legend(fontsize=6)

    return render_png(draw, figsize=(3.5 * m, 2.8))
