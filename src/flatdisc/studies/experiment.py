"""The paper's experiment end to end (seed-paper.tex §V): load and verify, discretize,
choose the gain, build the discrete references (:func:`build_setup`, the symbolic side:
its result :class:`RunSetup` is what the on-disk cache stores), run the sampled-data loop
(:func:`run_setup`, numerics only), and write ``summary.json``, ``trajectory.csv`` and
``figure.png``. A run served from the cache imports neither SymPy nor the config loader."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..control.gain import require_schur
from ..control.reference import DiscreteReference
from ..errors import ConfigError
from ..figures.labels import block_label, circle_angle, zxy_angles
from ..io.files import csv_text, json_text, write_files
from ..io.progress import Progress
from ..lazy_import import sympy as sp  # the symbolic side (build_setup) only
from ..model.manifold import StateSpace
from ..scheme.lifted import DiscreteModel
from ..simulation.closed_loop import ClosedLoopResult, simulate
from ..simulation.plant import Plant, RK4Plant, check_intervals
from ..simulation.spec import SimulationSpec
from ..simulation.verdict import tracking_verdict

if TYPE_CHECKING:
    from ..certificate.verify import VerifiedCertificate
    from ..config import Problem
    from ..figures.run import ManifoldView


@dataclass
class RunSetup:
    """Everything `flatdisc run` derives from its config before the loop, as values: the
    compiled model (Φ, DΦ, Φ⁻¹, ψ, the fused F_h step), the plant, the gain K and the
    eigenvalues of A_h + B_h K, the discrete references, and the names and labels the
    summary, the trajectory table and the figure print. Built by :func:`build_setup`
    (verification and code generation) or read back from the on-disk cache
    (:mod:`flatdisc.io.cache`), without SymPy; ``problem`` is the loaded config (None
    when read back)."""

    _cacheable = True  # stored whole in the on-disk cache (flatdisc.io.cache)
    _cache_drop = ("problem",)

    name: str
    source: str
    h: float
    simulation: SimulationSpec
    steps: int
    scheme: dict[str, Any]  # the map's parameters and the Φ⁻¹ method (summary.json's "scheme")
    scheme_title: str  # the map's name, as the figure's title says it
    model: DiscreteModel
    plant: Plant | RK4Plant
    K: np.ndarray
    eigenvalues: np.ndarray
    reference: DiscreteReference
    flat_outputs: list[str]  # φ as text, numeric parameters shown by value
    state_names: list[str]
    compensator_names: list[str]
    input_names: list[str]
    new_input_names: list[str]
    labels: dict[str, Any]  # the run figure's title, LaTeX names and units
    #: manifold models: the plant's state space, its blocks' state names and what each flat output is in the figure
    space: StateSpace | None = None
    block_states: list[list[str]] | None = None
    flat_match: tuple | None = None
    problem: Problem | None = None


@dataclass
class Experiment:
    """Everything one run computed: its :class:`RunSetup` and the closed loop."""

    setup: RunSetup
    result: ClosedLoopResult
    timings: dict[str, float] = field(default_factory=dict)
    #: the RK4 plant against solve_ivp on a few intervals (:meth:`RK4Plant.accuracy_check`); None for solve_ivp
    accuracy_check: dict[str, Any] | None = None
    #: from the on-disk cache: the problem, certificate and symbolic model are rebuilt when asked for
    cached: bool = False
    _full: RunSetup | None = field(default=None, repr=False)

    @property
    def model(self) -> DiscreteModel:
        return self.setup.model

    @property
    def K(self) -> np.ndarray:
        return self.setup.K

    @property
    def eigenvalues(self) -> np.ndarray:
        return self.setup.eigenvalues

    @property
    def reference(self) -> DiscreteReference:
        return self.setup.reference

    def full_setup(self) -> RunSetup:
        """The setup with its symbolic side: this one, or for a run from the cache the setup
        built again from the config (same numbers; SymPy is imported here)."""
        if self.setup.problem is not None:
            return self.setup
        if self._full is None:
            from ..config import load

            self._full = build_setup(load(Path(self.setup.source)), allow_unstable=True)
        return self._full

    @property
    def problem(self) -> Problem:
        return self.full_setup().problem

    @property
    def certificate(self) -> VerifiedCertificate:
        return self.full_setup().model.certificate


def _require(problem: Problem) -> None:
    missing = [
        name
        for name, val in (
            ("[reference]", problem.reference if not problem.reference_plan else True),
            ("[controller]", problem.controller),
            ("[simulation]", problem.simulation),
        )
        if val is None
    ]
    if missing:
        raise ConfigError(f"{problem.source}: `flatdisc run` needs the section(s) {', '.join(missing)}")


def prepare(
    problem: Problem, *, allow_unstable: bool = False
) -> tuple[VerifiedCertificate, DiscreteModel, np.ndarray, np.ndarray]:
    """Verify, discretize and choose the gain (refusing a gain that is not Schur stable)."""
    from ..certificate.verify import verify
    from ..control.gain import closed_loop_eigenvalues, tracking_gain
    from ..scheme.lifted import discretize

    _require(problem)
    sim = problem.simulation
    vc = verify(problem.system, problem.certificate)
    start = tuple(sim.initial_state) + tuple(sim.initial_compensator)
    model = discretize(vc, problem.map, problem.h, operating_point=problem.system.operating_point or start)
    K = tracking_gain(problem.controller, model.linear.A_h, model.linear.B_h)
    eigs = closed_loop_eigenvalues(model.linear.A_h, model.linear.B_h, K)
    require_schur(eigs, allow_unstable=allow_unstable)
    return vc, model, K, eigs


def problem_plant(problem: Problem) -> Plant | RK4Plant:
    """The plant x' = f(x, u) of ``problem`` integrated as its [simulation] says: solve_ivp
    (method, rtol, atol) or the fixed-step RK4 (``method = "rk4"``, substeps)."""
    from ..simulation.plant import make_plant

    sim = problem.simulation
    if sim.integrator == "rk4":
        return make_plant(problem.system, method="rk4", substeps=sim.substeps)
    return make_plant(problem.system, method=sim.method, rtol=sim.rtol, atol=sim.atol)


def simulate_problem(
    problem: Problem,
    model: DiscreteModel,
    plant: Plant,
    ref: DiscreteReference,
    K: np.ndarray,
    *,
    progress: Callable[[int], None] | None = None,
) -> ClosedLoopResult:
    """The closed loop v = v* + K(z − z*) of :func:`simulate` from the initial plant and
    compensator state of ``problem``'s [simulation], reset as it says."""
    return _simulate(problem.simulation, model, plant, ref, K, progress)


def _simulate(sim: SimulationSpec, model, plant, ref, K, progress) -> ClosedLoopResult:
    return simulate(
        model,
        plant,
        ref,
        K,
        np.array(sim.initial_state),
        np.array(sim.initial_compensator),
        reset_every=sim.reset_every,
        progress=progress,
    )


def build_setup(problem: Problem, *, allow_unstable: bool = False) -> RunSetup:
    """The symbolic side of a run of ``problem``: verify, discretize, the gain (refusing
    one that is not Schur stable unless ``allow_unstable``), the discrete references (or
    the [plan]'s), the initial state checked against the chart, the plant, and the names
    and labels of the outputs. Everything the loop then needs is compiled here (the fused
    step included), so that the setup runs, and is stored, as it is."""
    from ..control.reference import discrete_reference
    from ..figures.labels import reset_text
    from ..figures.text import shorten
    from ..maps.names import scheme_name
    from ..model.display import shown_latex, shown_text
    from ..simulation.chart_diagnosis import check_initial_state

    vc, model, K, eigs = prepare(problem, allow_unstable=allow_unstable)
    sim = problem.simulation
    steps = int(round(sim.horizon / problem.h))  # a multiple of h: checked by the loader
    try:
        if problem.reference_plan:  # [reference] plan = true: the [plan] table's plan
            from ..planning.plan import plan
            from .plan import plan_reference

            ref = plan_reference(plan(model, problem.plan), model, steps)
        else:
            ref = discrete_reference(model.linear, vc.structure, problem.reference, problem.time, steps)
    except ConfigError as exc:
        raise ConfigError(f"{problem.source}: [reference] {exc}") from None
    xi0 = np.array([*sim.initial_state, *sim.initial_compensator], dtype=float)
    with np.errstate(all="ignore"):
        v0 = ref.v[0] + K @ (model.phi(xi0) - ref.z[0]) if len(ref.v) else np.zeros(model.n_v)
    check_initial_state(model, xi0, v0, where=f"{problem.source}: [simulation]")
    if hasattr(model.scheme, "kernel"):
        model.scheme.kernel()  # the fused step, compiled now (not in the loop): the cache stores it
    system = problem.system
    params = system.parameters
    setup = RunSetup(
        name=problem.name,
        source=problem.source,
        h=problem.h,
        simulation=sim,
        steps=steps,
        scheme={**problem.map.params(), "inverse": model.inverse.method},
        scheme_title=scheme_name(problem.map),
        model=model,
        plant=problem_plant(problem),
        K=K,
        eigenvalues=eigs,
        reference=ref,
        flat_outputs=[shown_text(e, params) for e in vc.flat_outputs],
        state_names=[str(s) for s in system.states],
        compensator_names=[str(s) for s in problem.certificate.compensator_states],
        input_names=[str(s) for s in system.inputs],
        new_input_names=[str(s) for s in problem.certificate.new_inputs],
        labels={
            "title": f"{shorten(problem.name)}: {scheme_name(problem.map)}, h = {problem.h:g} s, "
            f"{reset_text(sim.reset_every, problem.h)}",
            "state_names": [sp.latex(s) for s in system.states],
            "input_names": [sp.latex(s) for s in system.inputs],
            "flat_names": [shown_latex(e, params) for e in vc.flat_outputs],
            "state_units": problem.state_units,
            "input_units": problem.input_units,
        },
        problem=problem,
    )
    if system.manifolds:
        setup.space = StateSpace(system.states, system.manifolds)
        setup.block_states = [[str(q) for q in b.states] for b in setup.space.blocks]
        setup.flat_match = _flat_match(setup.space, system.states, vc.flat_outputs)
    return setup


def _flat_match(space: StateSpace, states, flat_outputs) -> tuple:
    """What each flat output is in the figure's panels: a state, one of the Z-X-Y angles of
    an SO3 block (roll asin R32, pitch atan2(−R31, R33), yaw atan2(−R12, R22)), the angle
    atan2(s, c) of an S¹ block, or None (compared as expressions, after expansion)."""
    targets: dict = {s: ("state", i) for i, s in enumerate(states)}
    for b, blk in enumerate(space.blocks):
        q = blk.states
        if blk.kind == "SO3":
            targets[sp.asin(q[7])] = ("SO3", b, 0)
            targets[sp.atan2(-q[6], q[8])] = ("SO3", b, 1)
            targets[sp.atan2(-q[1], q[4])] = ("SO3", b, 2)
        elif blk.kind == "S1":
            targets[sp.atan2(q[1], q[0])] = ("S1", b)
    return tuple(targets.get(sp.expand(e)) for e in flat_outputs)


def run_setup(
    setup: RunSetup, *, allow_unstable: bool = False, progress: bool = True, cached: bool = False
) -> Experiment:
    """The closed loop of ``setup`` (numerics only): the gain's Schur test (``allow_unstable``),
    the sampled-data loop, and the RK4 plant's accuracy check against solve_ivp."""
    require_schur(setup.eigenvalues, allow_unstable=allow_unstable)
    timings: dict[str, float] = {}
    t1 = time.perf_counter()
    bar = Progress(setup.steps, "closed loop") if progress else None
    try:
        result = _simulate(setup.simulation, setup.model, setup.plant, setup.reference, setup.K, bar)
    finally:
        if bar is not None:
            bar.close()
    timings["simulate"] = time.perf_counter() - t1
    check = None
    if isinstance(setup.plant, RK4Plant):  # the run states its own integration accuracy
        t2 = time.perf_counter()
        check = setup.plant.accuracy_check(result.x_plant, result.u, setup.h, check_intervals(result.steps))
        timings["accuracy_check"] = time.perf_counter() - t2
    return Experiment(setup, result, timings, check, cached=cached)


def run_experiment(
    problem: Problem,
    *,
    allow_unstable: bool = False,
    progress: bool = True,
    built: Callable[[RunSetup], None] | None = None,
) -> Experiment:
    """Run the closed loop described by ``problem`` (:func:`build_setup`, then :func:`run_setup`);
    ``built(setup)`` is called in between, before the loop changes anything (the run cache
    stores the setup there)."""
    t0 = time.perf_counter()
    setup = build_setup(problem, allow_unstable=allow_unstable)
    if built is not None:
        built(setup)
    build = time.perf_counter() - t0
    exp = run_setup(setup, allow_unstable=allow_unstable, progress=progress)
    exp.timings = {"verify_and_build": build, **exp.timings}
    return exp


def summary(exp: Experiment) -> dict[str, Any]:
    """The figures of merit of a run (the keys of ``summary.json``)."""
    p, r = exp.setup, exp.result
    n_done = len(r.t) - 1
    err = np.abs(r.flat_plant - r.flat_ref)
    track = err[-1]
    model_err = np.abs(r.x_model - r.x_plant)
    verdict = tracking_verdict(r)
    out: dict[str, Any] = {
        "name": p.name,
        "h": p.h,
        "horizon": p.simulation.horizon,
        "steps": int(round(p.simulation.horizon / p.h)),
        "steps_completed": r.steps,
        "reset_every": p.simulation.reset_every,
        "scheme": dict(p.scheme),
        "A_h": exp.model.linear.A_h,
        "B_h": exp.model.linear.B_h,
        "K": exp.K,
        "closed_loop_eigenvalues": [[float(e.real), float(e.imag)] for e in exp.eigenvalues],
        "spectral_radius": float(np.abs(exp.eigenvalues).max()),
        "flat_outputs": list(p.flat_outputs),
        "discrete_flat_output_rows": exp.model.linear.structure.L,
        "flatness_residual_max": float(r.residual.max()) if len(r.residual) else 0.0,
        "relative_error_max": float(r.relative_error.max()),
        "model_error_max_abs": float(np.linalg.norm(r.x_model - r.x_plant, axis=1).max()),
        "model_error_max_abs_per_state": model_err.max(axis=0),
        "tracking_error_final": track,
        "tracking_time": float(r.t[n_done]),
        "tracking_error_rms": np.sqrt(np.mean(err**2, axis=0)),
        "tracking_error_max": err.max(axis=0),
        "plant": _plant_summary(exp),
        "complete": r.complete,
        "verdict": verdict.verdict,
        "verdict_reason": verdict.reason,
        "convergence": {
            "window_steps": verdict.window,
            "window_seconds": verdict.window * p.h,
            "scale": verdict.scale,
            "tolerance": verdict.tolerance,
            "tracking_error_window_max": verdict.tail_max,
            # None where the run has no window before the last one
            "tracking_error_previous_window_max": [float(c) if np.isfinite(c) else None for c in verdict.previous_max],
        },
    }
    if p.space is not None:  # only manifold models gain the key: the others' summary is unchanged
        out["manifold"] = manifold_summary(exp)
    if r.error is not None:
        out["error"] = {
            "type": type(r.error).__name__,
            "message": str(r.error),
            "step": r.error.step,
            "time": r.error.time,
            "chart_exit": r.chart_exit.label if r.chart_exit else None,
        }
    return out


def state_space(exp: Experiment) -> StateSpace:
    """The plant's state space: x ∈ M with the system's manifold blocks (no compensator)."""
    return exp.setup.space


def _max(values: np.ndarray) -> float | None:
    """The largest finite value (None when there is none: no step, or all blew up)."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    return float(finite.max()) if finite.size else None


def held_model_states(exp: Experiment) -> np.ndarray:
    """The state the model held at each sample: x[k] (the F_h step's output, or the initial
    state at k = 0), except at a reset, where it takes the plant's x(kh)."""
    r = exp.result
    held = np.array(r.x_model, dtype=float, copy=True)
    resets = [k for k in r.resets if k < len(held)]
    held[resets] = r.x_plant[resets]
    return held


def manifold_summary(exp: Experiment) -> dict[str, Any]:
    """summary.json's ``manifold`` (manifold models only): how far the states are off the
    state manifold M, as :meth:`StateSpace.defect` (the largest over the blocks of
    ‖RᵀR − I‖_F for SO(3), |‖q‖ − 1| for a sphere) and, with an SO(3) block,
    :meth:`StateSpace.det_defect` (|det R − 1|), each the maximum over the samples:

    - ``model_steps``: the outputs x[k] = F_h(ξ[k−1], v[k−1]), k ≥ 1, before any reset — what
      the scheme itself produces;
    - ``model_state``: every state the model held, its initial state and, after a reset
      (``reset_every``), the plant's state it took;
    - ``plant``: the plant x(kh) (solve_ivp or RK4 in the ambient coordinates drifts off M)."""
    r = exp.result
    space = state_space(exp)
    has_so3 = any(b.kind == "SO3" for b in space.blocks)

    def defects(x: np.ndarray) -> dict[str, float | None]:
        out = {"defect_max": _max(space.defect(x)) if len(x) else None}
        if has_so3:
            out["det_defect_max"] = _max(space.det_defect(x)) if len(x) else None
        return out

    out: dict[str, Any] = {
        "blocks": [
            {"kind": b.kind, "states": list(q)} for b, q in zip(space.blocks, exp.setup.block_states, strict=True)
        ],
        "defect": "max over the blocks of ‖RᵀR − I‖_F (SO3) or |‖q‖ − 1| (S1, S2, S3)",
    }
    if has_so3:
        out["det_defect"] = "max over the SO3 blocks of |det R − 1|"
    return out | {
        "model_steps": defects(r.x_model[1:]),
        "model_state": defects(held_model_states(exp)),
        "plant": defects(r.x_plant),
    }


def manifold_line(summ: dict[str, Any]) -> str | None:
    """One line for the terminal: the manifold defects of ``summ`` (a summary), or None
    for a model without manifold states."""
    m = summ.get("manifold")
    if not m:
        return None

    def num(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.2e}"

    det = "det_defect" in m
    parts = []
    for key, label in (
        ("model_steps", "model steps F_h"),
        ("model_state", "model state (with resets)"),
        ("plant", "plant"),
    ):
        d = m[key]
        parts.append(f"{label} {num(d['defect_max'])}" + (f" / {num(d['det_defect_max'])}" if det else ""))
    what = "max ‖RᵀR − I‖_F / |det R − 1|" if det else "max |‖q‖ − 1|"
    if det and any(b["kind"] != "SO3" for b in m["blocks"]):
        what = "max of ‖RᵀR − I‖_F, |‖q‖ − 1| / |det R − 1|"
    return f"  manifold defect ({what}): " + ", ".join(parts)


def _plant_summary(exp: Experiment) -> dict[str, Any]:
    """summary.json's ``plant``: the solve_ivp settings, or the RK4 plant's with its
    ``accuracy_check`` against solve_ivp."""
    sim = exp.setup.simulation
    if sim.integrator != "rk4":
        return {"method": sim.method, "rtol": sim.rtol, "atol": sim.atol}
    return {
        "method": "rk4",
        "substeps": sim.substeps,
        "dt": exp.setup.h / sim.substeps,
        "accuracy_check": exp.accuracy_check,
    }


def accuracy_line(summ: dict[str, Any]) -> str | None:
    """One line for the terminal: the RK4 plant's accuracy check of ``summ`` (a summary),
    or None for a solve_ivp plant."""
    check = summ.get("plant", {}).get("accuracy_check")
    if not check:
        return None
    ref = check["reference"]
    parts = [
        f"k={r['interval']}: "
        + ("failed" if r["max_relative_difference"] is None else f"{r['max_relative_difference']:.2e}")
        for r in check["intervals"]
    ]
    return (
        f"  plant: RK4, {summ['plant']['substeps']} substeps; max relative difference from solve_ivp "
        f"{ref['solver']} (rtol {ref['rtol']:g}) on the first, a middle and the last interval: {', '.join(parts) or 'none'}"
    )


def trajectory_table(exp: Experiment) -> str:
    """One row per sample k: time, model and plant states, compensator, u, v, z, z*,
    flat outputs and references, relative error; u and v are empty on the last row."""
    p, r = exp.setup, exp.result
    xs, ys, us, vs = p.state_names, p.compensator_names, p.input_names, p.new_input_names
    nz, m = r.z.shape[1], r.flat_ref.shape[1]
    header = (
        ["k", "t"]
        + [f"{x}_model" for x in xs]
        + [f"{x}_plant" for x in xs]
        + ys
        + us
        + vs
        + [f"z{i + 1}" for i in range(nz)]
        + [f"z{i + 1}_ref" for i in range(nz)]
        + [f"flat{i + 1}_plant" for i in range(m)]
        + [f"flat{i + 1}_ref" for i in range(m)]
        + ["relative_error", "reset"]
    )
    extra_header, extra = manifold_columns(exp) if p.space is not None else ([], np.zeros((len(r.t), 0)))
    resets = set(r.resets)
    rows = []
    for k in range(len(r.t)):
        has_u = k < len(r.u)
        rows.append(
            [k, r.t[k], *r.x_model[k], *r.x_plant[k], *r.y[k]]
            + (list(r.u[k]) if has_u else [None] * len(us))
            + (list(r.v[k]) if has_u else [None] * len(vs))
            + [*r.z[k], *r.z_ref[k], *r.flat_plant[k], *r.flat_ref[k], r.relative_error[k], int(k in resets)]
            + list(extra[k])
        )
    return csv_text(header + extra_header, rows)


def manifold_columns(exp: Experiment) -> tuple[list[str], np.ndarray]:
    """trajectory.csv's columns after ``reset`` for a manifold model, of the model's x[k]
    and the plant's x(kh): the Z-X-Y angles (roll, pitch, yaw in rad, principal values, see
    :func:`~flatdisc.figures.labels.zxy_angles`) of each SO3 block, atan2(s, c) of each S1
    block, then the manifold defect (and |det R − 1| with an SO3 block) of x[k] and x(kh)."""
    r = exp.result
    space = state_space(exp)
    header: list[str] = []
    cols: list[np.ndarray] = []
    kinds = [b.kind for b in space.blocks]
    for j, (b, idx) in enumerate(zip(space.blocks, space.block_index, strict=True)):
        name = block_label(b.kind, exp.setup.block_states[j], kinds[:j].count(b.kind), kinds.count(b.kind))
        for who, x in (("model", r.x_model), ("plant", r.x_plant)):
            if b.kind == "SO3":
                angles = zxy_angles(x[:, idx])
                header += [f"{name}_{a}_zxy_{who}" for a in ("roll", "pitch", "yaw")]
                cols += [angles[:, 0], angles[:, 1], angles[:, 2]]
            elif b.kind == "S1":
                header.append(f"{name}_{who}")
                cols.append(circle_angle(x[:, idx]))
    for who, x in (("model", r.x_model), ("plant", r.x_plant)):
        header.append(f"manifold_defect_{who}")
        cols.append(space.defect(x))
    if "SO3" in kinds:
        for who, x in (("model", r.x_model), ("plant", r.x_plant)):
            header.append(f"det_defect_{who}")
            cols.append(space.det_defect(x))
    return header, np.stack(cols, axis=1)


def figure_labels(exp: Experiment) -> dict[str, Any]:
    """The title, names (LaTeX) and units of the run figure of ``exp``."""
    labels = dict(exp.setup.labels)
    if exp.setup.space is not None:  # the manifold figure; the others' labels (and figure) are unchanged
        labels["manifold"] = manifold_view(exp)
    return labels


def manifold_view(exp: Experiment) -> ManifoldView:
    """The state space and what each flat output is in the figure's panels (see
    :func:`_flat_match`)."""
    from ..figures.run import ManifoldView

    return ManifoldView(exp.setup.space, exp.setup.flat_match)


def write_outputs(exp: Experiment, out_dir: Path, *, figure: bool = True) -> dict[str, Any]:
    """Write summary.json, trajectory.csv and (``figure``) figure.png atomically; return the
    summary. A figure that cannot be drawn is one warning line on stderr, not an error: the
    other files are written and a figure.png of an earlier run is removed."""
    t0 = time.perf_counter()
    summ = summary(exp)
    # render everything first, then write: an error while rendering leaves no new files
    png = None
    if figure:
        from ..figures.render import png_or_warning
        from ..figures.run import figure_png

        png = png_or_warning(lambda: figure_png(exp.result, **figure_labels(exp)), "figure.png")
    table = trajectory_table(exp)
    exp.timings["plot"] = time.perf_counter() - t0
    summ["timings_seconds"] = dict(exp.timings)
    text = json_text(summ)
    drawn = {} if png is None else {"figure.png": png}
    write_files(out_dir, {"trajectory.csv": table, **drawn, "summary.json": text})
    if figure and png is None:  # not drawn: no figure.png of an earlier run beside the new files
        from ..figures.render import discard_stale

        discard_stale(out_dir, "figure.png")
    return summ
