"""Scheme comparison (`flatdisc compare`): accuracy, difference flatness, tracking, cost.

Schemes: the lifted flatness-preserving scheme with α = 0, ½, 1 and the exact map, and
explicit Euler and RK4 of the original extended system ξ' = F(ξ, v).

- **Global error.** Along the references, v[k] = v_c*(kh) (the continuous nominal input
  of the flat parametrization) held constant on each interval, from ξ(0) = Φ⁻¹(z_c*(0)):
  max_k ‖ξ_k − ξ(kh)‖∞ over the horizon against an accurate ODE solution of the extended
  system under the same piecewise-constant v, for h halving; the order is the
  least-squares log-log slope. The error at T alone (``errors_at_T``) is reported too; it
  can converge faster than the method's order when the references are periodic over
  [0, T], because the leading error term is a boundary term (e.g. ∝ h·(z'(T) − z'(0)) for
  explicit Euler) that then cancels — the paper's example is such a case.
  Theory: α ≠ ½ first order, α = ½ second, the exact map exact up to the ODE tolerance
  (for constant v the lifted exact scheme *is* the flow), Euler first, RK4 fourth.
- **Flatness** of each discrete system, from :mod:`flatdisc.analysis` (the same test as
  ``flatdisc analyze``).
- **Tracking.** The closed loop of ``flatdisc run`` with each scheme as the controller's
  model. Flat schemes use their own (A_h, B_h) for the references and the gain; Euler and
  RK4 use the same tracking law on their own prediction z = Φ(ξ), with the references and
  gain of the exact pair (the most accurate linear model of the same flat system).
- **Cost.** Wall time per model step for one state (B = 1), measured in the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..certificate.verify import VerifiedCertificate
from ..config import Problem
from ..control.gain import closed_loop_eigenvalues, tracking_gain
from ..control.reference import continuous_nominal, discrete_reference
from ..errors import ChartError, ConfigError, InputError
from ..maps import Alpha, DiscretizationMap, Exact
from ..model.system import ContinuousSystem
from ..scheme.lifted import DiscreteModel
from ..simulation.chart_diagnosis import check_problem_start
from ..simulation.closed_loop import ClosedLoopResult
from ..simulation.plant import Plant
from .experiment import problem_plant, simulate_problem

SCHEMES: tuple[tuple[str, DiscretizationMap | None, int], ...] = (
    ("flat-alpha-0", Alpha(0.0), 1),
    ("flat-alpha-0.5", Alpha(0.5), 2),
    ("flat-alpha-1", Alpha(1.0), 1),
    ("flat-exact", Exact(), 0),  # 0: exact up to the ODE tolerance
    ("euler", None, 1),
    ("rk4", None, 4),
)


@dataclass
class SchemeResult:
    scheme: str
    expected_order: int
    flat: bool | None = None
    flat_detail: dict[str, Any] = field(default_factory=dict)
    errors: list[tuple[float, float | None]] = field(default_factory=list)  # max over the horizon
    order: float | None = None
    errors_at_T: list[tuple[float, float | None]] = field(default_factory=list)
    order_at_T: float | None = None
    tracking_error_final: list[float] = field(default_factory=list)
    tracking_error_rms: list[float] = field(default_factory=list)
    relative_error_max: float | None = None
    tracking_complete: bool = True
    tracking_note: str = ""
    spectral_radius: float | None = None
    step_seconds: float | None = None
    tracking: ClosedLoopResult | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "scheme": self.scheme,
            "flat": self.flat,
            "flatness_test": self.flat_detail,
            "order": self.order,
            "expected_order": self.expected_order if self.expected_order else "exact",
            "errors": [[h, e] for h, e in self.errors],
            "exact_to_tolerance": exact_to_tolerance(self.errors, self.order),
            "order_at_T": self.order_at_T,
            "errors_at_T": [[h, e] for h, e in self.errors_at_T],
            "tracking_error_final": self.tracking_error_final,
            "tracking_error_rms": self.tracking_error_rms,
            "relative_error_max": self.relative_error_max,
            "tracking_complete": self.tracking_complete,
            "tracking_note": self.tracking_note,
            "spectral_radius": self.spectral_radius,
            "step_seconds": self.step_seconds,
        }


def expected_order(name: str, default: int, kappa: tuple[int, ...]) -> int:
    """The theoretical order (0: exact). The midpoint rule is exact on chains of length ≤ 2:
    for A² = 0 its A_h = (I − hA/2)⁻¹(I + hA/2) = e^{Ah} and B_h = ∫₀ʰ e^{As} ds B; a chain of
    three differs in the h³A²B term, so it is second order there."""
    if name == "flat-alpha-0.5" and max(kappa) <= 2:
        return 0
    return default


def exact_to_tolerance(errors: list[tuple[float, float | None]], order: float | None) -> bool:
    """Errors that are the ODE tolerance and rounding: all below 1e-8 and not shrinking
    with h (a real O(h^p) error shrinks, accumulated rounding grows with the step count)."""
    errs = [e for _, e in errors if e is not None]
    return bool(errs) and max(errs) < 1e-8 and (order is None or order < 0.5)


def fit_order(hs: np.ndarray, errs: np.ndarray) -> float:
    """Least-squares slope of log(err) against log(h)."""
    hs, errs = np.asarray(hs, dtype=float), np.asarray(errs, dtype=float)
    if len(hs) < 2 or np.any(errs <= 0) or np.any(hs <= 0):
        raise InputError("an order fit needs at least two positive (h, error) pairs")
    return float(np.polyfit(np.log(hs), np.log(errs), 1)[0])


def _scheme_model(base: DiscreteModel, name: str, dmap: DiscretizationMap | None, h: float):
    if dmap is not None:
        return base.with_scheme(dmap, h)
    return base.with_scheme(Exact(), h).with_baseline(name)


def extended_plant(vc: VerifiedCertificate, *, rtol: float = 1e-12, atol: float = 1e-13) -> Plant:
    """The extended system ξ' = F(ξ, v) as a plant, for accurate reference solutions."""
    system = ContinuousSystem(vc.xi, vc.v, vc.F, vc.system.parameters, name=f"{vc.system.name} (extended)")
    return Plant(system, method="DOP853", rtol=rtol, atol=atol)


def convergence(
    problem: Problem,
    vc: VerifiedCertificate,
    base: DiscreteModel,
    hs: np.ndarray,
    results: dict[str, SchemeResult],
    tick: Callable[[], None],
    say: Callable[[str], None] | None = None,
) -> None:
    """Fill ``errors`` and ``order`` of each scheme (see the module docstring)."""
    sim = problem.simulation
    horizon = sim.horizon
    plant = extended_plant(vc)
    guess = np.array([*sim.initial_state, *sim.initial_compensator])
    for h in hs:
        steps = int(round(horizon / h))
        if say is not None:
            say(f"global error at h = {h:g} ({steps} steps, reference solution and {len(SCHEMES)} schemes)")
        times = h * np.arange(steps + 1)
        zc, vc_nom = continuous_nominal(problem.reference, problem.time, vc.structure, times)
        v = vc_nom[:steps]
        xi0 = base.inverse(zc[0], guess)
        exact = np.empty((steps + 1, len(xi0)))
        exact[0] = xi0
        for k in range(steps):
            exact[k + 1] = plant.advance(exact[k], v[k], times[k], times[k + 1])
        tick()
        for name, dmap, _ in SCHEMES:
            model = _scheme_model(base, name, dmap, h)
            xi = xi0.copy()
            worst = 0.0
            err: float | None
            try:
                for k in range(steps):
                    xi = model.step(xi, v[k])
                    worst = max(worst, float(np.abs(xi - exact[k + 1]).max()))
                err = float(np.abs(xi - exact[-1]).max())
            except ChartError:
                err = worst = None
            results[name].errors.append((float(h), worst))
            results[name].errors_at_T.append((float(h), err))
            tick()
    exact = results.get("flat-exact")
    for name, res in results.items():
        floors = None if exact is None or name == "flat-exact" else exact.errors
        floors_T = None if exact is None or name == "flat-exact" else exact.errors_at_T
        res.order = _order(res.errors, floors)
        res.order_at_T = _order(res.errors_at_T, floors_T)


FLOOR_FACTOR = 3.0
"""An error within this factor of the exact scheme's error at the same h is at the accuracy
of the reference solution (the exact lifted scheme *is* the flow for piecewise-constant v),
so it says nothing about a method's order and is left out of the fit."""


def _order(
    errors: list[tuple[float, float | None]], floors: list[tuple[float, float | None]] | None = None
) -> float | None:
    """The fitted order over the errors above the reference's accuracy (``floors``: the
    exact scheme's errors at the same h); all positive errors where fewer than two are."""
    pts = [(h, e) for h, e in errors if e is not None and e > 0]
    if floors is not None:
        floor = {h: f for h, f in floors if f is not None}
        above = [(h, e) for h, e in pts if h in floor and e > FLOOR_FACTOR * floor[h]]
        if len(above) >= 2:
            pts = above
    return fit_order(*zip(*pts)) if len(pts) >= 2 else None


def tracking(
    problem: Problem,
    vc: VerifiedCertificate,
    base: DiscreteModel,
    results: dict[str, SchemeResult],
    tick: Callable[[], None],
    say: Callable[[str], None] | None = None,
) -> None:
    """The closed loop with each scheme as the controller's model."""
    sim = problem.simulation
    steps = int(round(sim.horizon / problem.h))
    plant = problem_plant(problem)
    for name, dmap, _ in SCHEMES:
        if say is not None:
            say(f"closed loop with {name} as the controller's model")
        res = results[name]
        model = _scheme_model(base, name, dmap, problem.h)
        lin = model.linear
        K = tracking_gain(problem.controller, lin.A_h, lin.B_h)
        res.spectral_radius = float(np.abs(closed_loop_eigenvalues(lin.A_h, lin.B_h, K)).max())
        ref = discrete_reference(lin, vc.structure, problem.reference, problem.time, steps)
        out = simulate_problem(problem, model, plant, ref, K)
        err = np.abs(out.flat_plant - out.flat_ref)
        res.tracking = out
        res.tracking_complete = out.complete
        res.tracking_note = "" if out.complete else str(out.error)
        res.tracking_error_final = err[-1].tolist()
        res.tracking_error_rms = np.sqrt(np.mean(err**2, axis=0)).tolist()
        res.relative_error_max = float(out.relative_error.max())
        tick()


def step_cost(base: DiscreteModel, h: float, results: dict[str, SchemeResult], *, repeats: int = 400) -> None:
    """Seconds per model step for one state, best of three timed loops."""
    xi = np.asarray(base.operating_point if base.operating_point is not None else np.zeros(base.n_xi), dtype=float)
    v = np.zeros(base.n_v)
    for name, dmap, _ in SCHEMES:
        model = _scheme_model(base, name, dmap, h)
        model.step(xi, v)  # warm up
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(repeats):
                model.step(xi, v)
            best = min(best, (time.perf_counter() - t0) / repeats)
        results[name].step_seconds = best


def compare(
    problem: Problem,
    vc: VerifiedCertificate,
    base: DiscreteModel,
    *,
    levels: int = 5,
    verdicts: Callable[[str], tuple[bool | None, dict[str, Any]]] | None = None,
    progress: Callable[[int], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> dict[str, SchemeResult]:
    """The whole study; ``verdicts(scheme)`` gives each scheme's difference-flatness verdict;
    ``say`` receives one progress line per stage."""
    if problem.reference is None or problem.simulation is None or problem.controller is None:
        raise ConfigError(f"{problem.source}: `flatdisc compare` needs [reference], [controller] and [simulation]")
    if levels < 2:
        raise ConfigError("compare needs at least two step sizes")
    check_problem_start(problem, base, vc.structure)  # before any loop: ξ₀ inside the chart
    hs = problem.h / 2.0 ** np.arange(levels)
    results = {name: SchemeResult(name, expected_order(name, order, vc.kappa)) for name, _, order in SCHEMES}
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done)

    if verdicts is not None:
        for name in results:
            results[name].flat, results[name].flat_detail = verdicts(name)
            tick()
    convergence(problem, vc, base, hs, results, tick, say)
    tracking(problem, vc, base, results, tick, say)
    if say is not None:
        say("cost per step")
    step_cost(base, problem.h, results)
    return results


def total_ticks(levels: int, with_verdicts: bool) -> int:
    """The number of progress ticks `compare` makes (for the progress bar)."""
    return (len(SCHEMES) if with_verdicts else 0) + levels * (1 + len(SCHEMES)) + len(SCHEMES)
