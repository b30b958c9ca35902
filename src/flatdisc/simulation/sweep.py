"""Many closed loops at once (``flatdisc sweep``): the loop of :mod:`.loop` for a batch of
initial states, with the discrete controller evaluated batched.

The plant is integrated either by a batched fixed-step RK4 with ``substeps`` steps per
interval (``integrator="rk4"``, :class:`.batched_plant.BatchedPlant`) or one sample at a
time with ``solve_ivp`` (``integrator="solve_ivp"``, the plant of ``flatdisc run``).

A sample that leaves the chart (ψ singular, the inverse Φ⁻¹ undefined), whose plant fails
or whose model state blows up is stopped at that step and recorded with its status, step,
time, reason and :class:`~flatdisc.chart_exit.ChartExit` code; the others go on. Nothing is
dropped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..chart_exit import ChartExit
from ..control.controller import TrackingController
from ..errors import ConfigError
from ..model.system import ContinuousSystem
from ..scheme.lifted import DiscreteModel
from .batched_plant import BatchedPlant
from .loop import (  # noqa: F401 - the statuses are part of the sweep's interface
    CHART_EXIT,
    COMPLETE,
    MODEL_BLOW_UP_STATUS,
    PLANT_FAILURE,
    STATUSES,
    BatchPlant,
    LoopResult,
    LoopSpec,
    closed_loop,
)
from .plant import Plant

INTEGRATORS = ("rk4", "solve_ivp")


@dataclass
class SweepResult(LoopResult):
    """Per-sample figures of merit of N closed loops (:class:`.loop.LoopResult`).

    ``tracking_error_final[i]`` is |φ(x(t), y[k]) − φ*(t)| per flat output at the last
    sample k the loop reached (t = kh; the horizon for a complete loop);
    ``relative_error_max[i]`` the maximum of ‖x[k] − x(kh)‖/‖x(kh)‖ over its samples;
    ``flatness_residual_max[i]`` the maximum of ‖Φ(ξ[k+1]) − (A_hΦ(ξ[k]) + B_h v[k])‖∞.
    """

    @property
    def count(self) -> int:
        return len(self.status)

    @property
    def trajectories(self) -> dict[int, np.ndarray]:
        """x(kh), k = 0..steps completed, of the recorded samples."""
        return {i: np.array(s.x_plant) for i, s in self.signals.items()}

    def counts(self) -> dict[str, int]:
        return {s: self.status.count(s) for s in STATUSES}

    def chart_exit_label(self, i: int) -> str | None:
        """The :attr:`ChartExit.label` of sample i's chart exit (None if it did not leave the chart)."""
        code = ChartExit(int(self.chart_exit[i]))
        return None if code is ChartExit.OK else code.label

    def exit_time(self, i: int) -> float | None:
        return None if self.exit_step[i] < 0 else float(self.exit_step[i] * self.h)


def plant_for(
    system: ContinuousSystem,
    integrator: str = "rk4",
    *,
    substeps: int = 4,
    method: str = "RK45",
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> BatchPlant:
    """The sweep's plant: batched RK4 with ``substeps`` steps per interval, or ``solve_ivp``
    per sample (``method``, ``rtol``, ``atol``)."""
    if integrator not in INTEGRATORS:
        raise ConfigError(f"integrator must be one of {INTEGRATORS}, not {integrator!r}")
    if integrator == "rk4":
        return BatchedPlant(system, substeps=substeps)
    return Plant(system, method=method, rtol=rtol, atol=atol)


def sweep(
    model: DiscreteModel,
    plant: BatchPlant,
    controller: TrackingController,
    x0: np.ndarray,
    y0: np.ndarray,
    *,
    reset_every: int,
    record: Sequence[int] = (),
    progress: Callable[[int], None] | None = None,
) -> SweepResult:
    """Run len(x0) closed loops for ``controller.steps`` steps; see the module docstring.

    x0 is (N, n); y0 is (N, r) or (r,) (the same compensator state for every sample);
    every signal of the samples ``record`` is kept (``trajectories``: their x(kh)).
    """
    spec = LoopSpec(reset_every=reset_every, record=tuple(int(i) for i in record))
    return SweepResult(**closed_loop(model, plant, controller, x0, y0, spec, progress).__dict__)


def box_samples(center: Sequence[float], radius: float | Sequence[float], count: int, seed: int) -> np.ndarray:
    """``count`` points drawn uniformly from the box center ± radius (componentwise),
    with NumPy's default generator seeded by ``seed``."""
    center = np.asarray(center, dtype=float)
    radius = np.broadcast_to(np.asarray(radius, dtype=float), center.shape)
    if count < 1:
        raise ConfigError(f"the number of samples must be positive, got {count}")
    if np.any(radius < 0) or not np.isfinite(radius).all():
        raise ConfigError("the box radius must be finite and non-negative")
    rng = np.random.default_rng(seed)
    return center + radius * rng.uniform(-1.0, 1.0, size=(count, center.size))
