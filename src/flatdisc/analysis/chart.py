"""Local charts of the state manifold for the difference-flatness test.

The test of :mod:`flatdisc.analysis.forward_flatness` needs a map of Rⁿ to itself with
rank Df = n. A scheme of a model with manifold states is a map ξ⁺ = S(ξ, v) of the
*ambient* coordinates ξ ∈ R^N, whose Jacobian has rank dim M < N on M; it is analysed in
a local chart ξ = C(η), η ∈ Rᵈ, centred at the operating point:

    η⁺ = C⁻¹(S(C(η), v)),

a map of Rᵈ conjugate to S restricted to M (on the chart's domain). This needs S to map
M into M (the flat scheme, Lie–Euler); a scheme that leaves M (explicit Euler, RK4 in
ambient coordinates) has no such pull-back and is analysed in ambient coordinates
(:mod:`flatdisc.analysis.manifold_report`).

The charts are *rational*, so the symbolic machinery (exact rational points, the
Jacobians of SymPy, the zero test) applies to everything they touch:

* SO(3): R = R₀·cay(η), cay(s) = (I − ŝ)⁻¹(I + ŝ) = I + 2(ŝ + ŝ²)/(1 + s·s) (the Cayley
  chart of :meth:`flatdisc.model.manifold.Manifold.local_chart`), with the inverse on SO(3)
  η = vee(R' − R'ᵀ)/(1 + tr R'), R' = R₀ᵀR — the same as ŝ = (R' − I)(R' + I)⁻¹ there,
  since R' − R'ᵀ = 4ŝ/(1 + s·s) and 1 + tr R' = 4/(1 + s·s).
* Sᵏ (S¹, S², S³): the stereographic chart from −q₀, q = ((1 − |η|²) q₀ + 2Tη)/(1 + |η|²)
  with T an orthonormal basis of q₀⊥, and its inverse η = Tᵀq/(1 + q₀·q).

Both are *half-angle exponential coordinates*: cay(η) = exp(φ̂) and the stereographic
point is exp_{q₀}(Tφ) with φ = 2 arctan(|η|)·η/|η| = 2η − ⅔|η|²η + O(|η|⁵), so η agrees
with the exponential coordinates φ/2 around the point up to third-order terms (the
exponential map itself is transcendental, so the symbolic tools could not use it). The
chart misses only the rotations by π from R₀ (the antipode −q₀ on a sphere); the random
points of the test lie within |η| ≤ 0.1 of the centre.

The centre is made *exactly* a point of M with rational coordinates (R₀ = D·cay(s₀) with
a rational s₀ and a diagonal sign matrix D, q₀ the inverse stereographic image of a
rational parameter; T the columns of an exact rational Householder reflection), so that
C(η) ∈ M exactly for every η and C⁻¹∘C = id holds symbolically: a centre rounded to floats
would put the chart 1e-17 off M, which the 40- and 80-digit reruns of the rank test would
see as a real perturbation of the scheme.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..errors import ConfigError
from ..model.manifold import Manifold, StateSpace, cayley, hat

_SIGNS = ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1))


def _rational(value: float) -> sp.Rational:
    return sp.Rational(repr(float(value)))


def _vee(A: sp.Matrix) -> list[sp.Expr]:
    return [A[2, 1], A[0, 2], A[1, 0]]


@dataclass(frozen=True)
class BlockChart:
    """The chart of one manifold block: ``forward`` q = C(η) (rational in ``eta``),
    ``inverse`` η = C⁻¹(q) (rational in the block's ambient states), ``center`` the exact
    point C(0) of M, and ``text`` naming the chart."""

    block: Manifold
    eta: tuple[sp.Symbol, ...]
    forward: tuple[sp.Expr, ...]
    inverse: tuple[sp.Expr, ...]
    center: tuple[sp.Rational, ...]
    text: str


def so3_chart(block: Manifold, point: Sequence[float], eta: Sequence[sp.Symbol]) -> BlockChart:
    """R = R₀·cay(η) with an exactly orthogonal rational R₀ ≈ the polar factor of ``point``."""
    R = np.asarray(block.project(np.asarray(point, dtype=float)), dtype=float).reshape(3, 3)
    # R ≈ D·cay(s₀): the sign matrix D keeps 1 + tr(D R) away from 0 (rotations by π)
    D = max(_SIGNS, key=lambda d: 1 + float(np.trace(np.diag(d) @ R)))
    M = np.diag(D) @ R
    s0 = np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]]) / (1 + np.trace(M))
    R0 = sp.diag(*D) * cayley([_rational(c) for c in s0])
    eta = tuple(eta)
    C = R0 * cayley(eta)
    q = sp.Matrix(3, 3, list(block.states))
    Rp = R0.T * q
    inv = [sp.cancel(e / (1 + Rp.trace())) for e in _vee(Rp - Rp.T)]
    text = (
        f"Cayley chart of SO(3) ({', '.join(map(str, block.states))}): R = R₀·cay(η), "
        f"cay(η) = (I − η̂)⁻¹(I + η̂), η = ({', '.join(map(str, eta))}), "
        "R₀ the operating point's rotation (exact rational); inverse η = vee(R' − R'ᵀ)/(1 + tr R'), R' = R₀ᵀR"
    )
    return BlockChart(
        block,
        eta,
        tuple(sp.cancel(C[i, j]) for i in range(3) for j in range(3)),
        tuple(inv),
        tuple(R0[i, j] for i in range(3) for j in range(3)),
        text,
    )


def sphere_chart(block: Manifold, point: Sequence[float], eta: Sequence[sp.Symbol]) -> BlockChart:
    """The stereographic chart from −q₀ with an exact rational unit q₀ ≈ ``point`` and the
    frame T of :meth:`Manifold.tangent_basis` (columns 2… of the Householder reflection
    taking e₁ to ±q₀), exactly orthonormal."""
    q = np.asarray(block.project(np.asarray(point, dtype=float)), dtype=float)
    k = q.size
    # q₀ = the inverse stereographic image of a rational parameter: exactly on Sᵏ⁻¹
    sgn = 1 if q[0] >= 0 else -1
    t = [_rational(c) for c in q[1:] / (1 + abs(q[0]))]
    t2 = sum(c**2 for c in t)
    q0 = sp.Matrix([sgn * (1 - t2) / (1 + t2), *(2 * c / (1 + t2) for c in t)])
    w = q0 + sgn * sp.Matrix([1] + [0] * (k - 1))
    H = sp.eye(k) - 2 * w * w.T / (w.T * w)[0, 0]
    T = H[:, 1:]
    eta = tuple(eta)
    e = sp.Matrix(eta)
    n2 = sum(c**2 for c in eta)
    fwd = (q0 * (1 - n2) + 2 * T * e) / (1 + n2)
    qs = sp.Matrix(block.states)
    inv = (T.T * qs) / (1 + (q0.T * qs)[0, 0])
    name = {"S1": "S¹", "S2": "S²", "S3": "S³"}[block.kind]
    text = (
        f"stereographic chart of {name} ({', '.join(map(str, block.states))}) from −q₀: "
        f"q = ((1 − |η|²) q₀ + 2Tη)/(1 + |η|²), η = ({', '.join(map(str, eta))}), "
        f"q₀ = ({', '.join(sp.sstr(c) for c in q0)}); inverse η = Tᵀq/(1 + q₀·q)"
    )
    return BlockChart(block, eta, tuple(sp.cancel(c) for c in fwd), tuple(sp.cancel(c) for c in inv), tuple(q0), text)


def block_chart(block: Manifold, point: Sequence[float], prefix: str = "eta") -> BlockChart:
    """The rational chart of ``block`` centred at ``point`` (symbols ``eta_<first state>_i``,
    as :meth:`Manifold.local_chart` names them)."""
    eta = tuple(sp.Symbol(f"{prefix}_{block.states[0]}_{i + 1}", real=True) for i in range(block.dim))
    if block.kind == "SO3":
        return so3_chart(block, point, eta)
    return sphere_chart(block, point, eta)


@dataclass(frozen=True)
class Chart:
    """A chart ξ = C(η) of the product state space (Euclidean entries as themselves, each
    manifold block by its :class:`BlockChart`); η follows the order of
    :class:`~flatdisc.model.manifold.StateSpace`'s tangent coordinates."""

    ambient: tuple[sp.Symbol, ...]
    coords: tuple[sp.Symbol, ...]
    forward: tuple[sp.Expr, ...]  # ξ_i as a rational function of η
    inverse: tuple[sp.Expr, ...]  # η_j as a rational function of ξ
    blocks: tuple[BlockChart, ...]

    @property
    def N(self) -> int:
        return len(self.ambient)

    @property
    def dim(self) -> int:
        return len(self.coords)

    @property
    def substitution(self) -> dict[sp.Symbol, sp.Expr]:
        """{ξ_i: C_i(η)} for every ambient symbol on a block (the Euclidean ones are kept)."""
        return {x: e for x, e in zip(self.ambient, self.forward, strict=True) if e != x}

    @property
    def name(self) -> str:
        return "; ".join(b.text for b in self.blocks)

    @property
    def short_name(self) -> str:
        kinds = {
            "SO3": "Cayley chart R = R₀·cay(η) of SO(3)",
            "S1": "stereographic chart of S¹",
            "S2": "stereographic chart of S²",
            "S3": "stereographic chart of S³",
        }
        return ", ".join(f"{kinds[b.block.kind]} at the operating point" for b in self.blocks)

    def to_chart(self, xi: Sequence[float]) -> tuple[float, ...]:
        """η = C⁻¹(ξ) for a numeric ξ (on M)."""
        fn = sp.lambdify(self.ambient, list(self.inverse), modules="math")
        return tuple(float(c) for c in fn(*[float(c) for c in xi]))

    def to_ambient(self, eta: Sequence[float]) -> tuple[float, ...]:
        """ξ = C(η) for a numeric η."""
        fn = sp.lambdify(self.coords, list(self.forward), modules="math")
        return tuple(float(c) for c in fn(*[float(c) for c in eta]))


def state_chart(xi: Sequence[sp.Symbol], manifolds: Sequence[Manifold], point: Sequence[float]) -> Chart:
    """The chart of the state space ``StateSpace(xi, manifolds)`` centred at ``point``
    (ambient coordinates of a point of M; only its block entries are used)."""
    space = StateSpace(xi, manifolds)
    point = np.asarray(point, dtype=float)
    if point.shape != (space.N,):
        raise ConfigError(f"a chart centre needs {space.N} ambient entries, got {point.size}")
    coords: list[sp.Symbol] = []
    forward: dict[sp.Symbol, sp.Expr] = {x: x for x in space.xi}
    inverse: list[sp.Expr] = []
    blocks: list[BlockChart] = []
    for kind, k, _j in space.columns:
        if kind == "e":
            coords.append(space.xi[k])
            inverse.append(space.xi[k])
        else:
            b, idx = space.blocks[k], space.block_index[k]
            bc = block_chart(b, point[idx])
            coords.extend(bc.eta)
            inverse.extend(bc.inverse)
            forward.update(dict(zip(b.states, bc.forward, strict=True)))
            blocks.append(bc)
    taken = {s.name for s in space.xi}
    clash = [s.name for s in coords if s.name in taken and s not in space.xi]
    if clash:
        raise ConfigError(f"the chart coordinates {', '.join(clash)} clash with state names; rename the states")
    return Chart(space.xi, tuple(coords), tuple(forward[x] for x in space.xi), tuple(inverse), tuple(blocks))


def exp_step_exprs(
    xi: Sequence[sp.Symbol], manifolds: Sequence[Manifold], F: Sequence[sp.Expr], h: sp.Expr
) -> tuple[sp.Expr, ...]:
    """Lie–Euler ξ⁺ = exp-step(ξ, F, h) symbolically (the formula of
    :meth:`flatdisc.model.manifold.StateSpace.exp_step`): ξᵢ + hFᵢ for a Euclidean entry;
    R⁺ = R·exp(hω̂), ω = vee of the skew part of RᵀF_R, exp by Rodrigues' formula
    exp(θ̂) = I + (sin|θ|/|θ|) θ̂ + ((1 − cos|θ|)/|θ|²) θ̂²; on S¹ the rotation of q by
    hω, ω = q₁F₂ − q₂F₁ (the great circle, written without |ω|); on S², S³ the great
    circle cos(h|w|) q + (sin(h|w|)/|w|) w with w = F − (q·F) q. These are analytic but
    transcendental (sin, cos of h|ω|)."""
    xi = tuple(xi)
    out = [x + h * f for x, f in zip(xi, F, strict=True)]
    index = {s: i for i, s in enumerate(xi)}
    for b in manifolds:
        idx = [index[q] for q in b.states]
        q = sp.Matrix([xi[i] for i in idx])
        Fq = sp.Matrix([F[i] for i in idx])
        if b.kind == "SO3":
            R = sp.Matrix(3, 3, list(q))
            Om = R.T * sp.Matrix(3, 3, list(Fq))
            w = [(Om[2, 1] - Om[1, 2]) / 2, (Om[0, 2] - Om[2, 0]) / 2, (Om[1, 0] - Om[0, 1]) / 2]
            th = sp.sqrt(sum((h * c) ** 2 for c in w))
            W = hat([h * c for c in w])
            new = R * (sp.eye(3) + sp.sin(th) / th * W + (1 - sp.cos(th)) / th**2 * W * W)
            vals = [new[i, j] for i in range(3) for j in range(3)]
        elif b.kind == "S1":
            om = q[0] * Fq[1] - q[1] * Fq[0]
            c, s = sp.cos(h * om), sp.sin(h * om)
            vals = [c * q[0] - s * q[1], s * q[0] + c * q[1]]
        else:
            w = Fq - (q.T * Fq)[0, 0] * q
            nw = sp.sqrt(sum(c**2 for c in w))
            vals = list(sp.cos(h * nw) * q + sp.sin(h * nw) / nw * w)
        for i, e in zip(idx, vals, strict=True):
            out[i] = e
    return tuple(out)
