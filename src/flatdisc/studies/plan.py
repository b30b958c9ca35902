"""``flatdisc plan``: a point-to-point plan of the discrete model, validated on the
continuous plant.

1. The plan (:func:`flatdisc.planning.plan`): a trajectory of F_h between the [plan]
   table's boundary states, of least cost, within its bounds.
2. Open loop: the planned u[k] applied to x' = f(x, u) by zero-order hold from the start;
   the end-point error ‖x(Nh) − x_goal‖ and the largest deviation from the planned x[k].
   (The model holds v, not u, constant over a sample: with compensator states the two
   differ, and the end point misses by O(h) even for the exact map.)
3. Closed loop (with a [controller]): the tracking loop v = v* + K(z − z*) with the plan as
   its reference, from the plan's start; tracking errors of the flat outputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp

from ..certificate.verify import VerifiedCertificate, verify
from ..config import Problem
from ..control.gain import closed_loop_eigenvalues, require_schur, tracking_gain
from ..control.reference import DiscreteReference
from ..errors import ConfigError, PlantError
from ..figures.plan import plan_figure_png
from ..figures.render import discard_stale, png_or_warning
from ..figures.text import shorten
from ..io.files import csv_text, json_text, write_files
from ..io.progress import Progress
from ..maps.names import scheme_name
from ..model.display import shown_latex
from ..planning.plan import Plan, plan
from ..scheme.lifted import DiscreteModel, discretize
from ..simulation.closed_loop import ClosedLoopResult, simulate
from ..simulation.plant import Plant, RK4Plant
from ..simulation.verdict import tracking_verdict


@dataclass(frozen=True)
class OpenLoop:
    """The planned inputs applied to the plant by zero-order hold: x(kh), k = 0..K."""

    t: np.ndarray
    x: np.ndarray
    complete: bool
    error: PlantError | None


@dataclass
class PlanStudy:
    """A plan and its validations on the continuous plant (``tracking``: None without a gain)."""

    name: str
    certificate: VerifiedCertificate
    model: DiscreteModel
    plan: Plan
    open_loop: OpenLoop
    tracking: ClosedLoopResult | None
    K: np.ndarray | None
    state_units: tuple[str, ...] | None = None
    input_units: tuple[str, ...] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    reset_every: int = 1


def plan_reference(p: Plan, model: DiscreteModel, steps: int | None = None) -> DiscreteReference:
    """The plan as the tracking loop's reference: z*[k] = z[k], v*[k] = v[k], φ*[k] = the
    continuous flat outputs L·Φ(ξ[k]). ``steps`` beyond the plan continue it with the
    goal input held, z[k+1] = A_h z[k] + B_h v[N] (a trajectory of the model too)."""
    N = p.steps
    steps = N if steps is None else int(steps)
    z, v = p.z, p.v
    if steps > N:
        if p.v_goal is None:
            raise ConfigError(
                f"the run lasts {steps} steps but the plan only {N}: give [plan] goal_input (the input held at the "
                "goal) or a [simulation] horizon no longer than the plan's"
            )
        extra = [z[-1]]
        for _ in range(steps - N):
            extra.append(model.linear.step(extra[-1], p.v_goal))
        z = np.concatenate([z, np.array(extra[1:])])
        v = np.concatenate([v, np.tile(p.v_goal, (steps - N, 1))])
        xi = model.inverse(np.array(extra[1:]), np.broadcast_to(p.xi[-1], (steps - N, model.n_xi)))
        flat = np.concatenate([p.flat, model.flat_outputs(xi)])
    else:
        flat = p.flat
    t = model.h * np.arange(steps + 1)
    return DiscreteReference(t, flat[: steps + 1], z[: steps + 1], v[:steps])


def open_loop(p: Plan, plant: Plant) -> OpenLoop:
    """x' = f(x, u[k]) on [kh, (k+1)h] from the plan's start, as far as the plant goes."""
    h = p.h
    x = [np.asarray(p.x[0], dtype=float)]
    error = None
    for k in range(p.steps):
        try:
            x.append(plant.advance(x[-1], p.u[k], k * h, (k + 1) * h))
        except PlantError as exc:
            error = exc.located(step=k, time=k * h)
            break
    xs = np.array(x)
    return OpenLoop(h * np.arange(len(xs)), xs, error is None, error)


def _plant(problem: Problem) -> Plant | RK4Plant:
    """The plant of the plan's validations: as [simulation] says (solve_ivp or RK4), RK45 without one."""
    sim = problem.simulation
    if sim is None:
        return Plant(problem.system)
    if sim.integrator == "rk4":
        return RK4Plant(problem.system, substeps=sim.substeps)
    return Plant(problem.system, method=sim.method, rtol=sim.rtol, atol=sim.atol)


def model_for(problem: Problem) -> tuple[VerifiedCertificate, DiscreteModel]:
    """Verify and discretize ``problem`` at its operating point (or the plan's start)."""
    if problem.plan is None:
        raise ConfigError(f"{problem.source}: `flatdisc plan` needs a [plan] table")
    vc = verify(problem.system, problem.certificate)
    op = problem.system.operating_point or problem.plan.start
    return vc, discretize(vc, problem.map, problem.h, operating_point=op)


def validate_plan(
    model: DiscreteModel,
    p: Plan,
    *,
    plant: Plant | None = None,
    K: np.ndarray | None = None,
    reset_every: int = 1,
    name: str = "plan",
    state_units: tuple[str, ...] | None = None,
    input_units: tuple[str, ...] | None = None,
    timings: dict[str, float] | None = None,
) -> PlanStudy:
    """The plan's open loop on the plant (default: solve_ivp RK45, rtol 1e-10) and, with a
    gain K, the tracking loop v = v* + K(z − z*) with the plan as reference, the model
    reset to the plant every ``reset_every`` steps (≥ 1: a model never reset stays on the
    plan and the loop would replay the open loop)."""
    timings = {} if timings is None else timings
    vc = model.certificate
    plant = Plant(vc.system) if plant is None else plant
    t2 = time.perf_counter()
    ol = open_loop(p, plant)
    timings["open_loop"] = time.perf_counter() - t2
    result = None
    if K is not None:
        t3 = time.perf_counter()
        ref = plan_reference(p, model)
        bar = Progress(p.steps, "tracking the plan")
        try:
            result = simulate(model, plant, ref, K, p.x[0], p.y[0], reset_every=reset_every, progress=bar)
        finally:
            bar.close()
        timings["tracking"] = time.perf_counter() - t3
    return PlanStudy(name, vc, model, p, ol, result, K, state_units, input_units, timings, reset_every)


def run_plan(
    problem: Problem,
    *,
    track: bool = True,
    progress: Callable[[str], None] | None = None,
    allow_unstable: bool = False,
) -> PlanStudy:
    """Plan, then validate open loop and (with a [controller] and ``track``) closed loop."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    vc, model = model_for(problem)
    timings["verify_and_build"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    p = plan(model, problem.plan, progress=progress)
    timings["plan"] = time.perf_counter() - t1
    K = None
    if track and problem.controller is not None:
        K = tracking_gain(problem.controller, model.linear.A_h, model.linear.B_h)
        require_schur(closed_loop_eigenvalues(model.linear.A_h, model.linear.B_h, K), allow_unstable=allow_unstable)
    return validate_plan(
        model,
        p,
        plant=_plant(problem),
        K=K,
        # never resetting the model to the plant would replay the plan open loop
        reset_every=(problem.simulation.reset_every if problem.simulation else 0) or 1,
        name=problem.name,
        state_units=problem.state_units,
        input_units=problem.input_units,
        timings=timings,
    )


def _bounds_dict(p: Plan) -> dict[str, list[float | None]]:
    return {
        b.name: [None if not np.isfinite(b.lower) else b.lower, None if not np.isfinite(b.upper) else b.upper]
        for b in p.spec.bounds
    }


def plan_summary(study: PlanStudy) -> dict[str, Any]:
    """The figures of merit of a plan (the keys of ``summary.json``)."""
    p, ol = study.plan, study.open_loop
    goal_x = p.x[-1]
    end = ol.x[-1] - goal_x if ol.complete else None
    dev = np.abs(ol.x - p.x[: len(ol.x)])
    out: dict[str, Any] = {
        "name": study.name,
        "h": p.h,
        "steps": p.steps,
        "horizon": p.steps * p.h,
        "scheme": {**study.model.map.params(), "inverse": study.model.inverse.method},
        "start": p.xi[0],
        "goal": p.xi[-1],
        "start_requested": list(p.spec.start),
        "goal_requested": list(p.spec.goal),
        "start_input": None if p.spec.start_input is None else list(p.spec.start_input),
        "goal_input": None if p.spec.goal_input is None else list(p.spec.goal_input),
        "cost_kind": p.spec.cost,
        "basis": p.spec.resolved_basis,
        "decisions": p.dof,
        "solver": p.solver,
        "iterations": p.iterations,
        "cost": p.cost,
        "cost_unconstrained": p.cost_unconstrained,
        "bounds": _bounds_dict(p),
        "active_bounds": [
            {"name": a.name, "side": a.side, "value": a.value, "steps": len(a.steps), "first_step": a.steps[0]}
            for a in p.active
        ],
        "bound_violation_max": p.bound_violation_max,
        "fh_residual_max": p.residual_max,
        "boundary_error": list(p.boundary_error),
        "input_max_abs": np.abs(p.u).max(axis=0) if len(p.u) else [],
        "open_loop": {
            "complete": ol.complete,
            "end_point_error": None if end is None else end,
            "end_point_error_norm": None if end is None else float(np.linalg.norm(end)),
            "deviation_max_per_state": dev.max(axis=0),
            "error": None if ol.error is None else str(ol.error),
        },
    }
    if study.tracking is not None:
        r = study.tracking
        err = np.abs(r.flat_plant - r.flat_ref)
        verdict = tracking_verdict(r)
        out["tracking"] = {
            "complete": r.complete,
            "steps_completed": r.steps,
            "K": study.K,
            "reset_every": study.reset_every,
            "tracking_error_final": err[-1],
            "tracking_error_max": err.max(axis=0),
            "tracking_error_rms": np.sqrt(np.mean(err**2, axis=0)),
            "end_point_error_norm": float(np.linalg.norm(r.x_plant[-1] - goal_x)) if r.complete else None,
            "verdict": verdict.verdict,
            "error": None if r.error is None else str(r.error),
        }
    return out


def plan_table_csv(study: PlanStudy) -> str:
    """One row per sample: k, t, ξ, u, v (empty on the last row), discrete and continuous
    flat outputs, the open-loop plant state and, with tracking, the tracked plant state."""
    p, ol, r = study.plan, study.open_loop, study.tracking
    names = p.names
    m = p.eta.shape[1]
    header = (
        ["k", "t", *names["x"], *names["y"], *names["u"], *names["v"]]
        + [f"eta{i + 1}" for i in range(m)]
        + [f"flat{i + 1}" for i in range(m)]
        + [f"{x}_open_loop" for x in names["x"]]
        + ([f"{x}_tracked" for x in names["x"]] if r is not None else [])
    )
    rows = []
    nu, nv, nx = len(names["u"]), len(names["v"]), len(names["x"])
    for k in range(p.steps + 1):
        has_u = k < p.steps
        row = [k, p.t[k], *p.xi[k]]
        row += list(p.u[k]) if has_u else [None] * nu
        row += list(p.v[k]) if has_u else [None] * nv
        row += [*p.eta[k], *p.flat[k]]
        row += list(ol.x[k]) if k < len(ol.x) else [None] * nx
        if r is not None:
            row += list(r.x_plant[k]) if k < len(r.x_plant) else [None] * nx
        rows.append(row)
    return csv_text(header, rows)


def open_loop_flat(study: PlanStudy) -> np.ndarray | None:
    """The continuous flat outputs along the open-loop plant path, where they depend on x
    alone (the plant has no compensator state to evaluate them with otherwise)."""
    y = set(study.certificate.certificate.compensator_states)
    if any(e.free_symbols & y for e in study.certificate.flat_outputs):
        return None
    ol, p = study.open_loop, study.plan
    return study.model.flat_outputs(np.concatenate([ol.x, p.y[: len(ol.x)]], axis=1))


def plan_title(study: PlanStudy) -> str:
    p = study.plan
    return (
        f"{shorten(study.name)}: plan of {p.steps} steps, {scheme_name(study.model.map)}, h = {p.h:g} s "
        f"({p.spec.resolved_basis} basis, {p.spec.cost} cost)"
    )


def figure_labels(study: PlanStudy) -> dict[str, Any]:
    """The keywords of :func:`~flatdisc.figures.plan.plan_figure` for this study."""
    vc, ol, r = study.certificate, study.open_loop, study.tracking
    c = vc.certificate
    return {
        "open_loop": ol.x,
        "open_loop_flat": open_loop_flat(study),
        "tracked_flat": None if r is None else r.flat_plant,
        "title": plan_title(study),
        "state_names": [sp.latex(s) for s in (*vc.system.states, *c.compensator_states)],
        "input_names": [sp.latex(s) for s in vc.system.inputs],
        "flat_names": [shown_latex(e, vc.system.parameters) for e in vc.flat_outputs],
        "state_units": study.state_units,
        "input_units": study.input_units,
    }


def plan_png(study: PlanStudy) -> bytes:
    return plan_figure_png(study.plan, **figure_labels(study))


def write_plan(study: PlanStudy, out_dir, *, figure: bool = True) -> dict[str, Any]:
    """Write summary.json, plan.csv and plan.png atomically; return the summary."""
    t0 = time.perf_counter()
    summ = plan_summary(study)
    files: dict[str, str | bytes] = {"plan.csv": plan_table_csv(study)}
    png = png_or_warning(lambda: plan_png(study), "plan.png") if figure else None
    if png is not None:
        files["plan.png"] = png
    study.timings["write"] = time.perf_counter() - t0
    summ["timings_seconds"] = dict(study.timings)
    files["summary.json"] = json_text(summ)
    write_files(out_dir, files)
    if figure and png is None:  # not drawn: no plan.png of an earlier run beside the new files
        discard_stale(out_dir, "plan.png")
    return summ
