"""The paper's sampled-data loop (seed-paper.tex §IV-C, §V), once, for a batch of B
initial states (B = 1 for ``flatdisc run``, B = N for ``flatdisc sweep``).

At each sample k, for every sample b still running, with model state ξ[k] = (x[k], y[k]):

    z[k] = Φ(ξ[k]),  v[k] = v*[k] + K (z[k] − z*[k])  (the controller),
    u[k] = ψ(x[k], y[k], v[k]),
    x(kh) → x((k+1)h) under u[k] held (the plant object: solve_ivp per sample or batched RK4),
    ξ[k+1] = F_h(ξ[k], v[k]),  x[k+1] ← x((k+1)h) every ``reset_every`` steps (0: never).

A sample stops at the first step it cannot complete: the feedback ψ or the step F_h is not
defined there (a chart exit, recorded with its :class:`~flatdisc.chart_exit.ChartExit`
code), the plant fails, or the model state exceeds :data:`MODEL_BLOW_UP`. The others go on.
Per sample the loop keeps the sweep's figures of merit (the final tracking error, the
maxima of the relative model error ‖x[k] − x(kh)‖/‖x(kh)‖ and of the flatness residual
‖Φ(ξ[k+1]) − (A_hΦ(ξ[k]) + B_h v[k])‖∞), and every signal of the samples in
``LoopSpec.record``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..chart_exit import ChartExit
from ..control.controller import TrackingController
from ..errors import ChartError, LocatedError, PlantError
from ..scheme.lifted import DiscreteModel

MODEL_BLOW_UP = 1e12
COMPLETE, CHART_EXIT, PLANT_FAILURE, MODEL_BLOW_UP_STATUS = "complete", "chart_exit", "plant_failure", "model_blow_up"
STATUSES = (COMPLETE, CHART_EXIT, PLANT_FAILURE, MODEL_BLOW_UP_STATUS)
_ONE_OK = np.ones(1, dtype=bool)  # ``ok`` of a batch of one sample whose map succeeded (read-only)
_ONE_OK.setflags(write=False)


class BatchPlant(Protocol):
    """The plant object of the loop: :class:`.plant.Plant` or :class:`.batched_plant.BatchedPlant`."""

    def advance_batch(
        self, x: np.ndarray, u: np.ndarray, t0: float, h: float
    ) -> tuple[np.ndarray, np.ndarray, list[PlantError | None]]: ...

    def info(self, h: float) -> dict: ...


@dataclass(frozen=True)
class LoopSpec:
    """How the loop runs: the model's reset period (0: never) and the samples whose
    signals are all recorded (``flatdisc run`` records its one sample)."""

    reset_every: int = 0
    record: tuple[int, ...] = ()
    #: called as observe(rows, k, x_plant, xi) with the plant states x(kh) and model states ξ[k]
    #: (after any reset) of the running samples ``rows`` at k = 0 and after each step
    observe: Callable[[np.ndarray, int, np.ndarray, np.ndarray], None] | None = None


@dataclass
class Signals:
    """Every signal of one recorded sample, k = 0..K (K = steps completed): ``x_model[k]``
    the model's x before any reset at k, ``x_plant[k]`` = x(kh), ``y``, ``z`` after the
    reset; ``u``, ``v`` and ``z_raw`` (Φ(ξ[k+1]) before the reset) per completed step."""

    x_model: list = field(default_factory=list)
    x_plant: list = field(default_factory=list)
    y: list = field(default_factory=list)
    z: list = field(default_factory=list)
    u: list = field(default_factory=list)
    v: list = field(default_factory=list)
    z_raw: list = field(default_factory=list)
    resets: list[int] = field(default_factory=list)

    def array(self, key: str, width: int) -> np.ndarray:
        rows = getattr(self, key)
        return np.array(rows, dtype=float).reshape(len(rows), width)


@dataclass
class LoopResult:
    """Per-sample outcome of B closed loops (see the module docstring).

    ``status[b]`` is one of :data:`STATUSES`; ``exit_step[b]`` (−1 for a complete sample) is
    the step that could not be completed, ``reason[b]`` says why, ``chart_exit[b]`` is the
    :class:`ChartExit` code (``OK`` unless the status is ``"chart_exit"``) and
    ``errors[b]`` the located error of a stopped sample. ``signals`` holds the recorded
    samples' :class:`Signals`.
    """

    x0: np.ndarray
    y0: np.ndarray
    h: float
    steps: int
    status: list[str]
    steps_completed: np.ndarray
    exit_step: np.ndarray
    reason: list[str]
    chart_exit: np.ndarray
    tracking_error_final: np.ndarray
    relative_error_max: np.ndarray
    flatness_residual_max: np.ndarray
    integrator: dict
    errors: dict[int, LocatedError] = field(default_factory=dict)
    signals: dict[int, Signals] = field(default_factory=dict)


class _Batch:
    """The running state of the B loops and the per-sample figures of merit.

    While every sample runs (``full``) the arrays are used whole and replaced by the
    step's results (no gather/scatter by index); once some stopped, the running samples
    ``a`` are gathered and written back by index. The arithmetic is the same either way.
    """

    def __init__(self, model: DiscreteModel, x0: np.ndarray, y0: np.ndarray, record: Sequence[int]) -> None:
        self.model = model
        self.n = x0.shape[1]
        self.B = B = len(x0)
        self._phi = model.phi  # the bound Φ, looked up once
        self._AhT, self._BhT = model.linear.A_h.T, model.linear.B_h.T
        self.xi = np.concatenate([x0, y0], axis=1)
        self.xp = x0.copy()
        self.z = self._phi(self.xi)
        self.rel_max, self.res_max = np.zeros(B), np.zeros(B)
        self.done, self.exit_step = np.zeros(B, dtype=int), np.full(B, -1)
        self.status, self.reason = [COMPLETE] * B, [""] * B
        self.chart_exit = np.full(B, int(ChartExit.OK), dtype=np.int8)
        self.errors: dict[int, LocatedError] = {}
        self.signals = {int(i): Signals() for i in record}
        # one recorded sample (``flatdisc run``): its figures of merit are computed once from
        # its signals at the end (:meth:`merits_from_signals`), not at every step. (Only for
        # B = 1: a step of B > 1 samples multiplies (B, ·) matrices, whose rounding may differ.)
        self.deferred = B == 1 and set(self.signals) == {0}
        for i, s in self.signals.items():
            self._record_state(s, self.xi[i, : self.n], i)

    def _record_state(self, s: Signals, pred: np.ndarray, i: int) -> None:
        s.x_model.append(np.array(pred))
        s.x_plant.append(self.xp[i].copy())
        s.y.append(self.xi[i, self.n :].copy())
        s.z.append(self.z[i].copy())

    def stop(self, idx: np.ndarray, status: str, errors: Sequence[LocatedError], k: int, codes=None) -> None:
        """Stop the samples ``idx`` at step k (time kh) with their errors."""
        h = self.model.h
        for j, (i, exc) in enumerate(zip(idx.tolist(), errors, strict=True)):
            self.status[i], self.reason[i], self.exit_step[i] = status, exc.reason, k
            self.errors[i] = exc.located(step=k, time=k * h)
            if codes is not None:
                self.chart_exit[i] = codes[j]

    def stop_chart(self, idx: np.ndarray, code: np.ndarray, texts: np.ndarray, k: int) -> None:
        """Stop the samples ``idx`` at step k at their chart exits (ChartExit codes, messages)."""
        errors = [
            ChartError(str(t), state=self.xi[i].copy(), code=ChartExit(int(c)))
            for i, t, c in zip(idx.tolist(), texts.tolist(), code.tolist(), strict=True)
        ]
        self.stop(idx, CHART_EXIT, errors, k, code)

    def phi(self, xi: np.ndarray) -> np.ndarray:
        """Φ of a batch; one sample through the one-point code (the same values, faster)."""
        return self._phi(xi[0])[None, :] if len(xi) == 1 else self._phi(xi)

    def commit(self, a: np.ndarray, full: bool, k: int, v, xi_next, x_next, reset: bool) -> None:
        """Step k is complete for the samples ``a`` (all of them if ``full``): record it
        and move them on."""
        n = self.n
        z_next = self.phi(xi_next)
        pred = xi_next[:, :n]
        if not self.deferred:
            z_a = self.z if full else self.z[a]
            res, rel = self._merits(z_a, v, z_next, pred, x_next)
            if full:
                np.maximum(self.res_max, res, out=self.res_max)
                np.maximum(self.rel_max, rel, out=self.rel_max)
            else:
                self.res_max[a] = np.maximum(self.res_max[a], res)
                self.rel_max[a] = np.maximum(self.rel_max[a], rel)
        z_raw = z_next
        if reset:
            xi_next = np.concatenate([x_next, xi_next[:, n:]], axis=1)
            z_next = self.phi(xi_next)
        if full:
            self.xi, self.xp, self.z = xi_next, x_next, z_next  # fresh arrays of this step
            self.done.fill(k + 1)
        else:
            self.xi[a], self.xp[a], self.z[a] = xi_next, x_next, z_next
            self.done[a] = k + 1
        for i, s in self.signals.items():
            j = i if full else _position(a, i)
            if j is not None:
                s.v.append(v[j].copy())
                s.z_raw.append(z_raw[j].copy())
                if reset:
                    s.resets.append(k + 1)
                self._record_state(s, pred[j], i)

    def _merits(self, z, v, z_next, pred, x_next) -> tuple[np.ndarray, np.ndarray]:
        """Per sample of one step: the flatness residual ‖Φ(ξ[k+1]) − (A_hz[k] + B_hv[k])‖∞
        and the relative model error ‖x[k+1] − x((k+1)h)‖/‖x((k+1)h)‖ (arrays (…, B, ·))."""
        res = np.abs(z_next - (z @ self._AhT + v @ self._BhT)).max(axis=-1)
        return res, _norm(pred - x_next) / np.maximum(_norm(x_next), 1e-300)

    def merits_from_signals(self) -> None:
        """The maxima over the steps of :meth:`_merits` of the recorded samples of a batch of
        one, from their signals: the steps stacked as (K, 1, ·), so each step is the same
        (1, ·) arithmetic as at the step (the same values, bit for bit), done in one call."""
        n, nz = self.n, self.model.n_z
        for i, s in self.signals.items():
            k = len(s.v)
            if not k:
                continue
            z, z_raw = _steps(s.z[:k], nz), _steps(s.z_raw, nz)
            v = _steps(s.v, len(s.v[0]))
            pred, x_next = _steps(s.x_model[1:], n), _steps(s.x_plant[1:], n)
            res, rel = self._merits(z, v, z_raw, pred, x_next)
            self.res_max[i] = np.maximum.reduce(res[:, 0], initial=0.0)
            self.rel_max[i] = np.maximum.reduce(rel[:, 0], initial=0.0)

    def tracking_error_final(self, flat_ref: np.ndarray) -> np.ndarray:
        """|φ(x(t), y[k]) − φ*(t)| at the last sample k = steps completed of each sample."""
        flat = self.model.flat_outputs(np.concatenate([self.xp, self.xi[:, self.n :]], axis=1))
        return np.abs(flat - flat_ref[self.done])


def _steps(rows: list, width: int) -> np.ndarray:
    """Rows of a signal as a C-contiguous (K, 1, width) stack: each [k] a (1, width) array
    laid out as the step's own."""
    return np.array(rows, dtype=float).reshape(len(rows), 1, width)


def _position(a: np.ndarray, i: int) -> int | None:
    """The position of sample i among the running samples ``a``, or None."""
    j = np.flatnonzero(a == i)
    return int(j[0]) if j.size else None


def _norm(d: np.ndarray) -> np.ndarray:
    """‖d‖₂ along the last axis (NumPy's ``linalg.norm`` formula, without its overhead)."""
    return np.sqrt(np.add.reduce(d * d, axis=-1))


def _masked(masked: Callable, point: Callable, reasons: Callable, xi: np.ndarray, v: np.ndarray, width: int):
    """(out, ok, code, texts) of a model map for the batch: ``masked`` gives (out, ok,
    ChartExit code) and ``reasons`` the messages, computed only where a sample failed
    (``texts`` is None where none did). A batch of one sample goes through the model's
    one-point code (``point``, raising :class:`ChartError` with its code): the same values,
    without the batched code's overhead per call."""
    if len(xi) != 1:
        out, ok, code = masked(xi, v)
        return out, ok, code, (None if ok.all() else reasons(code, xi, v))
    try:
        out = np.asarray(point(xi[0], v[0]), dtype=float).reshape(1, width)
    except ChartError as exc:
        code = ChartExit.BOUNDARY if exc.code is None else exc.code
        failed = np.zeros(1, dtype=bool)
        return (
            np.full((1, width), np.nan),
            failed,
            np.array([code], dtype=np.int8),
            np.array([exc.reason], dtype=object),
        )
    return out, _ONE_OK, None, None


def _step(batch: _Batch, plant: BatchPlant, controller: TrackingController, a: np.ndarray, k: int, spec: LoopSpec):
    """One sample interval for the running samples ``a``; returns those still running."""
    model, h = batch.model, batch.model.h
    full = len(a) == batch.B
    xi_a = batch.xi if full else batch.xi[a]
    v = controller.output(k, batch.z if full else batch.z[a])
    u, ok, code, why = _masked(model.feedback_masked, model.feedback, model.feedback_reasons, xi_a, v, model.n_u)
    if why is not None:
        batch.stop_chart(a[~ok], code[~ok], why[~ok], k)
        a, xi_a, v, u, full = a[ok], xi_a[ok], v[ok], u[ok], False
        if not a.size:
            return a
    if getattr(plant, "per_sample", False):  # per-sample plant values (parameters, delay, noise) of rows a
        x_next, ok, errors = plant.advance_batch(batch.xp if full else batch.xp[a], u, k * h, h, rows=a)
    else:
        x_next, ok, errors = plant.advance_batch(batch.xp if full else batch.xp[a], u, k * h, h)
    if not ok.all():
        batch.stop(a[~ok], PLANT_FAILURE, [e for e, good in zip(errors, ok.tolist(), strict=True) if not good], k)
        a, xi_a, v, u, x_next, full = a[ok], xi_a[ok], v[ok], u[ok], x_next[ok], False
        if not a.size:
            return a
    xi_next, ok, code, why = _masked(model.step_masked, model.step, model.step_reasons, xi_a, v, model.n_xi)
    if why is not None:
        batch.stop_chart(a[~ok], code[~ok], why[~ok], k)
        a, v, u, xi_next, x_next, full = a[ok], v[ok], u[ok], xi_next[ok], x_next[ok], False
        if not a.size:
            return a
    if not np.abs(xi_next).max() <= MODEL_BLOW_UP:  # NaN too; then sample by sample
        big = ~(np.abs(xi_next).max(axis=-1) <= MODEL_BLOW_UP)
        why = f"the model state blew up (larger than {MODEL_BLOW_UP:g})"
        batch.stop(a[big], MODEL_BLOW_UP_STATUS, [ChartError(why, state=batch.xi[i].copy()) for i in a[big]], k)
        a, v, u, xi_next, x_next, full = a[~big], v[~big], u[~big], xi_next[~big], x_next[~big], False
        if not a.size:
            return a
    for i, s in batch.signals.items():
        j = i if full else _position(a, i)
        if j is not None:
            s.u.append(u[j].copy())
    batch.commit(a, full, k, v, xi_next, x_next, bool(spec.reset_every) and (k + 1) % spec.reset_every == 0)
    if spec.observe is not None:
        spec.observe(a, k + 1, batch.xp if full else batch.xp[a], batch.xi if full else batch.xi[a])
    return a


def closed_loop(
    model: DiscreteModel,
    plant: BatchPlant,
    controller: TrackingController,
    x0: np.ndarray,
    y0: np.ndarray,
    spec: LoopSpec,
    progress: Callable[[int], None] | None = None,
) -> LoopResult:
    """Run B = len(x0) closed loops for ``controller.steps`` steps; see the module docstring.

    x0 is (B, n); y0 is (B, r) or (r,) (the same compensator state for every sample).
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    B, n = x0.shape
    r = model.n_xi - n
    y0 = np.broadcast_to(np.asarray(y0, dtype=float).reshape(-1, r) if r else np.zeros((1, 0)), (B, r)).copy()
    batch = _Batch(model, x0, y0, spec.record)
    active = np.arange(B)
    if spec.observe is not None:
        spec.observe(active, 0, batch.xp, batch.xi)
    for k in range(controller.steps):
        active = _step(batch, plant, controller, active, k, spec)
        if active.size == 0:
            break
        if progress is not None:
            progress(k + 1)
    if batch.deferred:
        batch.merits_from_signals()
    return LoopResult(
        x0=x0,
        y0=y0,
        h=model.h,
        steps=controller.steps,
        status=batch.status,
        steps_completed=batch.done,
        exit_step=batch.exit_step,
        reason=batch.reason,
        chart_exit=batch.chart_exit,
        tracking_error_final=batch.tracking_error_final(controller.reference.flat),
        relative_error_max=batch.rel_max,
        flatness_residual_max=batch.res_max,
        integrator=plant.info(model.h),
        errors=batch.errors,
        signals=batch.signals,
    )
