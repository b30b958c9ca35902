"""The algebra of :mod:`flatdisc.certificate.derive`: expressions rational in the states,
S_θ = sin θ, C_θ = cos θ and the inputs, numerators reduced modulo S_θ² + C_θ² − 1 (a
Gröbner basis, so the reduced numerator of zero is zero); time derivatives along the
extended system; the choice of angle variables among the trig arguments."""

from __future__ import annotations

import itertools
import random
from collections.abc import Callable, Sequence

import numpy as np
import sympy as sp
from sympy.polys.fields import sfield

from ..model.system import ContinuousSystem
from .rational_points import random_point


def _fresh(base: str, taken: set[str], count: int) -> list[sp.Symbol]:
    """count new real symbols: ``base`` alone when one is asked and free, else base1, base2, …"""
    names: list[str] = []
    i = 0 if count == 1 else 1
    while len(names) < count:
        name = base if i == 0 else f"{base}{i}"
        i += 1
        if name in taken:
            continue
        taken.add(name)
        names.append(name)
    return [sp.Symbol(n, real=True) for n in names]


_TRIG = (sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc)
# a function h through which one input enters, and its inverse: h(w) = T ⇔ w = inverse(T)


_INVERSES: dict[type, Callable[[sp.Expr], sp.Expr]] = {
    sp.tan: sp.atan,
    sp.sin: sp.asin,
    sp.cos: sp.acos,
    sp.exp: sp.log,
    sp.sinh: sp.asinh,
    sp.tanh: sp.atanh,
    sp.atan: sp.tan,
}


def _in_field(exprs, gens: list[sp.Symbol]):
    """(K, element(s)): exprs (one expression or a list) in SymPy's sparse rational function
    field K over QQ in the generators ``gens``; None where they are not rational over QQ."""
    try:
        K, elems = sfield(exprs, *gens)
    except (sp.PolynomialError, sp.polys.polyerrors.PolificationFailed, ValueError):
        return None
    if K.domain not in (sp.QQ, sp.ZZ):
        return None
    return K, elems


class _Algebra:
    """Rational algebra in the states with sin θ, cos θ of state angles as symbols S, C.

    An expression is handled as a rational function of the states, the inputs, the
    parameters and the pairs (S_θ, C_θ), with S_θ² + C_θ² = 1 applied to numerators and
    denominators; sin and cos of integer combinations of angles are expanded into the pairs.
    """

    def __init__(self, taken: set[str], basis: Sequence[sp.Expr] = ()) -> None:
        self.taken = taken
        # basis angle (an integer combination of state angles) -> (S, C)
        self.pairs: dict[sp.Expr, tuple[sp.Symbol, sp.Symbol]] = {}
        for b in basis:
            self._add(b)

    def _add(self, angle: sp.Expr) -> None:
        s, c = _fresh(f"S_{len(self.pairs)}_", self.taken, 2)
        self.pairs[angle] = (s, c)

    def angles(self) -> set[sp.Symbol]:
        """The state angles the basis spans."""
        return set().union(*(b.free_symbols for b in self.pairs)) if self.pairs else set()

    def register(self, exprs: Sequence[sp.Expr], states: Sequence[sp.Symbol]) -> None:
        """Make a pair (S_θ, C_θ) for each state θ in a trig function's argument that the basis
        does not span yet."""
        st = set(states)
        for e in exprs:
            for a in e.atoms(*_TRIG):
                for theta in sorted(a.args[0].free_symbols & st, key=str):
                    if theta not in self.angles():
                        self._add(theta)

    def _coefficients(self, arg: sp.Expr) -> tuple[list[int], sp.Expr] | None:
        """arg = Σ k_b b + const over the basis angles b with integers k_b: (k, const), or None."""
        angles = sorted(self.angles(), key=str)
        if not arg.free_symbols or not arg.free_symbols <= set(angles):
            return None
        try:
            p = sp.Poly(arg, *angles)
        except sp.PolynomialError:
            return None
        if p.total_degree() > 1:
            return None
        const = arg - sum(sp.diff(arg, t) * t for t in angles)
        basis = list(self.pairs)
        Bm = sp.Matrix([[sp.diff(b, t) for t in angles] for b in basis])  # rows: basis angles
        target = sp.Matrix([[sp.diff(arg, t) for t in angles]])
        if Bm.rows != Bm.cols:
            return None
        k = target * Bm.inv()
        if not all(x.is_integer for x in k):
            return None
        return [int(x) for x in k], const

    def to_alg(self, expr: sp.Expr) -> sp.Expr:
        """expr with sin/cos/tan/… of angle combinations written in the pairs (S, C)."""
        if not self.pairs:
            return expr
        repl = {}
        dummies = [sp.Dummy("b") for _ in self.pairs]
        back = {sp.sin(d): p[0] for d, p in zip(dummies, self.pairs.values(), strict=True)}
        back.update({sp.cos(d): p[1] for d, p in zip(dummies, self.pairs.values(), strict=True)})
        for a in expr.atoms(*_TRIG):
            got = self._coefficients(a.args[0])
            if got is None:
                continue
            k, const = got
            arg = sum((kb * d for kb, d in zip(k, dummies, strict=True)), const)
            s = sp.expand_trig(sp.sin(arg)).xreplace(back)
            c = sp.expand_trig(sp.cos(arg)).xreplace(back)
            repl[a] = {sp.sin: s, sp.cos: c, sp.tan: s / c, sp.cot: c / s, sp.sec: 1 / c, sp.csc: 1 / s}[a.func]
        return expr.xreplace(repl) if repl else expr

    def back(self, expr: sp.Expr) -> sp.Expr:
        """sin θ, cos θ in place of the pairs."""
        if not self.pairs:
            return expr
        repl = {}
        for t, (s, c) in self.pairs.items():
            repl[s], repl[c] = sp.sin(t), sp.cos(t)
        return expr.xreplace(repl)

    def _mod(self, p: sp.Expr) -> sp.Expr:
        """p reduced modulo S² + C² − 1 for every pair: of degree ≤ 1 in each S."""
        for s, c in self.pairs.values():
            if not p.has(s):
                continue
            poly = sp.Poly(p, s)
            out = sp.Integer(0)
            for (k,), a in poly.terms():
                out += a.as_expr() * s ** (k % 2) * (1 - c**2) ** (k // 2)
            p = sp.expand(out)
        return p

    def reduce(self, expr: sp.Expr) -> sp.Expr:
        """A rational normal form; zero exactly when expr vanishes modulo S² + C² = 1."""
        pairsyms = [x for p in self.pairs.values() for x in p]
        if not pairsyms or not expr.has(*pairsyms):
            return sp.cancel(sp.together(expr))
        # functions of the pairs (atan(…) in a feedback): reduce inside, keep opaque outside
        masks = {}
        for a in expr.atoms(sp.Function, sp.Pow):
            if isinstance(a, sp.Pow) and a.exp.is_Integer:
                continue
            if a.has(*pairsyms):
                masks[a] = sp.Dummy("f")
        if masks:
            out = self.reduce(expr.xreplace(masks))
            return out.xreplace({d: a.func(*[self.reduce(x) for x in a.args]) for a, d in masks.items()})
        fast = self._reduce_field(expr)
        if fast is not None:
            return fast
        out = sp.cancel(sp.together(expr))
        if not out.has(*pairsyms):
            return out
        num, den = sp.fraction(out)
        num = self._mod(sp.expand(num))
        if num == 0:
            return sp.Integer(0)
        den = self._mod(sp.expand(den))
        num, den = sp.fraction(sp.cancel(num / den))
        # S² = 1 − C² hides common factors S² from cancel: divide them out
        for s, c in self.pairs.values():
            s2 = 1 - c**2
            while den.has(c) and num.has(c):
                qd, rd = sp.div(den, s2, c)
                if rd != 0:
                    break
                qn, rn = sp.div(num, s2, c)
                if rn == 0:
                    num, den = qn, qd
                    continue
                a, b = sp.div(num, s, s)
                if b == 0:  # num = S·a: S a / (S² qd) = a / (S qd)
                    num, den = a, sp.expand(s * qd)
                break
        return sp.cancel(num / den)

    def _gens(self, syms: set[sp.Symbol]) -> list[sp.Symbol]:
        """Generators in the order S₁, C₁, S₂, C₂, …, then the rest: the leading monomial of
        S² + C² − 1 in lex order is S², so the division below is the reduction modulo it."""
        order = [x for p in self.pairs.values() for x in p]
        return [x for x in order if x in syms] + sorted(syms - set(order), key=str)

    def field_of(self, exprs: Sequence[sp.Expr], extra: Sequence[sp.Symbol] = (), forbid: frozenset = frozenset()):
        """(field K, elements, generators, masks): exprs in SymPy's sparse rational function
        field over QQ, each non-rational atom (a function, a non-integer power) masked by a
        Dummy generator, the generators in the order of :meth:`_gens` (with ``extra`` and both
        members of every pair touched); None where an atom depends on a symbol of ``forbid``
        or a coefficient is not rational."""
        masks: dict[sp.Expr, sp.Dummy] = {}
        for e in exprs:
            for a in e.atoms(sp.Function, sp.Pow):
                if isinstance(a, sp.Pow) and a.exp.is_Integer:
                    continue
                if a.free_symbols & forbid:
                    return None
                masks.setdefault(a, sp.Dummy("a"))
        exprs = [e.xreplace(masks) for e in exprs]
        syms = set().union(*(e.free_symbols for e in exprs)) | set(extra)
        syms |= {x for p in self.pairs.values() if set(p) & syms for x in p}
        gens = self._gens(syms)
        got = _in_field(exprs, gens)
        return None if got is None else (*got, gens, masks)

    def _reduce_field(self, expr: sp.Expr) -> sp.Expr | None:
        """reduce() in SymPy's sparse rational function field over QQ (much faster than on
        expression trees); None when expr is not a rational function over QQ."""
        gens = self._gens(expr.free_symbols)
        got = _in_field(expr, gens)
        return None if got is None else self._normal(got[1], gens)

    def _normal(self, f, gens: list[sp.Symbol]) -> sp.Expr:
        """The normal form of a field element: numerator and denominator reduced modulo the
        ideal, common factors (S² = 1 − C² included) cancelled."""
        R = f.numer.ring
        ideal = [R(s**2 + c**2 - 1) for s, c in self.pairs.values() if s in gens and c in gens]
        num = f.numer.rem(ideal) if ideal else f.numer
        if not num:
            return sp.Integer(0)
        den = f.denom.rem(ideal) if ideal else f.denom
        g = num.gcd(den)
        num, den = num.exquo(g), den.exquo(g)
        for s, c in self.pairs.values():
            if s not in gens or c not in gens:
                continue
            s2, S = R(1 - c**2), R(s)
            while True:
                (qd,), rd = den.div([s2])
                if rd or qd == 0:
                    (qn,), rn = num.div([s2])
                    (a,), b = den.div([S])
                    if not rn and qn and not b:  # (S² qn) / (S a) = S qn / a
                        num, den = S * qn, a
                        continue
                    break
                (qn,), rn = num.div([s2])
                if not rn:
                    num, den = qn, qd
                    continue
                (a,), b = num.div([S])
                if not b:  # num = S·a: S a / (S² qd) = a / (S qd)
                    num, den = a, S * qd
                break
        if den.LC < 0:
            num, den = -num, -den
        return num.as_expr() / den.as_expr()

    def _lie_field(self, expr: sp.Expr, field: dict[sp.Symbol, sp.Expr]) -> sp.Expr | None:
        """lie() computed in the sparse rational function field; None where it does not apply
        (coefficients outside QQ, or a non-rational function of a state)."""
        states = set(field)
        pairsyms = {x: t for t, p in self.pairs.items() for x in p}
        used = [x for x in expr.free_symbols if x in states or x in pairsyms]
        need = {x for x in used if x in states}
        for x in used:
            if x in pairsyms:
                need |= pairsyms[x].free_symbols
        if not need <= states:
            return None
        exprs = [expr] + [field[x] for x in sorted(need, key=str)]
        got = self.field_of(exprs, forbid=frozenset(states | set(pairsyms)))
        if got is None:
            return None
        K, elems, gens, masks = got
        index = {g: K.gens[i] for i, g in enumerate(gens)}
        e = elems[0]
        rate = dict(zip(sorted(need, key=str), elems[1:], strict=True))
        total = K.zero
        for x, fx in rate.items():
            if x in index:
                total += e.diff(index[x]) * fx
        for t, (s, c) in self.pairs.items():
            if s not in index or c not in index:
                continue
            ds, dc = e.diff(index[s]), e.diff(index[c])
            if not ds and not dc:
                continue
            # the basis angle's rate: Σ k_i θ_i'
            tr = K.zero
            for th in t.free_symbols:
                tr += int(sp.diff(t, th)) * rate[th]
            total += (ds * index[c] - dc * index[s]) * tr
        out = self._normal(total, gens)
        return out.xreplace({d: a for a, d in masks.items()}) if masks else out

    def lie(self, expr: sp.Expr, field: dict[sp.Symbol, sp.Expr]) -> sp.Expr:
        """d/dt expr along ξ' = field, with S_θ' = C_θ θ', C_θ' = −S_θ θ'."""
        fast = self._lie_field(expr, field)
        if fast is not None:
            return fast
        total = sp.Integer(0)
        for s, f in field.items():
            if expr.has(s):
                total += sp.diff(expr, s) * f
        for t, (s, c) in self.pairs.items():
            if t.free_symbols <= set(field) and (expr.has(s) or expr.has(c)):
                rate = sum((sp.diff(t, th) * field[th] for th in t.free_symbols), sp.Integer(0))
                total += (sp.diff(expr, s) * c - sp.diff(expr, c) * s) * rate
        return self.reduce(total)

    def point(self, symbols: Sequence[sp.Symbol], rng: random.Random) -> dict[sp.Symbol, sp.Expr]:
        """A random point with S_θ = sin θ, C_θ = cos θ consistent with θ."""
        pairsyms = {x for p in self.pairs.values() for x in p}
        base = [s for s in symbols if s not in pairsyms]
        needed = set(base)
        for t, p in self.pairs.items():
            if set(p) & set(symbols):
                needed |= t.free_symbols
        pt = random_point(sorted(needed, key=str), rng)
        for t, (s, c) in self.pairs.items():
            if t.free_symbols <= set(pt):
                val = t.xreplace(pt)
                pt[s], pt[c] = sp.sin(val), sp.cos(val)
        return pt

    def rank(self, M: sp.Matrix, rng: random.Random) -> int:
        """Generic rank of M: the largest rank at three random points."""
        best = 0
        syms = sorted(M.free_symbols, key=str)
        for _ in range(3):
            pt = self.point(syms, rng)
            try:
                Mn = np.array(M.xreplace(pt).evalf(30), dtype=complex)
            except (TypeError, ValueError):
                continue
            if not np.isfinite(Mn).all() or np.abs(Mn.imag).max(initial=0.0) > 1e-9 * max(1.0, np.abs(Mn).max()):
                continue
            Mn = Mn.real
            best = max(best, int(np.linalg.matrix_rank(Mn, tol=1e-9 * max(1.0, np.abs(Mn).max()))))
        return best


def _is_affine(F: Sequence[sp.Expr], w: Sequence[sp.Symbol]) -> bool:
    return all(sp.diff(f, a, b) == 0 for f in F for a in w for b in w if f.has(a) and f.has(b))


def _angle_bases(system: ContinuousSystem, phi: Sequence[sp.Expr]) -> list[list[sp.Expr] | None]:
    """Candidate angle variables: None (the state angles themselves) and, when the trig
    arguments include combinations such as θ₀ − θ₁, every unimodular choice among them."""
    states = set(system.states)
    forms: list[sp.Expr] = []
    for e in (*system.dynamics, *phi):
        for a in e.atoms(*_TRIG):
            arg = a.args[0]
            if not arg.free_symbols or not arg.free_symbols <= states:
                continue
            try:
                p = sp.Poly(arg, *sorted(arg.free_symbols, key=str))
            except sp.PolynomialError:
                continue
            if p.total_degree() != 1:
                continue
            lin = sum((sp.diff(arg, t) * t for t in arg.free_symbols), sp.Integer(0))
            if not all(sp.diff(arg, t).is_integer for t in arg.free_symbols):
                continue
            first = sp.diff(lin, sorted(lin.free_symbols, key=str)[0])
            lin = sp.expand(-lin if first < 0 else lin)
            if lin not in forms:
                forms.append(lin)
    angles = sorted(set().union(*(f.free_symbols for f in forms)) if forms else set(), key=str)
    out: list[list[sp.Expr] | None] = [None]
    if len(forms) <= len(angles) or not 1 < len(angles) <= 3 or len(forms) > 6:
        return out
    for B in itertools.combinations(forms, len(angles)):
        if set(B) == set(angles):
            continue
        M = sp.Matrix([[sp.diff(b, t) for t in angles] for b in B])
        if abs(M.det()) == 1:
            out.append(list(B))
    return out
