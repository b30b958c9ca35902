"""The discretized linear system Λ_h: z⁺ = A_h z + B_h v (the Theorem's part (i)).

For D'(q, w) = (q + M₁w, q + M₂w), the scheme D'⁻¹(z, z⁺) = (q, h(Aq + Bv)) reads

    z = q + hM₁(Aq + Bv),   z⁺ = q + hM₂(Aq + Bv),

so with P = (I + hM₁A)⁻¹:  A_h = (I + hM₂A)P,  B_h = hM₂B − (I + hM₂A)P·hM₁B.
For the α-family this is (I − hαA) z⁺ = (I + h(1 − α)A) z + hBv, SciPy's generalized
bilinear transform; for the exact map A_h = e^{Ah}, B_h = ∫₀ʰ e^{As} ds B, SciPy's
zero-order hold (each map's :meth:`~flatdisc.maps.base.DiscretizationMap.pair`). The discrete flat outputs L_h z of (A_h, B_h) are
computed, not assumed: they are the chain heads only for α = 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..certificate.linear import FlatStructure, flat_structure
from ..errors import ConfigError, FlatnessError
from ..lazy_import import sympy as sp
from ..maps.base import DiscretizationMap


@dataclass(frozen=True)
class LinearScheme:
    """A_h, B_h of a map for step h, with the discrete flat structure of (A_h, B_h)."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    A: np.ndarray
    B: np.ndarray
    h: float
    map: DiscretizationMap
    A_h: np.ndarray
    B_h: np.ndarray
    M1: np.ndarray
    M2: np.ndarray
    structure: FlatStructure

    @property
    def order(self) -> float:
        """The order of the map on the linear system (``math.inf``: exact)."""
        return self.map.order

    def step(self, z: np.ndarray, v: np.ndarray) -> np.ndarray:
        """z⁺ = A_h z + B_h v on a batch (…, n)."""
        return z @ self.A_h.T + v @ self.B_h.T

    def to_control(self, *, inputs: list[str] | None = None, name: str | None = None) -> Any:
        """``control.ss(A_h, B_h, L_h, 0, dt=h)`` (outputs ``eta1 …`` = the discrete flat
        outputs L_h z; inputs ``v1 …`` unless named). python-control is imported on call."""
        from .interop import linear_system

        return linear_system(self, inputs=inputs, name=name)


def check_step(h: object) -> float:
    """h as a positive finite float, or a ConfigError."""
    if isinstance(h, sp.Symbol):
        raise ConfigError('step h is symbolic ([parameters] h = "symbolic"); numerics need a numeric h')
    if isinstance(h, bool) or not isinstance(h, (int, float)):
        raise ConfigError(f"step h must be a positive number, got {h!r}")
    h = float(h)
    if not np.isfinite(h) or h <= 0:
        raise ConfigError(f"step h must be a positive number, got {h}")
    return h


def discretize_linear(
    A: np.ndarray,
    B: np.ndarray,
    h: float,
    dmap: DiscretizationMap,
    *,
    reference_rows: np.ndarray | None = None,
) -> LinearScheme:
    """A_h, B_h for the map and step h (see the module docstring)."""
    h = check_step(h)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    eye = np.eye(n)
    with np.errstate(all="ignore"):
        try:
            M1, M2 = dmap.matrices(A, h)
            left = eye + h * M1 @ A
            singular = not np.isfinite(left).all() or np.linalg.cond(left) > 1e12
            if not singular:
                A_h, B_h = dmap.pair(A, B, h)
        except (np.linalg.LinAlgError, ValueError, OverflowError):
            singular = True
    if singular:
        raise FlatnessError(f"the scheme of {dmap!r} is not solvable for h = {h}: I + hM₁A is singular or overflows")
    if not (np.isfinite(A_h).all() and np.isfinite(B_h).all()):
        raise ConfigError(f"step h = {h} is too large: A_h, B_h of {dmap!r} overflow")
    structure = flat_structure(A_h, B_h, reference_rows=reference_rows, shift=1.0, scale=h)
    return LinearScheme(A, B, h, dmap, A_h, B_h, M1, M2, structure)
