"""Readable labels for figure titles and printouts: the model-reset schedule of a closed-loop
run, unit groups, the comparison's scheme ids (map names: :mod:`flatdisc.maps.names`)."""

from __future__ import annotations

from collections.abc import Sequence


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
