"""User text in figures, rendered as the user wrote it.

Matplotlib parses every label, title and legend entry with an even number of unescaped
``$`` as mathtext, and a malformed formula (``$\\frac{$``, ``$\\undefinedmacro$``, ``$$``)
raises from deep inside the drawing. Every piece of user text (a config name, a unit, a
scheme id) therefore goes through :func:`literal`, which makes mathtext show it verbatim,
and every LaTeX formula (names and flat outputs from SymPy's ``latex``) through
:func:`tex`, which keeps it as a formula only when mathtext parses it and shows it as
literal text otherwise. Text without ``$`` and without a trailing backslash is returned
unchanged, so the figures of ordinary names are unchanged.

How :func:`literal` works (matplotlib's rule, ``cbook.is_math_text``): a string is
mathtext iff its count of ``$`` minus its count of ``\\$`` is even and positive; inside
mathtext, text outside ``$…$`` is literal except that ``\\$`` is a dollar sign. So each
``$`` becomes ``\\$`` and, when there was one, an empty formula ``${}$`` (zero width) is put
in front to make the whole string mathtext; a backslash right before a formula's ``$``
would escape it, so a trailing run of backslashes is drawn as ``$\\backslash…$``.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.text import Text

MAX_NAME = 40
"""Characters of a config name shown in a figure title (longer names end in "…")."""

MAX_UNIT = 16
"""Characters of a unit shown in an axis label or legend."""

MAX_TEXT = 150
"""Characters of any other text drawn literally (a whole title, a legend entry): about the
width of the figures' titles."""

MAX_LATEX = 400
"""Longest LaTeX drawn as a formula; a longer one is shown as (shortened) literal text."""

_TRAILING_BACKSLASHES = re.compile(r"\\+$")


def shorten(text: object, limit: int = MAX_NAME) -> str:
    """``text`` as one printable line of at most ``limit`` characters: control characters
    (newlines, tabs, NUL) become spaces, a longer text is cut and ends in "…"."""
    s = "".join(c if c.isprintable() else " " for c in str(text))
    return s if len(s) <= limit else s[: max(0, limit - 1)] + "…"


def literal(text: object, limit: int = MAX_TEXT) -> str:
    """A label that matplotlib draws as exactly ``shorten(text, limit)``, also inside a
    label that holds formulas (``$\\varphi_1$ = `` + literal(…))."""
    s = shorten(text, limit)
    out = s.replace("$", r"\$")
    m = _TRAILING_BACKSLASHES.search(out)
    if m:
        out = out[: m.start()] + "$" + r"\backslash" * len(m.group()) + "$"
    if "$" in s:
        out = "${}$" + out
    return out


def tex(latex: str, limit: int = MAX_LATEX) -> str:
    """``$latex$`` when matplotlib's mathtext parses ``latex`` (a formula without ``$`` of at
    most ``limit`` characters), else ``latex`` as :func:`literal` text."""
    latex = str(latex)
    if "$" in latex or len(latex) > limit or not latex.strip() or not latex.isprintable():
        return literal(latex, min(limit, MAX_TEXT))
    from matplotlib.mathtext import MathTextParser

    try:
        MathTextParser("path").parse(f"${latex}$")
    except Exception:  # pyparsing's ParseException (a ValueError), RecursionError, …
        return literal(latex, min(limit, MAX_TEXT))
    return f"${latex}$"


def unit_text(unit: str) -> str:
    """A unit as literal text of at most :data:`MAX_UNIT` characters."""
    return literal(unit, MAX_UNIT)


MIN_FONT_SIZE = 5.0
"""The smallest font size :func:`fit_width` shrinks a title to (points)."""


def fit_width(text: Text, *, fraction: float = 0.98) -> None:
    """Shrink the font of ``text`` (a title) so that it is at most ``fraction`` of its
    figure's width (never below :data:`MIN_FONT_SIZE`); a title that fits is left alone."""
    fig = text.get_figure(root=True)
    try:
        width = text.get_window_extent(fig.canvas.get_renderer()).width
    except AttributeError:  # a canvas without a renderer (not Agg): leave the title as it is
        return
    room = fraction * fig.bbox.width
    if width > room > 0:
        text.set_fontsize(max(MIN_FONT_SIZE, text.get_fontsize() * room / width))
