"""Linear-systems structure of a controllable pair (A, B): controllability indices,
flat outputs and the flat parametrization.

For controllable (A, B) with n states and m inputs, pick columns of the controllability
matrix in Luenberger order b₁, …, b_m, Ab₁, …, Ab_m, A²b₁, … keeping those independent of
the ones kept so far; κ_i is the number kept from b_i (the controllability indices, the
Brunovsky chain lengths). With C = [b₁, Ab₁, …, A^{κ₁−1}b₁, b₂, …] and σ_i = κ₁ + … + κ_i,
the row q_i = e_{σ_i}ᵀ C⁻¹ gives the flat output y_i = q_i z. The stacked rows
T = (q_i A^j)_{i, j<κ_i} are invertible, and

    z = T⁻¹ η,   η = (y_i, y_i⁺, …) (discrete) or (y_i, y_i', …) (continuous),
    y_i^{[κ_i]} = q_i A^{κ_i} z + q_i A^{κ_i−1} B v,

which is the flat parametrization of z and v. The same algebra serves z' = Az + Bv and
z⁺ = A_h z + B_h v: only the meaning of the shift changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FlatnessError


def controllability_indices(A: np.ndarray, B: np.ndarray, *, tol: float = 1e-9) -> tuple[int, ...]:
    """Controllability indices κ_i of (A, B) by Luenberger column selection.

    A column is kept when its component orthogonal to the kept ones is larger than
    ``tol`` times its own norm. Raises :class:`FlatnessError` if (A, B) is not controllable.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    basis: list[np.ndarray] = []  # orthonormal basis of the kept columns
    kappa = [0] * m
    active = [True] * m
    power = B.copy()
    for _ in range(n):
        for i in range(m):
            if not active[i]:
                continue
            col = power[:, i]
            norm = np.linalg.norm(col)
            resid = col.copy()
            for _ in range(2):  # Gram–Schmidt twice: orthogonal to rounding
                for q in basis:
                    resid -= (q @ resid) * q
            if norm > 0 and np.linalg.norm(resid) > tol * norm:
                basis.append(resid / np.linalg.norm(resid))
                kappa[i] += 1
            else:
                # once A^j b_i depends on earlier columns, so does every A^{j+l} b_i
                active[i] = False
        power = A @ power
        if len(basis) == n:
            break
    if len(basis) < n:
        raise FlatnessError(f"(A, B) is not controllable: the controllability matrix has rank {len(basis)} < n = {n}")
    return tuple(kappa)


@dataclass(frozen=True)
class FlatStructure:
    """Flat outputs y = L z of a controllable pair and its flat parametrization.

    ``L`` (m × n) holds the flat-output rows, ``T`` (n × n) the rows q_i A^j (j < κ_i)
    ordered chain by chain, ``M`` (m × m) the rows q_i A^{κ_i−1} B (invertible) and
    ``N`` (m × n) the rows q_i A^{κ_i}.
    """

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    kappa: tuple[int, ...]
    L: np.ndarray
    T: np.ndarray
    M: np.ndarray
    N: np.ndarray

    def state_from_flag(self, flag: np.ndarray) -> np.ndarray:
        """z from the stacked shifts/derivatives η (…, n), chain by chain."""
        n = self.T.shape[0]
        flat = np.asarray(flag, dtype=float).reshape(-1, n)
        return np.linalg.solve(self.T, flat.T).T.reshape(np.shape(flag))

    def input_from_top(self, z: np.ndarray, top: np.ndarray) -> np.ndarray:
        """v from z and the highest shifts/derivatives y_i^{[κ_i]} (…, m)."""
        rhs = top - z @ self.N.T
        return np.linalg.solve(self.M, rhs.T).T


def flat_structure(
    A: np.ndarray,
    B: np.ndarray,
    *,
    reference_rows: np.ndarray | None = None,
    shift: float = 0.0,
    scale: float = 1.0,
) -> FlatStructure:
    """Flat outputs and parametrization of (A, B) (see the module docstring).

    The column selection and C⁻¹ use the pair ((A − shift·I)/scale, B/scale), which has the
    same Krylov subspaces, chain lengths and flat-output directions; for a discretized pair
    shift = 1, scale = h keeps the controllability matrix well conditioned for long chains
    and small h (A_h^j B_h alone has columns of size h^j).

    The rows q_i are defined up to scale; each is normalized so that its coefficient at
    the position where ``reference_rows[i]`` is largest equals one (so a discrete flat
    output reads as the continuous one plus O(h) corrections), or, without a reference,
    so that its largest coefficient is one.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    Ak = (A - shift * np.eye(n)) / scale
    Bk = B / scale
    kappa = controllability_indices(Ak, Bk)
    cols = []
    for i in range(m):
        col = Bk[:, i]
        for _ in range(kappa[i]):
            cols.append(col)
            col = Ak @ col
    C = np.column_stack(cols)
    Cinv = np.linalg.inv(C)
    sigma = np.cumsum(kappa) - 1
    L = Cinv[sigma, :].copy()
    for i in range(m):
        if reference_rows is not None:
            j = int(np.argmax(np.abs(reference_rows[i])))
        else:
            j = int(np.argmax(np.abs(L[i])))
        if abs(L[i, j]) < 1e-14 * np.abs(L[i]).max():
            j = int(np.argmax(np.abs(L[i])))
        L[i] /= L[i, j]
    T_rows, M_rows, N_rows = [], [], []
    for i in range(m):
        row = L[i]
        for _ in range(kappa[i]):
            T_rows.append(row)
            last = row
            row = row @ A
        M_rows.append(last @ B)
        N_rows.append(row)
    return FlatStructure(kappa, L, np.array(T_rows), np.array(M_rows), np.array(N_rows))
