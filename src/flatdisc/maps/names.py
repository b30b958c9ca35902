"""Readable names of discretization maps for titles, printouts and generated-code comments
(never a Python repr)."""

from __future__ import annotations

from fractions import Fraction

from .alpha import Alpha
from .base import DiscretizationMap
from .exact import Exact

_ALPHA_NAMES = {0.0: "explicit Euler (α = 0)", 0.5: "midpoint (α = ½)", 1.0: "implicit Euler (α = 1)"}


def scheme_name(dmap: DiscretizationMap) -> str:
    """The map as a reader of a control paper names it: α = 0, ½, 1 are explicit Euler,
    the midpoint rule and implicit Euler; other α are "α = 0.3" (a fraction such as 1/3 where the decimals do not end); the exact map is the
    exact zero-order-hold discretization; a user-given D' is a "custom map"."""
    if isinstance(dmap, Alpha):
        a = float(dmap.alpha)
        if a in _ALPHA_NAMES:
            return _ALPHA_NAMES[a]
        text = f"{a:g}"
        frac = Fraction(a).limit_denominator(12)
        if len(text) > 6 and abs(float(frac) - a) < 1e-12:  # 1/3, not 0.333333
            text = f"{frac.numerator}/{frac.denominator}"
        return f"α = {text}"
    if isinstance(dmap, Exact):
        return "exact zero-order hold"
    return f"{dmap.name} map"


def ascii_scheme_name(dmap: DiscretizationMap) -> str:
    """:func:`scheme_name` in ASCII, for C comments: α → alpha, ½ → 1/2."""
    return scheme_name(dmap).replace("α", "alpha").replace("½", "1/2")
