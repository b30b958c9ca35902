"""What a config's ``[controller]`` asks for: the tracking gain K of v = v* + K(z − z*) given
directly, by the discrete poles of A_h + B_h K, or by a discrete LQR (Q, R)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ControllerSpec:
    """One of: a gain matrix K, desired discrete poles, or a discrete LQR (Q, R)."""

    gain: tuple[tuple[float, ...], ...] | None = None
    poles: tuple[complex, ...] | None = None
    lqr: tuple[tuple[tuple[float, ...], ...], tuple[tuple[float, ...], ...]] | None = None
