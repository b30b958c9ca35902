"""Deriving a flatness certificate from flat outputs alone (dynamic extension).

Given x' = f(x, u) and candidate flat outputs φ(x) (m of them), repeat:

1. differentiate each φ_i along the current extended system ξ' = F(ξ, w) until an input
   appears: φ_i^{(ρ_i)} = d_i(ξ, w); the rows ∂d_i/∂w form the decoupling matrix D;
2. if D is invertible, stop: solve d(ξ, w) = v for w (w = D⁻¹(v − a) when d = a + D w is
   affine in w; for an input that enters through one invertible function, e.g. tan δ,
   that function is solved for as a new unknown, δ = atan(…));
3. otherwise (rank q < m) change inputs so that q of them act on the outputs and the others
   do not yet, and prolong the acting ones: each becomes a compensator state ζ_j with ζ_j'
   a new input (an integrator, as the paper does with y = u₂), and go back to 1.
   * d affine in w (D independent of w): w = β(ξ) w̃ with β = [C | N], N a basis of ker D
     and C identity columns completing it, so that D β = [DC | 0];
   * D depending on w (an input enters non-affinely) but its column space spanned by q
     columns C(ξ) of inputs w_J that enter affinely: d = a(ξ, w_rest) + C(ξ) w_J, and
     μ = Cᵀ d (q functions of (ξ, w)) replaces w_J; μ is prolonged, so an input that enters
     non-affinely is never integrated when it can be solved for later (the car's steering
     angle, the trailer's).

The inputs are never prolonged in advance; only when this lazy extension fails for a system
that is not input-affine are the candidate sets of inputs prolonged first, smallest first
(the last candidate, every input, makes the system affine). The algorithm stops with a
refusal when more than n integrators would be needed or when the chain lengths ρ_i of an
invertible D do not add up to n + r (the outputs then leave unobservable dynamics: they
are not flat outputs). On success, Φ = (φ_i, φ_i', …, φ_i^{(ρ_i−1)})_i, ψ and g follow from
solving d = v, and the result is an ordinary certificate that
:func:`flatdisc.certificate.verify` checks before it is returned.

Trigonometric functions of state angles θ are replaced during the algebra by symbols
S_θ, C_θ with S_θ' = C_θ θ', C_θ' = −S_θ θ', and every numerator is reduced modulo
S_θ² + C_θ² − 1 (a Gröbner basis: the reduction is a normal form, so an expression is zero
exactly when its reduced numerator is). All expressions stay rational in (ξ, S, C, w);
``trigsimp`` is never called, and sin/cos come back only in the result.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp
from sympy.polys.fields import sfield

from ..errors import ConfigError, FlatnessError
from ..io.progress import StderrProgress
from ..model.expressions import as_expr
from ..model.system import Certificate, ContinuousSystem
from .verify import VerifiedCertificate, verify
from .zero_test import random_point

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Derivation:
    """A derived and verified certificate, with the history of the algorithm."""

    certificate: VerifiedCertificate
    chains: tuple[int, ...]
    prolongations: int
    decoupling_matrix: sp.Matrix
    steps: tuple[str, ...]


def _quiet(message: str) -> None:
    """No progress output."""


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

    def _reduce_field(self, expr: sp.Expr) -> sp.Expr | None:
        """reduce() in SymPy's sparse rational function field over QQ (much faster than on
        expression trees); None when expr is not a rational function over QQ."""
        gens = self._gens(expr.free_symbols)
        try:
            K, f = sfield(expr, *gens)
        except (sp.PolynomialError, sp.polys.polyerrors.PolificationFailed, ValueError):
            return None
        if K.domain not in (sp.QQ, sp.ZZ):
            return None
        return self._normal(f, gens)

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
        masks: dict[sp.Expr, sp.Dummy] = {}
        for e in exprs:
            for a in e.atoms(sp.Function, sp.Pow):
                if isinstance(a, sp.Pow) and a.exp.is_Integer:
                    continue
                if a.free_symbols & (states | set(pairsyms)):
                    return None
                masks.setdefault(a, sp.Dummy("a"))
        exprs = [e.xreplace(masks) for e in exprs]
        syms = set().union(*(e.free_symbols for e in exprs))
        syms |= {x for t, p in self.pairs.items() if set(p) & syms for x in p}
        gens = self._gens(syms)
        try:
            K, elems = sfield(exprs, *gens)
        except (sp.PolynomialError, sp.polys.polyerrors.PolificationFailed, ValueError):
            return None
        if K.domain not in (sp.QQ, sp.ZZ):
            return None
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


def _short(e: sp.Expr, limit: int = 160) -> str:
    text = sp.sstr(e)
    return text if len(text) <= limit else text[: limit - 1] + "…"


_CACHE: dict[tuple, Derivation] = {}


def derive(
    system: ContinuousSystem,
    flat_outputs: Sequence[sp.Expr],
    *,
    seed: int = 0,
    compensator_name: str = "y",
    input_name: str = "v",
    progress: Progress | None = None,
) -> Derivation:
    """Compensator, feedback and coordinates from the flat outputs (see the module docstring).

    ``progress`` receives one line per stage (differentiation, decoupling matrix, solve,
    verification); :class:`StderrProgress` prints them on stderr.
    """
    m = system.m
    phi = [as_expr(e) for e in flat_outputs]
    if len(phi) != m:
        raise ConfigError(f"{system.name}: {len(phi)} flat outputs for {m} inputs; flatness needs exactly m = {m}")
    params = set(system.parameters)
    for i, e in enumerate(phi):
        if e.free_symbols & set(system.inputs):
            raise ConfigError(
                f"{system.name}: flat output {i + 1} ({e}) depends on the inputs; deriving a certificate from "
                "flat outputs φ(x, u) is not supported (only φ(x))"
            )
        bad = e.free_symbols - set(system.states) - params
        if bad:
            raise ConfigError(f"{system.name}: flat output {i + 1} uses undeclared {', '.join(map(str, bad))}")
    key = (
        system.states,
        system.inputs,
        tuple(system.dynamics),
        tuple(sorted(system.parameters, key=str)),
        tuple(phi),
        seed,
        compensator_name,
        input_name,
    )
    if key in _CACHE:
        return _CACHE[key]
    try:
        result = _derive(system, phi, seed, compensator_name, input_name, progress or _quiet)
    finally:
        if isinstance(progress, StderrProgress):
            progress.close()  # no late line from the timer after a quick result or a refusal
    _CACHE[key] = result
    return result


def _derive(
    system: ContinuousSystem, phi: list[sp.Expr], seed: int, compensator_name: str, input_name: str, say: Progress
) -> Derivation:
    """derive() without the cache: angle variables, extension candidates, verification."""
    m = system.m
    affine = _is_affine(system.dynamics, system.inputs)

    def attempt(basis: list[sp.Expr] | None) -> _Draft:
        # lazy extension first, prolonging the acting inputs, then prolonging the components
        # μ = Cᵀ φ^{(ρ)} of the output derivatives (e.g. the last trailer's speed rather than
        # the car's); for a system not affine in u, then candidate input sets prolonged in
        # advance, smallest first
        candidates: list[tuple[tuple[int, ...] | None, bool]] = [(None, False), (None, True)]
        if not affine:
            subsets = [c for k in range(1, m + 1) for c in itertools.combinations(range(m), k)] if m <= 3 else []
            candidates += [(c, False) for c in subsets or [tuple(range(m))]]
        errors: list[str] = []
        for cand, components in candidates:
            try:
                return _extend(system, phi, cand, seed, compensator_name, input_name, say, basis, components)
            except FlatnessError as exc:
                errors.append(str(exc))
                what = (
                    "lazy extension" if cand is None else "prolonging " + ", ".join(str(system.inputs[j]) for j in cand)
                )
                say(f"{what}{' (output components)' if components else ''} failed; trying the next candidate")
        raise FlatnessError(errors[0])

    # each choice of angle variables (e.g. θ₁ and θ₀ − θ₁ for the trailer) gives the same
    # certificate in another form; the most compact one is kept
    drafts: list[_Draft] = []
    error: FlatnessError | None = None
    bases = _angle_bases(system, phi)
    # combinations such as θ₀ − θ₁ as variables first (far more compact); the state angles
    # themselves only when no such choice succeeds
    for basis in [*bases[1:], bases[0]]:
        if basis is None and drafts:
            break
        if basis is not None:
            say(f"angle variables {', '.join(map(str, basis))}")
        try:
            drafts.append(attempt(basis))
        except FlatnessError as exc:
            error = error or exc
            if not drafts:
                break  # the first choice decides flatness; the others only change the form
    if not drafts:
        assert error is not None
        raise error
    best = min(drafts, key=lambda d: d.size)
    say(
        f"verifying the certificate (chains {best.chains}, {len(best.certificate.compensator_states)} compensator state(s))"
    )
    vc = verify(system, best.certificate, seed=seed)
    say("verified")
    return Derivation(vc, best.chains, len(best.certificate.compensator_states), best.D, best.steps)


def _extend(
    system: ContinuousSystem,
    phi: list[sp.Expr],
    initial: tuple[int, ...] | None,
    seed: int,
    compensator_name: str,
    input_name: str,
    say: Progress,
    basis: list[sp.Expr] | None = None,
    components: bool = False,
) -> _Draft:
    """One run of the dynamic-extension loop; ``initial``: inputs prolonged before it starts,
    ``basis``: the angle variables of the trig algebra (default: the state angles)."""
    n, m = system.n, system.m
    rng = random.Random(seed)
    taken = {str(s) for s in (*system.states, *system.inputs, *system.parameters)}
    alg = _Algebra(taken, basis or ())
    states = list(system.states)
    alg.register([*system.dynamics, *phi], states)
    comp: list[sp.Symbol] = []
    F = [alg.reduce(alg.to_alg(f)) for f in system.dynamics]
    w = list(system.inputs)
    u_of: list[sp.Expr] = list(system.inputs)  # the original inputs as expressions of (ξ, w)
    steps: list[str] = []
    # readable meaning of each internal input symbol, in u and derivatives of compensator states
    label: dict[sp.Symbol, sp.Expr] = {ui: ui for ui in system.inputs}
    system_names = {str(s) for s in (*system.states, *system.inputs, *system.parameters)}
    phi_alg = [alg.reduce(alg.to_alg(p)) for p in phi]

    def shown(M: sp.Matrix) -> list:
        """M with the internal names replaced by the final ones, for messages."""
        final = _fresh(compensator_name, set(system_names), len(comp)) if comp else []
        M = M.applyfunc(alg.back)
        return M.subs(dict(zip(comp, final, strict=True)), simultaneous=True).tolist()

    def prolong(indices: list[int], why: str) -> None:
        """Turn inputs w_j (j in indices) into compensator states with new inputs."""
        nonlocal F, w, u_of
        new_states = _fresh("zeta_", taken, len(indices) + 1)[-len(indices) :]
        new_inputs = _fresh("w_", taken, len(indices))
        subs = {w[j]: s for j, s in zip(indices, new_states, strict=True)}
        F = [f.subs(subs) for f in F] + list(new_inputs)
        u_of = [e.subs(subs) for e in u_of]
        states.extend(new_states)
        # a prolonged input inside a trig function becomes an angle of the algebra
        alg.register(F, states)
        F = [alg.reduce(alg.to_alg(f)) for f in F]
        u_of = [alg.to_alg(e) for e in u_of]
        for s_new, w_new in zip(new_states, new_inputs, strict=True):
            label[w_new] = sp.Symbol(f"{s_new}'")
        comp.extend(new_states)
        w = list(new_inputs) + [w[j] for j in range(len(w)) if j not in indices]
        steps.append(f"new compensator state(s) {', '.join(map(str, new_states))} {why}")
        say(f"prolonged: {len(comp)} compensator state(s)")

    if initial:
        prolong(list(initial), "prolonged in advance: " + ", ".join(str(system.inputs[j]) for j in initial))
        if len(comp) > n:
            raise FlatnessError(f"{system.name}: more than n = {n} compensator states")

    while True:
        field = dict(zip(states, F, strict=True))
        rows, ds, rho = [], [], []
        for i, p in enumerate(phi_alg):
            expr = p
            for k in range(1, len(states) + 2):
                d = alg.lie(expr, field)
                say(f"flat output {i + 1}: derivative {k} ({sp.count_ops(d)} operations)")
                b = [alg.reduce(sp.diff(d, wj)) if d.has(wj) else sp.Integer(0) for wj in w]
                if any(bj != 0 for bj in b):
                    rows.append(b)
                    ds.append(d)
                    rho.append(k)
                    break
                expr = d
            else:
                raise FlatnessError(
                    f"{system.name}: no input ever appears in the derivatives of flat output {i + 1} ({phi[i]}); "
                    "it is not a flat output"
                )
        D = sp.Matrix(rows)
        q = alg.rank(D, rng)
        affine = not (D.free_symbols & set(w))
        say(f"decoupling matrix of rank {q} (of {m}), chains {tuple(rho)}")
        if q == m:
            break
        if len(comp) + q > n:
            raise FlatnessError(
                f"{system.name}: the decoupling matrix {shown(D)} has rank {q} < {m} after {len(comp)} "
                f"prolongations; more than n = {n} would be needed: ({', '.join(map(str, phi))}) are not flat outputs"
            )
        J = _affine_columns(alg, D, q, w, rng) if components or not affine else None
        if affine and J is None:
            beta, meaning, acting_desc = _compress_affine(alg, D, q, m, w, rng, label, system.name, shown)
            steps.append(f"decoupling matrix {shown(D)} has rank {q} < {m}: prolong the acting input(s) {acting_desc}")
            w_tilde = _fresh("wt_", taken, m)
            label.update(zip(w_tilde, meaning, strict=True))
            repl = dict(zip(w, list(beta * sp.Matrix(w_tilde)), strict=True))
            F = [alg.reduce(f.subs(repl, simultaneous=True)) for f in F]
            u_of = [alg.reduce(e.subs(repl, simultaneous=True)) for e in u_of]
            w = list(w_tilde)
            prolong(list(range(q)), f"= {acting_desc}")
            continue
        # D depends on w (an input enters non-affinely), or components are prolonged
        if J is None:
            nonaff = [j for j in range(len(w)) if any(D[i, j].has(*w) for i in range(D.rows))]
            desc = ", ".join(sp.sstr(alg.back(label.get(w[j], w[j]))) for j in nonaff)
            steps.append(f"decoupling matrix of rank {q} < {m} depends on the inputs: prolong {desc}")
            prolong(nonaff, f"= {desc}")
            continue
        C = sp.Matrix.hstack(*[_primitive(alg, D[:, j]) for j in J])
        mu = _fresh("mu_", taken, q)
        dvec = sp.Matrix(ds)
        wJ = sp.Matrix([w[j] for j in J])
        rest = (dvec - D[:, J] * wJ).applyfunc(alg.reduce)  # free of w_J: d = rest + D_J w_J
        G = (C.T * D[:, J]).applyfunc(alg.reduce)
        sol = _linsolve(alg, G, sp.Matrix(mu) - (C.T * rest).applyfunc(alg.reduce))
        repl = {w[j]: alg.reduce(e) for j, e in zip(J, sol, strict=True)}
        F = [alg.reduce(f.subs(repl, simultaneous=True)) for f in F]
        u_of = [alg.reduce(e.subs(repl, simultaneous=True)) for e in u_of]
        for k in range(q):
            label[mu[k]] = sp.Symbol(f"mu{k + 1}")
        others = [w[j] for j in range(len(w)) if j not in J]
        w = list(mu) + others
        desc = ", ".join(f"mu{k + 1} = {_short(alg.back(e))}" for k, e in enumerate(C.T * dvec))
        steps.append(
            f"decoupling matrix of rank {q} < {m} depends on the inputs; its columns are spanned by those of "
            f"{', '.join(str(label.get(wj, wj)) for wj in wJ)}: new input(s) {desc}"
        )
        prolong(list(range(q)), "= " + ", ".join(f"mu{k + 1}" for k in range(q)))

    r = len(comp)
    if sum(rho) != n + r:
        raise FlatnessError(
            f"{system.name}: the decoupling matrix {shown(D)} is invertible (rank {m}) but the chain lengths "
            f"{tuple(rho)} add up to {sum(rho)} ≠ n + r = {n + r}: ({', '.join(map(str, phi))}) are not flat outputs "
            "(they leave unobservable dynamics)"
        )
    v = _fresh(input_name, taken, m)
    say("solving for the inputs")
    w_sub = _solve(alg, ds, D, w, v, system.name)
    psi = [alg.reduce(e.subs(w_sub, simultaneous=True)) for e in u_of]
    g = [alg.reduce(F[n + j].subs(w_sub, simultaneous=True)) for j in range(r)]
    coords: list[sp.Expr] = []
    field = dict(zip(states, F, strict=True))
    for p, k in zip(phi_alg, rho, strict=True):
        expr = p
        for _ in range(k):
            coords.append(expr)
            expr = alg.lie(expr, field)
    # back to sin/cos, readable names: y for one compensator state, y1 … yr for several
    base = {str(s) for s in (*system.states, *system.inputs, *system.parameters, *v)}
    names = _fresh(compensator_name, base, r) if r else []
    rename = dict(zip(comp, names, strict=True))

    def final(e: sp.Expr) -> sp.Expr:
        return alg.back(e).subs(rename, simultaneous=True)

    g_f = tuple(final(e) for e in g)
    psi_f = tuple(final(e) for e in psi)
    coords_f = [final(e) for e in coords]
    shown_inputs = {
        wj: label[wj] for wj in w if isinstance(label.get(wj), sp.Expr) and label[wj].free_symbols <= set(system.inputs)
    }
    D = D.xreplace(shown_inputs).applyfunc(final)
    for old_s, new_s in sorted(rename.items(), key=lambda kv: -len(str(kv[0]))):
        steps = [t.replace(str(old_s), str(new_s)) for t in steps]
    cert = Certificate(tuple(names), tuple(v), g_f, psi_f, tuple(coords_f))
    steps.append(f"decoupling matrix {D.tolist()} invertible; chains {tuple(rho)}")
    size = sum(sp.count_ops(e) for e in (*g_f, *psi_f, *coords_f))
    say(f"certificate found: chains {tuple(rho)}, {r} compensator state(s), {size} operations")
    return _Draft(cert, tuple(rho), D, tuple(steps), size)


@dataclass(frozen=True)
class _Draft:
    """A certificate found by one run of the loop, before verification."""

    certificate: Certificate
    chains: tuple[int, ...]
    D: sp.Matrix
    steps: tuple[str, ...]
    size: int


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


def _field_of(alg: _Algebra, exprs: Sequence[sp.Expr], extra: Sequence[sp.Symbol] = ()):
    """(field, elements, generators, masks) with non-rational atoms masked as generators, or None."""
    masks: dict[sp.Expr, sp.Dummy] = {}
    for e in exprs:
        for a in e.atoms(sp.Function, sp.Pow):
            if not (isinstance(a, sp.Pow) and a.exp.is_Integer):
                masks.setdefault(a, sp.Dummy("a"))
    exprs = [e.xreplace(masks) for e in exprs]
    syms = set().union(*(e.free_symbols for e in exprs)) | set(extra)
    syms |= {x for s_, c_ in alg.pairs.values() if s_ in syms or c_ in syms for x in (s_, c_)}
    gens = alg._gens(syms)
    try:
        K, elems = sfield(exprs, *gens)
    except (sp.PolynomialError, sp.polys.polyerrors.PolificationFailed, ValueError):
        return None
    if K.domain not in (sp.QQ, sp.ZZ):
        return None
    return K, elems, gens, masks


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
    got = _field_of(alg, list(dvec), [*unknowns, *v])
    if got is None:
        return None
    K, elems, gens, masks = got
    if set(masks) and any(a.has(*unknowns) for a in masks):
        return None
    idx = {g: K.gens[i] for i, g in enumerate(gens)}
    U = [idx[u] for u in unknowns]
    n = len(unknowns)
    M = [[_nf(alg, d.diff(u), gens) for u in U] for d in elems]
    if any(Mij.diff(u) for row in M for Mij in row for u in U):
        raise FlatnessError("the highest derivatives of the flat outputs are not affine in the inputs solved for")
    rhs = [
        _nf(alg, idx[vi] - (d - sum((Mij * u for Mij, u in zip(row, U, strict=True)), K.zero)), gens)
        for vi, d, row in zip(v, elems, M, strict=True)
    ]
    det = _det(alg, M, gens)
    if not det.numer:
        raise FlatnessError("the decoupling matrix is singular")
    back = {d: a for a, d in masks.items()}
    out = []
    for j in range(n):
        Mj = [row[:j] + [r] + row[j + 1 :] for row, r in zip(M, rhs, strict=True)]
        out.append(alg._normal(_det(alg, Mj, gens) / det, gens).xreplace(back))
    return out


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
    got = _field_of(alg, [*M, *rhs])
    if got is None:
        return None
    K, elems, gens, masks = got
    elems = [_nf(alg, e, gens) for e in elems]
    A = [elems[i * n : (i + 1) * n] for i in range(n)]
    b = elems[n * n :]
    det = _det(alg, A, gens)
    if not det.numer:
        raise FlatnessError("the decoupling matrix is singular")
    back = {d: a for a, d in masks.items()}
    out = []
    for j in range(n):
        Aj = [row[:j] + [r] + row[j + 1 :] for row, r in zip(A, b, strict=True)]
        out.append(alg._normal(_det(alg, Aj, gens) / det, gens).xreplace(back))
    return out


def _second(dvec: sp.Matrix, wj: sp.Symbol, w) -> bool:
    """Does any entry of dvec depend non-affinely on wj?"""
    return any(sp.diff(e, wj).has(*w) for e in dvec if e.has(wj))
