"""The schemes of a model with manifold states, as maps the difference-flatness test can take.

For ξ ∈ M ⊂ R^N (dim M = d < N) a scheme is a map S(ξ, v) of the ambient coordinates.

* A scheme that keeps M — the flat scheme F_h (Φ⁻¹ lands on M) and Lie–Euler
  (R·exp(hω̂), the great circle) — is analysed **in a local chart** ξ = C(η) centred at
  the operating point (:mod:`flatdisc.analysis.chart`): η⁺ = C⁻¹(S(C(η), v)), a map of Rᵈ.
  The flat scheme in the chart is built directly from Φ∘C: Rᵈ → Rᵈ (square), with the
  closed-form inverse C⁻¹∘Φ⁻¹ where the certificate gives Φ⁻¹, else Newton's method on Φ∘C.
* A scheme that leaves M — explicit Euler and RK4 in ambient coordinates — has no
  pull-back to a chart of M (C⁻¹ of a point off M would silently add a projection that the
  scheme does not make). It is analysed **in ambient coordinates as it is**: the map
  of R^N that is actually iterated, with the measured defect of one step reported
  ("leaves the manifold"). Its verdict concerns that map of R^N, not a scheme on M.

The coordinates follow the scheme's kind, not the step size: flat and Lie–Euler keep M
by construction, explicit Euler and RK4 leave it by O(h^{p+1}) per step (RK4's defect at
a small h can fall below any fixed threshold, and C⁻¹ of such a point is still a
projection the scheme does not make). The defect is measured every time and reported:
the largest ‖RᵀR − I‖_F or |‖q‖ − 1| of S(C(η), v) over random points of the chart and
random inputs (~1e-16 for flat and Lie–Euler).
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..maps import DiscretizationMap
from ..model.expressions import as_expr
from ..model.manifold import Manifold, StateSpace, hat
from ..scheme.closed_form import ClosedForm, given_closed_form
from .chart import Chart, exp_step_exprs, state_chart
from .discrete import DiscreteSystem, Evaluator, symbolic_evaluator
from .generic import FLOAT, Backend, rational_point, sample_parameters
from .schemes import lifted_system

#: the schemes that keep the manifold by construction (analysed in the chart)
KEEPING = ("flat", "lie-euler")
#: a one-step defect above this is reported as leaving the manifold (rounding: ~2e-16)
LEAVES_TOL = 4e-15  # 16 ulp of 1
#: random points of the chart at which the one-step defect is measured
DEFECT_POINTS = 8
#: the pulled-back symbolic map is kept (for printing) only below this many operations
MAX_CHART_MAP_OPS = 3000


@dataclass(frozen=True)
class ManifoldInfo:
    """How a scheme of a manifold model was analysed: ``coordinates`` "chart" or
    "ambient", the chart's name (or None), the measured one-step defect and whether the
    scheme leaves M."""

    coordinates: str
    chart: str | None
    chart_short: str | None
    defect: float | None  # None: not measured (F_h with Newton's Φ⁻¹ in the chart: on M exactly)
    leaves_manifold: bool
    ambient_dim: int
    manifold_dim: int
    note: str

    def as_dict(self) -> dict[str, object]:
        return {
            "coordinates": self.coordinates,
            "chart": self.chart,
            "one_step_defect": self.defect,
            "leaves_manifold": self.leaves_manifold,
            "ambient_states": self.ambient_dim,
            "manifold_dimension": self.manifold_dim,
            "note": self.note,
        }


def lie_euler_system(
    states: Sequence[sp.Symbol],
    inputs: Sequence[sp.Symbol],
    field: Sequence[sp.Expr],
    manifolds: Sequence[Manifold],
    h: sp.Expr,
    parameters: Mapping[sp.Symbol, float | None],
    *,
    name: str,
    label: str,
    operating_point: tuple[float, ...] | None = None,
) -> DiscreteSystem:
    """Lie–Euler of q' = X(q, w) in ambient coordinates (:func:`~flatdisc.analysis.chart.exp_step_exprs`).

    The numerics apply the chain rule through the two stages (q, w) ↦ (q, X(q, w)) ↦
    exp-step(q, X; h), the second differentiated with X as free symbols: differentiating the
    composed expressions (Rodrigues' formula of RᵀX) costs seconds for one SO(3) block."""
    states, inputs, field = tuple(states), tuple(inputs), tuple(field)
    exprs = exp_step_exprs(states, manifolds, field, h)
    n, m = len(states), len(inputs)
    index = {q: i for i, q in enumerate(states)}
    blocks = [(b, [index[q] for q in b.states]) for b in manifolds]

    def factory(values: Mapping[sp.Symbol, sp.Expr], backend: Backend) -> Evaluator:
        X = symbolic_evaluator(states, inputs, field, values, backend)
        hv = backend.number(as_expr(h).subs(dict(values)))
        stages = [_block_stages(b, as_expr(h).subs(dict(values)), backend) for b, _ in blocks]
        lift = backend.asarray(np.hstack([np.eye(n), np.zeros((n, m))]))

        def evaluate(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            Fv, DF = X(x, u)
            xn = x + hv * Fv
            J = lift + hv * DF
            for (_b, idx), stage in zip(blocks, stages, strict=True):
                xn[idx], J[idx] = stage(x[idx], Fv[idx], lift[idx], DF[idx])
            return xn, J

        return evaluate

    return DiscreteSystem(
        states,
        inputs,
        exprs,
        dict(parameters),
        name=name,
        scheme=label,
        operating_point=operating_point,
        factory=factory,
    )


def pull_back(ds: DiscreteSystem, chart: Chart, *, label: str) -> DiscreteSystem:
    """η⁺ = C⁻¹(S(C(η), v)) for an ambient map S = ``ds`` that keeps M. The numerics apply
    the chain rule, DC⁻¹(ξ⁺)·[D_ξS·DC | D_vS], so S's own (possibly structured) evaluator
    is used as it is; the symbolic map is kept where S has one of moderate size."""
    if tuple(ds.states) != chart.ambient:
        raise ValueError("the chart's ambient coordinates are not the scheme's states")
    N = chart.N
    eta = chart.coords
    exprs = None
    if ds.map is not None and sum(sp.count_ops(e) for e in ds.map) <= MAX_CHART_MAP_OPS:
        sub = chart.substitution
        inv = [sp.Matrix([e]) for e in chart.inverse]
        comp = tuple(
            e[0].subs(
                dict(zip(chart.ambient, [m.subs(sub, simultaneous=True) for m in ds.map], strict=True)),
                simultaneous=True,
            )
            for e in inv
        )
        if sum(sp.count_ops(e) for e in comp) <= MAX_CHART_MAP_OPS:
            exprs = comp

    def factory(values: Mapping[sp.Symbol, sp.Expr], backend: Backend) -> Evaluator:
        S = ds.evaluator(values, backend)
        Cf = _jet(eta, chart.forward, backend)
        Ci = _jet(chart.ambient, chart.inverse, backend)

        def evaluate(e: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            x, DC = Cf(e)
            xn, DS = S(x, u)
            en, DI = Ci(xn)
            return en, DI @ np.hstack([DS[:, :N] @ DC, DS[:, N:]])

        return evaluate

    op = None
    if ds.operating_point is not None:
        op = chart.to_chart(ds.operating_point[:N])
    known = None
    if ds.known_flat_output is not None:
        known = tuple(e.subs(chart.substitution, simultaneous=True) for e in ds.known_flat_output)
    return DiscreteSystem(
        eta,
        ds.inputs,
        exprs,
        dict(ds.parameters),
        name=ds.name,
        scheme=label,
        operating_point=op,
        factory=factory,
        known_flat_output=known,
    )


def _block_stages(block: Manifold, h: sp.Expr, backend: Backend):
    """(q, X_q, Dq, DX_q) ↦ (q⁺, Dq⁺) for one block of the exponential step, by the chain
    rule through small stages: on SO(3) (R, X_R) ↦ ω = vee(skew(RᵀX_R)) ↦ E = exp(hω̂)
    (Rodrigues' formula, a function of 3 variables) and R⁺ = R·E, dR⁺ = dR·E + R·dE; on a
    sphere the great-circle formula as a function of (q, X_q)."""
    k = block.ambient_dim
    q = sp.symbols(f"q1:{k + 1}", real=True)
    Fq = sp.symbols(f"f1:{k + 1}", real=True)
    if block.kind != "SO3":
        step = _jet([*q, *Fq], exp_step_exprs(q, [Manifold(block.kind, q)], Fq, h), backend)

        def sphere(x, F, Dx, DF):
            val, D = step(np.concatenate([x, F]))
            return val, D[:, :k] @ Dx + D[:, k:] @ DF

        return sphere
    R, FR = sp.Matrix(3, 3, list(q)), sp.Matrix(3, 3, list(Fq))
    Om = R.T * FR
    omega = _jet([*q, *Fq], [(Om[2, 1] - Om[1, 2]) / 2, (Om[0, 2] - Om[2, 0]) / 2, (Om[1, 0] - Om[0, 1]) / 2], backend)
    th = sp.symbols("t1:4", real=True)
    E = exp_step_exprs(q, [Manifold("SO3", q)], list(R * hat(th)), 1)  # R·exp(θ̂), θ = hω
    expo = _jet(th, [e.subs(dict(zip(q, [1, 0, 0, 0, 1, 0, 0, 0, 1], strict=True))) for e in E], backend)

    def rotation(x, F, Dx, DF):
        w, Dw = omega(np.concatenate([x, F]))
        Ev, DE = expo(h_num * w)
        dE = DE @ (h_num * (Dw[:, :9] @ Dx + Dw[:, 9:] @ DF))  # (9, K)
        Rm, Em = x.reshape(3, 3), Ev.reshape(3, 3)
        out = (Rm @ Em).reshape(9)
        cols = [(Dx[:, c].reshape(3, 3) @ Em + Rm @ dE[:, c].reshape(3, 3)).reshape(9) for c in range(Dx.shape[1])]
        return out, np.stack(cols, axis=1)

    h_num = backend.number(h)
    return rotation


def _jet(args: Sequence[sp.Symbol], exprs: Sequence[sp.Expr], backend: Backend):
    """a ↦ (g(a), Dg(a)) for k expressions in n arguments (Dg of shape (k, n))."""
    g = sp.Matrix(list(exprs))
    k, n = len(exprs), len(args)
    fn = sp.lambdify(list(args), [*g, *g.jacobian(list(args))], modules=backend.modules(), cse=True)

    def evaluate(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(all="ignore"):
            out = backend.asarray(fn(*a))
        return out[:k], out[k:].reshape(k, n)

    return evaluate


def flat_chart_system(
    vc,
    dmap: DiscretizationMap,
    h: sp.Expr,
    chart: Chart,
    *,
    name: str,
    operating_point: Sequence[float] | None,
) -> DiscreteSystem:
    """The flat scheme in the chart: η⁺ = (Φ∘C)⁻¹(A_h Φ(C(η)) + B_h v), Φ∘C: Rᵈ → Rᵈ;
    the closed-form inverse is C⁻¹∘Φ⁻¹ with the certificate's Φ⁻¹ (which lands on M),
    else Newton's method on Φ∘C."""
    sub = chart.substitution
    phi = tuple(sp.cancel(sp.together(p.subs(sub, simultaneous=True))) for p in vc.phi)
    n = chart.dim
    z = sp.symbols(f"z1:{n + 1}", real=True)
    closed = None
    op = None
    if operating_point is not None:
        full = tuple(float(p) for p in operating_point) + (0.0,) * (chart.N - len(operating_point))
        op = chart.to_chart(full[: chart.N])
    cert = vc.certificate
    if cert.inverse:
        zs = dict(zip(cert.inverse_symbols, z, strict=True))
        back = dict(zip(chart.ambient, [e.subs(zs, simultaneous=True) for e in cert.inverse], strict=True))
        sol = tuple(e.subs(back, simultaneous=True) for e in chart.inverse)
        values = {p: val for p, val in vc.system.parameters.items() if val is not None}
        if op is not None and len(values) == len(vc.system.parameters):
            # the branch through the operating point, checked with the parameters' values
            given_closed_form([e.subs(values) for e in sol], [p.subs(values) for p in phi], chart.coords, z, op)
        closed = ClosedForm(sol, ())
    return lifted_system(
        chart.coords,
        tuple(vc.v),
        phi,
        vc.A,
        vc.B,
        vc.system.parameters,
        dmap,
        h,
        closed,
        name=name,
        operating_point=op,
    )


def chart_of(vc_or_states, manifolds: Sequence[Manifold], point: Sequence[float] | None) -> Chart:
    """The chart of the state space of ``vc_or_states`` (a verified certificate's ξ, or a
    sequence of state symbols) centred at ``point`` (the operating point, padded with
    zeros for the compensator states; the identity rotation / first axis without one)."""
    xi = tuple(getattr(vc_or_states, "xi", vc_or_states))
    space = StateSpace(xi, manifolds)
    if point is None:
        centre = np.zeros(space.N)
        for idx, b in zip(space.block_index, space.blocks, strict=True):
            centre[idx] = np.eye(3).reshape(-1) if b.kind == "SO3" else np.eye(b.ambient_dim)[0]
    else:
        centre = np.zeros(space.N)
        pt = np.asarray(point, dtype=float)[: space.N]
        centre[: pt.size] = pt
    return state_chart(xi, manifolds, centre)


def one_step_defect(
    ds: DiscreteSystem, chart: Chart, manifolds: Sequence[Manifold], *, seed: int = 0, spread: float = 0.1
) -> float:
    """max over random chart points η (|ηᵢ| ≤ ``spread`` around the centre) and random
    inputs of the manifold defect of S(C(η), v) (float64): ~1e-16 for a scheme that keeps
    M, h²|ω|²-sized for explicit Euler."""
    rng = random.Random(seed)
    values = sample_parameters(ds.parameters, rng)
    ev = ds.evaluator(values, FLOAT)
    space = StateSpace(chart.ambient, manifolds)
    centre = None
    if ds.operating_point is not None:
        centre = list(chart.to_chart(ds.operating_point[: chart.N]))
    Cf = sp.lambdify(chart.coords, list(chart.forward), modules="numpy")
    worst = 0.0
    for _ in range(DEFECT_POINTS):
        eta = [float(c) for c in rational_point(rng, centre, chart.dim, spread)]
        u = np.array([float(c) for c in rational_point(rng, None, ds.m, 0.3)])
        x = np.array(Cf(*eta), dtype=float)
        with np.errstate(all="ignore"):
            xn, _ = ev(x, u)
        d = float(space.defect(np.asarray(xn, dtype=float)))
        if np.isfinite(d):
            worst = max(worst, d)
    return worst
