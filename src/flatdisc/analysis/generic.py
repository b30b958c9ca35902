"""Generic-rank linear algebra at random points.

A distribution or codistribution built from analytic functions has a *generic* rank:
its rank on an open dense set. Evaluating at a random point gives that rank with
probability one, which avoids the expression swell of symbolic elimination. The points
are random rationals (seeded, reported); the linear algebra is in double precision with
ranks read off the singular values relative to the largest one. Every decision records
its margin (smallest kept and largest dropped relative singular value) so a report can
say how clear-cut the ranks were.
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from ..errors import RefusalError


class NumericalError(RefusalError):
    """A numerical-library failure (an SVD that does not converge, …) inside a rank decision."""


def numerical(call, what: str):
    """Run ``call()``; a failure of the numerical libraries inside it (a singular solve, an
    overflow, mpmath's non-convergence) becomes one :class:`NumericalError` line."""
    try:
        return call()
    except (ArithmeticError, np.linalg.LinAlgError, RuntimeError) as exc:
        raise NumericalError(f"{what}: {type(exc).__name__}: {exc}") from exc


PRECISIONS = (40, 80)
"""The digits of the escalation after double precision: each rank test that was not
clear-cut is repeated with more digits (see :meth:`RankLog.clear_cut`)."""

RANK_TOL = 1e-8


@dataclass
class RankLog:
    """Margins of all rank decisions made: the worst (smallest) kept and the worst
    (largest) dropped singular value, each relative to the largest of its matrix."""

    smallest_kept: float = 1.0
    largest_dropped: float = 0.0
    decisions: int = 0
    notes: list[str] = field(default_factory=list)

    def record(self, s: np.ndarray, rank: int) -> None:
        self.decisions += 1
        if s.size == 0 or s[0] == 0:
            return
        rel = s / s[0]
        if rank > 0:
            self.smallest_kept = min(self.smallest_kept, float(rel[rank - 1]))
        if rank < rel.size:
            self.largest_dropped = max(self.largest_dropped, float(rel[rank]))

    def clear_cut(self, backend: Backend) -> bool:
        """Whether every rank decision was clear-cut: in double precision a dropped singular
        value ≤ 1e-12 and a kept one ≥ 1e5 times the largest dropped (relative to the
        largest of its matrix); at d digits a dropped one ≤ tol·1e-4 (tol = 10^−(d/2+2),
        the rank threshold) and a kept one ≥ 1e5 times the largest dropped."""
        if backend.dps is None:
            return self.largest_dropped <= 1e-12 and self.smallest_kept >= 1e5 * max(self.largest_dropped, 1e-16)
        floor = 10.0 ** (-backend.dps)
        return self.largest_dropped <= backend.tol * 1e-4 and self.smallest_kept >= 1e5 * max(
            self.largest_dropped, floor
        )

    def margins(self) -> str:
        """The worst margins as text."""
        return f"smallest kept {self.smallest_kept:.1e}, largest dropped {self.largest_dropped:.1e}"

    def as_dict(self) -> dict[str, float | int]:
        return {
            "decisions": self.decisions,
            "smallest_kept_singular_value": self.smallest_kept,
            "largest_dropped_singular_value": self.largest_dropped,
        }


def _svd_rank(s: np.ndarray, tol: float) -> int:
    return int(np.sum(s > tol * s[0])) if s.size and s[0] > 0 else 0


def _ranked_svd(M: np.ndarray, log: RankLog | None, backend: Backend):
    """(U, s, Vᵀ, r): the SVD M = U diag(s) Vᵀ and the numerical rank r (singular values
    above tol·σ_max), recorded in ``log``; FloatingPointError on non-finite entries."""
    if not backend.isfinite(M):
        raise FloatingPointError("non-finite entries in a rank computation")
    U, s, Vt = backend.svd(M)
    r = _svd_rank(s, backend.tol)
    if log is not None:
        log.record(s, r)
    return U, s, Vt, r


def rank_of(M: np.ndarray, log: RankLog | None = None, backend: Backend | None = None) -> int:
    """Numerical rank: singular values above tol·σ_max."""
    backend = backend or FLOAT
    M = np.atleast_2d(np.asarray(M))
    if M.size == 0:
        return 0
    return _ranked_svd(M, log, backend)[3]


def column_space(M: np.ndarray, log: RankLog | None = None, backend: Backend | None = None):
    """(orthonormal basis of the column space, orthonormal basis of its orthogonal
    complement) of an n × k matrix; the complement's columns are the annihilating rows."""
    backend = backend or FLOAT
    M = np.asarray(M)
    n = M.shape[0]
    if M.shape[1] == 0:
        eye = backend.asarray(np.eye(n))
        return eye[:, :0], eye
    U, _, _, r = _ranked_svd(M, log, backend)
    return U[:, :r], U[:, r:]


def null_space(rows: np.ndarray, log: RankLog | None = None, backend: Backend | None = None) -> np.ndarray:
    """Orthonormal basis (columns) of {w : rows·w = 0}."""
    backend = backend or FLOAT
    rows = np.atleast_2d(np.asarray(rows))
    n = rows.shape[1]
    if rows.shape[0] == 0:
        return backend.asarray(np.eye(n))
    _, _, Vt, r = _ranked_svd(rows, log, backend)
    return Vt[r:].T


def independent_columns(M: sp.Matrix, point: Mapping[sp.Symbol, sp.Expr], rank: int) -> list[int]:
    """The first columns of M, greedily from the left, that are linearly independent at
    ``point`` (exact rank), stopping when ``rank`` of them are found."""
    Mn = M.subs(point)
    chosen: list[int] = []
    for j in range(M.shape[1]):
        if sp.Matrix.hstack(*[Mn[:, c] for c in chosen], Mn[:, j]).rank() > len(chosen):
            chosen.append(j)
        if len(chosen) == rank:
            break
    return chosen


def random_rational(
    rng: random.Random, center: float = 0.0, spread: float = 0.5, *, positive: bool = False
) -> sp.Rational:
    """center + a random rational in [−spread, spread] with denominator 1000, kept away
    from center by at least spread/10 (so a symmetric operating point is left)."""
    k = rng.randint(100, 1000) * (1 if positive or rng.random() < 0.5 else -1)
    return sp.Rational(repr(float(center))) + sp.Rational(k, 1000) * sp.Rational(repr(float(spread)))


def sample_parameters(
    parameters: Mapping[sp.Symbol, float | None], rng: random.Random, *, step: sp.Symbol | None = None
) -> dict[sp.Symbol, sp.Rational]:
    """Values for every parameter: the given ones, and random positive rationals for the
    symbolic ones (the step h in [0.1, 0.3], others in [0.5, 1.5])."""
    out: dict[sp.Symbol, sp.Rational] = {}
    for p, val in parameters.items():
        if val is not None:
            out[p] = sp.Rational(repr(float(val)))
        elif p == step or p.name == "h":
            out[p] = sp.Rational(rng.randint(100, 300), 1000)
        else:
            out[p] = sp.Rational(rng.randint(500, 1500), 1000)
    return out


def rational_point(rng: random.Random, center: Sequence[float] | None, size: int, spread: float) -> list[sp.Rational]:
    """A random rational point of the given size around ``center`` (or around 0)."""
    c = list(center) if center is not None else [0.0] * size
    c = (c + [0.0] * size)[:size]
    return [random_rational(rng, ci, spread) for ci in c]


class Backend:
    """Arithmetic for the numerics: double precision (numpy) or mpmath at ``dps`` digits.

    Arrays are numpy arrays, of float or of mpmath numbers (dtype object); only the
    linear solves and singular value decompositions differ.
    """

    def __init__(self, dps: int | None = None) -> None:
        self.dps = dps
        self.tol = RANK_TOL if dps is None else 10.0 ** (-(dps // 2 + 2))
        self.name = "float64" if dps is None else f"mpmath ({dps} digits)"

    def context(self):
        import mpmath

        return mpmath.workdps(self.dps) if self.dps is not None else _Null()

    def modules(self) -> str:
        return "numpy" if self.dps is None else "mpmath"

    def asarray(self, values) -> np.ndarray:
        if self.dps is None:
            return np.asarray(values, dtype=float)
        import mpmath

        def conv(v):
            if isinstance(v, (mpmath.mpf, mpmath.mpc)):
                return v
            if isinstance(v, sp.Basic):
                return mpmath.mpmathify(sp.N(v, self.dps))
            return mpmath.mpmathify(v)

        arr = np.asarray(values, dtype=object)
        return np.vectorize(conv, otypes=[object])(arr) if arr.size else arr

    def number(self, value: sp.Expr | float):
        if self.dps is None:
            return float(value)
        import mpmath

        number = value if isinstance(value, sp.Basic) else sp.Float(value, self.dps + 5)
        return mpmath.mpmathify(sp.N(number, self.dps + 5))

    def solve(self, A: np.ndarray, b: np.ndarray) -> np.ndarray:
        """x with A·x = b for a square A and one or several right-hand sides (columns of b).

        In mpmath arithmetic A is factored once (Gaussian elimination with partial
        pivoting on the whole augmented matrix [A | b]), not once per column; a singular
        pivot raises ZeroDivisionError as mpmath's own solver does.
        """
        if self.dps is None:
            return np.linalg.solve(A, b)
        return _mp_solve(A, b)

    def svd(self, M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full U, singular values (float, descending), full Vᵀ.

        mpmath's SVD can stop with "no convergence" on matrices with clustered singular
        values; it is then retried with twice the digits, and if that fails too the
        failure becomes a :class:`NumericalError` (one line, no traceback)."""
        if self.dps is None:
            try:
                return np.linalg.svd(M, full_matrices=True)
            except np.linalg.LinAlgError as exc:
                raise NumericalError(f"singular value decomposition failed in double precision: {exc}") from exc
        import mpmath

        r, c = M.shape
        for dps in (self.dps, 2 * self.dps):
            try:
                with mpmath.workdps(dps):
                    U, S, V = mpmath.svd_r(mpmath.matrix(M.tolist()), full_matrices=True)
                break
            except (RuntimeError, ZeroDivisionError) as exc:
                failure = exc
        else:
            raise NumericalError(f"singular value decomposition failed at {2 * self.dps} digits: {failure}")
        s = np.array([float(S[i]) for i in range(min(r, c))])
        Un = np.array([[U[i, j] for j in range(r)] for i in range(r)], dtype=object)
        Vn = np.array([[V[i, j] for j in range(c)] for i in range(c)], dtype=object)
        return Un, s, Vn

    def isfinite(self, M: np.ndarray) -> bool:
        if self.dps is None:
            return bool(np.isfinite(M).all())
        import mpmath

        return all(mpmath.isfinite(v) for v in np.asarray(M, dtype=object).ravel())

    def maxabs(self, M: np.ndarray) -> float:
        M = np.asarray(M)
        return float(max((abs(v) for v in M.ravel()), default=0.0))


def _mp_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Gaussian elimination with partial pivoting on [A | b] over mpmath numbers (the
    current working precision); b is a vector or a matrix of right-hand sides."""
    import mpmath

    A = np.asarray(A, dtype=object)
    b = np.asarray(b, dtype=object)
    vector = b.ndim == 1
    B = b.reshape(-1, 1) if vector else b
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n:
        raise np.linalg.LinAlgError(
            f"solve needs a square matrix and matching right-hand sides, got {A.shape} and {b.shape}"
        )
    k = B.shape[1]
    rows = [[mpmath.mpmathify(v) for v in A[i]] + [mpmath.mpmathify(v) for v in B[i]] for i in range(n)]
    scale = max((abs(v) for row in rows for v in row[:n]), default=mpmath.mpf(0))
    tiny = scale * mpmath.eps * n
    for j in range(n):
        piv = max(range(j, n), key=lambda i: abs(rows[i][j]))
        if abs(rows[piv][j]) <= tiny:
            raise ZeroDivisionError("matrix is numerically singular")
        rows[j], rows[piv] = rows[piv], rows[j]
        pj = rows[j]
        inv = 1 / pj[j]
        for i in range(j + 1, n):
            ri = rows[i]
            factor = ri[j] * inv
            if factor:
                for c in range(j + 1, n + k):
                    ri[c] -= factor * pj[c]
    X = [[mpmath.mpf(0)] * k for _ in range(n)]
    for i in range(n - 1, -1, -1):
        ri = rows[i]
        inv = 1 / ri[i]
        for c in range(k):
            acc = ri[n + c]
            for q in range(i + 1, n):
                acc -= ri[q] * X[q][c]
            X[i][c] = acc * inv
    out = np.empty((n, k), dtype=object)
    for i in range(n):
        for c in range(k):
            out[i, c] = X[i][c]
    return out[:, 0] if vector else out


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


FLOAT = Backend()
