"""Every trajectory of z⁺ = A_h z + B_h v on N samples as an affine function of the flat
outputs, and the boundary conditions and costs on them.

With the discrete flat structure (L_h, T_h, M_h, N_h) of (A_h, B_h) (see
:mod:`flatdisc.certificate.linear`), a sequence η_i[0 .. N+κ_i−1] of each flat output
determines

    z[k] = T_h⁻¹ (η_i[k], …, η_i[k+κ_i−1])_i,        k = 0..N,
    v[k] = M_h⁻¹ ((η_i[k+κ_i])_i − N_h z[k]),          k = 0..N−1,

and z[k+1] = A_h z[k] + B_h v[k] holds for *every* choice of η (to rounding): the
sequences are free. Boundary states fix η_i[0..κ_i−1] = (T_h z[0])_i and
η_i[N..N+κ_i−1] = (T_h z[N])_i; a given v[0] (v[N]) fixes η_i[κ_i] (η_i[N+κ_i]) too.
η is stacked chain by chain; the maps η ↦ z, η ↦ v are sparse matrices.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..certificate.linear import FlatStructure
from ..errors import ConfigError

if TYPE_CHECKING:
    import scipy.sparse as sps


@dataclass(frozen=True)
class FlatParametrization:
    """The sparse maps of the stacked flat outputs η to z[0..N] and v[0..N−1+e]
    (e = 1 when the goal input is planned too), and the fixed entries of η."""

    structure: FlatStructure
    steps: int
    lengths: tuple[int, ...]  # len(η_i) = N + κ_i (+1 with a goal input)
    offsets: tuple[int, ...]  # start of η_i in the stacked vector
    Z: sps.csr_matrix  # ((N+1)·n × Σ len) : z[k] rows, sample-major
    V: sps.csr_matrix  # ((N+e)·m × Σ len): v[k] rows, sample-major

    @property
    def size(self) -> int:
        return int(sum(self.lengths))

    @property
    def n(self) -> int:
        return self.structure.T.shape[0]

    @property
    def m(self) -> int:
        return len(self.structure.kappa)

    def states(self, eta: np.ndarray) -> np.ndarray:
        """z[k], k = 0..N: (N+1, n)."""
        return (self.Z @ eta).reshape(self.steps + 1, self.n)

    def inputs(self, eta: np.ndarray) -> np.ndarray:
        """v[k], k = 0..N−1 (and v[N] with a goal input): (N(+1), m)."""
        return (self.V @ eta).reshape(-1, self.m)

    def outputs(self, eta: np.ndarray) -> np.ndarray:
        """The discrete flat outputs η_i[k] = L_h z[k] for k = 0..N: (N+1, m)."""
        return np.column_stack([eta[o : o + self.steps + 1] for o in self.offsets])

    def chain_values(self, z: np.ndarray) -> list[np.ndarray]:
        """(η_i[j])_{j<κ_i} for each chain i from one state z: the rows of T_h z."""
        flag = self.structure.T @ np.asarray(z, dtype=float)
        ends = np.cumsum(self.structure.kappa)
        return np.split(flag, ends[:-1])

    def top_values(self, z: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(η_i[κ_i])_i = M_h v + N_h z: the next flat-output values after the flag of z."""
        return self.structure.M @ np.asarray(v, dtype=float) + self.structure.N @ np.asarray(z, dtype=float)


def parametrize(structure: FlatStructure, steps: int, *, goal_input: bool = False) -> FlatParametrization:
    """The maps η ↦ z[0..N] and η ↦ v[0..N−1] (v[N] too with ``goal_input``)."""
    import scipy.sparse as sps  # imported on use (a run that plans nothing does not pay for it)

    kappa = structure.kappa
    N = int(steps)
    extra = 1 if goal_input else 0
    lengths = tuple(N + k + extra for k in kappa)
    offsets = tuple(int(o) for o in np.concatenate([[0], np.cumsum(lengths)[:-1]]))
    n, m = structure.T.shape[0], len(kappa)
    # column b of the flag of z[k] is η_i[k + j] for the b-th (i, j), chain by chain
    base = np.array([offsets[i] + j for i, k in enumerate(kappa) for j in range(k)])
    top = np.array([offsets[i] + k for i, k in enumerate(kappa)])
    Tinv = np.linalg.inv(structure.T)
    Minv = np.linalg.inv(structure.M)
    W = -Minv @ structure.N @ Tinv  # v[k] = Minv·top[k] + W·flag[k]
    size = int(sum(lengths))

    ks = np.arange(N + 1)
    rows = (ks[:, None, None] * n + np.arange(n)[None, :, None]) * np.ones((1, 1, n), dtype=int)
    cols = (ks[:, None, None] + base[None, None, :]) * np.ones((1, n, 1), dtype=int)
    data = np.broadcast_to(Tinv, (N + 1, n, n))
    Z = sps.csr_matrix((data.ravel(), (rows.ravel(), cols.ravel())), shape=((N + 1) * n, size))

    kv = np.arange(N + extra)
    r_top = (kv[:, None, None] * m + np.arange(m)[None, :, None]) * np.ones((1, 1, m), dtype=int)
    c_top = (kv[:, None, None] + top[None, None, :]) * np.ones((1, m, 1), dtype=int)
    r_flag = (kv[:, None, None] * m + np.arange(m)[None, :, None]) * np.ones((1, 1, n), dtype=int)
    c_flag = (kv[:, None, None] + base[None, None, :]) * np.ones((1, m, 1), dtype=int)
    V = sps.csr_matrix(
        (
            np.concatenate(
                [np.broadcast_to(Minv, (N + extra, m, m)).ravel(), np.broadcast_to(W, (N + extra, m, n)).ravel()]
            ),
            (np.concatenate([r_top.ravel(), r_flag.ravel()]), np.concatenate([c_top.ravel(), c_flag.ravel()])),
        ),
        shape=((N + extra) * m, size),
    )
    return FlatParametrization(structure, N, lengths, offsets, Z, V)


def boundary_conditions(
    par: FlatParametrization,
    z0: np.ndarray,
    zN: np.ndarray,
    *,
    v0: np.ndarray | None = None,
    vN: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(indices, values) of the entries of η fixed by z[0] = z0, z[N] = zN and, when
    given, v[0] = v0, v[N] = vN; a ConfigError where they overlap (N too short)."""
    kappa = par.structure.kappa
    N = par.steps
    need = max(kappa) + (1 if v0 is not None else 0)
    if N < need:
        raise ConfigError(
            f"plan steps = {N} is too short: the boundary conditions fix the first and last "
            f"{max(kappa)} values of the longest flat-output chain{' and v[0]' if v0 is not None else ''}; "
            f"need steps ≥ {need}"
        )
    idx: list[int] = []
    val: list[float] = []
    start, goal = par.chain_values(z0), par.chain_values(zN)
    top0 = None if v0 is None else par.top_values(z0, v0)
    topN = None if vN is None else par.top_values(zN, vN)
    for i, k in enumerate(kappa):
        o = par.offsets[i]
        idx += [o + j for j in range(k)] + [o + N + j for j in range(k)]
        val += list(start[i]) + list(goal[i])
        if top0 is not None:
            idx.append(o + k)
            val.append(float(top0[i]))
        if topN is not None:
            idx.append(o + N + k)
            val.append(float(topN[i]))
    return np.array(idx, dtype=int), np.array(val, dtype=float)


def cost_matrix(par: FlatParametrization, cost: str, h: float, weights: np.ndarray | None = None) -> sps.csr_matrix:
    """G with cost J(η) = ‖G η‖²: ``"input"``: rows W v[k] (k = 0..N−1, Σ‖W v[k]‖²);
    ``"smooth"``: rows Δ^{κ_i+1} η_i[k] / h^{κ_i+1} over each chain."""
    import scipy.sparse as sps

    if cost == "input":
        m = par.m
        rows = par.V[: par.steps * m]
        if weights is not None:
            w = np.asarray(weights, dtype=float)
            if w.shape != (m,):
                raise ConfigError(f"plan weights: {len(w)} given for {m} new inputs")
            rows = sps.diags(np.tile(w, par.steps)) @ rows
        return sps.csr_matrix(rows)
    blocks = []
    for i, k in enumerate(par.structure.kappa):
        r = k + 1
        length = par.lengths[i]
        if length <= r:
            continue
        D = sps.eye(length, format="csr")
        for _ in range(r):
            D = (D[1:] - D[:-1]).tocsr()
        left = sps.csr_matrix((D.shape[0], par.offsets[i]))
        right = sps.csr_matrix((D.shape[0], par.size - par.offsets[i] - length))
        blocks.append(sps.hstack([left, D / h**r, right]))
    if not blocks:  # every sequence is fixed by the boundary: no difference of that order exists
        return sps.csr_matrix((0, par.size))
    return sps.csr_matrix(sps.vstack(blocks))
