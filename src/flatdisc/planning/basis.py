"""Bases for the flat-output sequences and the affine family η = η₀ + P w of the
sequences that meet the boundary conditions.

``free``: every η_i[k] is a value of its own; the fixed entries are set and the others
are the decisions w (P selects them, sparse). ``polynomial``: η_i[k] = Σ_j c_ij T_j(s_k),
Chebyshev polynomials in s_k = 2k/(len_i − 1) − 1 (well conditioned, unlike powers of k).
``bspline``: clamped B-splines of degree κ_i + 2 on uniform knots over k = 0..len_i−1
(:data:`BSPLINE_DEFAULT` of them unless given). For
the last two the boundary equalities E c = e are solved exactly (least squares with a
zero residual, checked) and P = B·null(E).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from .parametrization import FlatParametrization

if TYPE_CHECKING:
    import scipy.sparse as sps

BSPLINE_DEFAULT = 24  # coefficients per flat output when not given


@dataclass(frozen=True)
class AffineFamily:
    """η = eta0 + P w: every sequence in the basis that meets the boundary conditions."""

    eta0: np.ndarray
    P: sps.csr_matrix | np.ndarray
    basis: str
    coefficients: tuple[int, ...] | None  # per flat output, for polynomial/bspline

    @property
    def dof(self) -> int:
        return int(self.P.shape[1])

    def eta(self, w: np.ndarray) -> np.ndarray:
        return self.eta0 + self.P @ w


def _chebyshev(length: int, count: int) -> np.ndarray:
    s = np.linspace(-1.0, 1.0, length) if length > 1 else np.zeros(1)
    return np.polynomial.chebyshev.chebvander(s, count - 1)


def _bspline(length: int, count: int, degree: int) -> np.ndarray:
    from scipy.interpolate import BSpline

    degree = min(degree, count - 1)
    inner = count - degree - 1
    knots = np.concatenate(
        [np.zeros(degree + 1), np.linspace(0.0, length - 1.0, inner + 2)[1:-1], np.full(degree + 1, length - 1.0)]
    )
    return BSpline.design_matrix(np.arange(length, dtype=float), knots, degree).toarray()


def affine_family(
    par: FlatParametrization, fixed: np.ndarray, values: np.ndarray, basis: str, coefficients: int | None
) -> AffineFamily:
    """The sequences of ``basis`` with η[fixed] = values, as η₀ + P w."""
    import scipy.linalg as sla
    import scipy.sparse as sps

    size = par.size
    if basis == "free":
        eta0 = np.zeros(size)
        eta0[fixed] = values
        free = np.setdiff1d(np.arange(size), fixed)
        P = sps.csr_matrix((np.ones(len(free)), (free, np.arange(len(free)))), shape=(size, len(free)))
        return AffineFamily(eta0, P, basis, None)
    conds = np.bincount(np.searchsorted(np.asarray(par.offsets), fixed, side="right") - 1, minlength=par.m)
    counts = []
    blocks = []
    for i, k in enumerate(par.structure.kappa):
        length = par.lengths[i]
        if coefficients is not None:
            count = int(coefficients)
        elif basis == "polynomial":
            count = int(conds[i]) + 2
        else:  # B-splines: enough pieces for a smooth plan, few enough for a fast bounded solve
            count = min(length, max(int(conds[i]) + 2, BSPLINE_DEFAULT))
        if count > length:
            raise ConfigError(
                f"plan coefficients = {count} exceed the {length} samples of flat output {i + 1}; "
                "use fewer coefficients or the free basis"
            )
        counts.append(count)
        blocks.append(_chebyshev(length, count) if basis == "polynomial" else _bspline(length, count, k + 2))
    B = sla.block_diag(*blocks)
    E = B[fixed]
    c_p, *_ = np.linalg.lstsq(E, values, rcond=None)
    miss = np.abs(E @ c_p - values).max(initial=0.0)
    if miss > 1e-9 * (1.0 + np.abs(values).max(initial=0.0)):
        raise ConfigError(
            f"the {basis} basis with {counts} coefficients cannot meet the boundary conditions "
            f"(residual {miss:.3g}); use more coefficients (at least {list(conds)} per flat output)"
        )
    null = sla.null_space(E)
    return AffineFamily(B @ c_p, B @ null, basis, tuple(counts))


def minimise(G: sps.csr_matrix, family: AffineFamily) -> np.ndarray:
    """w minimising ‖G(η₀ + P w)‖², by a direct solve: the sparse augmented system
    [[I, −GP], [(GP)ᵀ, 0]] [r; w] = [Gη₀; 0] for the free basis (conditioned like GP,
    not its square), dense least squares (SVD) otherwise."""
    import scipy.sparse as sps

    g0 = G @ family.eta0
    if family.dof == 0:
        return np.zeros(0)
    scale = float(abs(G).max()) or 1.0
    Gs = G / scale
    GP = Gs @ family.P
    g0s = g0 / scale
    if sps.issparse(GP):
        import scipy.sparse.linalg as spla

        rows, cols = GP.shape
        K = sps.bmat([[sps.eye(rows), -GP], [GP.T, None]], format="csc")
        sol = spla.spsolve(K, np.concatenate([g0s, np.zeros(cols)]))
        w = sol[rows:]
        if not np.isfinite(w).all():
            raise ConfigError("the planning least-squares system is singular")
        return w
    w, *_ = np.linalg.lstsq(GP, -g0s, rcond=None)
    return w
