"""Discrete point-to-point planning on the difference-flat model.

Every trajectory of the discrete model ξ⁺ = F_h(ξ, v) = Φ⁻¹(A_h Φ(ξ) + B_h v) is

    ξ[k] = Φ⁻¹(z[k]),   z[k], v[k] affine in the flat-output sequences η
    (:mod:`.parametrization`),   u[k] = ψ(ξ[k], v[k]).

Boundary states fix the first and last κ_i values of each η_i; among the sequences of a
basis (:mod:`.basis`) that meet them, :func:`plan` takes the one of least quadratic cost —
a linear least-squares problem solved directly. Bounds on states and inputs (nonlinear in
η through Φ⁻¹ and ψ) are met by SciPy's SLSQP over the same affine family, started at the
unconstrained optimum, with exact Jacobians (DΦ⁻¹ and the generated Jacobian of ψ). The
result is a trajectory of F_h to rounding whatever the solver did: the solver only
chooses η; ξ, v, u follow from it exactly.

When the compensator states y are not given at the ends, they are chosen to minimise the
unconstrained cost (an outer BFGS search over y[0], y[N]; the inner problem is exact).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from ..chart_exit import ChartExit
from ..errors import ChartError, ConfigError, PlanError
from ..io.limits import MAX_BOUNDED_DECISIONS
from ..scheme.codegen import VectorFunction
from ..scheme.lifted import DiscreteModel
from .basis import AffineFamily, affine_family, minimise
from .parametrization import boundary_conditions, cost_matrix, parametrize
from .spec import Bound, PlanSpec

__all__ = ["ActiveBound", "Plan", "plan", "plan_spec"]

FEASIBILITY_TOL = 1e-7  # relative to 1 + |bound|: a bound met to this is met
ACTIVE_TOL = 1e-5  # relative slack at which a bound counts as active
BOUNDARY_TOL = 1e-8  # relative ‖ξ[0] − start‖, ‖ξ[N] − goal‖ after Φ⁻¹
OFF_CHART = -1e6  # the constraint value of a sample off the chart (violated, finite for SLSQP)


@dataclass(frozen=True)
class ActiveBound:
    """A bound the plan touches: signal, side, value and the samples k where it is active."""

    name: str
    side: str
    value: float
    steps: tuple[int, ...]


@dataclass(frozen=True)
class Plan:
    """A planned trajectory of the discrete model, samples k = 0..N (inputs k = 0..N−1).

    ``xi`` (N+1, n+r) = (x, y); ``z`` = Φ(ξ); ``v`` (N, m) the new inputs, ``u`` (N, m_u)
    = ψ(ξ, v) the plant inputs; ``eta`` (N+1, m) the discrete flat outputs L_h z[k];
    ``flat`` the continuous flat outputs L·Φ(ξ[k]); ``v_goal``: v[N] when the goal input
    was given. ``residual_max``: max_k ‖F_h(ξ[k], v[k]) − ξ[k+1]‖ / (1 + ‖ξ[k+1]‖), computed.
    """

    spec: PlanSpec
    h: float
    t: np.ndarray
    xi: np.ndarray
    z: np.ndarray
    v: np.ndarray
    u: np.ndarray
    eta: np.ndarray
    flat: np.ndarray
    v_goal: np.ndarray | None
    cost: float
    cost_unconstrained: float
    active: tuple[ActiveBound, ...]
    bound_violation_max: float
    residual_max: float
    boundary_error: tuple[float, float]
    solver: str
    iterations: int
    dof: int
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def steps(self) -> int:
        return len(self.v)

    @property
    def n_x(self) -> int:
        return len(self.names.get("x", ()))

    @property
    def x(self) -> np.ndarray:
        """The plant states x[k] (the first n columns of ξ)."""
        return self.xi[:, : self.n_x]

    @property
    def y(self) -> np.ndarray:
        """The compensator states y[k]."""
        return self.xi[:, self.n_x :]

    def __repr__(self) -> str:
        act = ", ".join(f"{a.name} {a.side} {a.value:g}" for a in self.active) or "none"
        return (
            f"<Plan: {self.steps} steps of h = {self.h:g} s ({self.spec.resolved_basis} basis, {self.spec.cost} cost "
            f"{self.cost:.6g}), active bounds: {act}, F_h residual {self.residual_max:.2g}>"
        )


def plan_spec(
    start: Sequence[float],
    goal: Sequence[float],
    steps: int,
    **options: object,
) -> PlanSpec:
    """A :class:`PlanSpec` from Python values; ``bounds`` may be a mapping
    ``name → (lower, upper)`` (None for no bound on a side)."""
    bounds = options.pop("bounds", None) or ()
    if isinstance(bounds, Mapping):
        bounds = tuple(
            Bound(str(k), -math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))
            for k, (lo, hi) in bounds.items()
        )
    tup = {k: (None if v is None else tuple(float(c) for c in v)) for k, v in options.items() if k in _VECTORS}
    rest = {k: v for k, v in options.items() if k not in _VECTORS}
    return PlanSpec(
        tuple(float(c) for c in start), tuple(float(c) for c in goal), steps, bounds=tuple(bounds), **tup, **rest
    )


_VECTORS = ("weights", "start_input", "goal_input", "compensator_guess")


class _Problem:
    """The planning problem on one model: names, signals and their Jacobians."""

    def __init__(self, model: DiscreteModel, spec: PlanSpec) -> None:
        vc = model.certificate
        self.model, self.spec = model, spec
        self.n_x = vc.system.n
        self.r = len(vc.certificate.compensator_states)
        self.names = {
            "x": tuple(str(s) for s in vc.system.states),
            "y": tuple(str(s) for s in vc.certificate.compensator_states),
            "u": tuple(str(s) for s in vc.system.inputs),
            "v": tuple(str(s) for s in vc.v),
        }
        self.par = parametrize(model.linear.structure, spec.steps, goal_input=spec.goal_input is not None)
        self.G = cost_matrix(
            self.par, spec.cost, model.h, None if spec.weights is None else np.asarray(spec.weights, dtype=float)
        )
        self.signal_of = {}  # name → (kind, column)
        for kind in ("x", "y", "u", "v"):
            for j, nm in enumerate(self.names[kind]):
                self.signal_of[nm] = (kind, j)
        for b in spec.bounds:
            if b.name not in self.signal_of:
                raise ConfigError(
                    f"plan bound on {b.name!r}: not a state, compensator state, input or new input "
                    f"(known: {', '.join(self.signal_of)})"
                )
        self._psi_jac: VectorFunction | None = None

    # -- boundary ----------------------------------------------------------------------
    def ends(self, y0: np.ndarray, yN: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, g = self.spec, self.n_x
        xi0 = np.concatenate([np.asarray(s.start[:g]), y0])
        xiN = np.concatenate([np.asarray(s.goal[:g]), yN])
        return xi0, xiN

    def family(self, xi0: np.ndarray, xiN: np.ndarray) -> AffineFamily:
        s = self.spec
        with np.errstate(all="ignore"):
            z0, zN = self.model.phi(xi0), self.model.phi(xiN)
        if not (np.isfinite(z0).all() and np.isfinite(zN).all()):
            raise ChartError(
                "Φ is not finite at the start or the goal", state=xi0 if not np.isfinite(z0).all() else xiN
            )
        v0 = None if s.start_input is None else np.asarray(s.start_input)
        vN = None if s.goal_input is None else np.asarray(s.goal_input)
        idx, val = boundary_conditions(self.par, z0, zN, v0=v0, vN=vN)
        return affine_family(self.par, idx, val, s.resolved_basis, s.coefficients)

    # -- lifting -----------------------------------------------------------------------
    def lift(self, z: np.ndarray, xi0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ξ[k], code[k]) = Φ⁻¹(z[k]); a Newton inverse is chained from ξ[0] = ``xi0``
        sample by sample, each solve from the previous sample (as F_h steps: the
        branch is the one the model's steps follow, never a stale iterate's)."""
        inv = self.model.inverse
        if inv.method == "closed-form":
            xi, _, code = inv.solve(z, None)
            return xi, code
        xi = np.full((len(z), self.model.n_xi), np.nan)
        code = np.zeros(len(z), dtype=np.int8)
        prev = xi0
        for k in range(len(z)):
            sol, _, c = inv.solve(z[k], prev)
            xi[k], code[k] = sol, c
            if c != ChartExit.OK:
                code[k + 1 :] = c
                break
            prev = sol
        return xi, code

    def lift_near(self, z: np.ndarray, xi0: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`lift` for z close to a lifted trajectory ``near``: one batched Newton
        from ``near`` and one from the result shifted by a sample (ξ[k−1], ξ[0] = xi0);
        where both agree, each ξ[k] is the Newton solution from ξ[k−1] — what the
        sample-by-sample chain computes — else the chain itself."""
        inv = self.model.inverse
        if inv.method == "closed-form":
            return self.lift(z, xi0)
        a, ok_a, _ = inv.solve(z, near)
        if ok_a.all():
            b, ok_b, code = inv.solve(z, np.concatenate([xi0[None, :], a[:-1]]))
            if ok_b.all() and np.all(np.abs(a - b) <= 1e-12 * (1.0 + np.abs(a))):
                return b, code
        return self.lift(z, xi0)

    def boundary_factors(self) -> tuple[VectorFunction | None, list[str]]:
        """The chart-boundary factors of the certificate that depend on ξ alone
        (parameters substituted), generated, with their texts."""
        vc = self.model.certificate
        values = vc.system.parameter_values()
        xi = set(vc.xi)
        facs = [f.subs(values) for f in vc.chart_boundary]
        facs = [f for f in facs if f.free_symbols and f.free_symbols <= xi]
        if not facs:
            return None, []
        return VectorFunction([vc.xi], facs, name="chart_boundary"), [sp.sstr(f) for f in facs]

    def psi_jacobian(self) -> VectorFunction:
        """∂ψ/∂(ξ, v), generated (parameters substituted): (…, m_u·(n_ξ + m))."""
        if self._psi_jac is None:
            vc = self.model.certificate
            values = vc.system.parameter_values()
            psi = sp.Matrix([e.subs(values) for e in vc.psi])
            J = psi.jacobian(sp.Matrix([*vc.xi, *vc.v]))
            self._psi_jac = VectorFunction([vc.xi, vc.v], list(J), name="psi_jacobian")
        return self._psi_jac


def _chart_failure(prob: _Problem, xi: np.ndarray, z: np.ndarray, code: np.ndarray, what: str) -> ChartError:
    k = int(np.flatnonzero(code != ChartExit.OK)[0])
    prev = xi[k - 1] if k > 0 and np.isfinite(xi[k - 1]).all() else None
    reason = prob.model.inverse.explain(ChartExit(int(code[k])), z[k], prev)
    return ChartError(
        f"the {what} leaves the chart of Φ⁻¹: {reason}",
        step=k,
        time=k * prob.model.h,
        state=xi[k] if np.isfinite(xi[k]).all() else (prev if prev is not None else z[k]),
        code=ChartExit(int(code[k])),
    )


def _optimal_ends(prob: _Problem, guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """y[0], y[N] minimising the unconstrained cost (BFGS; each value an exact solve)."""
    r = prob.r

    def J(yy: np.ndarray) -> float:
        try:
            fam = prob.family(*prob.ends(yy[:r], yy[r:]))
            eta = fam.eta(minimise(prob.G, fam))
        except (ChartError, ConfigError):
            return 1e300
        val = float(np.sum((prob.G @ eta) ** 2))
        return val if math.isfinite(val) else 1e300

    from scipy.optimize import minimize  # imported on use: a run that plans nothing does not pay for it

    x0 = np.concatenate([guess, guess])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = minimize(J, x0, method="BFGS", options={"gtol": 1e-10, "maxiter": 200})
    return res.x[:r], res.x[r:]


def plan(
    model: DiscreteModel,
    start: Sequence[float] | PlanSpec,
    goal: Sequence[float] | None = None,
    steps: int | None = None,
    *,
    progress: Callable[[str], None] | None = None,
    **options: object,
) -> Plan:
    """A point-to-point plan of the discrete model from ``start`` to ``goal`` in ``steps``
    samples (or from a :class:`PlanSpec`); options as :class:`PlanSpec`'s fields.

    Raises :class:`ChartError` (with the step) where the plan would leave the chart of Φ⁻¹
    or ψ, :class:`PlanError` where the bounds cannot be met, :class:`ConfigError` for
    inconsistent input.
    """
    t_start = time.perf_counter()
    if model.n_z != model.n_xi:
        raise ConfigError(
            f"plan: {model.certificate.system.name} has states on a manifold; planning on manifold models is not supported yet"
        )
    if isinstance(start, PlanSpec):
        spec = start
    else:
        if goal is None or steps is None:
            raise ConfigError("plan needs start, goal and steps (or a PlanSpec)")
        spec = plan_spec(start, goal, steps, **options)
    prob = _Problem(model, spec)
    n_x, r, n_xi = prob.n_x, prob.r, model.n_xi
    for key in ("start", "goal"):
        val = getattr(spec, key)
        if len(val) not in (n_x, n_xi):
            raise ConfigError(f"plan {key} has {len(val)} entries; expected {n_x} (x) or {n_xi} (x, y)")
    for key, size in (("start_input", model.n_v), ("goal_input", model.n_v)):
        val = getattr(spec, key)
        if val is not None and len(val) != size:
            raise ConfigError(f"plan {key} has {len(val)} entries; expected {size} (the new inputs v)")
    given = len(spec.start) == n_xi and len(spec.goal) == n_xi
    if r and not given:
        if progress:
            progress("choosing the compensator states at the ends (outer search)")
        g = np.asarray(spec.compensator_guess if spec.compensator_guess is not None else np.zeros(r), dtype=float)
        if len(g) != r:
            raise ConfigError(f"plan compensator_guess has {len(g)} entries; expected {r}")
        y0 = np.asarray(spec.start[n_x:]) if len(spec.start) == n_xi else None
        yN = np.asarray(spec.goal[n_x:]) if len(spec.goal) == n_xi else None
        if y0 is None or yN is None:
            o0, oN = _optimal_ends(prob, g)
            y0 = o0 if y0 is None else y0
            yN = oN if yN is None else yN
    else:
        y0, yN = np.asarray(spec.start[n_x:], dtype=float), np.asarray(spec.goal[n_x:], dtype=float)
    xi0, xiN = prob.ends(np.asarray(y0, dtype=float), np.asarray(yN, dtype=float))
    fam = prob.family(xi0, xiN)
    w = minimise(prob.G, fam)
    cost_free = float(np.sum((prob.G @ fam.eta(w)) ** 2))
    eta = fam.eta(w)
    z = prob.par.states(eta)
    if progress:
        progress(f"least squares solved ({fam.dof} decisions); lifting {len(z)} samples through Φ⁻¹")
    xi, code = prob.lift(z, xi0)
    solver, iterations = "least squares", 0
    if spec.bounds and fam.dof == 0:
        solver = "unique (no free decisions: the bounds are only checked)"
    elif spec.bounds:
        if fam.dof > MAX_BOUNDED_DECISIONS:
            raise ConfigError(
                f"a bounded plan with {fam.dof} decisions is beyond the dense SLSQP solver "
                f"(at most {MAX_BOUNDED_DECISIONS}): use basis = 'bspline' (the default with bounds) "
                "or fewer coefficients"
            )
        if (code != ChartExit.OK).any():
            raise _chart_failure(prob, xi, z, code, "unconstrained plan (the start of the bounded solve)")
        w, xi, solver, iterations = _bounded(prob, fam, w, xi, xi0, progress)
        eta = fam.eta(w)
        z = prob.par.states(eta)
        xi, code = prob.lift(z, xi0)
    if (code != ChartExit.OK).any():
        raise _chart_failure(prob, xi, z, code, "plan")
    return _finish(prob, spec, fam, w, eta, z, xi, xi0, xiN, cost_free, solver, iterations, t_start)


def _signals(prob: _Problem, xi: np.ndarray, v: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
    out = {}
    for nm, (kind, j) in prob.signal_of.items():
        if kind == "x":
            out[nm] = xi[:, j]
        elif kind == "y":
            out[nm] = xi[:, prob.n_x + j]
        elif kind == "u":
            out[nm] = u[:, j]
        else:
            out[nm] = v[:, j]
    return out


def _bounded(
    prob: _Problem,
    fam: AffineFamily,
    w0: np.ndarray,
    xi_start: np.ndarray,
    xi0: np.ndarray,
    progress: Callable[[str], None] | None,
) -> tuple[np.ndarray, np.ndarray, str, int]:
    """w meeting the bounds with least cost (SLSQP from the unconstrained optimum w0)."""
    import scipy.linalg as sla
    from scipy.optimize import minimize

    model, par, N = prob.model, prob.par, prob.par.steps
    P = fam.P
    dof = fam.dof
    ZP = np.asarray((par.Z @ P).toarray() if hasattr(par.Z @ P, "toarray") else par.Z @ P)
    VP = np.asarray((par.V @ P).toarray() if hasattr(par.V @ P, "toarray") else par.V @ P)
    VP = VP[: N * par.m]
    # whitened decisions q = R w (GP = QR): the cost is ‖q + Qᵀg₀‖² + const, perfectly
    # conditioned, where in w it is as ill-conditioned as the κ-th differences of η
    GPd = G_P = prob.G @ P
    GPd = np.asarray(G_P.toarray() if hasattr(G_P, "toarray") else G_P)
    if GPd.shape[0] < dof:
        raise ConfigError("the planning cost does not determine every decision (fewer cost rows than decisions)")
    scale = float(np.abs(GPd).max()) or 1.0
    _, R = np.linalg.qr(GPd / scale, mode="reduced")
    if np.abs(np.diag(R)).min(initial=1.0) < 1e-13 * np.abs(np.diag(R)).max(initial=1.0):
        raise ConfigError("the planning cost does not determine every decision (singular least squares)")
    Rinv = sla.solve_triangular(R, np.eye(dof))
    ZP = ZP @ Rinv
    VP = VP @ Rinv
    q0 = R @ w0
    GP = GPd / scale @ Rinv  # orthonormal columns
    g0 = prob.G @ fam.eta0 / scale
    fscale = float(np.sum((GP @ q0 + g0) ** 2)) or 1.0
    state = {"xi": xi_start, "evals": 0}
    n_xi, m_u = model.n_xi, model.n_u

    ZP = ZP.reshape(N + 1, par.n, dof)
    VP = VP.reshape(N, par.m, dof)

    def evaluate(q: np.ndarray, need_jac: bool):
        eta = fam.eta(Rinv @ q)
        z = par.states(eta)
        v = par.inputs(eta)[:N]
        # as the sample-by-sample chain of F_h steps (a batch warm-started from the last
        # iterate alone could land on another branch of Φ⁻¹ and make the constraints jump)
        xi, code = prob.lift_near(z, xi0, state["xi"])
        ok = code == ChartExit.OK
        if ok.all():
            state["xi"] = xi
        u, _, _ = model.feedback_masked(xi[:N], v)
        vals, jacs = [], []
        if need_jac:
            with np.errstate(all="ignore"):
                Dinv = np.linalg.inv(np.where(np.isfinite(xi)[..., None], model.jacobian(np.nan_to_num(xi)), np.nan))
            dxi = np.einsum("kab,kbw->kaw", Dinv, ZP)  # (N+1, n_ξ, dof)
            Jpsi = prob.psi_jacobian()(np.nan_to_num(xi[:N]), v).reshape(N, m_u, n_xi + par.m)
            du = np.einsum("kai,kiw->kaw", Jpsi[:, :, :n_xi], dxi[:N]) + np.einsum(
                "kaj,kjw->kaw", Jpsi[:, :, n_xi:], VP
            )
        sig = _signals(prob, xi, v, u)
        for b in prob.spec.bounds:
            kind, j = prob.signal_of[b.name]
            s = sig[b.name]
            if need_jac:
                if kind == "x":
                    d = dxi[:, j]
                elif kind == "y":
                    d = dxi[:, prob.n_x + j]
                else:
                    d = du[:, j] if kind == "u" else VP[:, j]
            for val, sign in ((b.lower, 1.0), (b.upper, -1.0)):
                if not math.isfinite(val):
                    continue
                c = sign * (s - val)
                vals.append(np.where(np.isfinite(c), c, OFF_CHART))
                if need_jac:
                    jacs.append(np.where(np.isfinite(d), sign * d, 0.0))
        cv = np.concatenate(vals)
        return (cv, np.concatenate(jacs)) if need_jac else (cv, None)

    cache: dict[bytes, tuple] = {}

    def cons(w):
        key = w.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = evaluate(w, True)
            state["evals"] += 1
            if progress and state["evals"] % 25 == 0:
                progress(f"bounded plan: {state['evals']} constraint evaluations")
        return cache[key]

    def f(q):
        r = GP @ q + g0
        return float(r @ r) / fscale

    def df(q):
        return 2.0 * (GP.T @ (GP @ q + g0)) / fscale

    c0, _ = evaluate(q0, False)
    if (c0 >= -FEASIBILITY_TOL).all():
        return w0, state["xi"], "least squares (bounds inactive)", 0
    if progress:
        progress(f"bounded plan: SLSQP over {dof} decisions and {len(c0)} constraints")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = minimize(
            f,
            q0,
            jac=df,
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda w: cons(w)[0], "jac": lambda w: cons(w)[1]}],
            options={"maxiter": 200, "ftol": 1e-9},
        )
    w = Rinv @ res.x
    c, _ = evaluate(res.x, False)
    worst = _violations(prob, c)
    if worst:
        raise PlanError(
            f"the bounds cannot be met in {N} steps (SLSQP: {res.message}); most violated: {worst}; "
            "try a longer horizon, looser bounds or another basis"
        )
    return w, state["xi"], f"SLSQP ({res.message})", int(res.nit)


def _violations(prob: _Problem, c: np.ndarray) -> str:
    """The most violated bound as text, or "" when all are met to FEASIBILITY_TOL."""
    pos = 0
    worst, text = 0.0, ""
    for b in prob.spec.bounds:
        count = prob.par.steps + (1 if prob.signal_of[b.name][0] in "xy" else 0)
        for side, val in (("lower", b.lower), ("upper", b.upper)):
            if not math.isfinite(val):
                continue
            seg = c[pos : pos + count]
            pos += count
            tol = FEASIBILITY_TOL * (1 + abs(val))
            k = int(np.argmin(seg))
            if seg[k] <= OFF_CHART:
                return f"the optimizer's last iterate leaves the chart of Φ⁻¹ or ψ at step {k}"
            if seg[k] < -tol and -seg[k] > worst:
                worst = -seg[k]
                text = f"{b.name} {'≥' if side == 'lower' else '≤'} {val:g} by {-seg[k]:.3g} at step {k}"
    return text


def _check_chart_boundary(prob: _Problem, xi: np.ndarray) -> None:
    """A ChartError where a chart-boundary factor vanishes at a sample or changes sign
    between two (the sampled path crossed the boundary between them)."""
    fn, texts = prob.boundary_factors()
    if fn is None:
        return
    f = fn(xi)
    scale = 1.0 + np.abs(f).max(axis=0)
    zero = np.abs(f) <= 1e-10 * scale
    flip = np.zeros_like(zero)
    flip[1:] = np.sign(f[1:]) * np.sign(f[:-1]) < 0
    bad = zero | flip
    if bad.any():
        k, j = (int(c[0]) for c in np.nonzero(bad))
        how = "vanishes" if zero[k, j] else f"changes sign between steps {k - 1} and {k}"
        raise ChartError(
            f"the plan reaches the chart boundary: {texts[j]} {how}",
            step=k,
            time=k * prob.model.h,
            state=xi[k],
            code=ChartExit.SINGULAR_INVERSE,
        )


def _worst_bound(prob: _Problem, sig: dict[str, np.ndarray]) -> str:
    """The most violated bound (beyond FEASIBILITY_TOL) as text, or ""."""
    worst, text = 0.0, ""
    for b in prob.spec.bounds:
        s = sig[b.name]
        for side, val in (("lower", b.lower), ("upper", b.upper)):
            if not math.isfinite(val):
                continue
            slack = (s - val) if side == "lower" else (val - s)
            k = int(np.argmin(slack))
            if slack[k] < -FEASIBILITY_TOL * (1 + abs(val)) and -slack[k] > worst:
                worst = -slack[k]
                text = f"{b.name} {'≥' if side == 'lower' else '≤'} {val:g} missed by {worst:.3g} at step {k}"
    return text


def _finish(prob, spec, fam, w, eta, z, xi, xi0, xiN, cost_free, solver, iterations, t_start) -> Plan:
    model, par, N = prob.model, prob.par, prob.par.steps
    v_all = par.inputs(eta)
    v, v_goal = v_all[:N], (v_all[N] if spec.goal_input is not None else None)
    u, ok, code = model.feedback_masked(xi[:N], v)
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        reason = model.feedback_reasons(code, xi[:N], v)[k]
        raise ChartError(
            f"the plan's feedback ψ leaves the chart: {reason}",
            step=k,
            time=k * model.h,
            state=xi[k],
            code=ChartExit(int(code[k])),
        )
    _check_chart_boundary(prob, xi)
    err0 = float(np.abs(xi[0] - xi0).max() / (1 + np.abs(xi0).max()))
    errN = float(np.abs(xi[-1] - xiN).max() / (1 + np.abs(xiN).max()))
    if max(err0, errN) > BOUNDARY_TOL:
        which = "start" if err0 > BOUNDARY_TOL else "goal"
        raise ChartError(
            f"Φ⁻¹(Φ(ξ)) ≠ ξ at the {which}: it is not on the branch of the inverse through the operating point "
            f"(relative error {max(err0, errN):.3g})",
            step=0 if which == "start" else N,
            time=0.0 if which == "start" else N * model.h,
            state=xi0 if which == "start" else xiN,
        )
    nxt, okn, _ = model.step_masked(xi[:N], v)
    resid = np.linalg.norm(nxt - xi[1:], axis=1) / (1 + np.linalg.norm(xi[1:], axis=1))
    residual = float(resid.max()) if okn.all() else math.inf
    cost = float(np.sum((prob.G @ eta) ** 2))
    sig = _signals(prob, xi, v, u)
    active, violation = [], 0.0
    for b in spec.bounds:
        s = sig[b.name]
        for side, val in (("lower", b.lower), ("upper", b.upper)):
            if not math.isfinite(val):
                continue
            slack = (s - val) if side == "lower" else (val - s)
            violation = max(violation, float(max(0.0, -slack.min())))
            hits = np.flatnonzero(slack <= ACTIVE_TOL * (1 + abs(val)))
            if len(hits):
                active.append(ActiveBound(b.name, side, val, tuple(int(k) for k in hits)))
    worst = _worst_bound(prob, sig)
    if worst:
        raise PlanError(f"the plan violates its bounds ({solver}): {worst}; try a longer horizon or looser bounds")
    return Plan(
        spec=spec,
        h=model.h,
        t=model.h * np.arange(N + 1),
        xi=xi,
        z=z,
        v=v,
        u=u,
        eta=z @ model.linear.structure.L.T,
        flat=model.flat_outputs(xi),
        v_goal=v_goal,
        cost=cost,
        cost_unconstrained=cost_free,
        active=tuple(active),
        bound_violation_max=violation,
        residual_max=residual,
        boundary_error=(err0, errN),
        solver=solver,
        iterations=iterations,
        dof=fam.dof,
        names=prob.names,
        seconds=time.perf_counter() - t_start,
    )
