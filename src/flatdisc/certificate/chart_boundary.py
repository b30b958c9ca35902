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


BORDERED_MAX = 10  # ambient states + compensator states up to which det [DΦ; Dc] is computed


def chart_boundary(system: ContinuousSystem, cert: Certificate, F: tuple[sp.Expr, ...]) -> tuple[sp.Expr, ...]:
    """Factors of det DΦ (numerator and denominator) and of the denominators of ψ, g, F
    that depend on ξ, each up to sign, without duplicates; det DΦ is factored as a
    polynomial in sin θ, cos θ without the factors that are constant modulo
    sin² θ + cos² θ = 1, and a source that cannot be factored is reported unfactored."""
    xi = (*system.states, *cert.compensator_states)
    D = sp.Matrix(cert.coordinates).jacobian(xi)
    extra: tuple[sp.Expr, ...] = ()
    sources: list[sp.Expr] = []
    if system.manifolds:
        # DΦ on the tangent space of M is regular exactly where the bordered Jacobian
        # [DΦ; Dc] (c the constraints) is: its determinant is an ambient polynomial test,
        # computed for small systems; Φ's own denominators are chart conditions too
        extra = cert.coordinates
        if len(xi) <= BORDERED_MAX:
            cons = [c for b in system.manifolds for c in b.constraints()]
            D = D.col_join(sp.Matrix(cons).jacobian(xi))
        else:
            D = None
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
    return tuple(found)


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
