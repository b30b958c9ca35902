"""Whether a closed loop's tracking converged (the verdict of ``flatdisc run``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .closed_loop import ClosedLoopResult

VERDICT_RTOL = 0.1  # tolerance: 10 % of the manoeuvre's size …
VERDICT_ATOL = 1e-3  # … plus 1e-3 · (1 + max|φ*_i|)
VERDICT_WINDOW = 0.1  # the last 10 % of the horizon
VERDICT_GROWTH = 2.0  # an error more than doubling from one window to the next is growing


@dataclass(frozen=True)
class TrackingVerdict:
    """Whether a run's tracking converged; see :func:`tracking_verdict`.

    Per flat output i (arrays of length m): ``scale`` s_i, ``tolerance`` τ_i,
    ``tail_max`` (max error over the last window), ``previous_max`` (over the window
    before it); ``window`` is the window's length in samples.
    """

    verdict: str  # "converged" | "diverged" | "chart_exit"
    reason: str
    scale: np.ndarray
    tolerance: np.ndarray
    tail_max: np.ndarray
    previous_max: np.ndarray
    window: int


def tracking_verdict(
    result: ClosedLoopResult,
    *,
    rtol: float = VERDICT_RTOL,
    atol: float = VERDICT_ATOL,
    window: float = VERDICT_WINDOW,
    growth: float = VERDICT_GROWTH,
) -> TrackingVerdict:
    """Decide convergence from the errors e_i[k] = |φ_i(x(kh), y[k]) − φ*_i(kh)|, k = 0..N.

    With s_i = max(max_k φ*_i − min_k φ*_i, e_i[0]) (the manoeuvre: the reference's range or
    the initial offset, whichever is larger) and τ_i = rtol·s_i + atol·(1 + max_k |φ*_i|),
    over the last W = ⌈window·N⌉ samples (E_i = max e_i there, P_i = max over the W before):

    * ``"converged"`` — the run is complete, and for every i, E_i ≤ τ_i and the error is not
      growing: not (E_i > growth·P_i and E_i > τ_i/10);
    * ``"diverged"`` — a complete run that fails this, or a run stopped by the plant failing
      or the model state blowing up;
    * ``"chart_exit"`` — a run stopped by a :class:`ChartError` (boundary or Φ⁻¹ failure).
    """
    err = np.abs(result.flat_plant - result.flat_ref)
    ref = result.flat_ref
    m = err.shape[1]
    N = len(err) - 1
    W = max(1, math.ceil(window * N)) if N > 0 else 1
    tail = err[max(0, N + 1 - W) :].max(axis=0) if len(err) else np.zeros(m)
    prev_part = err[max(0, N + 1 - 2 * W) : max(0, N + 1 - W)]
    prev = prev_part.max(axis=0) if len(prev_part) else np.full(m, np.inf)
    scale = np.maximum(np.ptp(ref, axis=0), err[0]) if len(err) else np.zeros(m)
    tol = rtol * scale + atol * (1.0 + (np.abs(ref).max(axis=0) if len(ref) else 0.0))

    def make(verdict: str, reason: str) -> TrackingVerdict:
        return TrackingVerdict(verdict, reason, scale, tol, tail, prev, W)

    if not result.complete:
        what = str(result.error) if result.error is not None else "the run stopped early"
        if result.exit_kind in ("plant", "blow_up"):
            return make("diverged", what)
        return make("chart_exit", what)
    large = [i for i in range(m) if not tail[i] <= tol[i]]
    growing = [i for i in range(m) if tail[i] > growth * prev[i] and tail[i] > 0.1 * tol[i]]
    if large:
        i = max(large, key=lambda j: tail[j] / tol[j])
        return make(
            "diverged",
            f"the tracking error of flat output {i + 1} over the last {W} steps is {tail[i]:.3g} "
            f"(tolerance {tol[i]:.3g} = {rtol:g} × manoeuvre size {scale[i]:.3g} + {atol:g} × (1 + max|φ*|))",
        )
    if growing:
        i = growing[0]
        return make(
            "diverged",
            f"the tracking error of flat output {i + 1} is growing: {tail[i]:.3g} over the last {W} steps "
            f"after {prev[i]:.3g} over the {W} before",
        )
    return make("converged", f"every tracking error over the last {W} steps is within its tolerance")
