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

from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..errors import ConfigError, PlantError
from ..scheme.codegen import VectorFunction
from .plant import BLOW_UP

if TYPE_CHECKING:
    from ..model.system import ContinuousSystem


class BatchedPlant:
    """x' = f(x, u) with parameters substituted, generated once for batches (…, n)."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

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


class NoiseSource(Protocol):
    """Input noise by step: ``at(k)`` is w[k] of a chunk's samples, (B, m), for k = 0, 1, …"""

    def at(self, k: int) -> np.ndarray: ...


class ParametricPlant:
    """The plant x' = f(x, u, p) of a sweep with model–plant mismatch: the parameters
    ``names`` are arguments p (one row per sample), the others substituted as in
    :class:`BatchedPlant`. :meth:`bind` gives the plant of one chunk of samples, with their
    drawn parameters, the input delay d and the input noise w:

        the plant of sample i receives u_i[k − d] + w_i[k] over [kh, (k+1)h)   (u_i[0] for k < d),

    integrated by the batched fixed-step RK4 (``integrator="rk4"``, :class:`BatchedPlant`'s
    arithmetic) or by ``solve_ivp`` per sample (``integrator="solve_ivp"``). The controller
    never sees p, d or w. Without parameters the vector field is :class:`BatchedPlant`'s own
    (the same numbers)."""

    def __init__(
        self,
        system: ContinuousSystem,
        names: tuple[str, ...] = (),
        *,
        integrator: str = "rk4",
        substeps: int = 4,
        method: str = "RK45",
        rtol: float = 1e-10,
        atol: float = 1e-12,
    ) -> None:
        import sympy as sp

        from .plant import Plant

        by_name = {p.name: p for p in system.parameters}
        unknown = [nm for nm in names if nm not in by_name]
        if unknown:
            raise ConfigError(f"{system.name}: unknown parameter {unknown[0]!r} in the sweep's uncertainty")
        self.names = tuple(names)
        self.p_syms = [by_name[nm] for nm in self.names]
        values = {s: v for s, v in system.parameter_values().items() if s.name not in self.names}
        f = [e.subs(values) for e in system.dynamics]
        self.integrator, self.n, self.m = integrator, system.n, system.m
        if integrator == "rk4":
            base = BatchedPlant(system, substeps=substeps)
            if self.p_syms:
                base.f = VectorFunction([system.states, system.inputs, self.p_syms], f, name="plant_p")
            self.base = base
        else:
            base = Plant(system, method=method, rtol=rtol, atol=atol)
            base._f = sp.lambdify([*system.states, *system.inputs, *self.p_syms], f, modules="math", cse=True)
            self.base = base

    def bind(self, p: np.ndarray, delay: int = 0, noise: NoiseSource | None = None) -> BoundPlant:
        """The plant of a chunk of B samples: p (B, q) drawn parameters, ``delay`` d ≥ 0
        samples, ``noise`` (``noise.at(k)``: w[k] of the B samples, (B, m)) or None."""
        p = np.asarray(p, dtype=float)
        return BoundPlant(self, p.reshape(len(p), len(self.names)), int(delay), noise)


class BoundPlant:
    """The plant of one chunk (:meth:`ParametricPlant.bind`); ``advance_batch`` takes the
    running rows of the chunk (``per_sample``: the loop passes them)."""

    per_sample = True

    def __init__(self, owner: ParametricPlant, p: np.ndarray, delay: int, noise: NoiseSource | None) -> None:
        self.owner, self.p, self.delay, self.noise = owner, p, delay, noise
        B = len(p)
        self._first = np.zeros((B, owner.m))  # u[0], held while k < d
        self._line = np.zeros((delay, B, owner.m)) if delay else None  # u[k − d] at slot k mod d

    @property
    def method(self) -> str:
        return self.owner.integrator

    def info(self, h: float) -> dict:
        return self.owner.base.info(h)

    def applied(self, u: np.ndarray, rows: np.ndarray, k: int) -> np.ndarray:
        """The input the plant receives at step k: u[k − d] (u[0] for k < d) plus w[k]."""
        u = np.asarray(u, dtype=float)
        if k == 0:
            self._first[rows] = u
        if self._line is not None:
            slot = k % self.delay
            held = self._line[slot, rows] if k >= self.delay else self._first[rows]
            self._line[slot, rows] = u
            u = held
        if self.noise is not None:
            u = u + self.noise.at(k)[rows]
        return u

    def advance_batch(
        self, x: np.ndarray, u: np.ndarray, t0: float, h: float, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, list[PlantError | None]]:
        """(x(t0 + h), ok, errors) of the running samples ``rows`` (all if None) from x
        under the inputs the controller computed, u: see :meth:`applied`."""
        rows = np.arange(len(x)) if rows is None else np.asarray(rows)
        k = int(round(float(t0) / float(h)))
        ua = self.applied(u, rows, k)
        base, p = self.owner.base, self.p[rows]
        if self.owner.integrator != "rk4":
            out = np.full(np.shape(x), np.nan)
            ok = np.ones(len(out), dtype=bool)
            errors: list[PlantError | None] = [None] * len(out)
            for i in range(len(out)):
                try:
                    out[i] = base.advance(x[i], np.concatenate([ua[i], p[i]]), t0, t0 + h)
                except PlantError as exc:
                    ok[i], errors[i] = False, exc
            return out, ok, errors
        if not self.owner.p_syms:
            return base.advance_batch(x, ua, t0, h)
        x = np.array(x, dtype=float)
        dt = float(h) / base.substeps
        f = base.f
        with np.errstate(invalid="ignore", over="ignore"):
            for _ in range(base.substeps):
                k1 = f(x, ua, p)
                k2 = f(x + (0.5 * dt) * k1, ua, p)
                k3 = f(x + (0.5 * dt) * k2, ua, p)
                k4 = f(x + dt * k3, ua, p)
                x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            ok = np.isfinite(x).all(axis=-1) & (np.abs(x).max(axis=-1) <= BLOW_UP)
        why = "the plant state blew up (non-finite or larger than 1e8)"
        errors = [None if good else PlantError(why, state=xi) for good, xi in zip(ok.tolist(), x, strict=True)]
        return x, ok, errors
