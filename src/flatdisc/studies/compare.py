"""Scheme comparison (`flatdisc compare`): accuracy, difference flatness, tracking, cost.

Schemes: the lifted flatness-preserving scheme with α = 0, ½, 1 and the exact map, and
explicit Euler and RK4 of the original extended system ξ' = F(ξ, v); for a model whose
states lie on manifolds (SO(3), Sⁿ) also Lie–Euler (R⁺ = R·exp(hω̂), see
:class:`~flatdisc.scheme.baselines.LieEulerScheme`), which keeps them there but is not
flat. On a Euclidean model Lie–Euler *is* explicit Euler, so it is not offered there.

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
- **Manifold defect** (models with manifold states only). How far the *model's own
  steps* leave the manifold: d = ‖RᵀR − I‖_F per SO(3) block, |‖q‖ − 1| per sphere (the
  largest over the blocks), and |det R − 1|, as the max over k of the open-loop
  global-error trajectories above (ξ₀ = Φ⁻¹(z_c*(0)) on M, then only the scheme's
  steps), per h and over all h. Its growth: the fitted slope of log max_{[0,T]} d against
  log h, and, at the config's h (the largest, where the defects stand farthest above
  rounding), of log max_{[0,t]} d against log t for t = T/16 … T (points at rounding,
  d ≤ ``DEFECT_ROUNDING``, left out). Theory: the flat schemes rebuild ξ⁺
  through Φ⁻¹ onto M and Lie–Euler multiplies R by a rotation, so both stay at rounding;
  ambient Euler adds h²ω̂ᵀω̂ to RᵀR per step ((I + hω̂)ᵀ(I + hω̂) = I + h²ω̂ᵀω̂ for
  Ṙ = Rω̂), a defect ~T·h·|ω|² (slopes 1 in h and in t); RK4's defect per step is its local
  error's normal component, O(h⁵) in general (slope 4), O(h⁶) for a constant body rate
  (|P(iθ)|² = 1 − θ⁶/72 + θ⁸/576 for its polynomial P: slope 5). The closed-loop run is
  reported too: the max of d over the model's predictions x_model[k], k ≥ 1, each one
  model step from the previous model state — or from the plant's state where the loop
  reset it (every ``reset_every`` steps), so it carries the plant's own drift (its ODE
  solver's, reported as ``tracking_plant``) —, and the growth of d over the model's own
  steps between resets (d(x_model[k]) − d(the state at the last reset), the table's
  closed-loop column).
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
from ..scheme.baselines import LieEulerScheme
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
LIE_EULER: tuple[str, DiscretizationMap | None, int] = ("lie-euler", None, 1)
"""Lie–Euler, compared only on models with manifold states (elsewhere it is Euler)."""

DEFECT_ROUNDING = 1e-13
"""A manifold defect at or below this is rounding: left out of the defect-growth fits."""

GROWTH_POINTS = 5
"""The horizons t = T/2^j, j = 0 … GROWTH_POINTS − 1, of the defect-against-t fit."""


def scheme_table(base: DiscreteModel) -> tuple[tuple[str, DiscretizationMap | None, int], ...]:
    """The compared schemes: :data:`SCHEMES`, and Lie–Euler where ξ has manifold blocks."""
    return SCHEMES if base.coords.space.is_euclidean else (*SCHEMES, LIE_EULER)


def defect_name(base: DiscreteModel) -> str:
    """What the defect column measures: ‖RᵀR − I‖_F (SO(3)), |‖q‖ − 1| (spheres), or both
    (the largest over the blocks); "" for a Euclidean model."""
    kinds = {b.kind for b in base.coords.space.blocks}
    parts = (["‖RᵀR − I‖_F"] if "SO3" in kinds else []) + (["|‖q‖ − 1|"] if kinds - {"SO3"} else [])
    return " and ".join(parts)


@dataclass
class DefectResult:
    """The manifold defect of one scheme (see the module docstring): per h the max over
    the open-loop trajectory of d (``by_h``: (h, d, |det R − 1| or None)), at the config's h
    the running max at t = T/16 … T (``by_t``: (t, d)), the two fitted slopes, and the
    closed loop's max over the model's predictions, its growth over the model's steps
    between resets, and the max over the plant's states (see :func:`_tracking_defect`)."""

    name: str
    so3: bool
    by_h: list[tuple[float, float | None, float | None]] = field(default_factory=list)
    by_t: list[tuple[float, float]] = field(default_factory=list)
    slope_h: float | None = None
    slope_t: float | None = None
    tracking: float | None = None
    tracking_det: float | None = None
    tracking_growth: float | None = None
    tracking_plant: float | None = None
    curve: tuple[np.ndarray, np.ndarray] | None = None  # (t, d) at the config's h, for the figure

    @property
    def max(self) -> float | None:
        ds = [d for _, d, _ in self.by_h if d is not None]
        return max(ds) if ds else None

    @property
    def det_max(self) -> float | None:
        ds = [d for _, _, d in self.by_h if d is not None]
        return max(ds) if ds else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "measure": self.name,
            "measured_on": "open-loop global-error runs: max over k of the model's own trajectory",
            "max": self.max,
            "det_max": self.det_max if self.so3 else None,
            "by_h": [[h, d, dd if self.so3 else None] for h, d, dd in self.by_h],
            "slope_h": self.slope_h,
            "by_t_at_h": [[t, d] for t, d in self.by_t],
            "slope_t": self.slope_t,
            "tracking_model_steps": self.tracking,
            "tracking_model_steps_det": self.tracking_det if self.so3 else None,
            "tracking_growth_between_resets": self.tracking_growth,
            "tracking_plant": self.tracking_plant,
        }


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
    defect: DefectResult | None = None  # models with manifold states only

    def as_dict(self) -> dict[str, Any]:
        extra = {} if self.defect is None else {"manifold_defect": self.defect.as_dict()}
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
            **extra,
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


def _scheme_model(base: DiscreteModel, name: str, dmap: DiscretizationMap | None, h: float) -> DiscreteModel:
    if dmap is not None:
        return base.with_scheme(dmap, h)
    exact = base.with_scheme(Exact(), h)  # Φ, ψ and the exact pair for planning
    if name == LIE_EULER[0]:
        scheme = LieEulerScheme(exact.F_fn, h, exact.coords.space)
        return DiscreteModel(exact.certificate, exact.coords, exact.psi, exact.F_fn, exact.linear, scheme)
    return exact.with_baseline(name)


def fit_growth(points: list[tuple[float, float | None]]) -> float | None:
    """The log-log slope of the defects above rounding (None with fewer than two)."""
    pts = [(x, d) for x, d in points if d is not None and d > DEFECT_ROUNDING]
    return fit_order(*zip(*pts)) if len(pts) >= 2 else None


def _defect_of_run(res: DefectResult, space, h: float, traj: np.ndarray | None, growth: bool) -> None:
    """Record the defect of one open-loop trajectory (None: the scheme left the chart);
    ``growth``: also its running max at t = T/2^j and the curve (the config's h)."""
    if traj is None:
        res.by_h.append((float(h), None, None))
        return
    d = space.defect(traj)
    dd = space.det_defect(traj)
    res.by_h.append((float(h), float(d.max()), float(dd.max())))
    if growth:
        steps = len(traj) - 1
        run = np.maximum.accumulate(d)
        ks = sorted({max(1, int(round(steps / 2.0**j))) for j in range(GROWTH_POINTS)})
        res.by_t = [(float(k * h), float(run[k])) for k in ks]
        res.curve = (h * np.arange(steps + 1), d)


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
    schemes = scheme_table(base)
    space = base.coords.space
    for level, h in enumerate(hs):
        steps = int(round(horizon / h))
        if say is not None:
            say(f"global error at h = {h:g} ({steps} steps, reference solution and {len(schemes)} schemes)")
        times = h * np.arange(steps + 1)
        zc, vc_nom = continuous_nominal(problem.reference, problem.time, vc.structure, times)
        v = vc_nom[:steps]
        xi0 = base.inverse(zc[0], guess)
        exact = np.empty((steps + 1, len(xi0)))
        exact[0] = xi0
        for k in range(steps):
            exact[k + 1] = plant.advance(exact[k], v[k], times[k], times[k + 1])
        tick()
        for name, dmap, _ in schemes:
            model = _scheme_model(base, name, dmap, h)
            xi = xi0.copy()
            traj: np.ndarray | None = np.empty_like(exact)
            traj[0] = xi0
            worst: float | None
            err: float | None
            try:
                for k in range(steps):
                    xi = model.step(xi, v[k])
                    traj[k + 1] = xi
                worst = max(0.0, float(np.abs(traj[1:] - exact[1:]).max()))
                err = float(np.abs(xi - exact[-1]).max())
            except ChartError:
                err = worst = traj = None
            results[name].errors.append((float(h), worst))
            results[name].errors_at_T.append((float(h), err))
            defect = results[name].defect
            if defect is not None:
                _defect_of_run(defect, space, h, traj, level == 0)
            tick()
    exact = results.get("flat-exact")
    for name, res in results.items():
        floors = None if exact is None or name == "flat-exact" else exact.errors
        floors_T = None if exact is None or name == "flat-exact" else exact.errors_at_T
        res.order = _order(res.errors, floors)
        res.order_at_T = _order(res.errors_at_T, floors_T)
        if res.defect is not None:
            res.defect.slope_h = fit_growth([(h, d) for h, d, _ in res.defect.by_h])
            res.defect.slope_t = fit_growth(list(res.defect.by_t))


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
    for name, dmap, _ in scheme_table(base):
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
        if res.defect is not None:
            _tracking_defect(res.defect, base, out)
        tick()


def _tracking_defect(res: DefectResult, base: DiscreteModel, out: ClosedLoopResult) -> None:
    """The closed loop's defect. The model's prediction ξ_model[k] (k ≥ 1) is one model step
    from the model's state at k − 1, which the loop replaced by the plant's at a reset:
    ``tracking`` is the max of d over the predictions (the plant's drift inherited at the
    resets included), ``tracking_growth`` the max of d(ξ_model[k]) − d(state at the last
    reset before k, or ξ₀) — what the model's own steps added between resets (≥ 0) —, and
    ``tracking_plant`` the max of d over the plant's states (its ODE solver's drift)."""
    space = base.coords.space
    d_model = space.defect(np.concatenate([out.x_model, out.y], axis=1))
    d_plant = space.defect(np.concatenate([out.x_plant, out.y], axis=1))
    res.tracking_plant = float(d_plant.max())
    if len(d_model) < 2:
        return
    res.tracking = float(d_model[1:].max())
    res.tracking_det = float(space.det_defect(np.concatenate([out.x_model, out.y], axis=1)[1:]).max())
    start = np.zeros(len(d_model), dtype=int)  # the sample each window starts from (0: ξ₀)
    for r in sorted(out.resets):
        start[r + 1 :] = r
    base_d = np.where(start > 0, d_plant[start], d_model[0])
    res.tracking_growth = max(0.0, float((d_model[1:] - base_d[1:]).max()))


def step_cost(base: DiscreteModel, h: float, results: dict[str, SchemeResult], *, repeats: int = 400) -> None:
    """Seconds per model step for one state, best of three timed loops."""
    xi = np.asarray(base.operating_point if base.operating_point is not None else np.zeros(base.n_xi), dtype=float)
    v = np.zeros(base.n_v)
    for name, dmap, _ in scheme_table(base):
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
    results = {name: SchemeResult(name, expected_order(name, order, vc.kappa)) for name, _, order in scheme_table(base)}
    if not base.coords.space.is_euclidean:
        so3 = any(b.kind == "SO3" for b in base.coords.space.blocks)
        for res in results.values():
            res.defect = DefectResult(defect_name(base), so3)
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


def total_ticks(levels: int, with_verdicts: bool, n_schemes: int = len(SCHEMES)) -> int:
    """The number of progress ticks `compare` makes for ``n_schemes`` schemes (for the progress bar)."""
    return (n_schemes if with_verdicts else 0) + levels * (1 + n_schemes) + n_schemes
