"""``flatdisc.plan``: discrete point-to-point planning (the Python side of `flatdisc plan`)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError
from ..planning.plan import Plan
from ..planning.plan import plan as plan_model
from ..scheme.lifted import DiscreteModel
from ..studies.plan import PlanStudy, figure_labels, plan_reference, plan_summary, plan_table_csv, run_plan
from ..studies.plan import validate_plan as _validate
from ..studies.plan import write_plan as _write
from ._common import Config, StatusLines, as_problem, head, held_inputs, short, time_response

if TYPE_CHECKING:
    from control import TimeResponseData
    from matplotlib.figure import Figure


@dataclass(repr=False)
class PlanResult:
    """A plan of the discrete model and its validation on the continuous plant.

    ``plan`` is the :class:`~flatdisc.planning.Plan` (arrays ``t``, ``xi`` = (x, y), ``z``,
    ``v``, ``u``, ``eta``, ``flat``; cost, active bounds, the computed F_h residual);
    ``open_loop`` the plant under the planned u[k] held (``x`` per sample); ``tracking``
    the closed loop with the plan as reference (None without a gain). Signals in
    python-control's convention (signals × time): ``time``, ``states`` (ξ[k]), ``inputs``
    (u[k], NaN at k = N), ``outputs`` (the flat outputs). ``to_dict()`` is summary.json,
    ``write(out_dir)`` writes summary.json, plan.csv and plan.png, ``plot()`` the figure,
    ``reference()`` the plan as a tracking reference, ``to_control()`` a TimeResponseData.
    """

    study: PlanStudy

    @property
    def plan(self) -> Plan:
        return self.study.plan

    @property
    def model(self) -> DiscreteModel:
        return self.study.model

    @property
    def open_loop(self):
        return self.study.open_loop

    @property
    def tracking(self):
        return self.study.tracking

    # -- python-control-like signals ----------------------------------------------------
    @property
    def time(self) -> np.ndarray:
        return self.plan.t

    @property
    def states(self) -> np.ndarray:
        return self.plan.xi.T

    @property
    def inputs(self) -> np.ndarray:
        return held_inputs(self.plan.u, len(self.plan.t), self.plan.u.shape[1])

    @property
    def outputs(self) -> np.ndarray:
        return self.plan.flat.T

    def to_control(self) -> TimeResponseData:
        """The plan as a python-control ``TimeResponseData`` (states ξ, inputs u, outputs
        the flat outputs ``phi1 …``); python-control is imported here."""
        n = self.plan.names
        return time_response(
            self,
            output_labels=[f"phi{i + 1}" for i in range(self.outputs.shape[0])],
            state_labels=[*n["x"], *n["y"]],
            input_labels=list(n["u"]),
            title=f"{self.study.name}: flatdisc plan",
            sysname=self.study.name,
        )

    def reference(self, steps: int | None = None):
        """The plan as the tracking loop's :class:`~flatdisc.control.reference.DiscreteReference`
        (``steps`` beyond the plan hold the goal input)."""
        return plan_reference(self.plan, self.model, steps)

    # -- summary, files, figure ---------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON-safe summary (exactly summary.json / `flatdisc plan --json`)."""
        from ..io.files import finite_json

        summ = plan_summary(self.study)
        summ["timings_seconds"] = dict(self.study.timings)
        return finite_json(summ)

    def plan_csv(self) -> str:
        """The text of ``plan.csv`` (one row per sample)."""
        return plan_table_csv(self.study)

    def write(self, out_dir: str | Path, *, figure: bool = True) -> list[Path]:
        """Write summary.json, plan.csv and (``figure``) plan.png into ``out_dir``, each atomically."""
        out = Path(out_dir)
        _write(self.study, out, figure=figure)
        return [out / "summary.json", out / "plan.csv"] + ([out / "plan.png"] if figure else [])

    def plot(self) -> Figure:
        """The plan's figure (plan.png) as a matplotlib Figure (no pyplot)."""
        from ..figures.plan import plan_figure

        return plan_figure(self.plan, **figure_labels(self.study))

    def __repr__(self) -> str:
        d = self.to_dict()
        act = ", ".join(f"{a['name']} {a['side']} {a['value']:g}" for a in d["active_bounds"]) or "none"
        ol = d["open_loop"]
        lines = [
            f"{d['steps']} steps of h = {d['h']} s; {d['basis']} basis, {d['cost_kind']} cost {d['cost']:.6g} "
            f"({d['decisions']} decisions, {d['solver']})",
            f"active bounds: {act}; F_h residual {d['fh_residual_max']:.2e}",
            "open loop (ZOH of u): "
            + (f"end-point error {ol['end_point_error_norm']:.3e}" if ol["complete"] else f"stopped: {ol['error']}"),
        ]
        if "tracking" in d:
            tr = d["tracking"]
            lines.append(f"tracking the plan: {tr['verdict']}, max flat-output error {short(tr['tracking_error_max'])}")
        return head("PlanResult", d["name"], *lines)


def plan(
    target: DiscreteModel | Config,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    steps: int | None = None,
    *,
    gain: np.ndarray | None = None,
    track: bool = True,
    allow_unstable: bool = False,
    name: str = "plan",
    **options: Any,
) -> PlanResult:
    """A point-to-point plan of the discrete model, validated on the plant.

    ``plan(model, start, goal, steps, **options)``: on a :class:`DiscreteModel` (options:
    the fields of :class:`~flatdisc.planning.PlanSpec`: ``cost``, ``basis``,
    ``coefficients``, ``weights``, ``start_input``, ``goal_input``, ``bounds`` as
    ``{name: (lower, upper)}``, ``compensator_guess``); ``gain``: a K of v = v* + K(z − z*)
    to also track the plan in closed loop. ``plan(config)``: the [plan] table of a config
    (path or Problem), tracked with its [controller] when ``track``.

    Raises :class:`~flatdisc.errors.ChartError` (with the step) where the plan leaves the
    chart, :class:`~flatdisc.errors.PlanError` where the bounds cannot be met.
    """
    progress = StatusLines("plan")
    if isinstance(target, DiscreteModel):
        if start is None or goal is None or steps is None:
            raise ConfigError("plan(model, start, goal, steps): start, goal and steps are required")
        t0 = time.perf_counter()
        p = plan_model(target, start, goal, steps, progress=progress, **options)
        timings = {"plan": time.perf_counter() - t0}
        K = None if gain is None else np.asarray(gain, dtype=float)
        return PlanResult(_validate(target, p, K=K, name=name, timings=timings))
    if start is not None or goal is not None or steps is not None or options or gain is not None:
        raise ConfigError(
            "plan(config) takes the boundary problem from the config's [plan] table; pass a model instead"
        )
    t0 = time.perf_counter()
    problem = as_problem(target)
    load_seconds = time.perf_counter() - t0
    study = run_plan(problem, track=track, progress=progress, allow_unstable=allow_unstable)
    study.timings = {"load": load_seconds, **study.timings}
    return PlanResult(study)
