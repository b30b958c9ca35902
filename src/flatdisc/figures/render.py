"""One PNG rendering path for every figure: a :class:`matplotlib.figure.Figure` on a
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg` (no pyplot, no ``matplotlib.use``).
Any failure while drawing or saving is a :class:`~flatdisc.errors.FigureError` (the API's
``plot()`` raises it); the commands draw through :func:`png_or_warning`, which turns it into
one warning line, so a figure never stops a run."""

from __future__ import annotations

import io
import re
import sys
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FigureError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PAPER_RC: dict[str, Any] = {
    "font.size": 8,
    "axes.titlesize": 8,
    "legend.fontsize": 7,
    "axes.labelsize": 8,
    "lines.linewidth": 1.0,
}


@dataclass(frozen=True)
class FixedLayout:
    """A figure's layout without matplotlib's constrained layout (which measures every
    text, titles and legends included, several times: about a third of a run figure's
    rendering time). The vertical margins and gaps are fixed, in inches: each panel has
    one title line above it and one line of tick labels and an axis label below it, at
    most. The horizontal ones are measured once: only the y axes (their tick labels and
    labels, which vary with the data and the units) are measured, and the margin left
    of a column (right of the last one) is what they need plus the padding given here.

    ``grid``: the (rows, columns) of the figure's top-level grid, for the gaps."""

    left: float
    right: float
    bottom: float
    top: float
    wspace: float
    hspace: float
    grid: tuple[int, int] = (1, 1)

    def _panel(self, total: float, margins: float, gap: float, count: int) -> float:
        return (total - margins - (count - 1) * gap) / count

    def stacked_hspace(self, rows: int, gap: float, height: float) -> float:
        """The ``hspace`` of ``rows`` panels stacked over the full height between the
        margins of a figure ``height`` inches tall, ``gap`` inches apart (for a sub-grid,
        whose ``hspace`` is relative to its own panels)."""
        return gap / self._panel(height, self.top + self.bottom, gap, rows)

    def apply(self, fig: Figure) -> None:
        """Lay ``fig`` out: the vertical margins, then the horizontal ones from one
        measurement of the y axes."""
        w, h = fig.get_size_inches()
        rows, cols = self.grid
        bottom, top = self.bottom / h, 1 - self.top / h
        fig.subplots_adjust(
            bottom=bottom, top=top, hspace=self.hspace / self._panel(h, self.top + self.bottom, self.hspace, rows)
        )
        renderer = fig.canvas.get_renderer()
        left_need = [0.0] * cols  # inches the y axes of column j need left of it
        right_need = [0.0] * cols
        for ax in fig.axes:
            spec = ax.get_subplotspec()
            box = ax.yaxis.get_tightbbox(renderer)
            if spec is None or box is None:
                continue
            span = spec.get_topmost_subplotspec().colspan
            frame = ax.get_window_extent(renderer)
            left_need[span.start] = max(left_need[span.start], (frame.x0 - box.x0) / fig.dpi)
            right_need[span.stop - 1] = max(right_need[span.stop - 1], (box.x1 - frame.x1) / fig.dpi)
        margin_left = left_need[0] + self.left
        margin_right = right_need[-1] + self.right
        gap = max((right_need[j] + left_need[j + 1] for j in range(cols - 1)), default=0.0) + self.wspace
        fig.subplots_adjust(
            left=margin_left / w,
            right=1 - margin_right / w,
            wspace=gap / self._panel(w, margin_left + margin_right, gap, cols),
        )


def _filled(
    draw: Callable[[Figure], None], figsize: tuple[float, float], layout: FixedLayout | None, dpi: float | None = None
) -> Figure:
    """A figure ``draw`` filled and laid out. ``dpi``: the resolution it will be saved at,
    so that the texts measured for the layout are those drawn (matplotlib caches parsed
    math text per resolution)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained" if layout is None else None)
    FigureCanvasAgg(fig)
    draw(fig)
    if layout is not None:
        layout.apply(fig)
    return fig


def render_png(
    draw: Callable[[Figure], None],
    *,
    figsize: tuple[float, float],
    dpi: int = 200,
    rc: Mapping[str, Any] | None = None,
    layout: FixedLayout | None = None,
) -> bytes:
    """PNG bytes of a figure of size ``figsize`` (inches) that ``draw`` fills, laid out
    by ``layout`` (None: matplotlib's constrained layout); ``rc`` (default
    :data:`PAPER_RC`, 8 pt text) applies while drawing and saving."""
    try:
        # matplotlib is loaded lazily: importing the library must not pay for it
        from matplotlib import rc_context

        with rc_context(dict(PAPER_RC if rc is None else rc)):
            fig = _filled(draw, figsize, layout, dpi)
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi)
    except Exception as exc:
        raise _figure_error(exc) from exc
    return buf.getvalue()


def render_figure(
    draw: Callable[[Figure], None],
    *,
    figsize: tuple[float, float],
    rc: Mapping[str, Any] | None = None,
    layout: FixedLayout | None = None,
) -> Figure:
    """The same figure as :func:`render_png` draws, as a :class:`matplotlib.figure.Figure`
    on the Agg canvas (for the Python API: ``fig.savefig``, or display in Jupyter). It is
    laid out once under ``rc`` so that ticks and labels keep the 8 pt text when it is shown
    later outside that context."""
    try:
        from matplotlib import rc_context

        with rc_context(dict(PAPER_RC if rc is None else rc)):
            fig = _filled(draw, figsize, layout)
            fig.draw_without_rendering()
    except Exception as exc:
        raise _figure_error(exc) from exc
    return fig


def reason(exc: BaseException) -> str:
    """One line naming why a figure failed: the original exception's type and first line."""
    cause = exc.__cause__ if isinstance(exc, FigureError) and exc.__cause__ is not None else exc
    lines = [line.strip() for line in str(cause).splitlines() if line.strip()]
    # mathtext's ValueError shows the formula and a caret first, the parser's verdict last
    named = [line for line in lines if re.match(r"\w+(Exception|Error): ", line)]
    text = named[-1] if named else lines[0] if lines else "no message"
    if len(text) > 200:
        text = text[:199] + "…"
    return f"{type(cause).__name__}: {text}"


def _figure_error(exc: Exception) -> FigureError:
    return exc if isinstance(exc, FigureError) else FigureError(f"figure not drawn: {reason(exc)}")


_MISSING_GLYPH = re.compile(r"Glyph (\d+) .*missing from (current )?font")
"""matplotlib's UserWarning for a character its font does not have (drawn as a box)."""


def png_or_warning(make: Callable[[], bytes], file: str) -> bytes | None:
    """``make()`` (the PNG bytes of ``file``), or None after one line on stderr
    ``flatdisc: warning: figure not drawn: FILE: Kind: reason``: a figure is never what stops
    a command, which writes its other outputs and exits as it would have. Any exception
    counts (an unparsable label, a font, memory); KeyboardInterrupt and SystemExit do not.
    matplotlib's warnings for characters the font lacks become one line naming them; its
    other warnings are passed on under the caller's filters."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            png: bytes | None = make()
        except Exception as exc:
            print(f"flatdisc: warning: figure not drawn: {file}: {reason(exc)}", file=sys.stderr)
            png = None
    missing: list[str] = []
    seen: set[tuple[str, type[Warning], str, int]] = set()
    for w in caught:
        glyph = _MISSING_GLYPH.search(str(w.message))
        if glyph:  # matplotlib warns once per character and drawing pass: one line for all
            if chr(int(glyph.group(1))) not in missing:
                missing.append(chr(int(glyph.group(1))))
        elif (key := (str(w.message), w.category, w.filename, w.lineno)) not in seen:
            seen.add(key)
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)  # under the caller's filters
    if missing and png is not None:
        print(
            f"flatdisc: warning: {file}: characters its font does not have are drawn as boxes: {' '.join(missing)}",
            file=sys.stderr,
        )
    return png


def discard_stale(out_dir: Path, file: str) -> None:
    """Remove ``out_dir/file`` left by an earlier run, once a run whose figure was not drawn
    has written its other outputs (an old figure must not sit beside new results); a file
    that cannot be removed is left."""
    try:
        (Path(out_dir) / file).unlink()
    except OSError:
        pass
