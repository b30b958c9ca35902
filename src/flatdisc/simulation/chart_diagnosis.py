"""Why a closed loop left the chart, and whether its initial state is inside it.

A chart exit is explained with the certificate's chart boundary factors b_j (the factors of
det DΦ and of the denominators of ψ, g, F; :class:`ChartBoundary`): the run *reached the
boundary* when some b_j vanishes at the last state, at the solution ξ[k+1] of
Φ(ξ) = A_hΦ(ξ[k]) + B_h v[k], or at the closest point when that equation has no solution
near ξ[k]; otherwise *Φ⁻¹ failed* inside the chart (:class:`~flatdisc.errors.InverseError`).
:func:`check_initial_state` makes the same distinction before the first step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ChartError, ConfigError, InverseError
from ..lazy_import import sympy as sp
from ..scheme.lifted import DiscreteModel

AT_BOUNDARY = 1e-6  # |b_j| ≤ AT_BOUNDARY · max(1, Σ|terms of b_j|): the point is on the boundary b_j = 0
ON_BOUNDARY_INITIAL = 1e-10  # the same test for the initial state (a stricter one: it is not a limit)


@dataclass(frozen=True)
class BoundaryValue:
    """One chart boundary factor b at a point: its value and the size Σ|t_i| of its terms
    b = Σ t_i there; b = 0 is judged against max(1, Σ|t_i|) (cancellation among large terms,
    an absolute floor for a lone term such as a speed or cos θ)."""

    factor: str
    value: float
    scale: float

    @property
    def relative(self) -> float:
        """|b| / max(1, Σ|t_i|) (0 on the boundary; NaN if undefined)."""
        if not math.isfinite(self.value):
            return math.nan
        return abs(self.value) / max(1.0, self.scale)

    def __str__(self) -> str:
        return f"{self.factor} = {self.value:.3g}"


class ChartBoundary:
    """The certificate's chart boundary factors b_j(ξ, v), evaluated by SymPy at a point
    (independently of the compiled numerics, which may be what failed)."""

    def __init__(self, model: DiscreteModel) -> None:
        vc = model.certificate
        values = vc.system.parameter_values()
        self._syms = (*vc.xi, *vc.v)
        # a factor that is a number once the parameters are substituted never vanishes
        self.factors = tuple(g for g in (f.subs(values) for f in vc.chart_boundary) if not g.is_number)
        self._terms = [sp.Add.make_args(f) for f in self.factors]

    @staticmethod
    def _number(expr: sp.Expr) -> float:
        try:
            c = complex(expr.evalf(30))
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            return math.nan
        if not (math.isfinite(c.real) and math.isfinite(c.imag)) or abs(c.imag) > 1e-12 * (1 + abs(c.real)):
            return math.nan
        return c.real

    def values(self, xi: Sequence[float], v: Sequence[float]) -> list[BoundaryValue]:
        """Every factor at (ξ, v)."""
        point = [*np.asarray(xi, dtype=float).tolist(), *np.asarray(v, dtype=float).tolist()]
        subs = {s: sp.Float(c, 30) for s, c in zip(self._syms, point, strict=True)}
        out = []
        for fac, terms in zip(self.factors, self._terms, strict=True):
            vals = [self._number(t.xreplace(subs)) for t in terms]
            value = self._number(fac.xreplace(subs)) if len(vals) > 1 else vals[0]
            out.append(BoundaryValue(sp.sstr(fac), value, float(sum(abs(c) for c in vals))))
        return out

    def nearest(self, xi: Sequence[float], v: Sequence[float]) -> BoundaryValue | None:
        """The factor closest to vanishing at (ξ, v) (an undefined one first), or None."""
        vals = self.values(xi, v)
        if not vals:
            return None
        return min(vals, key=lambda b: -1.0 if math.isnan(b.relative) else b.relative)


def _fmt(a: Sequence[float]) -> str:
    return "[" + ", ".join(f"{float(c):.6g}" for c in a) + "]"


def _closest_preimage(model: DiscreteModel, w: np.ndarray, guess: np.ndarray) -> tuple[np.ndarray, float]:
    """A least-squares solution of Φ(ξ) = w from ``guess`` (finite-difference Jacobian, not
    the compiled DΦ) and its residual ‖Φ(ξ) − w‖∞; an independent check of Φ⁻¹."""

    def f(s: np.ndarray) -> np.ndarray:
        r = model.phi(s) - w
        return np.where(np.isfinite(r), r, 1e150)

    try:
        with np.errstate(all="ignore"):
            import scipy.optimize  # only to explain a failed Φ⁻¹

            sol = scipy.optimize.least_squares(f, guess, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=400)
        x = sol.x
        res = float(np.abs(model.phi(x) - w).max())
    except (ValueError, ChartError, FloatingPointError, np.linalg.LinAlgError):
        return guess, math.inf
    return x, res if math.isfinite(res) else math.inf


def explain_step_failure(model: DiscreteModel, xi: np.ndarray, v: np.ndarray, exc: ChartError) -> ChartError:
    """Tell "the state reached the chart boundary b = value" from "Φ⁻¹ failed" for a step
    ξ[k] → Φ⁻¹(A_hΦ(ξ[k]) + B_h v[k]) that raised ``exc``; see the module docstring."""
    boundary = ChartBoundary(model)
    why = exc.reason
    near = boundary.nearest(xi, v)
    if near is not None and not near.relative > AT_BOUNDARY:
        return ChartError(f"the state reached the chart boundary {near} ({why})", state=xi)
    w = model.linear.step(model.phi(xi), v)
    scale = 1.0 + float(np.abs(w).max())
    x_star, res = _closest_preimage(model, w, xi)
    near_star = boundary.nearest(x_star, v)
    at_star = near_star is not None and not near_star.relative > AT_BOUNDARY
    if res <= 1e-9 * scale:
        if at_star:
            return ChartError(f"the next state {_fmt(x_star)} is on the chart boundary {near_star} ({why})", state=xi)
        inside = "no chart boundary" if near_star is None else f"nearest chart boundary factor {near_star}"
        return InverseError(
            f"{why}; yet Φ(ξ) = A_hΦ(ξ[k]) + B_h v[k] has the solution {_fmt(x_star)} "
            f"(residual {res:.2e}, {inside} there)",
            state=xi,
        )
    if near_star is None:
        return InverseError(
            f"{why}; Φ(ξ) = A_hΦ(ξ[k]) + B_h v[k] has no solution near ξ[k] (least-squares residual "
            f"{res:.2e}) and the certificate has no chart boundary",
            state=xi,
        )
    return ChartError(
        f"the state reached the chart boundary: Φ(ξ) = A_hΦ(ξ[k]) + B_h v[k] has no solution near ξ[k] "
        f"(least-squares residual {res:.2e}); at the closest point {_fmt(x_star)}, {near_star} ({why})",
        state=xi,
    )


def explain_feedback_failure(model: DiscreteModel, xi: np.ndarray, v: np.ndarray, exc: ChartError) -> ChartError:
    """A feedback ψ(ξ, v) that cannot be evaluated: name the boundary factor nearest zero."""
    near = ChartBoundary(model).nearest(xi, v)
    if near is None:
        return exc
    return ChartError(f"the state reached the chart boundary {near} ({exc.reason})", state=xi)


def check_initial_state(model: DiscreteModel, xi0: np.ndarray, v0: np.ndarray, *, where: str = "") -> None:
    """Before a run: ξ₀ is inside the chart and Φ⁻¹(Φ(ξ₀)) = ξ₀.

    * every chart boundary factor b_j(ξ₀, v₀) is defined and |b_j| > 1e-10 max(1, Σ|terms of b_j|),
      Φ(ξ₀) is finite and the feedback ψ(ξ₀, v₀) is defined at the first input
      v₀ = v*[0] + K(Φ(ξ₀) − z*[0]) — else a :class:`ConfigError` (the user's initial state);
    * ‖Φ⁻¹(Φ(ξ₀)) − ξ₀‖∞ ≤ (1e-8 + 1e-13 κ₁(DΦ(ξ₀)))(1 + ‖ξ₀‖∞), Newton started from ξ₀
      perturbed by 1e-6 (1 + |ξ₀|) (from ξ₀ itself it would stop at once) — else an
      :class:`InverseError` with the residual, or a :class:`ConfigError` when a closed-form
      Φ⁻¹ returns another preimage of Φ(ξ₀) (another branch than the operating point's).
    """
    xi0 = np.asarray(xi0, dtype=float)
    lead = f"{where}: " if where else ""
    state = f"the initial state ξ₀ = (x₀, y₀) = {_fmt(xi0)}"
    z0 = _require_inside(model, xi0, np.asarray(v0, dtype=float), lead, state)
    if model.inverse.closed_form is not None:
        guess = None
    else:
        sign = np.where(np.arange(len(xi0)) % 2 == 0, 1.0, -1.0)
        guess = xi0 + 1e-6 * (1.0 + np.abs(xi0)) * sign
    with np.errstate(all="ignore"):
        back, ok, code = model.inverse.solve(z0, guess)
    if bool(np.all(ok)):
        _require_round_trip(model, xi0, z0, back, guess is None, lead, state)
        return
    _, res = _closest_preimage(model, z0, xi0 if guess is None else guess)
    why = np.asarray(model.inverse.reasons(code, z0, guess)).reshape(-1)[0]
    raise InverseError(
        f"{lead}before the first step, Φ⁻¹(Φ(ξ₀)) failed at the initial state (no chart boundary factor vanishes "
        f"there): {why}, while a least-squares solve of Φ(ξ) = Φ(ξ₀) from the same start reaches the residual "
        f"{res:.2e}",
        state=xi0,
    )


def check_problem_start(problem, model: DiscreteModel, structure, *, where: str = "") -> None:
    """:func:`check_initial_state` for the [simulation] start ξ₀ = (x₀, y₀) of ``problem``
    on ``model``, with the first input v₀ = v*[0] + K(Φ(ξ₀) − z*[0]) of its [controller]
    and [reference] (v₀ = 0 without them): for studies that run several loops (sweep,
    compare), before the first of them. ``structure``: the continuous flat structure."""
    from ..control.gain import tracking_gain
    from ..control.reference import discrete_reference

    sim = problem.simulation
    xi0 = np.array([*sim.initial_state, *sim.initial_compensator], dtype=float)
    v0 = np.zeros(model.n_v)
    if problem.controller is not None and problem.reference is not None:
        K = tracking_gain(problem.controller, model.linear.A_h, model.linear.B_h)
        ref = discrete_reference(model.linear, structure, problem.reference, problem.time, 1)
        with np.errstate(all="ignore"):
            v0 = ref.v[0] + K @ (model.phi(xi0) - ref.z[0])
    check_initial_state(model, xi0, v0, where=where or f"{problem.source}: [simulation]")


def _require_inside(model: DiscreteModel, xi0: np.ndarray, v0: np.ndarray, lead: str, state: str) -> np.ndarray:
    """Φ(ξ₀), after checking that it is finite, that no chart boundary factor is undefined
    or vanishes at (ξ₀, v₀) and that ψ(ξ₀, v₀) is defined; else a :class:`ConfigError`."""
    with np.errstate(all="ignore"):
        z0 = model.phi(xi0)
    if not np.isfinite(z0).all():
        raise ConfigError(f"{lead}{state} is outside the chart: Φ(ξ₀) = {_fmt(z0)} is not finite")
    for b in ChartBoundary(model).values(xi0, v0):
        if math.isnan(b.relative):
            raise ConfigError(f"{lead}{state} is outside the chart: the chart boundary factor {b.factor} is undefined")
        if not b.relative > ON_BOUNDARY_INITIAL:
            raise ConfigError(f"{lead}{state} is on the chart boundary {b} (move it off {b.factor} = 0)")
    try:
        u0 = model.feedback(xi0, v0)
    except ChartError as exc:
        raise ConfigError(
            f"{lead}the feedback is not defined at {state} and the first input v₀ = {_fmt(v0)}: {exc.reason}"
        ) from None
    if not np.isfinite(u0).all():  # pragma: no cover - feedback() raises on non-finite values
        raise ConfigError(f"{lead}the feedback at {state} is not finite: u₀ = {_fmt(u0)}")
    return z0


def _require_round_trip(
    model: DiscreteModel, xi0: np.ndarray, z0: np.ndarray, back: np.ndarray, closed: bool, lead: str, state: str
) -> None:
    """‖Φ⁻¹(Φ(ξ₀)) − ξ₀‖∞ ≤ (1e-8 + 1e-13 κ₁(DΦ(ξ₀)))(1 + ‖ξ₀‖∞) for the computed
    ``back`` = Φ⁻¹(Φ(ξ₀)); else a :class:`ConfigError` (another branch of a closed-form
    Φ⁻¹) or an :class:`InverseError`."""
    J = model.jacobian(xi0)
    if model.n_z != model.n_xi:  # on a manifold: DΦ on the tangent space, square
        J = J @ model.coords.space.tangent(xi0)
    with np.errstate(all="ignore"):
        try:
            kappa = float(np.linalg.cond(J, 1)) if np.isfinite(J).all() else math.inf
        except np.linalg.LinAlgError:
            kappa = math.inf
    tol = (1e-8 + 1e-13 * kappa) * (1.0 + float(np.abs(xi0).max()))
    gap = float(np.abs(back - xi0).max())
    if gap <= tol:
        return
    zres = float(np.abs(model.phi(back) - z0).max())
    if closed and zres <= 1e-8 * (1.0 + float(np.abs(z0).max())):
        raise ConfigError(
            f"{lead}{state} is not on the branch of the closed-form Φ⁻¹ chosen at the operating point: "
            f"Φ⁻¹(Φ(ξ₀)) = {_fmt(back)} (‖Φ⁻¹(Φ(ξ₀)) − ξ₀‖∞ = {gap:.3g}); set [system] operating_point "
            "to the initial state (or remove it)"
        )
    raise InverseError(
        f"{lead}before the first step, Φ⁻¹(Φ(ξ₀)) ≠ ξ₀ at the initial state (no chart boundary factor "
        f"vanishes there): ‖Φ⁻¹(Φ(ξ₀)) − ξ₀‖∞ = {gap:.3g} > {tol:.3g}, "
        f"‖Φ(Φ⁻¹(Φ(ξ₀))) − Φ(ξ₀)‖∞ = {zres:.3g}",
        state=xi0,
    )
