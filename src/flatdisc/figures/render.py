"""One PNG rendering path for every figure: a :class:`matplotlib.figure.Figure` on a
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg` (no pyplot, no ``matplotlib.use``)."""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PAPER_RC: dict[str, Any] = {
    "font.size": 8,
    "axes.titlesize": 8,
    "legend.fontsize": 7,
    "axes.labelsize": 8,
    "lines.linewidth": 1.0,
}


def _filled(draw: Callable[[Figure], None], figsize: tuple[float, float]) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    draw(fig)
    return fig


def render_png(
    draw: Callable[[Figure], None],
    *,
    figsize: tuple[float, float],
    dpi: int = 200,
    rc: Mapping[str, Any] | None = None,
) -> bytes:
    """PNG bytes of a constrained-layout figure of size ``figsize`` (inches) that ``draw``
    fills; ``rc`` (default :data:`PAPER_RC`, 8 pt text) applies while drawing and saving."""
    # matplotlib is loaded lazily: importing the library must not pay for it
    from matplotlib import rc_context

    with rc_context(dict(PAPER_RC if rc is None else rc)):
        fig = _filled(draw, figsize)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def render_figure(
    draw: Callable[[Figure], None], *, figsize: tuple[float, float], rc: Mapping[str, Any] | None = None
) -> Figure:
    """The same figure as :func:`render_png` draws, as a :class:`matplotlib.figure.Figure`
    on the Agg canvas (for the Python API: ``fig.savefig``, or display in Jupyter). It is
    laid out once under ``rc`` so that ticks and labels keep the 8 pt text when it is shown
    later outside that context."""
    from matplotlib import rc_context

    with rc_context(dict(PAPER_RC if rc is None else rc)):
        fig = _filled(draw, figsize)
        fig.draw_without_rendering()
    return fig
