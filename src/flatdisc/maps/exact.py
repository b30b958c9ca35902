"""The exact zero-order-hold pair A_h = e^{Ah}, B_h = ∫₀ʰ e^{As} ds B.

As a map, D'_h(q, w) = (q, q + φ₁(hA) w) with φ₁(M) = (e^M − I)/M, since the exact step
is z⁺ − z = φ₁(hA)·h(Az + Bv) for constant v. It depends on A and h; axiom (i) holds
exactly and axiom (ii) up to O(h) (φ₁(hA) = I + hA/2 + …). With it the lifted scheme
is the exact flow of the extended system for constant v. The pair itself is SciPy's
``cont2discrete(…, method="zoh")`` (the exponential of [[A, B], [0, 0]]·h).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from .base import DiscretizationMap, scipy_pair


def phi1(A: np.ndarray, h: float) -> np.ndarray:
    """φ₁(hA) = (1/h)∫₀ʰ e^{As} ds, from the exponential of the block matrix [[A, I], [0, 0]]·h."""
    n = np.shape(A)[0]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = A
    block[:n, n:] = np.eye(n)
    return expm(block * h)[:n, n:] / h


class Exact(DiscretizationMap):
    """The exact zero-order-hold discretization of the linear system."""

    name = "exact"
    order = math.inf

    def matrices(self, A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        n = np.shape(A)[0]
        return np.zeros((n, n)), phi1(A, h)

    def pair(self, A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(e^{Ah}, ∫₀ʰ e^{As} ds B): the zero-order hold."""
        return scipy_pair(A, B, h, "zoh")

    def params(self) -> dict[str, object]:
        return {"map": "exact"}
