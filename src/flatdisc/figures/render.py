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
    try:
        # matplotlib is loaded lazily: importing the library must not pay for it
        from matplotlib import rc_context

        with rc_context(dict(PAPER_RC if rc is None else rc)):
            fig = _filled(draw, figsize)
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi)
    except Exception as exc:
        raise _figure_error(exc) from exc
    return buf.getvalue()


def render_figure(
    draw: Callable[[Figure], None], *, figsize: tuple[float, float], rc: Mapping[str, Any] | None = None
) -> Figure:
    """The same figure as :func:`render_png` draws, as a :class:`matplotlib.figure.Figure`
    on the Agg canvas (for the Python API: ``fig.savefig``, or display in Jupyter). It is
    laid out once under ``rc`` so that ticks and labels keep the 8 pt text when it is shown
    later outside that context."""
    try:
        from matplotlib import rc_context

        with rc_context(dict(PAPER_RC if rc is None else rc)):
            fig = _filled(draw, figsize)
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
