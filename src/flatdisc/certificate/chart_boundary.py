"""The chart boundary of a certificate: the factors of det DΦ and of the denominators of
ψ, g and F, each shown once (up to sign and constant factors), in a readable form; a
determinant that is a polynomial in sin θ, cos θ is simplified first."""

from __future__ import annotations

from collections.abc import Mapping

import sympy as sp

from ..model.display import shown
from ..model.manifold import StateSpace
from ..model.system import Certificate, ContinuousSystem
from .algebraize import Algebraizer, reduce
from .zero_test import test_zero


def _factors(src: sp.Expr) -> list[sp.Expr]:
    """Irreducible factors of ``src``, or ``src`` itself where SymPy cannot factor it
    (e.g. powers with rational exponents of non-polynomial bases). A positive rational
    power b^(p/q) vanishes where b does: its factors are those of b."""
    if src.is_Pow and src.exp.is_Rational and src.exp > 0 and not src.exp.is_Integer:
        return _factors(src.base)
    try:
        _, factors = sp.factor_list(src)
        return [fac for fac, _mult in factors]
    except (sp.PolynomialError, sp.GeneratorsNeeded, TypeError, ValueError, NotImplementedError):
        return [src]


def _circle_sources(e: sp.Expr) -> list[sp.Expr] | None:
    """The irreducible factors of numerator and denominator of e as polynomials in the
    variables, sin θ and cos θ, without those that are constant modulo
    sin² θ + cos² θ = 1 (None where e has other non-rational atoms)."""
    alg = Algebraizer(keep_constants=True)
    R = alg(e)
    if not alg.exact or alg.atoms:
        return None
    back = {x: f(theta) for theta, pair in alg.circles.items() for x, f in zip(pair, (sp.sin, sp.cos), strict=True)}
    out = []
    for part in sp.fraction(sp.cancel(sp.together(R))):
        for fac in _factors(part):
            red = fac
            for s, c in alg.circles.values():
                red = sp.rem(sp.expand(red), s**2 + c**2 - 1, s) if red.has(s) else red
            if not sp.expand(red).is_number:
                out.append(fac.xreplace(back))
    return out


def _readable(fac: sp.Expr) -> sp.Expr:
    """A trigonometric factor in its shortest form (cos(θ0 − θ1) rather than its expansion)."""
    if fac.has(sp.sin, sp.cos) and sp.count_ops(fac) < 60:
        try:
            short = sp.trigsimp(fac)
            if sp.count_ops(short) < sp.count_ops(fac) and not short.has(sp.pi):
                return short
        except (sp.PolynomialError, TypeError, ValueError, NotImplementedError):
            pass
    return fac


def _simplified(e: sp.Expr) -> sp.Expr:
    try:
        return reduce(e)
    except (sp.PolynomialError, TypeError, ValueError, NotImplementedError):
        return e


BORDERED_MAX = 8  # size of the tangent-space Jacobian up to which its determinant is computed


def tangent_jacobian(system: ContinuousSystem, xi: tuple[sp.Symbol, ...], D: sp.Matrix) -> sp.Matrix:
    """A square polynomial test of DΦ on the tangent space of M: DΦ·T with T the
    polynomial tangent frame of the SO(3) blocks (vec(R·Êᵢ)) and of the S¹ blocks
    ((−s, c)), and for S², S³ blocks (no polynomial frame) the bordered rows qᵀ; regular
    exactly where DΦ restricted to T_ξM is."""
    index = {q: i for i, q in enumerate(xi)}
    cols: list[list[sp.Expr]] = []
    rows: list[sp.Expr] = []
    replaced: set[int] = set()
    for b in system.manifolds:
        idx = [index[q] for q in b.states]
        if b.kind == "SO3":
            R = b.matrix()
            for k in range(3):
                E = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
                E[(k + 1) % 3][(k + 2) % 3], E[(k + 2) % 3][(k + 1) % 3] = -1, 1  # Ê_k
                RE = R * sp.Matrix(E)
                col = [sp.Integer(0)] * len(xi)
                for i in range(3):
                    for j in range(3):
                        col[idx[3 * i + j]] = RE[i, j]
                cols.append(col)
            replaced.update(idx)
        elif b.kind == "S1":
            c, s_ = b.states
            col = [sp.Integer(0)] * len(xi)
            col[idx[0]], col[idx[1]] = -s_, c
            cols.append(col)
            replaced.update(idx)
        else:
            rows.append(sp.Matrix([b.constraints()[0]]).jacobian(xi))
    for i in range(len(xi)):
        if i not in replaced:
            col = [sp.Integer(0)] * len(xi)
            col[i] = sp.Integer(1)
            cols.append(col)
    T = sp.Matrix(cols).T
    M = D
    for r in rows:
        M = M.col_join(r)
    return M * T


def chart_boundary(system: ContinuousSystem, cert: Certificate, F: tuple[sp.Expr, ...]) -> tuple[sp.Expr, ...]:
    """Factors of det DΦ (numerator and denominator) and of the denominators of ψ, g, F
    that depend on ξ, each up to sign, without duplicates; det DΦ is factored as a
    polynomial in sin θ, cos θ without the factors that are constant modulo
    sin² θ + cos² θ = 1, and a source that cannot be factored is reported unfactored.
    On a manifold, det DΦ is that of :func:`tangent_jacobian` (computed up to
    :data:`BORDERED_MAX` rows), and the denominators of Φ count too."""
    xi = (*system.states, *cert.compensator_states)
    D = sp.Matrix(cert.coordinates).jacobian(xi)
    extra: tuple[sp.Expr, ...] = ()
    sources: list[sp.Expr] = []
    if system.manifolds:
        extra = cert.coordinates
        D = tangent_jacobian(system, xi, D) if len(cert.coordinates) <= BORDERED_MAX else None
    if D is not None:
        det = D.det(method="berkowitz")
        det_sources = _circle_sources(det)
        if det_sources is None:
            det = _simplified(det)
            det_sources = [sp.numer(det), sp.denom(det)]
        sources += det_sources
    for e in (*cert.feedback, *cert.compensator_dynamics, *F, *extra):
        sources.append(sp.denom(sp.together(e)))
    found: list[sp.Expr] = []
    P = StateSpace(xi, system.manifolds).parametrization()[1] if system.manifolds else {}
    for src in sources:
        if src.is_number:
            continue
        for fac in _factors(src):
            if not (fac.free_symbols & set(xi)) or _simplified(fac).is_number:
                continue  # constant, or a condition on the parameters only
            if P and sp.cancel(sp.together(fac.xreplace(P))).is_number:
                continue  # constant on the manifold (c² + s² = 1)
            fac = _readable(fac)
            if fac.could_extract_minus_sign():
                fac = -fac
            if not any(_same_factor(fac, g) for g in found):
                found.append(fac)
    return _on_manifold_only(system, found) if system.manifolds else tuple(found)


def _covering(system: ContinuousSystem) -> tuple[dict[sp.Symbol, sp.Expr], set[sp.Expr]] | None:
    """A rational map onto all of each manifold block (SO(3): R(q)/|q|² of a quaternion
    q ≠ 0, which reaches every rotation; S¹: ((a² − b²), 2ab)/(a² + b²); S²: the Hopf map
    of a quaternion), and the norms |q|² (never 0) — or None where a block has no such
    map here (S³)."""
    subs: dict[sp.Symbol, sp.Expr] = {}
    norms: set[sp.Expr] = set()
    for k, b in enumerate(system.manifolds):
        if b.kind == "S3":
            return None
        if b.kind == "S1":
            a, c = sp.symbols(f"_a{k} _b{k}", real=True)
            n = a**2 + c**2
            values = [(a**2 - c**2) / n, 2 * a * c / n]
        else:
            w, x, y, z = sp.symbols(f"_w{k} _x{k} _y{k} _z{k}", real=True)
            n = w**2 + x**2 + y**2 + z**2
            R = [
                [w**2 + x**2 - y**2 - z**2, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), w**2 - x**2 + y**2 - z**2, 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), w**2 - x**2 - y**2 + z**2],
            ]
            values = [R[i][j] / n for i in range(3) for j in range(3)] if b.kind == "SO3" else [r[2] / n for r in R]
        norms.add(sp.expand(n))
        subs.update(zip(b.states, values, strict=True))
    return subs, norms


def _zero_set_key(fac: sp.Expr, subs: dict[sp.Symbol, sp.Expr], norms: set[sp.Expr]) -> frozenset[sp.Expr] | None:
    """The irreducible factors (up to sign) of the numerator of fac on the covering map,
    without the norms: where fac vanishes on the manifold (None if it cannot be factored)."""
    try:
        num = sp.numer(sp.cancel(sp.together(fac.xreplace(subs))))
        out = set()
        for f in _factors(sp.expand(num)):
            f = sp.expand(f)
            if f.is_number or f in norms or sp.expand(-f) in norms:
                continue
            out.add(-f if f.could_extract_minus_sign() else f)
        return frozenset(out)
    except (sp.PolynomialError, TypeError, ValueError, NotImplementedError):
        return None


def _on_manifold_only(system: ContinuousSystem, found: list[sp.Expr]) -> tuple[sp.Expr, ...]:
    """The factors as conditions on the manifold: one that never vanishes there is left
    out, and so is one whose zero set on the manifold is covered by simpler factors
    (decided on a rational map onto the whole manifold, :func:`_covering`)."""
    cover = _covering(system)
    if cover is None:
        return tuple(found)
    subs, norms = cover
    kept: list[tuple[sp.Expr, frozenset | None]] = []
    for fac in sorted(found, key=sp.count_ops):
        key = _zero_set_key(fac, subs, norms)
        if key is not None:
            if not key:
                continue  # never zero on the manifold
            if key <= frozenset().union(*(k for _, k in kept if k is not None)):
                continue  # vanishes only where a simpler factor does
        kept.append((fac, key))
    order = {id(f): i for i, f in enumerate(found)}
    return tuple(f for f, _ in sorted(kept, key=lambda fk: order[id(fk[0])]))


def _same_factor(f: sp.Expr, g: sp.Expr) -> bool:
    """f = g identically (modulo sin² + cos² = 1), decided like the certificate identity."""
    if f.free_symbols != g.free_symbols:
        return False
    if sp.expand(f - g) == 0:
        return True
    return test_zero(f - g).zero


def shown_boundary(
    factors: tuple[sp.Expr, ...], parameters: Mapping[sp.Symbol, float | None]
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The chart boundary factors as printed for the configured system, and notes on the
    factors left out: each factor b with the numeric parameters substituted
    (:func:`flatdisc.model.display.shown`), without its constant content (20·x1 + 20 → x1 + 1)
    or sign, each once. A factor that becomes a nonzero number never vanishes and is
    left out with a note; one that becomes 0 (every state is on it) is kept, with a note."""
    kept: list[str] = []
    notes: list[str] = []
    for fac in factors:
        value = shown(fac, parameters)
        if value.is_number:
            if value != 0:
                notes.append(
                    f"{sp.sstr(fac)} is the nonzero constant {sp.sstr(value)} for the given parameters: left out"
                )
                continue
            notes.append(f"{sp.sstr(fac)} vanishes identically for the given parameters")
            text = sp.sstr(fac)
        else:
            if value is not fac:
                coeff, rest = sp.factor_terms(value).as_coeff_Mul()
                value = rest if coeff.is_number and coeff != 0 else value
                if value.could_extract_minus_sign():
                    value = -value
            text = sp.sstr(value)
        if text not in kept:
            kept.append(text)
    return tuple(kept), tuple(notes)
