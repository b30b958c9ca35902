"""Discrete-time systems produced from a continuous model by a named scheme.

For a vector field q' = X(q, w) (the original x' = f(x, u) or the extended
ξ' = F(ξ, v) of a verified certificate) and a step h (number or positive symbol):

    euler:  q⁺ = q + h X(q, w)                                        (explicit Euler)
    rk4:    q⁺ = q + h/6 (k₁ + 2k₂ + 2k₃ + k₄),  k₁ = X(q, w), k₂ = X(q + h/2 k₁, w),
            k₃ = X(q + h/2 k₂, w),  k₄ = X(q + h k₃, w)                (w held over the step)
    flat:   ξ⁺ = F_h(ξ, v) = Φ⁻¹(A_h Φ(ξ) + B_h v)                    (the lifted scheme, any map)

The symbolic F_h uses the closed-form Φ⁻¹ on the branch through the operating point
(:func:`flatdisc.scheme.inverse.solve_closed_form`); the numerics of every scheme apply
the chain rule stage by stage, so RK4 never differentiates its (large) composed map:
DF_h(ξ, v) = DΦ(ξ⁺)⁻¹ [A_h DΦ(ξ) | B_h].
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import sympy as sp

from ..certificate.verify import VerifiedCertificate, verify
from ..config import Problem
from ..errors import ConfigError, RefusalError
from ..maps import DiscretizationMap
from ..maps.names import scheme_name
from ..model.display import shown_text
from ..model.expressions import as_expr
from ..model.system import ContinuousSystem
from ..scheme.inverse import ClosedForm, solve_closed_form
from ..scheme.linear_scheme import discretize_linear
from .discrete import DiscreteSystem, Evaluator, symbolic_evaluator
from .generic import Backend
from .loader import OriginalProblem
from .symbolic_linear import symbolic_flat_output_rows, symbolic_linear_scheme

SCHEMES = ("euler", "rk4", "flat")
SYSTEMS = ("original", "extended")

MAX_PRINTED_OPS = 4000
MAX_INVERSE_OPS = 400


def _step_value(h: sp.Expr, values: Mapping[sp.Symbol, sp.Expr]) -> sp.Expr:
    return as_expr(h).subs(dict(values))


def euler_system(
    states: Sequence[sp.Symbol],
    inputs: Sequence[sp.Symbol],
    field: Sequence[sp.Expr],
    h: sp.Expr,
    parameters: Mapping[sp.Symbol, float | None],
    *,
    name: str,
    label: str,
    operating_point: tuple[float, ...] | None = None,
) -> DiscreteSystem:
    """q⁺ = q + h X(q, w)."""
    exprs = tuple(q + h * e for q, e in zip(states, field, strict=True))
    return DiscreteSystem(
        tuple(states), tuple(inputs), exprs, dict(parameters), name=name, scheme=label, operating_point=operating_point
    )


def rk4_system(
    states: Sequence[sp.Symbol],
    inputs: Sequence[sp.Symbol],
    field: Sequence[sp.Expr],
    h: sp.Expr,
    parameters: Mapping[sp.Symbol, float | None],
    *,
    name: str,
    label: str,
    operating_point: tuple[float, ...] | None = None,
) -> DiscreteSystem:
    """Classical RK4 with the input held over the step; numerics by the chain rule."""
    states, inputs, field = tuple(states), tuple(inputs), tuple(field)
    n = len(states)
    hs = as_expr(h)

    def factory(values: Mapping[sp.Symbol, sp.Expr], backend: Backend) -> Evaluator:
        X = symbolic_evaluator(states, inputs, field, values, backend)
        hv = backend.number(_step_value(hs, values))
        eye = backend.asarray(np.hstack([np.eye(n), np.zeros((n, len(inputs)))]))
        e_u = backend.asarray(np.hstack([np.zeros((len(inputs), n)), np.eye(len(inputs))]))

        def stage(q, Q, u):
            k, J = X(q, u)
            return k, J[:, :n] @ Q + J[:, n:] @ e_u

        def evaluate(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            k1, K1 = stage(x, eye, u)
            k2, K2 = stage(x + hv / 2 * k1, eye + hv / 2 * K1, u)
            k3, K3 = stage(x + hv / 2 * k2, eye + hv / 2 * K2, u)
            k4, K4 = stage(x + hv * k3, eye + hv * K3, u)
            return x + hv / 6 * (k1 + 2 * k2 + 2 * k3 + k4), eye + hv / 6 * (K1 + 2 * K2 + 2 * K3 + K4)

        return evaluate

    return DiscreteSystem(
        states,
        inputs,
        None,
        dict(parameters),
        name=name,
        scheme=label,
        operating_point=operating_point,
        factory=factory,
    )


def flat_system(
    vc: VerifiedCertificate,
    dmap: DiscretizationMap,
    h: sp.Expr,
    *,
    name: str,
    operating_point: Sequence[float] | None,
) -> DiscreteSystem:
    """ξ⁺ = Φ⁻¹(A_h Φ(ξ) + B_h v) with A_h, B_h exact in h, Φ⁻¹ in closed form when SymPy has one."""
    system = vc.system
    xi = tuple(vc.xi)
    n = len(xi)
    op = None
    if operating_point is not None:
        op = tuple(float(p) for p in operating_point)
        if len(op) == system.n:
            op = op + (0.0,) * (n - system.n)
    z = sp.symbols(f"z1:{n + 1}", real=True)
    closed = solve_closed_form(vc.phi, xi, z, op)
    return lifted_system(
        xi, tuple(vc.v), vc.phi, vc.A, vc.B, system.parameters, dmap, h, closed, name=name, operating_point=op
    )


def lifted_system(
    xi: Sequence[sp.Symbol],
    v: Sequence[sp.Symbol],
    phi_exprs: Sequence[sp.Expr],
    A: sp.Matrix,
    B: sp.Matrix,
    parameters: Mapping[sp.Symbol, float | None],
    dmap: DiscretizationMap,
    h: sp.Expr,
    closed: ClosedForm | None,
    *,
    name: str,
    operating_point: tuple[float, ...] | None,
) -> DiscreteSystem:
    """ξ⁺ = Φ⁻¹(A_h Φ(ξ) + B_h v) for a square Φ: Rⁿ → Rⁿ (the certificate's, or Φ∘C in a
    chart of the state manifold) with the closed-form Φ⁻¹ ``closed`` (expressions in
    z1…zn) or, where it is None, Newton's method from the current state."""
    xi, v = tuple(xi), tuple(v)
    n = len(xi)
    op = operating_point
    params = dict(parameters)
    if isinstance(h, sp.Symbol):
        params[h] = None
    try:
        Ah, Bh = symbolic_linear_scheme(A, B, h, dmap)
    except ConfigError:
        Ah = Bh = None
    z = sp.symbols(f"z1:{n + 1}", real=True)
    exprs = None
    inverse = None
    inverse_inputs = None
    known = None
    if Ah is not None:
        znext = Ah * sp.Matrix(phi_exprs) + Bh * sp.Matrix(v)
        try:
            rows, _ = symbolic_flat_output_rows(Ah, Bh)
            known = tuple(sp.expand(e) for e in rows * sp.Matrix(phi_exprs))  # simplify: seconds, same output
        except (ConfigError, ValueError, ZeroDivisionError):
            known = None
        if closed is not None:
            zsub = dict(zip(z, znext, strict=True))
            exprs = tuple(e.subs(zsub, simultaneous=True) for e in closed.solution)
            if not Ah.det() == 0 and sum(sp.count_ops(e) for e in closed.solution) <= MAX_INVERSE_OPS:
                # used only by the construction by straightening; cancel, not simplify
                # (sp.simplify of a trigonometric Φ⁻¹ can take minutes)
                # x = F_h(·, v*)⁻¹(x⁺) = Φ⁻¹(A_h⁻¹(Φ(x⁺) − B_h v*)) with v* = 0
                zprev = Ah.inv() * sp.Matrix(phi_exprs)
                inverse = tuple(
                    sp.cancel(e.subs(dict(zip(z, zprev, strict=True)), simultaneous=True)) for e in closed.solution
                )
                inverse_inputs = tuple(sp.Integer(0) for _ in v)
    phi = [as_expr(p) for p in phi_exprs]
    hs = as_expr(h)

    def factory(values: Mapping[sp.Symbol, sp.Expr], backend: Backend) -> Evaluator:
        subs = dict(values)
        hv = _step_value(hs, values)
        if Ah is not None:
            Ahn = backend.asarray(np.array(Ah.subs(subs).tolist(), dtype=object))
            Bhn = backend.asarray(np.array(Bh.subs(subs).tolist(), dtype=object))
        else:
            An, Bn = np.array(A.subs(subs), dtype=float), np.array(B.subs(subs), dtype=float)
            lin = discretize_linear(An, Bn, float(hv), dmap)
            Ahn, Bhn = backend.asarray(lin.A_h), backend.asarray(lin.B_h)
        phis = [p.subs(subs) for p in phi]
        Phi = symbolic_evaluator(xi, (), phis, {}, backend)
        inv_fn = None
        if closed is not None:
            inv_fn = sp.lambdify(z, [e.subs(subs) for e in closed.solution], modules=backend.modules(), cse=True)
        tol = 1e-14 if backend.dps is None else 10.0 ** (-backend.dps + 5)
        none = backend.asarray(np.zeros(0))
        Phi_float = symbolic_evaluator(xi, (), phis, {}) if backend.dps is not None and inv_fn is None else None

        def phi_inverse(zn: np.ndarray, guess: np.ndarray) -> np.ndarray:
            if inv_fn is not None:
                with np.errstate(all="ignore"):
                    out = list(inv_fn(*zn))
                real = []
                for e in out:
                    im = getattr(e, "imag", 0)
                    if abs(im) > 1e-12 * (1 + abs(e)):
                        raise RefusalError("the closed-form Φ⁻¹ is complex here (outside the chart)")
                    real.append(getattr(e, "real", e))
                arr = backend.asarray(real)
                if not backend.isfinite(arr):
                    raise RefusalError("the closed-form Φ⁻¹ is not finite here (outside the chart)")
                return arr
            x = guess.copy()
            if Phi_float is not None:
                # double-precision Newton first; the extended-precision loop below then only
                # polishes (quadratic convergence: two or three steps instead of many)
                try:
                    xf = _float_newton(Phi_float, np.array(zn, dtype=float), np.array(guess, dtype=float))
                except (np.linalg.LinAlgError, FloatingPointError, ValueError, TypeError):
                    xf = None
                if xf is not None:
                    x = backend.asarray(xf)
            for _ in range(60):
                val, J = Phi(x, none)
                r = val - zn
                if backend.maxabs(r) < tol * (1 + backend.maxabs(zn)):
                    return x
                x = x - backend.solve(J, r)
            raise RefusalError("Newton's method for Φ⁻¹ did not converge")

        def evaluate(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            zx, Dx = Phi(x, none)
            xn = phi_inverse(Ahn @ zx + Bhn @ u, x)
            _, Dn = Phi(xn, none)
            J = backend.solve(Dn, np.hstack([Ahn @ Dx, Bhn]))
            return xn, J

        return evaluate

    label = f"flat, {scheme_name(dmap)}"
    return DiscreteSystem(
        xi,
        v,
        exprs,
        params,
        name=name,
        scheme=label,
        operating_point=op,
        factory=factory,
        inverse=inverse,
        inverse_inputs=inverse_inputs,
        known_flat_output=known,
    )


def _float_newton(Phi: Evaluator, zn: np.ndarray, x: np.ndarray) -> np.ndarray | None:
    """Φ(x) = zn by Newton's method in double precision, or None where it does not converge."""
    none = np.zeros(0)
    for _ in range(40):
        val, J = Phi(x, none)
        r = val - zn
        if not np.isfinite(r).all():
            return None
        if np.abs(r).max() < 1e-13 * (1 + np.abs(zn).max()):
            return x
        x = x - np.linalg.solve(J, r)
    return None


def discretize_problem(
    problem: Problem | OriginalProblem,
    scheme: str = "flat",
    *,
    system: str | None = None,
    vc: VerifiedCertificate | None = None,
) -> DiscreteSystem:
    """The discrete system of a continuous problem under ``scheme`` ("euler", "rk4", "flat").

    ``system`` chooses the vector field for euler/rk4: "original" (x' = f(x, u)) or
    "extended" (ξ' = F(ξ, v) of the certificate, the default). The flat scheme always
    discretizes the extended system through Φ.
    """
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r} (use {', '.join(SCHEMES)})")
    which = system or "extended"
    if which not in SYSTEMS:
        raise ConfigError(f"unknown system {which!r} (use original or extended)")
    h = problem.h
    params: dict[sp.Symbol, float | None] = dict(problem.system.parameters)
    if isinstance(h, sp.Symbol):
        params[h] = None
    hs = h if isinstance(h, sp.Symbol) else sp.Rational(repr(float(h)))
    cs: ContinuousSystem = problem.system
    op = cs.operating_point
    if scheme == "flat" or which == "extended":
        if not isinstance(problem, Problem):
            raise ConfigError(f"{problem.source}: the {scheme} scheme of the {which} system needs a certificate")
        vc = vc or verify(cs, problem.certificate)
    if scheme == "flat":
        return flat_system(vc, problem.map, hs, name=problem.name, operating_point=op)  # type: ignore[arg-type]
    if which == "original":
        states, inputs, field = cs.states, cs.inputs, cs.dynamics
        point = tuple(op[: cs.n]) if op is not None else None
    else:
        states, inputs, field = vc.xi, vc.v, vc.F  # type: ignore[union-attr]
        point = None
        if op is not None:
            point = tuple(op) + (0.0,) * (len(states) - len(op))
    label = f"{scheme} of the {which} system"
    build = euler_system if scheme == "euler" else rk4_system
    return build(states, inputs, field, hs, params, name=problem.name, label=label, operating_point=point)


def printable_map(system: DiscreteSystem) -> list[str] | None:
    """The map as text when it is small enough to print."""
    if system.map is None:
        return None
    if sum(sp.count_ops(e) for e in system.map) > MAX_PRINTED_OPS:
        return None
    return [shown_text(e, system.parameters) for e in system.map]  # numeric parameters by their values
