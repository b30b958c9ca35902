"""The continuous plant x' = f(x, u) for a batch of samples under a zero-order-hold input,
integrated with the classical fourth-order Runge–Kutta method at a fixed step.

    one interval [kh, (k+1)h) = ``substeps`` RK4 steps of dt = h / substeps, u held:
    k₁ = f(x, u), k₂ = f(x + dt/2 k₁, u), k₃ = f(x + dt/2 k₂, u), k₄ = f(x + dt k₃, u),
    x ← x + dt/6 (k₁ + 2k₂ + 2k₃ + k₄)                                   (order 4)

The local error per interval is O(dt⁵) for smooth f; :func:`flatdisc.simulation.sweep.sweep`
states the accuracy it reached by comparing sample trajectories with ``solve_ivp``.
Samples whose state becomes non-finite or exceeds :data:`BLOW_UP` are flagged, not raised.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError, PlantError
from ..model.system import ContinuousSystem
from ..scheme.codegen import VectorFunction
from .plant import BLOW_UP


class BatchedPlant:
    """x' = f(x, u) with parameters substituted, generated once for batches (…, n)."""

    method = "rk4"

    def __init__(self, system: ContinuousSystem, *, substeps: int = 4) -> None:
        if int(substeps) < 1:
            raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
        values = system.parameter_values()
        f = [e.subs(values) for e in system.dynamics]
        self.f = VectorFunction([system.states, system.inputs], f, name="plant")
        self.n, self.m = system.n, system.m
        self.substeps = int(substeps)

    def advance(self, x: np.ndarray, u: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(x((k+1)h), ok) from x(kh) with u held: ``substeps`` RK4 steps per interval;
        ok is False where the state became non-finite or larger than 1e8."""
        x = np.array(x, dtype=float)
        u = np.asarray(u, dtype=float)
        dt = float(h) / self.substeps
        f = self.f
        with np.errstate(invalid="ignore", over="ignore"):
            for _ in range(self.substeps):
                k1 = f(x, u)
                k2 = f(x + (0.5 * dt) * k1, u)
                k3 = f(x + (0.5 * dt) * k2, u)
                k4 = f(x + dt * k3, u)
                x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            ok = np.isfinite(x).all(axis=-1) & (np.abs(x).max(axis=-1) <= BLOW_UP)
        return x, ok

    def info(self, h: float) -> dict:
        """The integrator's settings, as the sweep reports them."""
        return {"method": "rk4", "substeps": self.substeps, "dt": float(h) / self.substeps}

    def advance_batch(
        self, x: np.ndarray, u: np.ndarray, t0: float, h: float
    ) -> tuple[np.ndarray, np.ndarray, list[PlantError | None]]:
        """(x(t0 + h), ok, errors) like :meth:`flatdisc.simulation.plant.Plant.advance_batch`
        (the system is autonomous: t0 is not used)."""
        out, ok = self.advance(x, u, h)
        why = "the plant state blew up (non-finite or larger than 1e8)"
        errors = [None if good else PlantError(why, state=xi) for good, xi in zip(ok.tolist(), x, strict=True)]
        return out, ok, errors
