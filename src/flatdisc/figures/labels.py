"""Readable names for figure titles and printouts: the discretization map (never its Python
repr) and the model-reset schedule of a closed-loop run."""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

from ..maps import Alpha, DiscretizationMap, Exact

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


def reset_text(reset_every: int, h: float) -> str:
    """The reset schedule: 0 is never, 1 every step, N every N steps (N·h seconds)."""
    if reset_every <= 0:
        return "no model reset"
    if reset_every == 1:
        return "model reset every step"
    return f"model reset every {reset_every} steps ({reset_every * h:g} s)"


def unit_groups(units: Sequence[str] | None, count: int) -> list[tuple[str, list[int]]]:
    """Indices 0…count−1 grouped by unit, in order of first appearance; without units one
    group with the empty unit."""
    if not units:
        return [("", list(range(count)))]
    groups: dict[str, list[int]] = {}
    for i in range(count):
        groups.setdefault(units[i] if i < len(units) else "", []).append(i)
    return list(groups.items())


COMPARE_SCHEMES = {
    "flat-alpha-0": "flat, explicit Euler (α = 0)",
    "flat-alpha-0.5": "flat, midpoint (α = ½)",
    "flat-alpha-1": "flat, implicit Euler (α = 1)",
    "flat-exact": "flat, exact zero-order hold",
    "euler": "explicit Euler of ξ' = F(ξ, v)",
    "rk4": "RK4 of ξ' = F(ξ, v)",
}
"""`flatdisc compare`'s scheme ids as a reader names them: the lifted flatness-preserving
schemes ("flat, …") and the classical integrators of the extended system."""


def compare_scheme_name(scheme: str) -> str:
    """The readable name of a `flatdisc compare` scheme id (the id itself if unknown)."""
    return COMPARE_SCHEMES.get(scheme, scheme)
