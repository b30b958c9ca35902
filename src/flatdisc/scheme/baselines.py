"""Baselines: explicit Euler, classical RK4 and Lie–Euler of the extended system
ξ' = F(ξ, v), with v held constant over the step; the same
:class:`~flatdisc.scheme.base.Scheme` interface as the lifted scheme.

    Euler:      ξ⁺ = ξ + h F(ξ, v)                                  (order 1)
    RK4:        ξ⁺ = ξ + h/6 (k₁ + 2k₂ + 2k₃ + k₄)                  (order 4)
    Lie–Euler:  R⁺ = R·exp(h ω̂), ω̂ = skew(Rᵀ F_R(ξ, v)) per SO(3) block,
                the great-circle step per sphere block, ξ + h F elsewhere   (order 1)

Euler and RK4 act on the ambient coordinates and leave a manifold (SO(3), Sⁿ) the
states lie on: for Ṙ = R ω̂, (I + hω̂)ᵀ(I + hω̂) = I + h²ω̂ᵀω̂, so Euler's defect
‖RᵀR − I‖ grows by ~h²|ω|² per step (~T·h|ω|² over a horizon T); Lie–Euler keeps every
block on its manifold to rounding. None of them is flatness preserving in general. None
solves for ξ⁺ through Φ⁻¹ (``inverse`` is None); a step that is not finite is their only
failure.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

from ..chart_exit import ChartExit
from ..errors import ChartError
from .codegen import VectorFunction

if TYPE_CHECKING:
    from ..model.manifold import StateSpace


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

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    name = "euler"
    label = "Euler"
    order = 1

    def advance(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        return xi + self.h * self.F(xi, v)


class RK4Scheme(ExplicitScheme):
    """Classical fourth-order Runge–Kutta with v held over the step."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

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


class LieEulerScheme(ExplicitScheme):
    """Lie–Euler (the exponential Euler method of a Lie-group integrator) of ξ' = F(ξ, v)
    on the state space ``space`` (:class:`~flatdisc.model.manifold.StateSpace`): the map
    of ``space.exp_step``(ξ, F(ξ, v), h), that is

        R⁺ = R·exp(h ω̂),  ω̂ = the skew part of Rᵀ F_R(ξ, v)   (= RᵀṘ on SO(3))

    for each SO(3) block (exp by Rodrigues' formula), the great circle
    q⁺ = cos(h‖w‖) q + sin(h‖w‖) w/‖w‖, w the tangential part of F_q, for each sphere
    block, and explicit Euler ξᵢ + h Fᵢ for every Euclidean entry. Order 1. Each block
    stays on its manifold to rounding (R⁺ is R times a rotation), but the scheme is not
    flatness preserving: Φ(ξ⁺) is not A_hΦ(ξ) + B_hv. On a Euclidean state space (no
    manifold block) it *is* explicit Euler; :mod:`flatdisc.studies.compare` offers it
    only for models with manifold states.

    The blocks are evaluated in increment form, R⁺ = R + R(aŴ + bŴ²) with W = hω,
    a = sin θ/θ, b = 2 sin²(θ/2)/θ² (θ = |W|), and q⁺ = q − 2 sin²(θ/2) q + sin θ w/‖w‖:
    the same map as ``exp_step``, but R·(I + aŴ + bŴ²) rounds I + bŴ² (and cos θ) the same
    way at every step of a slowly varying rate, a defect that grows linearly with the step
    count (~8e-13 after 10⁴ steps at |ω|h = 4e-3), whereas the increment's rounding does not
    accumulate (~1e-14)."""

    name = "lie-euler"
    label = "Lie–Euler"
    order = 1

    def __init__(self, F: VectorFunction, h: float, space: StateSpace) -> None:
        super().__init__(F, h)
        self.space = space

    def advance(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        F = self.F(xi, v)
        out = xi + self.h * F
        for idx, block in zip(self.space.block_index, self.space.blocks, strict=True):
            q, qdot = xi[..., idx], F[..., idx]
            out[..., idx] = so3_exp_step(q, qdot, self.h) if block.kind == "SO3" else sphere_exp_step(q, qdot, self.h)
        return out


def _hat(w: np.ndarray) -> np.ndarray:
    """ŵ for a batch of w (…, 3) → (…, 3, 3)."""
    z = np.zeros(w.shape[:-1])
    w1, w2, w3 = w[..., 0], w[..., 1], w[..., 2]
    return np.stack([np.stack([z, -w3, w2], -1), np.stack([w3, z, -w1], -1), np.stack([-w2, w1, z], -1)], -2)


def so3_exp_step(q: np.ndarray, qdot: np.ndarray, h: float) -> np.ndarray:
    """R·exp(h ω̂) for R the row-major 9 entries ``q`` and ω̂ the skew part of RᵀṘ
    (Ṙ = ``qdot``), as R + R(aŴ + bŴ²), W = hω, θ = |W|, a = sin θ/θ, b = (1 − cos θ)/θ²
    (Taylor series below θ = 1e-4)."""
    if q.ndim == 1:
        return _so3_exp_step_point(q, qdot, h)
    shape = q.shape
    R = q.reshape(shape[:-1] + (3, 3))
    Om = np.swapaxes(R, -1, -2) @ qdot.reshape(shape[:-1] + (3, 3))
    w = 0.5 * np.stack(
        [Om[..., 2, 1] - Om[..., 1, 2], Om[..., 0, 2] - Om[..., 2, 0], Om[..., 1, 0] - Om[..., 0, 1]], -1
    )
    W = _hat(h * w)
    th = h * np.sqrt((w**2).sum(axis=-1))[..., None, None]
    small = th < 1e-4
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1 - th**2 / 6 + th**4 / 120, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th**2 / 24 + th**4 / 720, 2 * np.sin(safe / 2) ** 2 / safe**2)
    return (R + R @ (a * W + b * (W @ W))).reshape(shape)


def _so3_exp_step_point(q: np.ndarray, qdot: np.ndarray, h: float) -> np.ndarray:
    """:func:`so3_exp_step` for one point, in scalar arithmetic (the same formulas)."""
    R = q.reshape(3, 3)
    Om = R.T @ qdot.reshape(3, 3)
    c = 0.5 * h
    w1, w2, w3 = c * float(Om[2, 1] - Om[1, 2]), c * float(Om[0, 2] - Om[2, 0]), c * float(Om[1, 0] - Om[0, 1])
    th = math.sqrt(w1 * w1 + w2 * w2 + w3 * w3)
    if th < 1e-4:
        a, b = 1 - th**2 / 6 + th**4 / 120, 0.5 - th**2 / 24 + th**4 / 720
    else:
        a, b = math.sin(th) / th, 2 * math.sin(th / 2) ** 2 / th**2
    W = np.array([[0.0, -w3, w2], [w3, 0.0, -w1], [-w2, w1, 0.0]])
    return (R + R @ (a * W + b * (W @ W))).reshape(9)


def sphere_exp_step(q: np.ndarray, qdot: np.ndarray, h: float) -> np.ndarray:
    """The great-circle step cos(h‖w‖) q + sin(h‖w‖) w/‖w‖ (w = q̇ − (q·q̇) q, the tangential
    part), as q − 2 sin²(θ/2) q + (sin θ/‖w‖) w with θ = h‖w‖ (q + h w where w = 0)."""
    w = qdot - (q * qdot).sum(axis=-1, keepdims=True) * q
    nw = np.sqrt((w**2).sum(axis=-1, keepdims=True))
    th = h * nw
    pos = nw > 0
    sinc = np.where(pos, np.sin(th) / np.where(pos, nw, 1.0), h)
    return q + (sinc * w - 2 * np.sin(th / 2) ** 2 * q)


Euler = EulerScheme  # the names before the Scheme interface
RK4 = RK4Scheme
