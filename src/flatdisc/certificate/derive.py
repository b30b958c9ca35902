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

import sympy as sp

from ..errors import ConfigError, FlatnessError
from ..io.progress import StderrProgress
from ..model.expressions import as_expr
from ..model.system import Certificate, ContinuousSystem
from .derive_algebra import _Algebra, _angle_bases, _fresh, _is_affine
from .derive_linear import _affine_columns, _compress_affine, _linsolve, _primitive, _solve
from .verify import VerifiedCertificate, verify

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
    if system.manifolds:
        raise ConfigError(
            f"{system.name}: deriving a certificate from flat outputs is not supported for states on a manifold "
            f"({', '.join(b.kind for b in system.manifolds)}) yet; write the certificate (see examples/quadrotor.toml)"
        )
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
