"""The closed loop of ``flatdisc run``: the loop of :mod:`.loop` for one initial state
(B = 1) with every signal recorded, and its chart exit explained.

At each sample k, with model state ξ[k] = (x[k], y[k]):

    z[k] = Φ(ξ[k]),  v[k] = v*[k] + K (z[k] − z*[k]),  u[k] = ψ(x[k], y[k], v[k]),

the plant x' = f(x, u[k]) is integrated over [kh, (k+1)h) and the model advances
ξ[k+1] = F_h(ξ[k], v[k]). Every ``reset_every`` steps the model's x is re-synchronised
with the plant's (0: never). Leaving the chart stops the run with what was computed so far;
the exit is explained by :mod:`.chart_diagnosis` (boundary reached or Φ⁻¹ failed), and
:func:`~.verdict.tracking_verdict` decides whether a run's tracking converged.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..chart_exit import ChartExit
from ..control.controller import TrackingController
from ..control.reference import DiscreteReference
from ..errors import ChartError, InverseError, PlantError
from ..scheme.lifted import DiscreteModel
from .chart_diagnosis import explain_feedback_failure, explain_step_failure
from .loop import CHART_EXIT, MODEL_BLOW_UP, MODEL_BLOW_UP_STATUS, LoopResult, LoopSpec, closed_loop
from .plant import Plant

__all__ = ["MODEL_BLOW_UP", "ClosedLoopResult", "simulate"]


@dataclass
class ClosedLoopResult:
    """Recorded signals for samples k = 0..K (K = steps completed).

    ``x_model[k]`` is the model's prediction of x at kh before any reset at k,
    ``x_plant[k]`` the plant state x(kh); ``u``, ``v``, ``residual`` have one entry per
    completed step.
    """

    t: np.ndarray
    x_model: np.ndarray
    x_plant: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    z: np.ndarray
    z_ref: np.ndarray
    flat_plant: np.ndarray
    flat_ref: np.ndarray
    relative_error: np.ndarray
    residual: np.ndarray
    resets: list[int] = field(default_factory=list)
    complete: bool = True
    error: ChartError | PlantError | None = None
    #: why an incomplete run stopped: "boundary" (reached the chart boundary), "inverse"
    #: (Φ⁻¹ failed inside the chart), "blow_up" (the model state blew up), "plant"
    exit_kind: str | None = None
    #: the kind of chart exit (``ChartExit.OK`` unless the run left the chart)
    chart_exit: ChartExit = ChartExit.OK

    @property
    def steps(self) -> int:
        return len(self.u)


def simulate(
    model: DiscreteModel,
    plant: Plant,
    reference: DiscreteReference,
    K: np.ndarray,
    x0: np.ndarray,
    y0: np.ndarray,
    *,
    reset_every: int,
    progress: Callable[[int], None] | None = None,
) -> ClosedLoopResult:
    """Run the loop for len(reference.v) steps from one initial state; see the module docstring."""
    controller = TrackingController(K, reference)
    x0 = np.asarray(x0, dtype=float).reshape(1, -1)
    out = closed_loop(model, plant, controller, x0, y0, LoopSpec(reset_every=reset_every, record=(0,)), progress)
    error, exit_kind = _explained(model, controller, out)
    return _result(model, reference, out, error, exit_kind)


def _explained(
    model: DiscreteModel, controller: TrackingController, out: LoopResult
) -> tuple[ChartError | PlantError | None, str | None]:
    """The error that stopped the run, a chart exit explained (boundary reached or Φ⁻¹
    failed), and its kind: "boundary", "inverse", "blow_up" or "plant"."""
    error = out.errors.get(0)
    status = out.status[0]
    if error is None or status != CHART_EXIT:
        return error, (None if error is None else "blow_up" if status == MODEL_BLOW_UP_STATUS else "plant")
    k, sig = error.step, out.signals[0]
    xi = np.asarray(error.state, dtype=float)
    v = controller.output(k, sig.z[-1][None, :])[0]
    feedback = ChartExit(int(out.chart_exit[0])) in (ChartExit.FEEDBACK_SINGULAR, ChartExit.FEEDBACK_NOT_FINITE)
    explain = explain_feedback_failure if feedback else explain_step_failure
    exc = ChartError(error.reason, state=xi)
    try:
        exc = explain(model, xi, v, exc)
    except (ArithmeticError, ValueError, TypeError, np.linalg.LinAlgError):  # pragma: no cover
        pass  # the diagnosis is an addition: without it the original error stands
    if exc.code is None:
        exc.code = error.code
    return exc.located(step=k, time=error.time), "inverse" if isinstance(exc, InverseError) else "boundary"


def _result(
    model: DiscreteModel, reference: DiscreteReference, out: LoopResult, error, exit_kind: str | None
) -> ClosedLoopResult:
    """The recorded signals of the one sample, with the figures of merit computed once."""
    sig = out.signals[0]
    n, m = out.x0.shape[1], reference.v.shape[1]
    nxi = model.n_xi
    count = len(sig.x_model)
    x_model, x_plant, y = sig.array("x_model", n), sig.array("x_plant", n), sig.array("y", nxi - n)
    z, v = sig.array("z", model.n_z), sig.array("v", m)
    flat_plant = model.flat_outputs(np.concatenate([x_plant, y], axis=1)).reshape(count, m)
    rel = np.linalg.norm(x_model - x_plant, axis=1) / np.maximum(np.linalg.norm(x_plant, axis=1), 1e-300)
    done = len(sig.z_raw)
    lin = model.linear
    residual = np.abs(sig.array("z_raw", model.n_z) - (z[:done] @ lin.A_h.T + v @ lin.B_h.T)).max(axis=1)
    return ClosedLoopResult(
        t=reference.t[:count],
        x_model=x_model,
        x_plant=x_plant,
        y=y,
        u=sig.array("u", model.n_u),
        v=v,
        z=z,
        z_ref=reference.z[:count],
        flat_plant=flat_plant,
        flat_ref=reference.flat[:count],
        relative_error=rel,
        residual=residual if done else np.zeros(0),
        resets=list(sig.resets),
        complete=error is None,
        error=error,
        exit_kind=exit_kind,
        chart_exit=ChartExit(int(out.chart_exit[0])),
    )
