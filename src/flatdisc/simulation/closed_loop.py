"""The paper's sampled-data loop (seed-paper.tex §IV-C, §V).

At each sample k, with model state ξ[k] = (x[k], y[k]):

    z[k] = Φ(ξ[k]),  v[k] = v*[k] + K (z[k] − z*[k]),  u[k] = ψ(x[k], y[k], v[k]),

the plant x' = f(x, u[k]) is integrated over [kh, (k+1)h) and the model advances
ξ[k+1] = F_h(ξ[k], v[k]). Every ``reset_every`` steps the model's x is re-synchronised
with the plant's (0: never). Leaving the chart stops the run with what was computed so far.

A chart exit is explained with the certificate's chart boundary factors b_j (the factors of
det DΦ and of the denominators of ψ, g, F; :class:`ChartBoundary`): the run *reached the
boundary* when some b_j vanishes at the last state, at the solution ξ[k+1] of
Φ(ξ) = A_hΦ(ξ[k]) + B_h v[k], or at the closest point when that equation has no solution
near ξ[k]; otherwise *Φ⁻¹ failed* inside the chart (:class:`~flatdisc.errors.InverseError`).
:func:`check_initial_state` makes the same distinction before the first step, and
:func:`tracking_verdict` decides whether a run's tracking converged.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import sympy as sp

from ..control.reference import DiscreteReference
from ..errors import ChartError, ConfigError, InverseError, PlantError
from ..scheme.lifted import DiscreteModel
from .plant import Plant

MODEL_BLOW_UP = 1e12
AT_BOUNDARY = 1e-6  # |b_j| ≤ AT_BOUNDARY · max(1, Σ|terms of b_j|): the point is on the boundary b_j = 0
ON_BOUNDARY_INITIAL = 1e-10  # the same test for the initial state (a stricter one: it is not a limit)
VERDICT_RTOL = 0.1  # tolerance: 10 % of the manoeuvre's size …
VERDICT_ATOL = 1e-3  # … plus 1e-3 · (1 + max|φ*_i|)
VERDICT_WINDOW = 0.1  # the last 10 % of the horizon
VERDICT_GROWTH = 2.0  # an error more than doubling from one window to the next is growing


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
    v0 = np.asarray(v0, dtype=float)
    lead = f"{where}: " if where else ""
    state = f"the initial state ξ₀ = (x₀, y₀) = {_fmt(xi0)}"
    with np.errstate(all="ignore"):
        z0 = model.phi(xi0)
    if not np.isfinite(z0).all():
        raise ConfigError(f"{lead}{state} is outside the chart: Φ(ξ₀) = {_fmt(z0)} is not finite")
    boundary = ChartBoundary(model)
    for b in boundary.values(xi0, v0):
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
    J = model.jacobian(xi0)
    with np.errstate(all="ignore"):
        try:
            kappa = float(np.linalg.cond(J, 1)) if np.isfinite(J).all() else math.inf
        except np.linalg.LinAlgError:
            kappa = math.inf
    size = 1.0 + float(np.abs(xi0).max())
    tol = (1e-8 + 1e-13 * kappa) * size
    if model.inverse.closed_form is not None:
        guess = None
    else:
        sign = np.where(np.arange(len(xi0)) % 2 == 0, 1.0, -1.0)
        guess = xi0 + 1e-6 * (1.0 + np.abs(xi0)) * sign
    with np.errstate(all="ignore"):
        back, ok, reason = model.inverse.solve(z0, guess)
    ok = bool(np.all(ok))
    gap = float(np.abs(back - xi0).max()) if ok else math.nan
    if ok and gap <= tol:
        return
    if ok:
        z_back = model.phi(back)
        zres = float(np.abs(z_back - z0).max())
        if guess is None and zres <= 1e-8 * (1.0 + float(np.abs(z0).max())):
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
    _, res = _closest_preimage(model, z0, xi0 if guess is None else guess)
    raise InverseError(
        f"{lead}before the first step, Φ⁻¹(Φ(ξ₀)) failed at the initial state (no chart boundary factor vanishes "
        f"there): {np.asarray(model.inverse.reasons(reason, z0, guess)).reshape(-1)[0]}, while a least-squares solve of Φ(ξ) = Φ(ξ₀) from the same "
        f"start reaches the residual {res:.2e}",
        state=xi0,
    )


@dataclass
class ClosedLoopResult:
    """Recorded signals for samples k = 0..K (K = steps completed).

    ``x_model[k]`` is the model's prediction of x at kh before any reset at k,
    ``x_plant[k]`` the plant state x(kh); ``u``, ``v``, ``residual`` have one entry per
    completed step.
    """

    t: np.ndarray
    x_model: np.ndarray
    x_plant: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    z: np.ndarray
    z_ref: np.ndarray
    flat_plant: np.ndarray
    flat_ref: np.ndarray
    relative_error: np.ndarray
    residual: np.ndarray
    resets: list[int] = field(default_factory=list)
    complete: bool = True
    error: ChartError | PlantError | None = None
    #: why an incomplete run stopped: "boundary" (reached the chart boundary), "inverse"
    #: (Φ⁻¹ failed inside the chart), "blow_up" (the model state blew up), "plant"
    exit_kind: str | None = None

    @property
    def steps(self) -> int:
        return len(self.u)


def simulate(
    model: DiscreteModel,
    plant: Plant,
    reference: DiscreteReference,
    K: np.ndarray,
    x0: np.ndarray,
    y0: np.ndarray,
    *,
    reset_every: int,
    progress: Callable[[int], None] | None = None,
) -> ClosedLoopResult:
    """Run the loop for len(reference.v) steps; see the module docstring."""
    n = plant.n
    steps = len(reference.v)
    h = model.h
    A_h, B_h = model.linear.A_h, model.linear.B_h
    xi = np.concatenate([np.asarray(x0, dtype=float), np.asarray(y0, dtype=float)])
    x_plant = np.asarray(x0, dtype=float).copy()
    rec: dict[str, list] = {k: [] for k in ("x_model", "x_plant", "y", "u", "v", "z", "z_raw")}
    resets: list[int] = []

    def record_state(pred_x: np.ndarray, xi_used: np.ndarray, xp: np.ndarray, z: np.ndarray | None = None) -> None:
        rec["x_model"].append(pred_x)
        rec["x_plant"].append(xp.copy())
        rec["y"].append(xi_used[n:].copy())
        rec["z"].append(model.phi(xi_used) if z is None else z)

    record_state(xi[:n].copy(), xi, x_plant)
    error: ChartError | PlantError | None = None
    exit_kind: str | None = None
    for k in range(steps):
        t0 = k * h
        stage = "feedback"
        try:
            z = rec["z"][-1]
            v = reference.v[k] + K @ (z - reference.z[k])
            u = model.feedback(xi, v)
            stage = "plant"
            x_next = plant.advance(x_plant, u, t0, t0 + h)
            stage = "step"
            xi_next = model.step(xi, v)
            if np.abs(xi_next).max() > MODEL_BLOW_UP:
                stage = "blow_up"
                raise ChartError(f"the model state blew up (larger than {MODEL_BLOW_UP:g})", state=xi)
        except (ChartError, PlantError) as exc:
            if isinstance(exc, PlantError) or stage == "plant":
                exit_kind = "plant"
            elif stage == "blow_up":
                exit_kind = "blow_up"
            else:
                explain = explain_feedback_failure if stage == "feedback" else explain_step_failure
                try:
                    exc = explain(model, xi, np.asarray(v, dtype=float), exc)
                except (ArithmeticError, ValueError, TypeError, np.linalg.LinAlgError):  # pragma: no cover
                    pass  # the diagnosis is an addition: without it the original error stands
                exit_kind = "inverse" if isinstance(exc, InverseError) else "boundary"
            error = exc.located(step=k, time=t0)
            break
        rec["u"].append(u)
        rec["v"].append(v)
        z_next = model.phi(xi_next)
        rec["z_raw"].append(z_next)  # Φ(ξ[k+1]) before any reset, for the residual
        pred = xi_next[:n].copy()
        if reset_every and (k + 1) % reset_every == 0:
            xi_next = np.concatenate([x_next, xi_next[n:]])
            resets.append(k + 1)
            z_next = None
        xi, x_plant = xi_next, x_next
        try:
            record_state(pred, xi, x_plant, z_next)
        except ChartError as exc:  # pragma: no cover - Φ is defined wherever F_h landed
            error = exc.located(step=k + 1, time=t0 + h)
            exit_kind = "boundary"
            break
        if progress is not None:
            progress(k + 1)
    count = len(rec["x_model"])

    def arr(key: str, width: int) -> np.ndarray:
        return np.array(rec[key], dtype=float).reshape(len(rec[key]), width)

    m = len(K)
    # figures of merit computed once for the whole run (batched), not inside the loop
    x_model, x_plant_rec, y_rec = arr("x_model", n), arr("x_plant", n), arr("y", len(xi) - n)
    z_rec, v_rec = arr("z", len(xi)), arr("v", m)
    flat_plant = model.flat_outputs(np.concatenate([x_plant_rec, y_rec], axis=1)).reshape(count, m)
    rel = np.linalg.norm(x_model - x_plant_rec, axis=1) / np.maximum(np.linalg.norm(x_plant_rec, axis=1), 1e-300)
    steps_done = len(rec["z_raw"])
    residual = np.abs(arr("z_raw", len(xi)) - (z_rec[:steps_done] @ A_h.T + v_rec @ B_h.T)).max(axis=1)
    return ClosedLoopResult(
        t=reference.t[:count],
        x_model=x_model,
        x_plant=x_plant_rec,
        y=y_rec,
        u=arr("u", model.n_u),
        v=v_rec,
        z=z_rec,
        z_ref=reference.z[:count],
        flat_plant=flat_plant,
        flat_ref=reference.flat[:count],
        relative_error=rel,
        residual=residual if steps_done else np.zeros(0),
        resets=resets,
        complete=error is None,
        error=error,
        exit_kind=exit_kind,
    )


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
