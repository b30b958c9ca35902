"""The interface every discrete scheme ξ⁺ = S_h(ξ, v) offers (flat, Euler, RK4, …).

A scheme advances the extended state ξ = (x, y) by one step h with the input v held
over the step. It states its ``order`` p (the local error is O(h^{p+1}) and the global
error O(hᵖ); ``math.inf`` for a scheme that is the exact flow for constant v) and, where
its step solves for ξ⁺ through the inverse Φ⁻¹ of the linearizing coordinates, that
``inverse`` (``None`` for explicit schemes such as Euler and RK4).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from .inverse import PhiInverse


@runtime_checkable
class Scheme(Protocol):
    """ξ⁺ = S_h(ξ, v); arrays carry the components on the last axis, any leading axes are a batch."""

    name: str
    h: float

    @property
    def order(self) -> float:
        """p with local error O(h^{p+1}); ``math.inf``: exact for constant v."""
        ...

    @property
    def inverse(self) -> PhiInverse | None:
        """Φ⁻¹ as the step uses it, or None for an explicit scheme."""
        ...

    def step(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """ξ⁺; a :class:`flatdisc.errors.ChartError` if a sample cannot be advanced."""
        ...

    def step_masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ξ⁺, ok, code) per sample; samples that cannot be advanced hold NaN and their
        :class:`~flatdisc.chart_exit.ChartExit` code (an ``int8`` array, ``OK`` elsewhere)."""
        ...

    def reasons(self, code: np.ndarray, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The messages (an object array, ``""`` where ``OK``) of the codes
        :meth:`step_masked` gave for the same (ξ, v): the texts its ChartErrors carry."""
        ...
