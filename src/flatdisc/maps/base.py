"""Linear discretization maps on Rⁿ.

Every map flatdisc offers has the form

    D'(q, w) = (D₁, D₂) = (q + M₁ w, q + M₂ w),   M₂ − M₁ = I,

so axiom (i) D'(q, 0) = (q, q) holds, and axiom (ii) T D₂ − T D₁ = I at the zero section
holds because M₂ − M₁ = I. Only such maps keep the discretized linear system linear.

The discrete pair (A_h, B_h) of z' = Az + Bv follows from the scheme D'⁻¹(z, z⁺) =
(q, h(Aq + Bv)): z = q + hM₁(Aq + Bv), z⁺ = q + hM₂(Aq + Bv), so with P = (I + hM₁A)⁻¹

    A_h = (I + hM₂A)P,   B_h = hM₂B − A_h·hM₁B                     (:func:`pair_from_matrices`).

The α-family and the exact map override :meth:`DiscretizationMap.pair` with SciPy's
``cont2discrete`` (the generalized bilinear transform and the zero-order hold), which
give the same pair to rounding; the formula above serves user maps (:class:`Custom`
and subclasses of :class:`DiscretizationMap` that only give M₁, M₂).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from scipy import linalg


def pair_from_matrices(
    M1: np.ndarray, M2: np.ndarray, A: np.ndarray, B: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """A_h = (I + hM₂A)(I + hM₁A)⁻¹ and B_h = hM₂B − A_h·hM₁B (see the module docstring)."""
    eye = np.eye(np.shape(A)[0])
    A_h = (eye + h * M2 @ A) @ np.linalg.inv(eye + h * M1 @ A)
    return A_h, h * M2 @ B - A_h @ (h * M1 @ B)


def scipy_pair(A: np.ndarray, B: np.ndarray, h: float, method: str, **options: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_h, B_h) of ``scipy.signal.cont2discrete((A, B, C, D), h, method, …)`` for the
    methods ``"gbt"`` (with ``alpha``: (I − αhA) A_h = I + (1 − α)hA, (I − αhA) B_h = hB)
    and ``"zoh"`` ([[A_h, B_h], [0, I]] = exp(h [[A, B], [0, 0]])): the same operations on
    the same arrays as SciPy's (identical bits), without importing :mod:`scipy.signal`
    (most of a second of start-up, for two lines of linear algebra)."""
    a, b = np.asarray(A), np.asarray(B)
    n, m = b.shape
    if method == "gbt":
        alpha = options["alpha"]
        ima = np.eye(a.shape[0]) - alpha * h * a
        A_h = linalg.solve(ima, np.eye(a.shape[0]) + (1.0 - alpha) * h * a)
        B_h = linalg.solve(ima, h * b)
    elif method == "zoh":
        em = np.vstack((np.hstack((a, b)), np.hstack((np.zeros((m, n)), np.zeros((m, m))))))
        ms = linalg.expm(h * em)[:n, :]
        A_h, B_h = ms[:, :n], ms[:, n:]
    else:
        raise ValueError(f"unknown method {method!r}")
    return np.asarray(A_h, dtype=float), np.asarray(B_h, dtype=float)


class DiscretizationMap(ABC):
    """A discretization map D'(q, w) = (q + M₁ w, q + M₂ w) on Rⁿ.

    ``order`` is the order p of the linear scheme it induces (local error O(h^{p+1});
    ``math.inf`` for a map exact for constant v); every map satisfying the axioms is at
    least first order.
    """

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    name: str = "map"
    order: float = 1

    @abstractmethod
    def matrices(self, A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """M₁ and M₂ (n × n) for the linear system z' = Az + Bv and step h."""

    @abstractmethod
    def params(self) -> dict[str, object]:
        """The map's name and parameters, for reports (JSON-serialisable)."""

    def pair(self, A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_h, B_h) of z' = Az + Bv for step h; I + hM₁A must be invertible."""
        M1, M2 = self.matrices(A, h)
        return pair_from_matrices(M1, M2, A, B, h)

    def apply(self, q: np.ndarray, w: np.ndarray, A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """D'(q, w) on a batch (…, n)."""
        M1, M2 = self.matrices(A, h)
        return q + w @ M1.T, q + w @ M2.T

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self.params().items() if k != "map")
        return f"{type(self).__name__}({inner})"
