"""A Monte Carlo study of the experiment of a config (``flatdisc sweep``): the closed loop
of ``flatdisc run`` from many initial states, batched; outputs ``sweep.csv``,
``sweep.json`` and the histogram figure ``sweep.png``.

Initial states come from a CSV file or are drawn uniformly from a box around the config's
[simulation] initial_state (see :func:`box_samples`); the compensator starts at the
config's initial_compensator unless the file gives it.

With an ``[uncertainty]`` table (:mod:`flatdisc.config.uncertainty`) the plant is not the
model: sample i's plant parameters, initial state, compensator and input noise are drawn
from its own streams (a function of (seed, i) alone) and its plant receives u[k − d] + w[k];
the controller keeps the nominal model. Every sweep reports per sample the verdict of
``flatdisc run``'s convergence criterion, and over all samples the success rate with its
Wilson interval, quantiles of the final and maximum tracking errors, and which drawn
quantities predict failure (:func:`failure_influence`; ``failures.png`` with a table).
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..chart_exit import ChartExit
from ..config import Problem, read_text
from ..config.loader import MAX_STATE  # where the plant counts as blown up
from ..config.reader import real_text
from ..config.uncertainty import UncertaintySpec, draw_noise, draw_static
from ..control.controller import TrackingController
from ..control.reference import discrete_reference
from ..errors import ConfigError
from ..figures.render import discard_stale, png_or_warning
from ..figures.sweep import failures_png, histogram_png
from ..io.files import json_text, write_files
from ..io.limits import (
    MAX_DISTRIBUTED_SAMPLES,
    MAX_RK4_SUBSTEPS,
    MAX_SAMPLE_STEPS,
    MAX_SAMPLES,
    MAX_STEPS,
    MAX_SUBSTEPS,
)
from ..io.progress import Progress
from ..model.display import shown_text
from ..simulation.batched_plant import ParametricPlant
from ..simulation.chart_diagnosis import check_initial_state
from ..simulation.sweep import (
    COMPLETE,
    CONVERGED,
    DEFAULT_CHUNK,
    VERDICTS,
    SweepResult,
    box_samples,
    chunk_count,
    plant_for,
    sweep,
)
from .experiment import prepare

DEFAULT_RADIUS = 0.05
DEFAULT_SUBSTEPS = 4
DEFAULT_CHECK = 2
#: sweep.json holds the per-sample records of at most this many samples (the first ones by
#: index); sweep.csv holds every sample
PER_SAMPLE_JSON = 1000
#: rows of sweep.csv formatted at a time while it is streamed to disk
CSV_ROWS_PER_PIECE = 4096


@dataclass
class Study:
    problem: Problem
    result: SweepResult
    source: dict[str, Any]
    scheme: dict[str, Any]
    accuracy: dict[str, Any] | None
    flat_outputs: list[str]
    timings: dict[str, float] = field(default_factory=dict)
    uncertainty: UncertaintySpec | None = None
    seed: int = 0
    #: an open text file holding the rows of sweep.csv (without its header), in sample
    #: order, as a distributed sweep streamed them (:mod:`.distributed`); None: the rows
    #: are formatted from ``result``
    table_file: Any = None


@dataclass
class SweepJob:
    """What a sweep's simulation gets once :func:`run_study` has prepared it (for a runner
    other than the in-process :func:`~flatdisc.simulation.sweep.sweep`, see
    :mod:`.distributed`): the initial states ``x0`` (N, n) and ``y0`` (N, r), the drawn
    plant parameters (N, q) or None, the samples whose signals are kept (``checked``), the
    resolved uncertainty table and seed, the chunk size and the progress callback (steps
    done of steps × chunks)."""

    problem: Problem
    x0: np.ndarray
    y0: np.ndarray
    drawn: np.ndarray | None
    checked: list[int]
    spec: UncertaintySpec | None
    seed: int
    steps: int
    integrator: str
    substeps: int
    allow_unstable: bool
    chunk_size: int
    progress: Callable[[int], None] | None
    #: set by a runner that streamed the rows of sweep.csv to a file (:attr:`Study.table_file`)
    table_file: Any = None


def _on_manifold(system, x0: np.ndarray, *, box: bool) -> np.ndarray:
    """Initial states of a model with manifold blocks, on the manifold: a box drawn in the
    ambient coordinates is projected block by block onto the manifold (the nearest rotation,
    the nearest unit vector); given states must lie on it within ON_MANIFOLD_TOL (then they
    are projected to rounding), else a ConfigError names the first that does not."""
    from ..model.manifold import ON_MANIFOLD_TOL, StateSpace

    space = StateSpace(system.states, system.manifolds)
    if not box:
        defect = np.maximum(space.defect(x0), space.det_defect(x0))
        bad = np.flatnonzero(~(defect <= ON_MANIFOLD_TOL))
        if bad.size:
            i = int(bad[0])
            raise ConfigError(
                f"initial state {i} is off the state manifold by {defect[i]:.3g} (tolerance {ON_MANIFOLD_TOL:g}; "
                f"{bad.size} of {len(x0)} states): give the manifold blocks ({', '.join(b.kind for b in system.manifolds)}) "
                "as points of the manifold"
            )
    return space.project(x0)


def read_initial_states(path: Path, n: int, r: int, names: list[str], comp_names: list[str]) -> np.ndarray:
    """Initial states from a CSV file: one per row, n values (x) or n + r values (x, y).

    An optional first row of column names (the state names, then optionally the
    compensator names, in any order) fixes the columns; lines starting with ``#`` and
    blank lines are skipped. Returns (N, n) or (N, n + r).
    """
    path = Path(path)
    text = read_text(path, what="CSV file of initial states")
    rows = [(i + 1, row) for i, row in enumerate(csv.reader(io.StringIO(text))) if row and "".join(row).strip()]
    rows = [(i, [c.strip() for c in row]) for i, row in rows if not row[0].lstrip().startswith("#")]
    if not rows:
        raise ConfigError(f"{path}: no initial states (expected one row of {n} or {n + r} numbers per sample)")
    order = None
    first_line, first = rows[0]
    try:
        [float(c) for c in first]
    except ValueError:
        known = names + comp_names
        unknown = [c for c in first if c not in known]
        if unknown or len(set(first)) != len(first) or not set(names) <= set(first):
            raise ConfigError(
                f"{path}:{first_line}: header {first} must name the states {names}"
                + (f" and optionally the compensator states {comp_names}" if comp_names else "")
            ) from None
        order = [first.index(c) for c in known if c in first]
        rows = rows[1:]
    if len(rows) > MAX_SAMPLES:  # before a single row is converted
        raise ConfigError(
            f"{path}: {len(rows):,} initial states exceed the limit of {MAX_SAMPLES:,} samples per sweep; "
            "split the file into several sweeps"
        )
    values = []
    width = None
    for line, row in rows:
        try:
            vals = [real_text(c) for c in row]
        except ValueError as exc:
            why = str(exc) if "double" in str(exc) else f"expected numbers, got {_cut(row)}"
            raise ConfigError(f"{path}:{line}: {why}") from None
        if order is not None:
            if len(vals) != len(order):
                raise ConfigError(f"{path}:{line}: {len(vals)} values for the {len(order)} columns of the header")
            vals = [vals[j] for j in order]
        if len(vals) not in (n, n + r):
            raise ConfigError(f"{path}:{line}: {len(vals)} values; expected {n} (x) or {n + r} (x, y)")
        if width is not None and len(vals) != width:
            raise ConfigError(f"{path}:{line}: {len(vals)} values where earlier rows have {width}")
        if not all(np.isfinite(vals)):
            raise ConfigError(f"{path}:{line}: non-finite initial state {row}")
        if max(abs(c) for c in vals) > MAX_STATE:
            raise ConfigError(
                f"{path}:{line}: {_cut(row)} exceeds {MAX_STATE:g} in magnitude, where the plant counts as blown up"
            )
        width = len(vals)
        values.append(vals)
    if not values:
        raise ConfigError(f"{path}: no initial states after the header")
    return np.array(values, dtype=float)


def _require_finite_start(model, x0: np.ndarray, y0: np.ndarray) -> None:
    """Before the loop: every initial state ξ₀ = (x₀, y₀) has entries of at most MAX_STATE
    in magnitude and a finite Φ(ξ₀) (else it starts outside the chart and its figures of
    merit would not be numbers); a ConfigError naming the first bad sample."""
    xi = np.concatenate([x0, y0], axis=1) if y0.shape[1] else np.asarray(x0, dtype=float)
    big = np.flatnonzero(~(np.abs(xi) <= MAX_STATE).all(axis=1))
    if big.size:
        i = int(big[0])
        raise ConfigError(
            f"initial state {i} ({_fmt(xi[i])}) exceeds {MAX_STATE:g} in magnitude, where the plant counts as blown up"
        )
    with np.errstate(all="ignore"):
        try:
            z = np.asarray(model.phi(xi), dtype=float).reshape(len(xi), -1)
        except (ValueError, TypeError, ArithmeticError):  # pragma: no cover - one by one below
            z = np.array([model.phi(row) for row in xi], dtype=float)
    bad = np.flatnonzero(~np.isfinite(z).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(
            f"initial state {i} ξ₀ = (x₀, y₀) = {_fmt(xi[i])} is outside the chart: Φ(ξ₀) = {_fmt(z[i])} is not "
            f"finite ({bad.size} of {len(xi)} initial states)"
        )


def _cut(row: list[str]) -> str:
    """A CSV row as printed in a message, at most 80 characters."""
    text = str(row)
    return text if len(text) <= 80 else text[:77] + "..."


def _fmt(a: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(c):.6g}" for c in a) + "]"


def _steps(problem: Problem) -> int:
    sim = problem.simulation
    steps = int(round(sim.horizon / problem.h))
    if steps < 1 or abs(steps * problem.h - sim.horizon) > 1e-9 * max(1.0, sim.horizon):
        raise ConfigError(
            f"{problem.source}: [simulation] horizon {sim.horizon} is not a positive multiple of h = {problem.h}"
        )
    return steps


def require_limits(
    problem: Problem, count: int, *, integrator: str, substeps: int, check: int, distributed: bool = False
) -> None:
    """The sweep's size, refused before any work (see :mod:`flatdisc.io.limits`): ``count``
    samples of K = horizon/h steps; the batched loop costs count·K controller and model
    evaluations and count·K·substeps RK4 steps, each sample integrated by ``solve_ivp``
    (every sample with ``integrator="solve_ivp"``, else the first ``check``) K intervals."""
    sim = problem.simulation
    if sim is None or not isinstance(problem.h, (int, float)):
        return  # refused with its reason by prepare
    steps = sim.horizon / problem.h
    # on a cluster the work is the workers'; the client keeps ~200 B per sample
    max_samples = MAX_DISTRIBUTED_SAMPLES if distributed else MAX_SAMPLES
    max_sample_steps = MAX_SAMPLE_STEPS * (MAX_DISTRIBUTED_SAMPLES // MAX_SAMPLES if distributed else 1)
    max_rk4 = MAX_RK4_SUBSTEPS * (MAX_DISTRIBUTED_SAMPLES // MAX_SAMPLES if distributed else 1)
    if count > max_samples:
        hint = "split it into several sweeps" if distributed else "run it on a cluster (--scheduler) or split it"
        raise ConfigError(f"{count:,} samples exceed the limit of {max_samples:,} per sweep; {hint}")
    if substeps > MAX_SUBSTEPS:
        raise ConfigError(f"--substeps {substeps:,} exceeds the limit of {MAX_SUBSTEPS:,}")
    where = f"{problem.source}: sweep of {count:,} samples × {steps:.6g} steps (horizon {sim.horizon:g} s, h = {problem.h:g})"
    if count * steps > max_sample_steps:
        raise ConfigError(
            f"{where}: {count * steps:,.0f} sample-steps exceed the limit of {max_sample_steps:,}; "
            "use fewer samples, a shorter horizon or a larger h"
        )
    if integrator == "rk4" and count * steps * substeps > max_rk4:
        raise ConfigError(
            f"{where} × {substeps:,} substeps: {count * steps * substeps:,.0f} RK4 steps exceed the limit of "
            f"{max_rk4:,}; use fewer substeps or samples"
        )
    exact = count if integrator == "solve_ivp" else min(max(int(check), 0), count)
    if exact * steps > MAX_STEPS:
        what = (
            "samples integrated by solve_ivp" if integrator == "solve_ivp" else "samples rerun by solve_ivp (--check)"
        )
        raise ConfigError(
            f"{where}: {exact:,} {what} × {steps:.6g} steps = {exact * steps:,.0f} solve_ivp intervals exceed the "
            f"limit of {MAX_STEPS:,}; use fewer samples"
            + ("" if integrator == "solve_ivp" else " to --check")
            + " or a shorter horizon"
        )


def run_study(
    problem: Problem,
    initial: np.ndarray | None = None,
    *,
    samples: int | None = None,
    seed: int | None = None,
    radius: float = DEFAULT_RADIUS,
    integrator: str = "rk4",
    substeps: int = DEFAULT_SUBSTEPS,
    check: int = DEFAULT_CHECK,
    allow_unstable: bool = False,
    progress: bool = True,
    source: dict[str, Any] | None = None,
    chunk_size: int = DEFAULT_CHUNK,
    uncertainty: UncertaintySpec | None | bool = True,
    simulate: Callable[[SweepJob], SweepResult] | None = None,
    loop: str = "auto",
) -> Study:
    """Prepare the experiment of ``problem`` and run its closed loop from many initial
    states: ``initial`` (N, n) or (N, n + r), or ``samples`` points of the box
    initial_state ± radius. With the RK4 plant, the first ``check`` samples are run again
    with ``solve_ivp`` (the config's plant settings) and the differences are reported as
    the integrator's accuracy. The samples run in chunks of ``chunk_size`` (see
    :func:`flatdisc.simulation.sweep.sweep`; the results do not depend on it).

    ``uncertainty`` (True: the config's ``[uncertainty]`` table, if any; False or None:
    none; or an :class:`UncertaintySpec`) makes the plant differ from the model: sample i's
    parameters, initial state, compensator and input noise are drawn from
    ``SeedSequence(seed, spawn_key=(i, ·))`` (:mod:`flatdisc.config.uncertainty`), so they
    depend on (seed, i) alone; ``seed`` None is the table's seed, else 0.

    ``simulate`` (None: in process) runs the closed loops of the prepared
    :class:`SweepJob` instead of :func:`~flatdisc.simulation.sweep.sweep` (a Dask cluster:
    :func:`flatdisc.studies.distributed.runner`); it must return the same per-sample
    :class:`SweepResult`, with the signals of ``job.checked``.

    ``loop``: the in-process loop (:func:`~flatdisc.simulation.sweep.sweep`): ``"auto"``
    (the Numba loop where it is installed, supports the case and the sweep is large enough,
    else NumPy), ``"numpy"`` or ``"compiled"`` (a :class:`ConfigError` where it cannot run;
    also with ``simulate``: a cluster's workers run the NumPy loop)."""

    timings: dict[str, float] = {}
    drawn = None
    if loop not in ("auto", "numpy", "compiled"):
        raise ConfigError(f"loop must be 'auto', 'numpy' or 'compiled', not {loop!r}")
    if loop == "compiled" and simulate is not None:
        raise ConfigError("the compiled loop runs in this process only: a cluster's workers run the NumPy loop")
    spec = problem.uncertainty if uncertainty is True else (uncertainty or None)
    if seed is None:
        seed = spec.seed if spec is not None and spec.seed is not None else 0
    count = len(np.atleast_2d(initial)) if initial is not None else int(samples or 0)
    require_limits(
        problem,
        count,
        integrator=integrator,
        substeps=int(substeps),
        check=int(check),
        distributed=simulate is not None,
    )
    t0 = time.perf_counter()
    vc, model, K, _ = prepare(problem, allow_unstable=allow_unstable)
    sim = problem.simulation
    steps = _steps(problem)
    if problem.reference_plan:  # [reference] plan = true: the [plan] table's plan, as `flatdisc run`
        from ..planning.plan import plan
        from .plan import plan_reference

        ref = plan_reference(plan(model, problem.plan), model, steps)
    else:
        ref = discrete_reference(model.linear, vc.structure, problem.reference, problem.time, steps)
    timings["verify_and_build"] = time.perf_counter() - t0
    n = problem.system.n
    r = model.n_xi - n
    if initial is None:
        if samples is None:
            raise ConfigError("give initial states or a number of samples")
        if not (isinstance(radius, (int, float, np.floating)) and np.isfinite(radius) and radius >= 0):
            raise ConfigError(f"--radius must be a finite non-negative number, got {radius}")
        reach = float(np.abs(np.asarray(sim.initial_state, dtype=float)).max()) + float(radius)
        if reach > MAX_STATE:
            raise ConfigError(
                f"--radius {radius:g}: the box initial_state ± R reaches |x| = {reach:.3g}, beyond {MAX_STATE:g} "
                "where the plant counts as blown up"
            )
        xi_c = np.array([*sim.initial_state, *sim.initial_compensator], dtype=float)
        with np.errstate(all="ignore"):
            v_c = ref.v[0] + K @ (model.phi(xi_c) - ref.z[0]) if len(ref.v) else np.zeros(model.n_v)
        check_initial_state(model, xi_c, v_c, where=f"{problem.source}: [simulation] (the centre of the box)")
        if spec is None:
            x0 = box_samples(sim.initial_state, radius, samples, seed)
            y0 = np.broadcast_to(np.array(sim.initial_compensator, dtype=float), (samples, r))
        else:
            t_draw = time.perf_counter()
            drawn, x0, y0 = draw_static(spec, seed, range(samples), sim.initial_state, sim.initial_compensator, radius)
            timings["draw"] = time.perf_counter() - t_draw
        source = {"kind": "box", "center": list(sim.initial_state), "radius": radius, "seed": seed, "samples": samples}
        if spec is not None:
            source["kind"] = "uncertainty"
            if spec.initial_state is not None:  # the table's distributions, not the box ± radius
                source["radius"] = None
    else:
        initial = np.atleast_2d(np.asarray(initial, dtype=float))
        x0 = initial[:, :n]
        if initial.shape[1] == n + r:
            y0 = initial[:, n:]
        else:
            y0 = np.broadcast_to(np.array(sim.initial_compensator, dtype=float), (len(x0), r))
        source = source or {"kind": "array", "samples": len(x0)}
        if spec is not None:
            if spec.initial_state is not None or spec.initial_compensator is not None:
                raise ConfigError(
                    f"{spec.source}: [uncertainty] initial_state/initial_compensator and given initial states "
                    "exclude each other: remove one"
                )
            t_draw = time.perf_counter()
            drawn, _, _ = draw_static(spec, seed, range(len(x0)), sim.initial_state, sim.initial_compensator, 0.0)
            timings["draw"] = time.perf_counter() - t_draw
            source = {**source, "seed": seed}
    if problem.system.manifolds:
        x0 = _on_manifold(problem.system, x0, box=initial is None)
    _require_finite_start(model, x0, y0)
    plant_opts = {"method": sim.method, "rtol": sim.rtol, "atol": sim.atol}
    checked = list(range(min(int(check), len(x0)))) if integrator == "rk4" else []
    controller = TrackingController(K, ref)
    t1 = time.perf_counter()
    bar = Progress(steps * chunk_count(len(x0), chunk_size), f"sweep of {len(x0)}") if progress else None
    bind = bind_exact = None
    if spec is not None:
        bind, bind_exact = _binders(problem, spec, drawn, seed, steps, integrator, substeps, plant_opts, checked)
    table_file = None
    try:
        if simulate is not None:
            job = SweepJob(
                problem, x0, y0, drawn, checked, spec, seed, steps, integrator, int(substeps), allow_unstable,
                int(chunk_size), bar,
            )  # fmt: skip
            result = simulate(job)
            table_file = job.table_file
        else:
            result = _in_process(
                problem, model, controller, x0, y0, checked, bar, chunk_size, bind, drawn, integrator, substeps,
                plant_opts, loop,
            )  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    timings["simulate"] = time.perf_counter() - t1
    compile_s = getattr(result, "loop_seconds", {}).get("compile")
    if compile_s:  # part of "simulate"
        timings["compile_loop"] = compile_s
    accuracy = None
    if checked:
        t2 = time.perf_counter()
        plant = plant_for(problem.system, "solve_ivp", **plant_opts)
        exact = sweep(
            model,
            plant,
            controller,
            x0[checked],
            y0[checked],
            reset_every=sim.reset_every,
            record=range(len(checked)),
            bind=bind_exact,
        )
        accuracy = _accuracy(result, exact, checked, plant_opts)
        timings["accuracy_check"] = time.perf_counter() - t2
    scheme = {**problem.map.params(), "inverse": model.inverse.method, "h": model.h}
    flat = [shown_text(e, problem.system.parameters) for e in vc.flat_outputs]  # numeric parameters by value
    return Study(problem, result, source, scheme, accuracy, flat, timings, spec, seed, table_file)


def _in_process(
    problem, model, controller, x0, y0, checked, bar, chunk_size, bind, drawn, integrator, substeps, plant_opts, loop
) -> SweepResult:
    """The sweep's closed loops in this process (:func:`~flatdisc.simulation.sweep.sweep`)."""
    plant = None if bind is not None else plant_for(problem.system, integrator, substeps=substeps, **plant_opts)
    return sweep(
        model,
        plant,
        controller,
        x0,
        y0,
        reset_every=problem.simulation.reset_every,
        record=checked,
        progress=bar,
        chunk_size=chunk_size,
        bind=bind,
        parameters=drawn,
        loop=loop,
    )


def _binders(
    problem, spec: UncertaintySpec, drawn: np.ndarray, seed: int, steps: int, integrator, substeps, opts, checked
):
    """The per-chunk plants of the sweep and of its solve_ivp check: sample i gets the
    parameters drawn[i], the table's input delay and its input noise, drawn per chunk from
    sample i's own noise stream (a function of (seed, i) only)."""
    names = spec.parameter_names
    main = ParametricPlant(problem.system, names, integrator=integrator, substeps=substeps, **opts)

    def bind(idx: np.ndarray):
        return main.bind(drawn[idx], spec.input_delay, draw_noise(spec, seed, idx.tolist(), steps))

    if not checked:
        return bind, None
    ref = ParametricPlant(problem.system, names, integrator="solve_ivp", **opts)
    chosen = np.asarray(checked)

    def bind_exact(idx: np.ndarray):
        return ref.bind(drawn[chosen[idx]], spec.input_delay, draw_noise(spec, seed, chosen[idx].tolist(), steps))

    return bind, bind_exact


def _accuracy(result: SweepResult, exact: SweepResult, checked: list[int], opts: dict) -> dict[str, Any]:
    """Differences between the RK4 plant and solve_ivp on the checked samples."""
    dx, dtrack, drel, same = 0.0, 0.0, 0.0, True
    for j, i in enumerate(checked):
        a, b = result.trajectories[i], exact.trajectories[j]
        common = min(len(a), len(b))
        dx = max(dx, float(np.abs(a[:common] - b[:common]).max()))
        same &= result.status[i] == exact.status[j] and result.steps_completed[i] == exact.steps_completed[j]
        dtrack = max(dtrack, float(np.abs(result.tracking_error_final[i] - exact.tracking_error_final[j]).max()))
        drel = max(drel, float(abs(result.relative_error_max[i] - exact.relative_error_max[j])))
    return {
        "reference": f"solve_ivp {opts['method']} rtol={opts['rtol']:g} atol={opts['atol']:g}, same controller",
        "checked_samples": checked,
        "max_plant_state_difference": dx,
        "max_tracking_error_difference": dtrack,
        "max_relative_error_difference": drel,
        "same_outcome": bool(same),
    }


def integrator_text(study: Study) -> str:
    info = study.result.integrator
    if info["method"] == "solve_ivp":
        return (
            f"plant: solve_ivp {info['solver']} (rtol={info['rtol']:g}, atol={info['atol']:g}) per sample and interval"
        )
    text = f"plant: batched fixed-step RK4, {info['substeps']} substeps of dt = {info['dt']:.6g} s per interval"
    acc = study.accuracy
    if acc is None:
        return text + " (accuracy not checked)"
    return text + (
        f"; against {acc['reference']} on samples {acc['checked_samples']}: "
        f"max |Δx(kh)| = {acc['max_plant_state_difference']:.2e}, "
        f"max Δ(final tracking error) = {acc['max_tracking_error_difference']:.2e}"
        + ("" if acc["same_outcome"] else " (OUTCOMES DIFFER: use more substeps or --integrator solve_ivp)")
    )


def _stats(values: np.ndarray) -> dict[str, float] | None:
    if values.size == 0:
        return None
    return {
        "min": float(values.min()),
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "max": float(values.max()),
    }


#: the quantiles of the tracking errors in sweep.json
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95, 0.99)
#: z of the two-sided 95 % interval (Φ⁻¹(0.975))
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval for a binomial proportion: with p̂ = k/n,
    (p̂ + z²/2n ± z √(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n); (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def success(r: SweepResult) -> dict[str, Any]:
    """The success rate (verdict "converged") with its 95 % Wilson score interval."""
    k, n = r.verdict.count(CONVERGED), r.count
    lo, hi = wilson_interval(k, n)
    return {
        "converged": k,
        "of": n,
        "rate": k / n if n else None,
        "confidence_interval_95": [lo, hi],
        "method": "Wilson score interval, z = 1.96",
    }


def error_quantiles(r: SweepResult) -> dict[str, Any]:
    """Quantiles of the final and of the maximum tracking error (each the max over the flat
    outputs) over the complete samples (the others stopped early: see ``counts``)."""
    ok = np.array([s == COMPLETE for s in r.status], dtype=bool)

    def q(values: np.ndarray) -> dict[str, float] | None:
        if not values.size:
            return None
        qs = np.quantile(values, QUANTILES)
        return {
            **{f"q{round(100 * a):02d}": float(v) for a, v in zip(QUANTILES, qs, strict=True)},
            "max": float(values.max()),
        }

    final = r.tracking_error_final.max(axis=1, initial=0.0)[ok]
    peak = r.tracking_error_max.max(axis=1, initial=0.0)[ok]
    return {"samples": int(ok.sum()), "over": "complete samples", "final": q(final), "max": q(peak)}


def drawn_quantities(study: Study) -> list[tuple[str, np.ndarray]]:
    """The per-sample drawn values that vary: the plant parameters, then the initial state
    and compensator entries whose values are not all equal."""
    p, r = study.problem, study.result
    out = []
    names = study.uncertainty.parameter_names if study.uncertainty is not None else ()
    out += [(name, r.parameters[:, j]) for j, name in enumerate(names)]
    xs = [f"{s}_0" for s in p.system.states] + [f"{s}_0" for s in p.certificate.compensator_states]
    cols = np.concatenate([r.x0, r.y0], axis=1)
    out += [(name, cols[:, j]) for j, name in enumerate(xs)]
    return [(name, v) for name, v in out if v.size and np.ptp(v) > 0]


#: the number of quantile bins of a drawn quantity in :func:`failure_influence`
INFLUENCE_BINS = 10
INFLUENCE_METHOD = (
    "per drawn quantity, with F the failure indicator (verdict not 'converged'): the correlation ratio "
    "eta2 = sum_b n_b (F̄_b - F̄)² / sum_i (F_i - F̄)² over 10 equally populated bins of the quantity "
    "(the share of the variance of F explained by the quantity, 0..1; also a two-sided failure region, "
    "e.g. a stability interval), ranked by eta2; and the standardized difference of means "
    "d = (mean over the failed - mean over the converged) / standard deviation over all samples"
)


def failure_influence(study: Study) -> dict[str, Any]:
    """Which drawn quantities predict failure (:data:`INFLUENCE_METHOD`): per quantity the
    correlation ratio η² of the failure indicator F over 10 equally populated bins of the
    quantity, η² = Σ_b n_b (F̄_b − F̄)² / Σ_i (F_i − F̄)² ∈ [0, 1], and the standardized
    difference of means d = (x̄_failed − x̄_converged)/s (s the standard deviation over all
    samples); ranked by η² (then |d|). Empty where all samples converged or all failed."""
    r = study.result
    failed = np.array([v != CONVERGED for v in r.verdict], dtype=bool)
    rows = []
    if failed.any() and not failed.all():
        F = failed.astype(float)
        total = float(((F - F.mean()) ** 2).sum())
        for name, v in drawn_quantities(study):
            s = float(np.std(v))
            mf, ms = float(v[failed].mean()), float(v[~failed].mean())
            order = np.argsort(v, kind="stable")
            between = sum(
                len(b) * (F[b].mean() - F.mean()) ** 2 for b in np.array_split(order, INFLUENCE_BINS) if len(b)
            )
            rows.append(
                {
                    "quantity": name,
                    "eta2": float(between / total),
                    "standardized_difference": (mf - ms) / s,
                    "mean_failed": mf,
                    "mean_converged": ms,
                    "std": s,
                    "failed_range": [float(v[failed].min()), float(v[failed].max())],
                    "converged_range": [float(v[~failed].min()), float(v[~failed].max())],
                }
            )
        rows.sort(key=lambda row: (-row["eta2"], -abs(row["standardized_difference"])))
    return {"method": INFLUENCE_METHOD, "failed": int(failed.sum()), "ranking": rows}


def study_summary(study: Study) -> dict[str, Any]:
    """The content of ``sweep.json``: the statistics of all samples and the per-sample
    records of the first :data:`PER_SAMPLE_JSON` (``per_sample_shown`` says how many of
    how many; sweep.csv has every sample), so its size is bounded whatever N."""
    p, r = study.problem, study.result
    ok = np.array([s == COMPLETE for s in r.status], dtype=bool)
    track_max = r.tracking_error_final.max(axis=1) if r.tracking_error_final.size else np.zeros(r.count)
    per = []
    names = study.uncertainty.parameter_names if study.uncertainty is not None else ()
    shown = min(r.count, PER_SAMPLE_JSON)
    for i in range(shown):
        per.append(
            {
                "index": i,
                "status": r.status[i],
                "steps_completed": int(r.steps_completed[i]),
                "exit_step": None if r.exit_step[i] < 0 else int(r.exit_step[i]),
                "exit_time": r.exit_time(i),
                "reason": r.reason[i] or None,
                "chart_exit": r.chart_exit_label(i),
                "x0": r.x0[i],
                "y0": r.y0[i],
                "tracking_error_final": r.tracking_error_final[i],
                "tracking_error_final_max": float(track_max[i]),
                "relative_error_max": float(r.relative_error_max[i]),
                "flatness_residual_max": float(r.flatness_residual_max[i]),
                "verdict": r.verdict[i],
                "tracking_error_max": r.tracking_error_max[i],
                "parameters": dict(zip(names, r.parameters[i].tolist(), strict=True)),
            }
        )
    return {
        "name": p.name,
        "config": p.source,
        "samples": r.count,
        "initial_states": study.source,
        "h": r.h,
        "horizon": p.simulation.horizon,
        "steps": r.steps,
        "reset_every": p.simulation.reset_every,
        "scheme": study.scheme,
        "flat_outputs": study.flat_outputs,
        "integrator": {**r.integrator, "accuracy": study.accuracy, "text": integrator_text(study)},
        "loop": dict(getattr(r, "loop", None) or {"kind": "numpy"}),
        "counts": r.counts(),
        "statistics_complete_samples": {
            "tracking_error_final_max": _stats(track_max[ok]),
            "relative_error_max": _stats(r.relative_error_max[ok]),
            "flatness_residual_max": _stats(r.flatness_residual_max[ok]),
        },
        "verdicts": {v: r.verdict.count(v) for v in VERDICTS},
        "success": success(r),
        "tracking_error_quantiles": error_quantiles(r),
        "uncertainty": None
        if study.uncertainty is None
        else {
            "seed": study.seed,
            **study.uncertainty.to_dict(
                [str(s) for s in p.system.states], [str(s) for s in p.certificate.compensator_states]
            ),
        },
        "failure_influence": failure_influence(study),
        "timings_seconds": dict(study.timings),
        "per_sample_shown": {"records": shown, "of": r.count, "all_samples_in": "sweep.csv"},
        "per_sample": per,
    }


def study_table(study: Study) -> str:
    """``sweep.csv``: one row per sample (the text of :func:`study_table_pieces` joined)."""
    return "".join(study_table_pieces(study))


def study_table_pieces(
    study: Study, rows: int = CSV_ROWS_PER_PIECE, *, start: int = 0, header: bool = True
) -> Iterator[str]:
    """``sweep.csv`` as pieces of text: the header, then ``rows`` samples at a time (each
    float as its shortest round-trip ``repr``, an absent value empty), so the file can be
    streamed without being whole in memory. Each row is formatted from its own sample
    alone, so the rows of a chunk of samples (``study.result`` holding samples
    ``start``, ``start`` + 1, …; ``header`` False) are the lines of the whole table. A study
    with a ``table_file`` (the rows a distributed sweep streamed) yields the header, then
    that file's text."""
    if study.table_file is not None and start == 0:
        yield from _header_piece(study) if header else ()
        study.table_file.seek(0)
        while piece := study.table_file.read(1 << 20):
            yield piece
        return
    r = study.result
    if header:
        yield from _header_piece(study)
    labels = {int(c): c.label for c in ChartExit if c is not ChartExit.OK}
    for first in range(0, r.count, rows):
        sl = slice(first, min(first + rows, r.count))
        exit_step = r.exit_step[sl].tolist()
        te = r.tracking_error_final[sl]
        columns = [
            range(start + sl.start, start + sl.stop),
            r.status[sl],
            r.steps_completed[sl].tolist(),
            ["" if e < 0 else e for e in exit_step],
            ["" if e < 0 else repr(float(e * r.h)) for e in exit_step],  # SweepResult.exit_time
            r.reason[sl],
            *(map(repr, col) for col in r.x0[sl].T.tolist()),
            *(map(repr, col) for col in r.y0[sl].T.tolist()),
            *(map(repr, col) for col in te.T.tolist()),
            map(repr, te.max(axis=1).tolist()),
            map(repr, r.relative_error_max[sl].tolist()),
            map(repr, r.flatness_residual_max[sl].tolist()),
            [labels.get(c, "") for c in r.chart_exit[sl].tolist()],
            r.verdict[sl],
            *(map(repr, col) for col in r.tracking_error_max[sl].T.tolist()),
            map(repr, r.tracking_error_max[sl].max(axis=1, initial=0.0).tolist()),
            *(map(repr, col) for col in r.parameters[sl].T.tolist()),
        ]
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(zip(*columns, strict=True))
        yield buf.getvalue()


def _header_piece(study: Study) -> Iterator[str]:
    """The header line of ``sweep.csv``."""
    p, r = study.problem, study.result
    xs = [str(s) for s in p.system.states]
    ys = [str(s) for s in p.certificate.compensator_states]
    m = r.tracking_error_final.shape[1]
    names = study.uncertainty.parameter_names if study.uncertainty is not None else ()
    header = (
        ["index", "status", "steps_completed", "exit_step", "exit_time", "reason"]
        + [f"{x}_0" for x in xs]
        + [f"{y}_0" for y in ys]
        + [f"tracking_error_final_{j + 1}" for j in range(m)]
        + ["tracking_error_final_max", "relative_error_max", "flatness_residual_max", "chart_exit"]
        + ["verdict"]
        + [f"tracking_error_max_{j + 1}" for j in range(m)]
        + ["tracking_error_max_max"]
        + [f"param_{name}" for name in names]
    )
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(header)
    yield buf.getvalue()


def write_study(study: Study, out_dir: Path) -> dict[str, Any]:
    """Write sweep.csv (streamed, :func:`study_table_pieces`), sweep.json and sweep.png
    atomically as one set (the figure rendered first); return the summary."""
    t0 = time.perf_counter()
    png = png_or_warning(lambda: histogram_png(study.result, study.problem.name), "sweep.png")
    figure = {} if png is None else {"sweep.png": png}
    if study.uncertainty is not None:  # the failures over the two most influential drawn quantities
        fail = png_or_warning(lambda: failures_png(study.result, study.problem.name, influential(study)), FAILURES_PNG)
        if fail is not None:
            figure[FAILURES_PNG] = fail
    study.timings["write"] = time.perf_counter() - t0  # the figures; the CSV is written with the set
    summ = study_summary(study)
    text = json_text(summ)
    write_files(out_dir, {"sweep.csv": lambda: study_table_pieces(study), **figure, "sweep.json": text})
    for name in ("sweep.png", FAILURES_PNG):  # not drawn: no PNG of an earlier run beside the new files
        if name not in figure:
            discard_stale(out_dir, name)
    return summ


#: the failure figure of a sweep with [uncertainty]
FAILURES_PNG = "failures.png"


def influential(study: Study, count: int = 2) -> list[tuple[str, np.ndarray]]:
    """The ``count`` drawn quantities ranked first by :func:`failure_influence` (the first
    drawn ones where none failed or all did), with their per-sample values."""
    values = dict(drawn_quantities(study))
    ranked = [row["quantity"] for row in failure_influence(study)["ranking"]] or list(values)
    return [(name, values[name]) for name in ranked[:count]]
