"""States on embedded manifolds: SO(3), S¹, S², S³ in their ambient coordinates.

A :class:`Manifold` block names k ambient states q ∈ Rᵏ that are constrained to a
d-dimensional submanifold M = {c(q) = 0}:

* ``SO3``: the 9 entries of a rotation matrix R, **row-major** (R11, R12, R13, R21, …, R33),
  so the columns of R are the body axes; c(q) = the 6 entries (i ≤ j) of RᵀR − I, d = 3, and
  the component det R = +1.
* ``S1``: (cos θ, sin θ); ``S2``: a unit vector; ``S3``: a unit quaternion (w, x, y, z);
  c(q) = q·q − 1, d = k − 1.

Symbolically each block offers its constraint equations and a *rational* parametrization
P: Rᵈ → M (Cayley's for SO(3): R = (I − Ŝ)⁻¹(I + Ŝ) = I + 2(Ŝ + Ŝ²)/(1 + s·s); the inverse
stereographic projection from −e₁ for the spheres), dense in M, so that an identity
between rational functions holds on M exactly when it holds after substituting P — the
zero test of :mod:`flatdisc.certificate.zero_test` then decides it at exact rational
points. Numerically: the defect (how far a point is off M), the projection onto M (the
polar factor of R; q/‖q‖), an orthonormal-up-to-R tangent basis, a retraction
q ⊕ η (R·cay(η); (q + Tη)/‖q + Tη‖) and the exponential step of a vector field
(R·exp(h ω̂) with ω̂ = RᵀṘ; the great-circle step on a sphere) used by the Lie–Euler
baseline.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..lazy_import import sympy as sp

#: kind → (ambient dimension k, manifold dimension d)
KINDS: dict[str, tuple[int, int]] = {"SO3": (9, 3), "S1": (2, 1), "S2": (3, 2), "S3": (4, 3)}

#: largest defect of a given point accepted (and then projected onto M to rounding)
ON_MANIFOLD_TOL = 1e-6


def hat(w: Sequence) -> sp.Matrix:
    """ŵ, the skew matrix with ŵ·a = w × a."""
    w1, w2, w3 = w
    return sp.Matrix([[0, -w3, w2], [w3, 0, -w1], [-w2, w1, 0]])


def cayley(s: Sequence) -> sp.Matrix:
    """R = (I − ŝ)⁻¹(I + ŝ) = I + 2(ŝ + ŝ²)/(1 + s·s): a rotation for every s ∈ R³ (all of
    SO(3) but the rotations by π), rational in s."""
    S = hat(s)
    return sp.eye(3) + 2 * (S + S * S) / (1 + sum(si**2 for si in s))


@dataclass(frozen=True)
class Manifold:
    """A block of ambient states constrained to SO(3), S¹, S² or S³ (see the module docstring)."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    kind: str
    states: tuple[sp.Symbol, ...]

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown manifold kind {self.kind!r}: expected one of {', '.join(KINDS)}")
        object.__setattr__(self, "states", tuple(self.states))
        k = KINDS[self.kind][0]
        if len(self.states) != k:
            raise ConfigError(f"a {self.kind} block has {k} ambient states, got {len(self.states)}")

    @property
    def ambient_dim(self) -> int:
        return KINDS[self.kind][0]

    @property
    def dim(self) -> int:
        return KINDS[self.kind][1]

    def matrix(self) -> sp.Matrix:
        """R as a 3×3 matrix of the state symbols (SO3 only)."""
        return sp.Matrix(3, 3, list(self.states))

    # ------------------------------------------------------------------ symbolic

    def constraints(self) -> tuple[sp.Expr, ...]:
        """c(q) with M = {c = 0} (for SO3 the component det R = +1 of it)."""
        if self.kind == "SO3":
            R = self.matrix()
            C = R.T * R - sp.eye(3)
            return tuple(sp.expand(C[i, j]) for i in range(3) for j in range(i, 3))
        return (sp.expand(sum(q**2 for q in self.states) - 1),)

    def constraint_names(self) -> tuple[str, ...]:
        if self.kind == "SO3":
            return tuple(f"(RᵀR − I)[{i + 1},{j + 1}]" for i in range(3) for j in range(i, 3))
        return ("q·q − 1",)

    def parametrization(self, prefix: str = "eta") -> tuple[tuple[sp.Symbol, ...], dict[sp.Symbol, sp.Expr]]:
        """(η, q = P(η)): a rational parametrization of a dense open subset of M."""
        eta = tuple(sp.Symbol(f"{prefix}_{self.states[0]}_{i + 1}", real=True) for i in range(self.dim))
        if self.kind == "SO3":
            R = cayley(eta)
            values = [R[i, j] for i in range(3) for j in range(3)]
        else:
            t2 = sum(t**2 for t in eta)
            values = [(1 - t2) / (1 + t2), *(2 * t / (1 + t2) for t in eta)]
        return eta, {q: sp.cancel(v) for q, v in zip(self.states, values, strict=True)}

    def local_chart(self, point: Sequence[float], prefix: str = "eta") -> tuple[tuple[sp.Symbol, ...], list[sp.Expr]]:
        """(η, q(η)): a rational chart centred at ``point`` (η = 0 ↦ the point):
        R = R₀·cay(η) for SO3, the sphere's stereographic chart rotated to the point."""
        eta = tuple(sp.Symbol(f"{prefix}_{self.states[0]}_{i + 1}", real=True) for i in range(self.dim))
        q0 = self.project(np.asarray(point, dtype=float))
        if self.kind == "SO3":
            R0 = sp.Matrix(3, 3, [sp.Rational(repr(float(c))) for c in q0])
            R = R0 * cayley(eta)
            return eta, [sp.cancel(R[i, j]) for i in range(3) for j in range(3)]
        T = self.tangent_basis(q0)
        q0r = sp.Matrix([sp.Rational(repr(float(c))) for c in q0])
        Tr = sp.Matrix(T.shape[0], T.shape[1], [sp.Rational(repr(float(c))) for c in T.reshape(-1)])
        t2 = sum(t**2 for t in eta)
        q = (q0r * (1 - t2) + 2 * Tr * sp.Matrix(eta)) / (1 + t2)
        return eta, [sp.cancel(c) for c in q]

    # ------------------------------------------------------------------ numeric

    def _R(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, dtype=float).reshape(q.shape[:-1] + (3, 3))

    def defect(self, q: np.ndarray) -> np.ndarray:
        """How far q is off M: ‖RᵀR − I‖_F for SO3, |‖q‖ − 1| for a sphere (shape q.shape[:-1])."""
        q = np.asarray(q, dtype=float)
        if self.kind == "SO3":
            R = self._R(q)
            E = np.swapaxes(R, -1, -2) @ R - np.eye(3)
            return np.sqrt((E**2).sum(axis=(-1, -2)))
        return np.abs(np.sqrt((q**2).sum(axis=-1)) - 1.0)

    def det_defect(self, q: np.ndarray) -> np.ndarray | None:
        """|det R − 1| for SO3; None for a sphere."""
        if self.kind != "SO3":
            return None
        return np.abs(np.linalg.det(self._R(np.asarray(q, dtype=float))) - 1.0)

    def project(self, q: np.ndarray) -> np.ndarray:
        """The nearest point of M: the polar factor U Vᵀ of R = U Σ Vᵀ (det fixed to +1), q/‖q‖."""
        q = np.asarray(q, dtype=float)
        if self.kind == "SO3":
            U, _, Vt = np.linalg.svd(self._R(q))
            d = np.sign(np.linalg.det(U @ Vt))
            U = U.copy()
            U[..., :, -1] *= d[..., None]
            return (U @ Vt).reshape(q.shape)
        return q / np.sqrt((q**2).sum(axis=-1, keepdims=True))

    def tangent_basis(self, q: np.ndarray) -> np.ndarray:
        """T(q), shape (…, k, d), whose columns span the tangent space T_qM: the row-major
        entries of R·Êᵢ (i = 1, 2, 3) for SO3 (so Ṙ = R ω̂ is T·ω), and an orthonormal basis
        of q⊥ for a sphere (columns 2… of the Householder reflection taking e₁ to ±q)."""
        q = np.asarray(q, dtype=float)
        if self.kind == "SO3":
            R = self._R(q)
            E = np.array([np.array(hat(e).tolist(), dtype=float) for e in np.eye(3)])  # Êᵢ
            cols = [(R @ E[i]).reshape(q.shape[:-1] + (9,)) for i in range(3)]
            return np.stack(cols, axis=-1)
        k = self.ambient_dim
        u = q / np.sqrt((q**2).sum(axis=-1, keepdims=True))
        sign = np.where(u[..., :1] >= 0, 1.0, -1.0)
        w = u.copy()
        w[..., :1] += sign
        w = w / np.sqrt((w**2).sum(axis=-1, keepdims=True))
        H = np.eye(k) - 2 * w[..., :, None] * w[..., None, :]
        return H[..., :, 1:]

    def retract(self, q: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """q ⊕ η: R·cay(η) for SO3, (q + T(q)η)/‖q + T(q)η‖ for a sphere; a point of M for
        every η (to rounding), with q ⊕ 0 = q and d/dη (q ⊕ η) at 0 = T(q)."""
        q = np.asarray(q, dtype=float)
        eta = np.asarray(eta, dtype=float)
        if self.kind == "SO3":
            return (self._R(q) @ _cayley_np(eta / 2)).reshape(q.shape)
        T = self.tangent_basis(q)
        p = q + (T @ eta[..., :, None])[..., 0]
        return p / np.sqrt((p**2).sum(axis=-1, keepdims=True))

    def exp_step(self, q: np.ndarray, qdot: np.ndarray, h: float) -> np.ndarray:
        """One exponential (Lie–Euler) step of q' = X(q): R·exp(h ω̂) with ω̂ the skew part
        of RᵀX (= RᵀṘ on SO(3)); on a sphere the great circle through q with initial
        velocity the tangential part w of X: cos(h‖w‖) q + sin(h‖w‖) w/‖w‖."""
        q = np.asarray(q, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        if self.kind == "SO3":
            R = self._R(q)
            Om = np.swapaxes(R, -1, -2) @ self._R(qdot)
            w = np.stack(
                [Om[..., 2, 1] - Om[..., 1, 2], Om[..., 0, 2] - Om[..., 2, 0], Om[..., 1, 0] - Om[..., 0, 1]], -1
            )
            # in increment form R + R(exp(ŵ) − I): forming I + … first rounds the same way at
            # every step of a slowly varying rate, and the defect then grows linearly
            return (R + R @ (_expm_so3(h * w / 2) - np.eye(3))).reshape(q.shape)
        w = qdot - (q * qdot).sum(axis=-1, keepdims=True) * q
        nw = np.sqrt((w**2).sum(axis=-1, keepdims=True))
        th = h * nw
        with np.errstate(invalid="ignore", divide="ignore"):
            sinc = np.where(nw > 0, np.sin(th) / np.where(nw > 0, nw, 1.0), h)
        return q + (-2.0 * np.sin(th / 2) ** 2 * q + sinc * w)  # cos θ − 1 = −2 sin²(θ/2)


def _hat_np(w: np.ndarray) -> np.ndarray:
    z = np.zeros(w.shape[:-1])
    w1, w2, w3 = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(
        [np.stack([z, -w3, w2], -1), np.stack([w3, z, -w1], -1), np.stack([-w2, w1, z], -1)],
        -2,
    )


def _cayley_np(s: np.ndarray) -> np.ndarray:
    """I + 2(ŝ + ŝ²)/(1 + s·s) for a batch of s (…, 3) → (…, 3, 3)."""
    S = _hat_np(s)
    return np.eye(3) + 2 * (S + S @ S) / (1 + (s**2).sum(axis=-1))[..., None, None]


def _expm_so3(w: np.ndarray) -> np.ndarray:
    """exp(ŵ) by Rodrigues' formula, with the series for small ‖w‖ (…, 3) → (…, 3, 3)."""
    th = np.sqrt((w**2).sum(axis=-1))[..., None, None]
    W = _hat_np(w)
    small = th < 1e-4
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1 - th**2 / 6 + th**4 / 120, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th**2 / 24 + th**4 / 720, (1 - np.cos(safe)) / safe**2)
    return np.eye(3) + (a * W + b * (W @ W))


def manifold_dimension(n: int, manifolds: Sequence[Manifold]) -> int:
    """The dimension of the state space: n ambient states less Σ (k − d) over the blocks."""
    return n - sum(b.ambient_dim - b.dim for b in manifolds)


class StateSpace:
    """The extended state space ξ ∈ M ⊂ R^N as a product: the manifold blocks of the
    system and R for every other entry of ξ. Its dimension d = N − Σ (k − d_b). The
    tangent coordinates η ∈ Rᵈ follow the order of ξ: a Euclidean entry is one
    coordinate, a block contributes its d_b coordinates where its first state stands."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    def __init__(self, xi: Sequence[sp.Symbol], manifolds: Sequence[Manifold]) -> None:
        self.xi = tuple(xi)
        self.blocks = tuple(manifolds)
        index = {s: i for i, s in enumerate(self.xi)}
        self.block_index = [np.array([index[q] for q in b.states]) for b in self.blocks]
        member = {int(i): k for k, idx in enumerate(self.block_index) for i in idx}
        self.columns: list[tuple[str, int, int]] = []  # ("e", ξ index, η index) | ("b", block, first η index)
        eta = 0
        for i in range(len(self.xi)):
            k = member.get(i)
            if k is None:
                self.columns.append(("e", i, eta))
                eta += 1
            elif int(self.block_index[k][0]) == i:
                self.columns.append(("b", k, eta))
                eta += self.blocks[k].dim
        self.N, self.dim = len(self.xi), eta
        self.euclidean = [(i, j) for kind, i, j in self.columns if kind == "e"]

    @property
    def is_euclidean(self) -> bool:
        return not self.blocks

    def tangent(self, xi: np.ndarray) -> np.ndarray:
        """T(ξ), shape (…, N, d): its columns span T_ξM (see :meth:`Manifold.tangent_basis`)."""
        xi = np.asarray(xi, dtype=float)
        T = np.zeros(xi.shape[:-1] + (self.N, self.dim))
        for i, j in self.euclidean:
            T[..., i, j] = 1.0
        for kind, k, j in self.columns:
            if kind == "b":
                idx, b = self.block_index[k], self.blocks[k]
                T[..., idx, j : j + b.dim] = b.tangent_basis(xi[..., idx])
        return T

    def _map_blocks(self, xi: np.ndarray, fn) -> np.ndarray:
        out = np.array(xi, dtype=float, copy=True)
        for idx, b in zip(self.block_index, self.blocks, strict=True):
            out[..., idx] = fn(b, idx)
        return out

    def project(self, xi: np.ndarray) -> np.ndarray:
        """Each block projected onto its manifold; the Euclidean entries unchanged."""
        xi = np.asarray(xi, dtype=float)
        return self._map_blocks(xi, lambda b, idx: b.project(xi[..., idx]))

    def retract(self, xi: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """ξ ⊕ η: Euclidean entries ξᵢ + ηⱼ, blocks by :meth:`Manifold.retract`."""
        xi = np.asarray(xi, dtype=float)
        eta = np.asarray(eta, dtype=float)
        out = np.array(xi, dtype=float, copy=True)
        for i, j in self.euclidean:
            out[..., i] = xi[..., i] + eta[..., j]
        for kind, k, j in self.columns:
            if kind == "b":
                idx, b = self.block_index[k], self.blocks[k]
                out[..., idx] = b.retract(xi[..., idx], eta[..., j : j + b.dim])
        return out

    def exp_step(self, xi: np.ndarray, F: np.ndarray, h: float) -> np.ndarray:
        """Lie–Euler: Euclidean entries ξ + hF, blocks by :meth:`Manifold.exp_step`."""
        xi = np.asarray(xi, dtype=float)
        F = np.asarray(F, dtype=float)
        out = xi + h * F
        for idx, b in zip(self.block_index, self.blocks, strict=True):
            out[..., idx] = b.exp_step(xi[..., idx], F[..., idx], h)
        return out

    def defect(self, xi: np.ndarray) -> np.ndarray:
        """The largest block defect (0 for a Euclidean space), shape ξ.shape[:-1]."""
        xi = np.asarray(xi, dtype=float)
        out = np.zeros(xi.shape[:-1])
        for idx, b in zip(self.block_index, self.blocks, strict=True):
            out = np.maximum(out, b.defect(xi[..., idx]))
        return out

    def det_defect(self, xi: np.ndarray) -> np.ndarray:
        """The largest |det R − 1| over the SO3 blocks (0 without one)."""
        xi = np.asarray(xi, dtype=float)
        out = np.zeros(xi.shape[:-1])
        for idx, b in zip(self.block_index, self.blocks, strict=True):
            d = b.det_defect(xi[..., idx])
            if d is not None:
                out = np.maximum(out, d)
        return out

    def _assembled(self, block_chart) -> tuple[tuple[sp.Symbol, ...], dict[sp.Symbol, sp.Expr]]:
        """(η, ξ(η)) with each Euclidean entry as itself and block k by ``block_chart(k)``
        = (its η, {state: expression}); η in the order of the tangent coordinates."""
        eta: list[sp.Symbol] = []
        subs: dict[sp.Symbol, sp.Expr] = {}
        for kind, k, _j in self.columns:
            if kind == "e":
                eta.append(self.xi[k])
            else:
                e, values = block_chart(k)
                eta.extend(e)
                subs.update(values)
        return tuple(eta), subs

    def parametrization(self) -> tuple[tuple[sp.Symbol, ...], dict[sp.Symbol, sp.Expr]]:
        """(η, ξ = P(η)): the Euclidean entries as themselves, each block by its rational
        parametrization; η in the order of the tangent coordinates."""
        return self._assembled(lambda k: self.blocks[k].parametrization())

    def local_chart(self, point: Sequence[float]) -> tuple[tuple[sp.Symbol, ...], dict[sp.Symbol, sp.Expr]]:
        """(η, ξ(η)): a rational chart centred at ``point`` (blocks by
        :meth:`Manifold.local_chart`, Euclidean entries as themselves)."""
        point = np.asarray(point, dtype=float)

        def block_chart(k: int):
            b = self.blocks[k]
            e, values = b.local_chart(point[self.block_index[k]])
            return e, dict(zip(b.states, values, strict=True))

        return self._assembled(block_chart)

    def constraints(self) -> list[tuple[str, sp.Expr]]:
        """(name, c) for every constraint of every block."""
        out = []
        for b in self.blocks:
            for name, c in zip(b.constraint_names(), b.constraints(), strict=True):
                out.append((f"{b.kind} ({b.states[0]}, …, {b.states[-1]}): {name}", c))
        return out
