"""The α-family D_α(q, w) = (q − α w, q + (1 − α) w), α ∈ [0, 1].

For q' = X(q) it induces x⁺ = x + h X((1 − α) x + α x⁺): α = 0 explicit Euler (first
order), α = ½ the midpoint rule (second order on linear systems), α = 1 implicit Euler
(first order). Its linear pair is SciPy's generalized bilinear transform,
``cont2discrete(…, method="gbt", alpha=α)``: (I − hαA) A_h = I + h(1 − α)A,
(I − hαA) B_h = hB. The paper's Example prints α and 1 − α swapped; this is the convention
under which its own choice D'(z, ρ) = (z, z + ρ) is α = 0, explicit Euler.
"""

from __future__ import annotations

import numpy as np

from ..errors import MapError
from .base import DiscretizationMap, scipy_pair


class Alpha(DiscretizationMap):
    """D_α(q, w) = (q − α w, q + (1 − α) w)."""

    name = "alpha"

    def __init__(self, alpha: float = 0.0) -> None:
        if isinstance(alpha, bool) or not isinstance(alpha, (int, float)):
            raise MapError(f"alpha must be a number in [0, 1], got {alpha!r}")
        if not 0.0 <= float(alpha) <= 1.0:
            raise MapError(f"alpha must lie in [0, 1], got {alpha}")
        self.alpha = float(alpha)

    def matrices(self, A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        eye = np.eye(np.shape(A)[0])
        return -self.alpha * eye, (1.0 - self.alpha) * eye

    @property
    def order(self) -> float:
        """2 for the midpoint rule α = ½, else 1."""
        return 2 if self.alpha == 0.5 else 1

    def pair(self, A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_h, B_h) by the generalized bilinear transform with this α."""
        return scipy_pair(A, B, h, "gbt", alpha=self.alpha)

    def params(self) -> dict[str, object]:
        return {"map": "alpha", "alpha": self.alpha}
