"""Baselines: explicit Euler and classical RK4 of the extended system ξ' = F(ξ, v),
with v held constant over the step; the same :class:`~flatdisc.scheme.base.Scheme`
interface as the lifted scheme.

    Euler:  ξ⁺ = ξ + h F(ξ, v)                                  (order 1)
    RK4:    ξ⁺ = ξ + h/6 (k₁ + 2k₂ + 2k₃ + k₄)                  (order 4)

Neither is flatness preserving in general. Neither solves for ξ⁺ through Φ⁻¹
(``inverse`` is None); a step that is not finite is their only failure.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..chart_exit import ChartExit
from ..errors import ChartError
from .codegen import VectorFunction


class ExplicitScheme(ABC):
    """An explicit one-step scheme ξ⁺ = Ψ_h(ξ, v) of ξ' = F(ξ, v); see the subclasses."""

    name = "explicit"
    label = "explicit"
    order: float = 1
    inverse = None

    def __init__(self, F: VectorFunction, h: float) -> None:
        self.F, self.h = F, float(h)

    @abstractmethod
    def advance(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Ψ_h(ξ, v) without checks."""

    def step_masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ξ⁺, ok, code) per sample; a sample whose ξ⁺ is not finite holds NaN and the
        code ``ChartExit.NOT_FINITE`` (``int8``, ``OK`` elsewhere)."""
        xi = np.asarray(xi, dtype=float)
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            out = self.advance(xi, v)
        ok = np.isfinite(out).all(axis=-1)
        code = np.where(ok, np.int8(ChartExit.OK), np.int8(ChartExit.NOT_FINITE)).astype(np.int8)
        out[~ok] = np.nan
        return out, ok, code

    def reasons(self, code: np.ndarray, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The messages of :meth:`step_masked`'s codes: an object array, ``""`` where ``OK``."""
        code = np.asarray(code)
        out = np.full(code.shape, "", dtype=object)
        out[code != ChartExit.OK] = self._not_finite
        return out

    @property
    def _not_finite(self) -> str:
        return f"the {self.label} step is not finite"

    def step(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """ξ⁺; :class:`ChartError` (code ``NOT_FINITE``) if it is not finite."""
        xi = np.asarray(xi, dtype=float)
        out = self.advance(xi, v)
        if not np.isfinite(out).all():
            raise ChartError(self._not_finite, state=xi, code=ChartExit.NOT_FINITE)
        return out


class EulerScheme(ExplicitScheme):
    """ξ⁺ = ξ + h F(ξ, v)."""

    name = "euler"
    label = "Euler"
    order = 1

    def advance(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        return xi + self.h * self.F(xi, v)


class RK4Scheme(ExplicitScheme):
    """Classical fourth-order Runge–Kutta with v held over the step."""

    name = "rk4"
    label = "RK4"
    order = 4

    def advance(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        h, F = self.h, self.F
        k1 = F(xi, v)
        k2 = F(xi + 0.5 * h * k1, v)
        k3 = F(xi + 0.5 * h * k2, v)
        k4 = F(xi + h * k3, v)
        return xi + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


Euler = EulerScheme  # the names before the Scheme interface
RK4 = RK4Scheme
