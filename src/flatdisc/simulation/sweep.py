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

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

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
from .verdict import VERDICT_ATOL, VERDICT_GROWTH, VERDICT_RTOL, VERDICT_WINDOW

INTEGRATORS = ("rk4", "solve_ivp")
CONVERGED, DIVERGED = "converged", "diverged"
VERDICTS = (CONVERGED, DIVERGED, CHART_EXIT)


@dataclass
class SweepResult(LoopResult):
    """Per-sample figures of merit of N closed loops (:class:`.loop.LoopResult`).

    ``tracking_error_final[i]`` is |φ(x(t), y[k]) − φ*(t)| per flat output at the last
    sample k the loop reached (t = kh; the horizon for a complete loop);
    ``relative_error_max[i]`` the maximum of ‖x[k] − x(kh)‖/‖x(kh)‖ over its samples;
    ``flatness_residual_max[i]`` the maximum of ‖Φ(ξ[k+1]) − (A_hΦ(ξ[k]) + B_h v[k])‖∞.

    The tracking errors e_i[k] = |φ_i(x(kh), y[k]) − φ*_i(kh)| of every sample give
    ``tracking_error_max`` (N, p: max over the samples k it reached), ``tracking_error_initial``
    (e[0]), ``tracking_error_window_max`` and ``tracking_error_previous_window_max`` (over the
    last W = ⌈N/10⌉ samples k and the W before), and ``verdict[i]``: "converged", "diverged"
    or "chart_exit" by the criterion of ``flatdisc run``
    (:func:`~flatdisc.simulation.verdict.tracking_verdict`, batched in :func:`verdicts`).
    ``parameters`` (N, q) are the plant parameters drawn per sample (q = 0 without mismatch).
    ``loop`` says which loop ran (``{"kind": "numpy"}``, or ``"compiled"`` with its sample
    counts: :mod:`.compiled_loop`), ``loop_seconds`` the compiled loop's timings.
    """

    tracking_error_max: np.ndarray | None = None
    tracking_error_initial: np.ndarray | None = None
    tracking_error_window_max: np.ndarray | None = None
    tracking_error_previous_window_max: np.ndarray | None = None
    verdict: list[str] | None = None
    parameters: np.ndarray | None = None
    loop: dict = field(default_factory=lambda: {"kind": "numpy"})
    loop_seconds: dict = field(default_factory=dict)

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


class _Tracking:
    """The loop's observer for one chunk of B samples: e[k] = |φ(x(kh), y[k]) − φ*(kh)| per
    flat output, kept as e[0], max over k, max over the last W samples k ≥ N + 1 − W and over
    the W before (the windows of :func:`~flatdisc.simulation.verdict.tracking_verdict`)."""

    def __init__(self, model: DiscreteModel, flat_ref: np.ndarray, B: int, steps: int) -> None:
        self.model, self.ref = model, flat_ref
        m = flat_ref.shape[1]
        N = int(steps)
        self.W = W = max(1, math.ceil(VERDICT_WINDOW * N)) if N > 0 else 1
        self.tail_from, self.prev_from = max(0, N + 1 - W), max(0, N + 1 - 2 * W)
        self.initial = np.zeros((B, m))
        self.max = np.zeros((B, m))
        self.tail = np.zeros((B, m))
        self.prev = np.full((B, m), -np.inf)

    def __call__(self, rows: np.ndarray, k: int, x_plant: np.ndarray, xi: np.ndarray) -> None:
        n = x_plant.shape[1]
        with np.errstate(all="ignore"):
            flat = self.model.flat_outputs(np.concatenate([x_plant, xi[:, n:]], axis=1)).reshape(len(rows), -1)
            e = np.abs(flat - self.ref[k])
        if k == 0:
            self.initial[rows] = e
        self.max[rows] = np.fmax(self.max[rows], e)
        if k >= self.tail_from:
            self.tail[rows] = np.fmax(self.tail[rows], e)
        elif k >= self.prev_from:
            self.prev[rows] = np.fmax(self.prev[rows], e)

    def previous(self) -> np.ndarray:
        """The max over the window before the last (inf where that window is empty)."""
        return np.full_like(self.prev, np.inf) if self.prev_from == self.tail_from else self.prev


def verdicts(
    status: Sequence[str],
    flat_ref: np.ndarray,
    initial: np.ndarray,
    window_max: np.ndarray,
    previous_max: np.ndarray,
) -> list[str]:
    """:func:`~flatdisc.simulation.verdict.tracking_verdict` for N samples at once: with
    s_i = max(range of φ*_i, e_i[0]) and τ_i = 0.1 s_i + 10⁻³(1 + max|φ*_i|), a complete
    sample is "converged" iff for every flat output i E_i ≤ τ_i and not (E_i > 2 P_i and
    E_i > τ_i/10) (E, P: the max over the last window and the one before); a sample stopped
    by the plant or a model blow-up, or complete but not converged, is "diverged"; one that
    left the chart "chart_exit"."""
    ref = np.asarray(flat_ref, dtype=float)
    scale = np.maximum(np.ptp(ref, axis=0), initial)
    tol = VERDICT_RTOL * scale + VERDICT_ATOL * (1.0 + np.abs(ref).max(axis=0))
    with np.errstate(invalid="ignore"):
        large = ~(window_max <= tol)
        growing = (window_max > VERDICT_GROWTH * previous_max) & (window_max > 0.1 * tol)
    good = ~(large | growing).any(axis=1)
    if len(status) != len(good):
        raise ValueError(f"{len(status)} statuses for {len(good)} samples")
    out = np.array([DIVERGED, CONVERGED], dtype=object)[good.astype(np.intp)].tolist()  # as if all complete
    if status.count(COMPLETE) != len(out):  # (a Python loop over 10⁵ samples costs 25 ms)
        for i, st in enumerate(status):
            if st != COMPLETE:
                out[i] = CHART_EXIT if st == CHART_EXIT else DIVERGED
    return out


#: samples per chunk of the batched loop: the working arrays of a chunk stay in the CPU's
#: caches (measured on the 2-core machine: 8,192 to 16,384 samples per chunk were fastest per
#: sample-step at 10⁵ samples; 10⁵ in one batch cost 3.9× per sample-step what 10⁴ did).
DEFAULT_CHUNK = 8192


def chunk_count(count: int, chunk_size: int) -> int:
    """The number of chunks of ``chunk_size`` samples that hold ``count`` samples (⌈count/chunk⌉)."""
    return max(1, -(-int(count) // int(chunk_size)))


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
    chunk_size: int = DEFAULT_CHUNK,
    bind: Callable[[np.ndarray], BatchPlant] | None = None,
    parameters: np.ndarray | None = None,
    loop: str = "numpy",
) -> SweepResult:
    """Run len(x0) closed loops for ``controller.steps`` steps; see the module docstring.

    x0 is (N, n); y0 is (N, r) or (r,) (the same compensator state for every sample);
    every signal of the samples ``record`` is kept (``trajectories``: their x(kh)).

    The samples run in consecutive chunks of ``chunk_size`` (the last one shorter), each
    chunk a batched loop of its own: every operation of the loop acts on each sample's row
    alone, so each sample's outcome is the one of the unchunked loop, bit for bit (tested
    for chunk sizes 1, 7 and N). A chunk of one sample of a larger sweep runs as that sample
    twice: a batch of one takes the one-point code and (1, ·) matrix products of ``flatdisc
    run``, which round differently; a sweep of one sample is that loop of ``run``, as before.
    (Not covered: once every other sample of a chunk has stopped, its last running sample
    takes that one-point code, as the last running sample of an unchunked sweep always did;
    its later steps may then differ from the unchunked run in the last bits.)
    ``progress`` gets the steps done summed over the chunks (of
    ``steps × chunk_count(N, chunk_size)``).

    ``bind(indices)``, where given, is the plant of the samples ``indices`` (global, in
    chunk order; a per-sample plant such as
    :meth:`~flatdisc.simulation.batched_plant.ParametricPlant.bind` whose values are a
    function of the index alone), used instead of ``plant`` chunk by chunk; ``parameters``
    (N, q) are recorded as the drawn plant parameters.

    ``loop``: ``"numpy"`` (the batched NumPy loop above), ``"compiled"`` (the Numba loop of
    :mod:`.compiled_loop`; a :class:`ConfigError` where it cannot run this sweep) or
    ``"auto"`` (compiled where it can and the sweep is large enough to pay for compiling).
    The compiled loop's results equal the NumPy loop's to rounding; the samples it stops
    and the recorded ones are run again by the NumPy loop."""
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ConfigError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    count, n = x0.shape
    r = model.n_xi - n
    y0 = np.asarray(y0, dtype=float)
    y0 = np.broadcast_to(y0.reshape(-1, r) if r else np.zeros((1, 0)), (count, r))
    record = sorted({int(i) for i in record})
    steps = controller.steps
    if loop != "numpy":
        from . import compiled_loop as cl

        why, compiled_plant = cl.choose(loop, model, plant, bind=bind, sample_steps=count * steps)
        fast = None if why is not None else cl.build(model, compiled_plant, controller, reset_every, loop)
        if fast is not None:
            return cl.compiled_sweep(
                fast, x0, y0, record=record, progress=progress, chunk_size=int(chunk_size), parameters=parameters
            )
    parts: list[LoopResult] = []
    tracks: list[_Tracking] = []
    flat_ref = controller.reference.flat
    for c, start in enumerate(range(0, count, int(chunk_size))):
        stop = min(start + int(chunk_size), count)
        rec = tuple(i - start for i in record if start <= i < stop)
        tick = None if progress is None else (lambda k, done=c * steps: progress(done + k))
        # alone, a sample would take the one-point code and (1, ·) products: run it twice
        idx = np.array([start, start]) if stop - start == 1 and count > 1 else np.arange(start, stop)
        track = _Tracking(model, flat_ref, len(idx), steps)
        spec = LoopSpec(reset_every, rec, observe=track)
        part = closed_loop(model, plant if bind is None else bind(idx), controller, x0[idx], y0[idx], spec, tick)
        if len(idx) != stop - start:
            part = _first(part)
        tracks.append(track)
        parts.append(part)
    out = SweepResult(**_joined(parts, int(chunk_size)).__dict__)
    out.tracking_error_max = np.concatenate([t.max[: len(p.status)] for t, p in zip(tracks, parts, strict=True)])
    out.tracking_error_initial = np.concatenate(
        [t.initial[: len(p.status)] for t, p in zip(tracks, parts, strict=True)]
    )
    out.tracking_error_window_max = np.concatenate(
        [t.tail[: len(p.status)] for t, p in zip(tracks, parts, strict=True)]
    )
    out.tracking_error_previous_window_max = np.concatenate(
        [t.previous()[: len(p.status)] for t, p in zip(tracks, parts, strict=True)]
    )
    return with_verdicts(out, flat_ref, parameters)


def with_verdicts(out: SweepResult, flat_ref: np.ndarray, parameters: np.ndarray | None) -> SweepResult:
    """``out`` with its per-sample verdicts (from its status and tracking-error windows) and
    its drawn parameters ((N, 0) without mismatch), as both loops finish a sweep."""
    out.verdict = verdicts(
        out.status,
        flat_ref,
        out.tracking_error_initial,
        out.tracking_error_window_max,
        out.tracking_error_previous_window_max,
    )
    out.parameters = np.zeros((len(out.status), 0)) if parameters is None else np.asarray(parameters, dtype=float)
    return out


def _first(two: LoopResult) -> LoopResult:
    """Sample 0 of a loop run on one sample twice (its two rows are the same loop)."""
    return LoopResult(
        x0=two.x0[:1],
        y0=two.y0[:1],
        h=two.h,
        steps=two.steps,
        status=two.status[:1],
        steps_completed=two.steps_completed[:1],
        exit_step=two.exit_step[:1],
        reason=two.reason[:1],
        chart_exit=two.chart_exit[:1],
        tracking_error_final=two.tracking_error_final[:1],
        relative_error_max=two.relative_error_max[:1],
        flatness_residual_max=two.flatness_residual_max[:1],
        integrator=two.integrator,
        errors={i: e for i, e in two.errors.items() if i == 0},
        signals={i: s for i, s in two.signals.items() if i == 0},
    )


def _joined(parts: list[LoopResult], chunk_size: int) -> LoopResult:
    """The chunks' results as one: arrays and lists concatenated in sample order, the
    errors and signals of chunk c re-keyed by the global index (c·chunk_size + local)."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    errors, signals = {}, {}
    for c, p in enumerate(parts):
        errors.update({c * chunk_size + i: e for i, e in p.errors.items()})
        signals.update({c * chunk_size + i: s for i, s in p.signals.items()})
    return LoopResult(
        x0=np.concatenate([p.x0 for p in parts]),
        y0=np.concatenate([p.y0 for p in parts]),
        h=first.h,
        steps=first.steps,
        status=[s for p in parts for s in p.status],
        steps_completed=np.concatenate([p.steps_completed for p in parts]),
        exit_step=np.concatenate([p.exit_step for p in parts]),
        reason=[s for p in parts for s in p.reason],
        chart_exit=np.concatenate([p.chart_exit for p in parts]),
        tracking_error_final=np.concatenate([p.tracking_error_final for p in parts]),
        relative_error_max=np.concatenate([p.relative_error_max for p in parts]),
        flatness_residual_max=np.concatenate([p.flatness_residual_max for p in parts]),
        integrator=first.integrator,
        errors=errors,
        signals=signals,
    )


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
