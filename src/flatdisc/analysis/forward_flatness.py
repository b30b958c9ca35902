"""The forward-flatness test of Kolar, Diwold and Schöberl (IEEE TAC 2023), decided by
generic ranks at random points.

For x⁺ = f(x, u) with rank ∂f/∂u = m and rank Df = n, let K = ker Df (the tangent
spaces of the fibres f⁻¹(x⁺), dimension m). Start with Δ₀ = span{∂/∂u} on X × U and
repeat

    E_k     = the largest subdistribution of Δ_k that is projectable along f, i.e. with
              [K, E_k] ⊂ E_k + K,
    D_{k+1} = f_*(E_k), a distribution on X,
    Δ_{k+1} = D_{k+1} ⊕ span{∂/∂u}.

The system is forward flat iff dim D_k reaches n; if dim D_{k+1} = dim D_k < n the
sequence has stalled and the system is not forward flat. It is static feedback
linearizable iff moreover every Δ_k is itself projectable (E_k = Δ_k).

How it is computed. A distribution E on X × U is projectable iff its image
S(p) = Df(p)·E(p) ⊂ T_{f(p)}X is the same at every point p of a fibre. With
S_k(p) = ∂f/∂x(p)·D_k(x) + im ∂f/∂u(p) the image of Δ_k, the largest projectable
subdistribution has the image

    D_{k+1}(x⁺) = ∩_{p ∈ f⁻¹(x⁺)} S_k(p),

and E_k = Δ_k ∩ Df⁻¹(D_{k+1}) (so dim E_k = dim D_{k+1} + dim(Δ_k ∩ K)). For analytic
data the intersection over a connected piece of the fibre equals the intersection over
finitely many generic points of it: each generic point either lowers the dimension or
the intersection is already final (with probability one). So D_{k+1} at a point x⁺ is
computed from a few random points of the fibre over x⁺ (found by Newton's method from a
known point, moving the fibre coordinates at random), and D_k at the base points of those
fibre points recursively in the same way, along a random base trajectory
p̄₀ → p̄₁ → … (x̄_{j+1} = f(p̄_j)) that supplies a known preimage at every level.
E_k = Δ_k holds iff dim D_{k+1} = dim S_k at a generic point.

Everything is a generic-rank decision: the verdict holds on an open dense set of
points and parameter values; the random base point, the sampled parameter values (a
symbolic h) and the seed are reported, with the margins of the rank decisions.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp

from ..errors import FlatdiscError, RefusalError
from .discrete import DiscreteSystem, Evaluator
from .fibres import FibreError, Fibres
from .generic import (
    FLOAT,
    PRECISIONS,
    Backend,
    RankLog,
    rank_of,
    rational_point,
    sample_parameters,
)

METHOD = "generic rank at random rational points (probability-one decision)"


@dataclass(frozen=True)
class ForwardFlatness:
    """The outcome of the test.

    ``dimensions`` are dim D_1, …, dim D_s (ending at n, or repeating the stalled value);
    ``delta_dimensions`` dim Δ_k, ``projectable_dimensions`` dim E_k and
    ``kernel_dimensions`` dim(Δ_k ∩ K) for k = 0 … s−1.
    """

    flat: bool
    static_feedback_linearizable: bool
    dimensions: tuple[int, ...]
    delta_dimensions: tuple[int, ...]
    projectable_dimensions: tuple[int, ...]
    kernel_dimensions: tuple[int, ...]
    n: int
    m: int
    seed: int
    point: tuple[str, ...]
    parameters: dict[str, str]
    ranks: dict[str, Any]
    seconds: float
    method: str = METHOD
    notes: tuple[str, ...] = field(default_factory=tuple)
    clear_cut: bool = True  # every rank decision was clear-cut at the final arithmetic

    def as_dict(self) -> dict[str, Any]:
        return {
            "flat": self.flat,
            "static_feedback_linearizable": self.static_feedback_linearizable,
            "dimensions": list(self.dimensions),
            "delta_dimensions": list(self.delta_dimensions),
            "projectable_dimensions": list(self.projectable_dimensions),
            "kernel_dimensions": list(self.kernel_dimensions),
            "n": self.n,
            "m": self.m,
            "method": self.method,
            "seed": self.seed,
            "point": list(self.point),
            "parameters": dict(self.parameters),
            "rank_margins": dict(self.ranks),
            "seconds": round(self.seconds, 4),
            "notes": list(self.notes),
            "clear_cut": self.clear_cut,
        }


FIBRE_ATTEMPTS = 6


def _dimensions(system, ev, rng, seed, point, traj, log, bk, ev_float=None, say=None):
    """dim D_1, dim D_2, … (stopping at n or where the sequence stalls) and dim S_{k−1};
    a base trajectory on which some fibre cannot be reached (Newton's method leaves the
    domain, or the fibre has no point near it) is replaced by another random one, up to
    FIBRE_ATTEMPTS times, before the test refuses."""
    n, m = system.n, system.m
    failure: FibreError | None = None
    for attempt in range(1, FIBRE_ATTEMPTS + 1):
        if attempt > 1:
            try:
                point, traj = _trajectory(system, ev, rng, n + 2, bk)
            except (FlatdiscError, ZeroDivisionError, FloatingPointError, ValueError, TypeError):
                continue
            if not all(bk.isfinite(p) for p in traj):
                continue
        fib = Fibres(
            ev, n, m, traj, np.random.default_rng(seed if attempt == 1 else [seed, attempt]), log, bk, ev_float
        )
        top = n + 1
        dims: list[int] = []
        sdims: list[int] = []
        previous = 0
        try:
            for k in range(1, n + 2):
                if say is not None:  # one line per k: the fibres of the k-fold map are the slow part
                    say(
                        f"forward-flatness test ({bk.name}): D_{k} (at most {n + 1}), {fib.evaluations} map evaluations"
                    )
                D, s_dim = fib.distribution(k, traj[top][:n], top)
                dims.append(D.shape[1])
                sdims.append(s_dim)
                if D.shape[1] == n or D.shape[1] == previous:
                    break
                previous = D.shape[1]
        except FibreError as exc:
            failure = exc
            continue
        return dims, sdims, fib, point, attempt
    raise FibreError(f"{system.name}: {failure} ({FIBRE_ATTEMPTS} random base trajectories tried)")


def _trajectory(system: DiscreteSystem, ev: Evaluator, rng: random.Random, length: int, bk: Backend):
    n, m = system.n, system.m
    op = system.operating_point
    center = list(op[:n]) if op is not None else None
    spread = 0.1 if op is not None else 0.5
    x0 = rational_point(rng, center, n, spread)
    u0 = rational_point(rng, None, m, 0.3)
    point = [*x0, *u0]
    traj = [bk.asarray(point)]
    for _ in range(length - 1):
        p = traj[-1]
        xn, _ = ev(p[:n], p[n:])
        u = bk.asarray(rational_point(rng, None, m, 0.3))
        traj.append(np.concatenate([xn, u]))
    return point, traj


def forward_flatness(
    system: DiscreteSystem,
    *,
    seed: int = 0,
    precision: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> ForwardFlatness:
    """Run the test on x⁺ = f(x, u) (see the module docstring); raise
    :class:`RefusalError` where its assumptions fail at the random point.

    ``precision`` None: double precision first, and again with 40- and then 80-digit
    mpmath arithmetic while a rank decision was not clear-cut (see
    :meth:`~flatdisc.analysis.generic.RankLog.clear_cut`); a number: that many digits from
    the start. ``progress`` receives one line per escalation.
    """
    t0 = time.perf_counter()
    backend = FLOAT if precision is None else Backend(precision)
    result = _run(system, seed, backend, progress)
    for digits in PRECISIONS if precision is None else ():
        if _log_of(result).clear_cut(backend):
            break
        if progress is not None:
            progress(f"forward-flatness test: ranks not clear-cut ({_log_of(result).margins()}); {digits} digits")
        previous = result
        backend = Backend(digits)
        result = _run(system, seed, backend, progress)
        note = (
            f"{previous.ranks['arithmetic']} was not clear-cut ({_log_of(previous).margins()}); "
            f"decided with {digits}-digit arithmetic"
        )
        if result.dimensions != previous.dimensions:
            note += f" ({previous.ranks['arithmetic']} had read dimensions {list(previous.dimensions)})"
        result = _with_note(result, note)
    if not _log_of(result).clear_cut(backend):
        result = _with_note(
            result, f"the rank decisions were not clear-cut even at {backend.name} ({_log_of(result).margins()})"
        )
        result = ForwardFlatness(**{**result.__dict__, "clear_cut": False})
    return _timed(result, t0)


def _log_of(result: ForwardFlatness) -> RankLog:
    log = RankLog()
    log.smallest_kept = result.ranks["smallest_kept_singular_value"]
    log.largest_dropped = result.ranks["largest_dropped_singular_value"]
    return log


def _timed(result: ForwardFlatness, t0: float) -> ForwardFlatness:
    return ForwardFlatness(**{**result.__dict__, "seconds": time.perf_counter() - t0})


def _with_note(result: ForwardFlatness, note: str) -> ForwardFlatness:
    return ForwardFlatness(**{**result.__dict__, "notes": (*result.notes, note)})


def _run(system: DiscreteSystem, seed: int, bk: Backend, say: Callable[[str], None] | None = None) -> ForwardFlatness:
    with bk.context():
        return _run_in(system, seed, bk, say)


def _run_in(
    system: DiscreteSystem, seed: int, bk: Backend, say: Callable[[str], None] | None = None
) -> ForwardFlatness:
    n, m = system.n, system.m
    rng = random.Random(seed)
    values = sample_parameters(system.parameters, rng)
    ev = system.evaluator(values, bk)
    log = RankLog()
    point, traj = None, None
    for _attempt in range(5):
        try:
            point, traj = _trajectory(system, ev, rng, n + 2, bk)
            _, J = ev(traj[0][:n], traj[0][n:])
            if all(bk.isfinite(p) for p in traj) and bk.isfinite(J):
                break
        except (FlatdiscError, ZeroDivisionError, FloatingPointError, ValueError, TypeError):
            pass
        point = None
    if point is None or traj is None:
        raise RefusalError(f"{system.name}: the map is not defined along a random base trajectory (seed {seed})")
    _, J = ev(traj[0][:n], traj[0][n:])
    if rank_of(J[:, n:], log, bk) < m:
        raise RefusalError(
            f"{system.name}: rank ∂f/∂u < m = {m} at the random point: the inputs are not independent, "
            "which the test assumes"
        )
    if rank_of(J, log, bk) < n:
        raise RefusalError(f"{system.name}: rank Df < n = {n} at the random point: f is not a submersion")
    ev_float = system.evaluator(values, FLOAT) if bk.dps is not None else None
    dims, sdims, fib, point, attempts = _dimensions(system, ev, rng, seed, point, traj, log, bk, ev_float, say)
    flat = dims[-1] == n
    deltas = [(0 if k == 0 else dims[k - 1]) + m for k in range(len(dims))]
    kernels = [d - s for d, s in zip(deltas, sdims, strict=True)]
    projectable = [dims[k] + kernels[k] for k in range(len(dims))]
    sfl = flat and all(e == d for e, d in zip(projectable, deltas, strict=True))
    notes = []
    if attempts > 1:
        notes.append(
            f"a fibre could not be reached from {attempts - 1} base trajectory(ies); decided on trajectory {attempts}"
        )
    if system.symbolic_parameters():
        names = ", ".join(str(p) for p in system.symbolic_parameters())
        notes.append(f"symbolic parameter(s) {names} sampled at random: the verdict holds for generic values")
    return ForwardFlatness(
        flat=flat,
        static_feedback_linearizable=sfl,
        dimensions=tuple(dims),
        delta_dimensions=tuple(deltas),
        projectable_dimensions=tuple(projectable),
        kernel_dimensions=tuple(kernels),
        n=n,
        m=m,
        seed=seed,
        point=tuple(sp.sstr(c) for c in point),
        parameters={str(p): sp.sstr(v) for p, v in values.items()},
        ranks={**log.as_dict(), "map_evaluations": fib.evaluations, "arithmetic": bk.name},
        seconds=0.0,
        notes=tuple(notes),
    )
