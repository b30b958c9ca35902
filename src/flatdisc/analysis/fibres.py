"""Points on the fibres f⁻¹(x⁺) of a map x⁺ = f(x, u), and the distributions D_k of the
forward-flatness test (:mod:`flatdisc.analysis.forward_flatness`) at arbitrary points:
D_{k+1}(x⁺) = ∩_{p ∈ f⁻¹(x⁺)} S_k(p), S_k(p) = ∂f/∂x(p)·D_k(x) + im ∂f/∂u(p), the intersection
taken over generic fibre points found by Newton's method from a known base trajectory
p̄₀ → p̄₁ → … with the fibre coordinates moved at random."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..errors import FlatdiscError, RefusalError
from .discrete import Evaluator
from .generic import Backend, RankLog, column_space, null_space


class FibreError(RefusalError):
    """No point of a fibre f⁻¹(x⁺) could be found near the base trajectory."""


class Fibres:
    """Random points on fibres of f, and the recursion D_k(x) at arbitrary points."""

    def __init__(
        self,
        ev: Evaluator,
        n: int,
        m: int,
        traj: list[np.ndarray],
        rng: np.random.Generator,
        log: RankLog,
        backend: Backend,
        ev_float: Evaluator | None = None,
    ):
        self.ev, self.n, self.m, self.traj, self.rng, self.log = ev, n, m, traj, rng, log
        self.backend = backend
        self.ev_float = ev_float  # a double-precision evaluator for the first Newton steps
        self.newton_tol = 1e-13 if backend.dps is None else 10.0 ** (-backend.dps + 6)
        self.split: list[tuple[np.ndarray, np.ndarray]] = []
        for p in traj:
            _, J = self.ev(p[:n], p[n:])
            J = np.array(J, dtype=float)
            # pivoted QR picks n well-conditioned columns; the other m variables are fibre coordinates
            _, _, perm = scipy.linalg.qr(J, pivoting=True)
            self.split.append((np.sort(perm[:n]), np.sort(perm[n:])))
        self.evaluations = 0

    def solve(self, target: np.ndarray, level: int, free_values: np.ndarray) -> np.ndarray | None:
        """A point q of f⁻¹(target) with the fibre coordinates fixed, by Newton's method
        from the known point p̄_{level}."""
        piv, free = self.split[level]
        q = self.traj[level].copy()
        q[free] = free_values
        n, bk = self.n, self.backend
        scale = 1.0 + bk.maxabs(target)
        if self.ev_float is not None:
            # double-precision Newton first; the loop below then only polishes
            qf = self._float_solve(np.array(target, dtype=float), np.array(q, dtype=float), piv)
            if qf is not None:
                q[piv] = bk.asarray(qf[piv])
        for _ in range(50):
            try:
                val, J = self.ev(q[:n], q[n:])
            except (FlatdiscError, ZeroDivisionError, FloatingPointError, ValueError, TypeError):
                return None
            self.evaluations += 1
            r = val - target
            if not bk.isfinite(r) or not bk.isfinite(J):
                return None
            if bk.maxabs(r) < self.newton_tol * scale:
                return q
            try:
                dq = bk.solve(J[:, piv], r)
            except (np.linalg.LinAlgError, ZeroDivisionError, ValueError):
                return None
            q[piv] = q[piv] - dq
            if bk.maxabs(dq) > 1e3:
                return None
        return None

    def _float_solve(self, target: np.ndarray, q: np.ndarray, piv: np.ndarray) -> np.ndarray | None:
        n = self.n
        for _ in range(40):
            try:
                val, J = self.ev_float(q[:n], q[n:])  # type: ignore[misc]
                r = val - target
                if not (np.isfinite(r).all() and np.isfinite(J).all()):
                    return None
                if np.abs(r).max() < 1e-13 * (1 + np.abs(target).max()):
                    return q
                dq = np.linalg.solve(J[:, piv], r)
            except (FlatdiscError, ZeroDivisionError, FloatingPointError, ValueError, TypeError, np.linalg.LinAlgError):
                return None
            q[piv] = q[piv] - dq
            if np.abs(dq).max() > 1e3:
                return None
        return None

    def fibre_point(self, target: np.ndarray, level: int, first: bool) -> np.ndarray:
        piv, free = self.split[level]
        base = self.traj[level][free]
        if first:
            q = self.solve(target, level, base)
            if q is not None:
                return q
        size = 0.1
        for _ in range(8):
            delta = self.rng.uniform(0.2, 1.0, free.size) * self.rng.choice([-1.0, 1.0], free.size) * size
            q = self.solve(target, level, base + self.backend.asarray(delta))
            if q is not None:
                return q
            size /= 2
        raise FibreError(
            f"no point of the fibre f⁻¹(x⁺) near the base trajectory could be found at level {level} "
            "(the random points may have left the domain of the map; try another --seed)"
        )

    def distribution(self, k: int, x: np.ndarray, level: int) -> tuple[np.ndarray, int]:
        """(orthonormal basis of D_k at x, dim S_{k−1} at the first fibre point); x must lie
        near x̄_level = f(p̄_{level−1})."""
        n = self.n
        bk = self.backend
        if k == 0:
            return bk.asarray(np.zeros((n, 0))), 0
        rows: list[np.ndarray] = []
        current = None
        s_dim = -1
        for i in range(n + 2):
            q = self.fibre_point(x, level - 1, first=(i == 0))
            prev, _ = self.distribution(k - 1, q[:n], level - 1)
            _, J = self.ev(q[:n], q[n:])
            S = np.hstack([J[:, :n] @ prev, J[:, n:]])
            basis, ann = column_space(S, self.log, bk)
            if i == 0:
                s_dim = basis.shape[1]
            rows.append(ann.T)
            D = null_space(np.vstack(rows), self.log, bk)
            if current is not None and D.shape[1] == current.shape[1]:
                return D, s_dim
            current = D
            if D.shape[1] == 0:
                break
        return current, s_dim  # type: ignore[return-value]
