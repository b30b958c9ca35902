"""The decoupling matrix D of :mod:`flatdisc.certificate.derive`: pivots and kernel for the
input change w = β(ξ) w̃ (chosen so that the kernel has no denominators), and the solve of
d(ξ, w) = v for w by Cramer's rule in the sparse rational field modulo S² + C² = 1."""

from __future__ import annotations

import itertools
import random

import numpy as np
import sympy as sp

from ..errors import FlatnessError
from .derive_algebra import _INVERSES, _Algebra


def _compress_affine(
    alg: _Algebra, D: sp.Matrix, q: int, m: int, w, rng: random.Random, label, name: str, shown
) -> tuple[sp.Matrix, list[sp.Expr], str]:
    """The input change w = β(ξ) w̃ for an affine d = a + D w of rank q < m: β = [C | N] with N a
    basis of ker D, so that only w̃₁…w̃_q act; (β, w̃ = β⁻¹w in readable inputs, a description
    of the acting ones)."""
    choices = _pivots(alg, D, q, rng)
    if not choices:
        raise FlatnessError(f"{name}: cannot compress the decoupling matrix {shown(D)} (rank {q})")
    best = None
    for R, P in choices:
        # kernel vectors k_f = e_f − Σ_P (D_RP⁻¹ D_Rf)_p e_p for the free columns f
        DRP = D.extract(R, P)
        kernel = []
        for f in (j for j in range(m) if j not in P):
            sol = _linsolve(alg, DRP, D.extract(R, [f]))
            k = sp.zeros(m, 1)
            k[f] = 1
            for p_idx, val in zip(P, sol, strict=True):
                k[p_idx] = alg.reduce(-val)
            kernel.append(k)
        # prefer a kernel without denominators: a denominator of β⁻¹ is a spurious singularity
        score = (
            sum(
                sp.Poly(sp.denom(e), *sorted(e.free_symbols, key=str)).total_degree() if e.free_symbols else 0
                for k in kernel
                for e in k
            ),
            sum(sp.count_ops(e) for k in kernel for e in k),
        )
        if best is None or score < best[0]:
            best = (score, P, kernel)
    _, P, kernel = best
    # [e_P | kernel] is invertible (its free rows are the identity)
    beta = sp.Matrix.hstack(*[sp.eye(m)[:, c] for c in P], *kernel)
    binv = beta.inv().applyfunc(alg.reduce)
    meaning = [alg.reduce(e.subs(label)) for e in binv * sp.Matrix(w)]
    return beta, meaning, ", ".join(sp.sstr(alg.back(e)) for e in meaning[:q])


def _pivots(alg: _Algebra, D: sp.Matrix, q: int, rng: random.Random) -> list[tuple[list[int], list[int]]]:
    """Every choice of q rows R and q columns P of D with D[R, P] generically invertible
    (decided at a random point; a fixed row choice R, every column choice)."""
    for _ in range(3):
        pt = alg.point(sorted(D.free_symbols, key=str), rng)
        try:
            Dn = np.array(D.xreplace(pt).evalf(30), dtype=complex).real
        except (TypeError, ValueError):
            continue
        if not np.isfinite(Dn).all():
            continue
        tol = 1e-9 * max(1.0, np.abs(Dn).max())
        rows: list[int] = []
        for i in range(Dn.shape[0]):
            if np.linalg.matrix_rank(Dn[[*rows, i], :], tol=tol) == len(rows) + 1:
                rows.append(i)
            if len(rows) == q:
                break
        if len(rows) != q:
            continue
        out = [
            (rows, list(P))
            for P in itertools.combinations(range(Dn.shape[1]), q)
            if np.linalg.matrix_rank(Dn[np.ix_(rows, list(P))], tol=tol) == q
        ]
        if out:
            return out
    return []


def _primitive(alg: _Algebra, col: sp.Matrix) -> sp.Matrix:
    """col divided by the gcd of its entries (fewer spurious factors in what follows)."""
    entries = [alg.reduce(e) for e in col]
    nz = [e for e in entries if e != 0]
    if not nz:
        return col
    try:
        g = sp.gcd_list([sp.numer(e) for e in nz])
    except (sp.PolynomialError, sp.GeneratorsNeeded):
        return sp.Matrix(entries)
    if g == 0:
        return sp.Matrix(entries)
    return sp.Matrix([alg.reduce(e / g) for e in entries])


def _affine_columns(alg: _Algebra, D: sp.Matrix, q: int, w, rng) -> list[int] | None:
    """q columns of D free of w that span its column space, or None."""
    free = [j for j in range(D.cols) if not D[:, j].has(*w) and any(e != 0 for e in D[:, j])]
    for J in itertools.combinations(free, q):
        CJ = D[:, list(J)]
        if alg.rank(CJ, rng) == q and alg.rank(sp.Matrix.hstack(CJ, D), rng) == q:
            return list(J)
    return None


def _solve(alg: _Algebra, ds, D: sp.Matrix, w, v, name: str) -> dict[sp.Symbol, sp.Expr]:
    """w(ξ, v) with d(ξ, w) = v: linear when d is affine in w; an input that enters through one
    invertible function h (tan, sin, exp, …) is solved for through T = h(w_j)."""
    dvec = sp.Matrix(ds)
    unknowns: list[sp.Symbol] = []
    inverse: dict[sp.Symbol, tuple[sp.Symbol, sp.Expr]] = {}
    for j, wj in enumerate(w):
        if not any(D[i, j].has(*w) for i in range(D.rows)) and not _second(dvec, wj, w):
            unknowns.append(wj)
            continue
        apps = {a for a in dvec.atoms(sp.Function) if a.has(wj)}
        heads = {a for a in apps if a.args == (wj,)}
        if len(heads) != 1 or type(next(iter(heads))) not in _INVERSES:
            raise FlatnessError(
                f"{name}: the input {wj} enters the highest derivatives of the flat outputs non-affinely "
                f"(through {', '.join(sorted(map(str, apps))) or 'powers'}); cannot solve for it"
            )
        (h,) = heads
        T = sp.Dummy(f"T_{wj}", real=True)
        dvec = dvec.xreplace({h: T})
        if dvec.has(wj):
            raise FlatnessError(f"{name}: the input {wj} enters through {h} and otherwise; cannot solve for it")
        inverse[wj] = (T, _INVERSES[type(h)](T))
        unknowns.append(T)
    fast = _solve_field(alg, dvec, unknowns, v)
    if fast is not None:
        values = dict(zip(unknowns, fast, strict=True))
    else:
        dvec = dvec.applyfunc(alg.reduce)
        M = dvec.jacobian(unknowns).applyfunc(alg.reduce)
        if M.has(*unknowns):
            raise FlatnessError(f"{name}: the highest derivatives of the flat outputs cannot be solved for the inputs")
        a = (dvec - M * sp.Matrix(unknowns)).applyfunc(alg.reduce)
        values = dict(zip(unknowns, _linsolve(alg, M, sp.Matrix(v) - a), strict=True))
    out: dict[sp.Symbol, sp.Expr] = {}
    for wj in w:
        if wj in inverse:
            T, inv = inverse[wj]
            out[wj] = inv.xreplace({T: values[T]})
        else:
            out[wj] = values[wj]
    return out


def _nf(alg: _Algebra, f, gens: list[sp.Symbol]):
    """f with numerator and denominator reduced modulo S² + C² − 1 (a field element)."""
    R = f.numer.ring
    ideal = [R(s**2 + c**2 - 1) for s, c in alg.pairs.values() if s in gens and c in gens]
    if not ideal:
        return f
    return f.field.new(f.numer.rem(ideal), f.denom.rem(ideal))


def _det(alg: _Algebra, M: list[list], gens) -> object:
    """Determinant by cofactors (small matrices), normalised after each product."""
    n = len(M)
    if n == 1:
        return M[0][0]
    total = None
    for j in range(n):
        if not M[0][j]:
            continue
        minor = [row[:j] + row[j + 1 :] for row in M[1:]]
        term = _nf(alg, M[0][j] * _det(alg, minor, gens), gens)
        term = term if j % 2 == 0 else -term
        total = term if total is None else total + term
    return _nf(alg, total, gens) if total is not None else M[0][0].field.zero


def _solve_field(alg: _Algebra, dvec: sp.Matrix, unknowns: list, v) -> list[sp.Expr] | None:
    """d(ξ, U) = v, d affine in the unknowns U, by Cramer's rule in the sparse rational field."""
    if len(unknowns) > 4:
        return None
    got = alg.field_of(list(dvec), [*unknowns, *v])
    if got is None:
        return None
    K, elems, gens, masks = got
    if set(masks) and any(a.has(*unknowns) for a in masks):
        return None
    idx = {g: K.gens[i] for i, g in enumerate(gens)}
    U = [idx[u] for u in unknowns]
    M = [[_nf(alg, d.diff(u), gens) for u in U] for d in elems]
    if any(Mij.diff(u) for row in M for Mij in row for u in U):
        raise FlatnessError("the highest derivatives of the flat outputs are not affine in the inputs solved for")
    rhs = [
        _nf(alg, idx[vi] - (d - sum((Mij * u for Mij, u in zip(row, U, strict=True)), K.zero)), gens)
        for vi, d, row in zip(v, elems, M, strict=True)
    ]
    return _cramer(alg, M, rhs, gens, masks)


def _linsolve(alg: _Algebra, M: sp.Matrix, rhs: sp.Matrix) -> list[sp.Expr]:
    """M⁻¹ rhs: Gaussian elimination in the sparse rational function field (exact, cancelled at
    each step); by Cramer's rule on expressions where the entries are not rational over QQ."""
    fast = _linsolve_field(alg, M, rhs)
    if fast is not None:
        return fast
    M = M.applyfunc(alg.reduce)
    det = alg.reduce(M.det(method="berkowitz"))
    if det == 0:
        raise FlatnessError("the decoupling matrix is singular")
    adj = M.adjugate(method="berkowitz").applyfunc(alg.reduce)
    return [
        alg.reduce(alg.reduce(sum((adj[i, k] * rhs[k] for k in range(M.rows)), sp.Integer(0))) / det)
        for i in range(M.rows)
    ]


def _linsolve_field(alg: _Algebra, M: sp.Matrix, rhs: sp.Matrix) -> list[sp.Expr] | None:
    """M⁻¹ rhs by Cramer's rule in the sparse rational field (None where it does not apply)."""
    n = M.rows
    if n > 4:
        return None
    got = alg.field_of([*M, *rhs])
    if got is None:
        return None
    K, elems, gens, masks = got
    elems = [_nf(alg, e, gens) for e in elems]
    A = [elems[i * n : (i + 1) * n] for i in range(n)]
    b = elems[n * n :]
    return _cramer(alg, A, b, gens, masks)


def _cramer(alg: _Algebra, A: list[list], b: list, gens: list[sp.Symbol], masks) -> list[sp.Expr]:
    """x = A⁻¹b for a square A over the field, by Cramer's rule x_j = det A_j / det A (A_j: A
    with column j replaced by b), normalised, the masked atoms put back; FlatnessError where
    det A ≡ 0."""
    det = _det(alg, A, gens)
    if not det.numer:
        raise FlatnessError("the decoupling matrix is singular")
    back = {d: a for a, d in masks.items()}
    out = []
    for j in range(len(b)):
        Aj = [row[:j] + [r] + row[j + 1 :] for row, r in zip(A, b, strict=True)]
        out.append(alg._normal(_det(alg, Aj, gens) / det, gens).xreplace(back))
    return out


def _second(dvec: sp.Matrix, wj: sp.Symbol, w) -> bool:
    """Does any entry of dvec depend non-affinely on wj?"""
    return any(sp.diff(e, wj).has(*w) for e in dvec if e.has(wj))
