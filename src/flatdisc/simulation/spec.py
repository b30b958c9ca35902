"""The [simulation] table of a config: the experiment's horizon, initial state, resets and
the plant's integrator (plain values: a run served from the cache rebuilds it without the
config loader)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SimulationSpec:
    horizon: float
    initial_state: tuple[float, ...]
    initial_compensator: tuple[float, ...]
    reset_every: int
    method: str = "RK45"  # the solve_ivp method (the plant, or the reference of an RK4 plant)
    rtol: float = 1e-10
    atol: float = 1e-12
    #: "solve_ivp" (default), or "rk4": fixed-step RK4, ``substeps`` per interval (plant.method = "rk4")
    integrator: str = "solve_ivp"
    substeps: int = 16

    _cacheable = True  # plain values: stored in the on-disk cache of `flatdisc run`
