"""Symbolic verification of a flatness certificate.

Given x' = f(x, u) and a certificate (y' = g, u = ψ, z = Φ), form the extended system
ξ' = F(ξ, v) = (f(x, ψ(x, y, v)), g(x, y, v)) on ξ = (x, y) and check the identity

    DΦ(ξ) · F(ξ, v) − (A Φ(ξ) + B v) ≡ 0

with A, B constant: B = ∂(DΦ·F)/∂v must not depend on (ξ, v), and each row of
DΦ·F − Bv must be a constant combination of the coordinates Φ (constants recovered
exactly, parameters kept as symbols), and each component of the identity must vanish
as decided by :func:`flatdisc.certificate.zero_test.test_zero`. Then (A, B) must be
controllable; its controllability indices are the Brunovsky chain lengths and L·Φ the
flat outputs (L from :mod:`flatdisc.certificate.linear`). The chart boundary is the set of
factors of det DΦ and of the denominators of ψ, g and F.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass

import mpmath
import numpy as np
import sympy as sp
from sympy.matrices.exceptions import NonInvertibleMatrixError
from sympy.polys.domains import QQ
from sympy.polys.matrices import DomainMatrix
from sympy.polys.matrices.exceptions import DMNonInvertibleMatrixError

from ..errors import ConfigError, FlatnessError
from ..model.display import shown
from ..model.manifold import StateSpace
from ..model.system import Certificate, ContinuousSystem
from .algebraize import Algebraizer
from .chart_boundary import chart_boundary
from .linear import FlatStructure, flat_structure
from .rational_points import random_point, variety_point
from .zero_test import ZeroTest, readable, test_zero


@dataclass(frozen=True)
class VerifiedCertificate:
    """A certificate whose identity DΦ·F = AΦ + Bv has been checked.

    ``method`` is ``"symbolic"`` when every component was proved zero symbolically
    (modulo sin² + cos² = 1), else the numeric decisions used: ``"numeric at N points,
    exact rational arithmetic (Schwartz–Zippel: P(error) < …)"`` for rational residuals
    too large to normalize, ``"numeric at N points, D digits"`` for residuals with other
    transcendental functions (see :mod:`flatdisc.certificate.zero_test`).
    """

    system: ContinuousSystem
    certificate: Certificate
    xi: tuple[sp.Symbol, ...]
    v: tuple[sp.Symbol, ...]
    F: tuple[sp.Expr, ...]
    A: sp.Matrix
    B: sp.Matrix
    structure: FlatStructure
    flat_outputs: tuple[sp.Expr, ...]
    chart_boundary: tuple[sp.Expr, ...]
    method: str

    @property
    def kappa(self) -> tuple[int, ...]:
        return self.structure.kappa

    @property
    def phi(self) -> tuple[sp.Expr, ...]:
        return self.certificate.coordinates

    @property
    def psi(self) -> tuple[sp.Expr, ...]:
        return self.certificate.feedback

    def _repr_latex_(self) -> str:
        """The certificate in LaTeX for Jupyter: the extended system ξ' = F(ξ, v), the
        coordinates z = Φ(ξ) with ż = Az + Bv, the feedback u = ψ(ξ, v), the flat outputs
        and the chart boundary (``$$\\begin{aligned}…\\end{aligned}$$``, MathJax)."""
        return certificate_latex(self)

    def numeric_AB(self) -> tuple[np.ndarray, np.ndarray]:
        """A and B as float arrays (parameters substituted)."""
        values = self.system.parameter_values()
        return (
            np.array(self.A.subs(values), dtype=float),
            np.array(self.B.subs(values), dtype=float),
        )


def _tuple_latex(symbols) -> str:
    return r"\left(" + ", ".join(sp.latex(s) for s in symbols) + r"\right)"


def certificate_latex(vc: VerifiedCertificate) -> str:
    """LaTeX of a verified certificate (see :meth:`VerifiedCertificate._repr_latex_`),
    numeric parameters shown by their values (:func:`flatdisc.model.display.shown`)."""
    params = vc.system.parameters

    def col(e):
        if isinstance(e, sp.MatrixBase):
            return sp.latex(e.applyfunc(lambda c: shown(c, params)))
        return sp.latex(shown(e, params))

    u = vc.system.inputs
    rows = [
        rf"\xi &= {_tuple_latex(vc.xi)}, \quad v = {_tuple_latex(vc.v)}",
        rf"\dot{{\xi}} = F(\xi, v) &= {col(sp.Matrix(vc.F))}",
        rf"z = \Phi(\xi) &= {col(sp.Matrix(vc.phi))}, \quad \dot z = A z + B v, \quad A = {col(vc.A)}, \; B = {col(vc.B)}",
        rf"{_tuple_latex(u)} = \psi(\xi, v) &= {col(sp.Matrix(vc.psi))}",
        rf"\text{{flat outputs}} &= {col(sp.Matrix([vc.flat_outputs]))}, \quad \text{{chains }} {_tuple_latex(vc.kappa)}",
    ]
    boundary = [b for b in vc.chart_boundary if not shown(b, params).is_number]
    if boundary:
        rows.append(r"\text{chart} &: " + r", \; ".join(rf"{col(b)} \neq 0" for b in boundary))
    rows.append(rf"&\text{{verified ({vc.method})}}")
    return "$$\\begin{aligned}\n" + " \\\\\n".join(rows) + "\n\\end{aligned}$$"


def _component(i: int, phi: sp.Expr) -> str:
    return f"z{i + 1} = {sp.sstr(phi)}"


def _check_shapes(system: ContinuousSystem, cert: Certificate) -> None:
    n, m, r = system.n, system.m, len(cert.compensator_states)
    d = system.dim
    checks = [
        ("feedback", len(cert.feedback), m, "one per input"),
        ("new_inputs", len(cert.new_inputs), m, "one per input"),
        ("compensator_dynamics", len(cert.compensator_dynamics), r, "one per compensator state"),
        (
            "coordinates",
            len(cert.coordinates),
            d + r,
            "n + r = states + compensator states"
            if d == n
            else f"d + r = {d} + {r}: the state manifold's dimension, not the {n} ambient states",
        ),
    ]
    if cert.inverse:
        checks.append(("inverse", len(cert.inverse), n + r, "one per state and compensator state"))
        checks.append(("inverse symbols", len(cert.inverse_symbols), d + r, "one per coordinate"))
    for key, got, want, why in checks:
        if got != want:
            raise ConfigError(f"{system.name}: [linearization] {key} has {got} entries, expected {want} ({why})")
    xi = set(system.states) | set(cert.compensator_states)
    params = set(system.parameters)
    allowed_fb = xi | set(cert.new_inputs) | params
    for key, exprs, allowed in (
        ("feedback", cert.feedback, allowed_fb),
        ("compensator_dynamics", cert.compensator_dynamics, allowed_fb),
        ("coordinates", cert.coordinates, xi | params),
    ):
        for i, e in enumerate(exprs):
            bad = e.free_symbols - allowed
            if bad:
                names = ", ".join(sorted(map(str, bad)))
                raise ConfigError(f"{system.name}: [linearization] {key}[{i}] uses {names}, which it may not depend on")
    for i, e in enumerate(cert.inverse):
        bad = e.free_symbols - (set(cert.inverse_symbols) | params)
        if bad:
            names = ", ".join(sorted(map(str, bad)))
            raise ConfigError(
                f"{system.name}: [linearization] inverse[{i}] uses {names}: Φ⁻¹ is written in the coordinates "
                f"{', '.join(map(str, cert.inverse_symbols))} and the parameters only"
            )
    for i, e in enumerate(system.dynamics):
        bad = e.free_symbols - (set(system.states) | set(system.inputs) | params)
        if bad:
            raise ConfigError(
                f"{system.name}: [system] dynamics[{i}] uses undeclared {', '.join(sorted(map(str, bad)))}"
            )


def extended_vector_field(system: ContinuousSystem, cert: Certificate) -> tuple[sp.Expr, ...]:
    """F(ξ, v) = (f(x, ψ(x, y, v)), g(x, y, v)).

    Each f_i is given only the inputs that occur in it (a component without inputs is
    kept as it is: SymPy's simultaneous ``subs`` would walk its whole tree comparing every
    node with each input, which for long chains costs more than all the rest)."""
    subs = dict(zip(system.inputs, cert.feedback, strict=True))

    def applied(f: sp.Expr) -> sp.Expr:
        free = f.free_symbols
        used = {u: psi for u, psi in subs.items() if u in free}
        return f.subs(used, simultaneous=True) if used else f

    return tuple(applied(f) for f in system.dynamics) + tuple(cert.compensator_dynamics)


def _method(methods: list[str]) -> str:
    """One label for the whole identity: "symbolic" when every component was proved
    symbolically, else the numeric methods used (each named once)."""
    numeric = list(dict.fromkeys(m for m in methods if m != "symbolic"))
    return "; ".join(numeric) if numeric else "symbolic"


def _subs_point(exprs, point: dict) -> list[sp.Expr]:
    return [e.xreplace(point) for e in exprs]


class _Fitter:
    """Exact constants from the algebraized expressions (:mod:`.zero_test`).

    A row r(ξ, v) of DΦ·F − Bv equals a·Φ with constant a exactly when ∇_ξ r = a·DΦ, so
    a = ∇_ξ r · DΦ⁻¹ at any point where DΦ is invertible. Evaluated at exact rational points
    of the variety (sin θ, cos θ on the unit circle), with the parameters first at random
    values and, if the result depends on them, as symbols, a is exact: rational, or with
    the constants of the expressions (√2, π, …) as they are, or a rational function of
    the parameters. Expressions with other non-rational atoms are fitted in mpmath at
    60 digits and the constants recovered as rationals (then checked exactly like all).
    """

    def __init__(self, D: sp.Matrix, xi, v, params, seed: int) -> None:
        self.alg = Algebraizer(keep_constants=True)
        self.D = D
        self.D_alg = D.applyfunc(self.alg)
        self.xi, self.v, self.params = tuple(xi), tuple(v), tuple(params)
        self.rng = random.Random(seed)

    def _point(self, exprs, *, with_params: bool = True) -> dict:
        free = set().union(*(e.free_symbols for e in exprs)) | set(self.xi) | set(self.v)
        if not with_params:
            free -= set(self.params)
        pt = variety_point(sorted(free, key=str), self.alg, self.rng)
        return {k: sp.Rational(val.numerator, val.denominator) for k, val in pt.items()}

    def constant(self, expr: sp.Expr) -> sp.Expr:
        """A candidate for the constant value of ``expr`` (to be checked exactly)."""
        e = self.alg(expr)
        if not self.alg.exact:
            rng = random.Random(self.rng.random())
            pt = random_point(sorted(expr.free_symbols - set(self.params), key=str), rng)
            return sp.cancel(sp.together(expr.xreplace(pt)))
        pt = self._point([e], with_params=False)
        return sp.cancel(sp.together(e.xreplace(pt)))

    def rows(self, rests: list[sp.Expr]) -> list[list[sp.Expr] | None]:
        """Constant rows a_i with rest_i ≡ a_i·Φ (None where ∇r·DΦ⁻¹ is not constant).

        Non-rational atoms (exp(x), √(1 + x²), …) are variables of the exact solve; where
        that leaves a row non-constant (the atoms are related), the row is fitted in mpmath.
        """
        J = sp.Matrix([[sp.diff(r, x) for x in self.xi] for r in rests])
        J_alg = J.applyfunc(self.alg)
        exprs = [*self.D_alg, *J_alg]
        p1 = self._solve_at(J_alg, self._point(exprs))
        base = {k: val for k, val in p1[0].items() if k in set(self.params)}
        p2 = self._solve_at(J_alg, {**self._point(exprs), **base})
        fresh = {k: val for k, val in self._point(exprs).items() if k in set(self.params)}
        p3 = self._solve_at(J_alg, {**p1[0], **fresh})
        out: list[list[sp.Expr] | None] = []
        symbolic: sp.Matrix | None = None
        numeric: list[list[sp.Expr] | None] | None = None
        for i in range(len(rests)):
            a1, a2, a3 = p1[1][i, :], p2[1][i, :], p3[1][i, :]
            if any(not _same(x, y) for x, y in zip(a1, a2, strict=True)):
                if self.alg.exact:
                    out.append(None)
                else:
                    numeric = numeric if numeric is not None else self._rows_numeric(J)
                    out.append(numeric[i])
                continue
            if all(_same(x, y) for x, y in zip(a1, a3, strict=True)):
                out.append([_tidy(c) for c in a1])
                continue
            if symbolic is None:  # A depends on the parameters: solve with them as symbols
                pt = {k: val for k, val in p1[0].items() if k not in set(self.params)}
                symbolic = self._solve_at(J_alg, pt)[1]
            out.append([_tidy(c) for c in symbolic[i, :]])
        return out

    def _solve_at(self, J_alg: sp.Matrix, point: dict, tries: int = 8) -> tuple[dict, sp.Matrix]:
        """(point, J·DΦ⁻¹ at the point), redrawing the point where DΦ is singular."""
        exprs = [*self.D_alg, *J_alg]
        for _ in range(tries):
            try:
                D0 = self.D_alg.xreplace(point)
                J0 = J_alg.xreplace(point)
                if D0.has(sp.zoo, sp.nan) or J0.has(sp.zoo, sp.nan):
                    raise ZeroDivisionError
                return point, _solve_transposed(D0, J0)
            except (ValueError, ZeroDivisionError, NonInvertibleMatrixError, DMNonInvertibleMatrixError):
                keep = {k: val for k, val in point.items() if k in set(self.params)}
                point = {**self._point(exprs), **keep}
        raise FlatnessError("DΦ is singular at every random point tried: Φ is not a chart")

    def _sign(self, s: sp.Symbol) -> int:
        return 1 if s.is_positive else self.rng.choice((1, -1))

    def _rows_numeric(self, J: sp.Matrix) -> list[list[sp.Expr] | None]:
        syms = sorted(set(self.xi) | set(self.params), key=str)
        fD = sp.lambdify(syms, self.D, "mpmath")
        fJ = sp.lambdify(syms, J, "mpmath")
        fits = []
        with mpmath.workdps(60):
            for k in range(3):
                for _ in range(8):
                    pt = {s: mpmath.mpf(self.rng.uniform(0.5, 2.0)) * self._sign(s) for s in syms}
                    if k == 1:
                        pt.update({p: fits[0][0][p] for p in self.params})
                    try:
                        D0 = mpmath.matrix(fD(*pt.values()))
                        J0 = mpmath.matrix(fJ(*pt.values()))
                        fits.append((pt, J0 * mpmath.inverse(D0)))  # rows a_i = ∇r_i · DΦ⁻¹
                        break
                    except (ZeroDivisionError, ValueError, TypeError):  # a pole or a singular DΦ
                        continue
                else:
                    return [None] * J.rows
            out: list[list[sp.Expr] | None] = []
            for i in range(J.rows):
                a = [fits[k][1][i, j] for k in range(3) for j in range(J.cols)]
                a1, a2, a3 = (a[k * J.cols : (k + 1) * J.cols] for k in range(3))
                if not all(_close(x, y) for x, y in (*zip(a1, a2, strict=True), *zip(a1, a3, strict=True))):
                    out.append(None)
                    continue
                row = [_recover(x) for x in a1]
                out.append(None if any(c is None for c in row) else row)
        return out


def _solve_transposed(D0: sp.Matrix, J0: sp.Matrix) -> sp.Matrix:
    """X = J0·D0⁻¹ (X·D0 = J0), each entry cancelled; D0 singular raises.

    Where every entry is rational (the usual case: the states at a rational point of the
    variety, the parameters at rational values) the system D0ᵀ·Xᵀ = J0ᵀ is solved over ℚ
    as the reduced row echelon form of the sparse :class:`DomainMatrix` [D0ᵀ | J0ᵀ]
    (arithmetic on Python rationals, touching only the non-zero entries: DΦ of a chain
    is banded); D0 is regular exactly when the first n pivots are the first n columns,
    and then Xᵀ is the right block. The solution of a regular linear system is unique, so
    it is the same matrix as SymPy's ``LUsolve`` gives. Other entries (constants such as
    √2, parameters kept as symbols) use ``LUsolve``."""
    if all(c.is_Rational for c in D0) and all(c.is_Rational for c in J0):
        n = D0.rows
        reduced, pivots = DomainMatrix.from_Matrix(D0.T.row_join(J0.T)).convert_to(QQ).rref()
        if tuple(pivots[:n]) != tuple(range(n)):
            raise DMNonInvertibleMatrixError("DΦ is singular at this point")
        return reduced[:, n:].to_Matrix().T
    sol = D0.T.LUsolve(J0.T).T
    return sol.applyfunc(lambda c: sp.cancel(sp.together(c)))


def _close(x, y) -> bool:
    return abs(x - y) <= mpmath.mpf(10) ** -40 * (1 + abs(x))


def _recover(x) -> sp.Expr | None:
    """An exact constant for a 60-digit value: a rational within 1e-40 with a denominator
    of at most 10²⁰ (a decimal coefficient of up to 20 digits is found exactly), else None.
    The bound keeps a wrong guess detectable: an irrational constant is then missed by
    more than 1e-40, far above the 50-digit threshold of the numeric decision."""
    f = sp.Float(mpmath.nstr(x, 60, strip_zeros=False), 60)
    r = sp.nsimplify(f, rational=True, tolerance=sp.Float(10) ** -40)
    return r if r.is_Rational and r.q <= 10**20 else None


def _same(x: sp.Expr, y: sp.Expr) -> bool:
    d = sp.cancel(sp.together(x - y))
    if d == 0:
        return True
    if d.is_number:
        return abs(sp.N(d, 50)) < sp.Float(10) ** -40
    return False


def _tidy(c: sp.Expr) -> sp.Expr:
    c = sp.cancel(sp.together(c))
    if c.is_number and not c.is_Rational and sp.count_ops(c) < 200:
        c = sp.simplify(sp.radsimp(c))
    return c


Progress = Callable[[str], None]


def _ambient_witness(res: ZeroTest, P: dict, xi) -> str:
    """The witness of a residual decided in the parametrization, as a point of the states
    (ξ = P(η) evaluated), for the message."""
    if res.point is None:
        return ""
    pt = {k: sp.Float(str(val), 30) for k, val in res.point.items()}
    values = []
    for s in xi:
        e = P.get(s, s)
        try:
            values.append(f"{s} = {float(sp.N(e.xreplace(pt), 20)):.6g}")
        except (TypeError, ValueError):
            return res.witness()
    return f"at the point of the manifold {', '.join(values)}: value ≈ {mpmath.nstr(res.value, 8)}"


def _check_tangent(space: StateSpace, xi, F, seed: int, say: Progress) -> list[str]:
    """F tangent to M: d/dt c(ξ) = Dc(ξ)·F(ξ, v) ≡ 0 on M for every constraint c of every
    block (SO(3): RᵀR' skew), decided through the parametrization; a FlatnessError names
    the failing constraint."""
    _, P = space.parametrization()
    index = {s: j for j, s in enumerate(xi)}
    failures, methods = [], []
    for name, c in space.constraints():
        rate = sp.Add(*(sp.diff(c, q) * F[index[q]] for q in c.free_symbols if q in index))
        res = test_zero(rate.xreplace(P), seed=seed)
        if res.zero:
            methods.append(res.method)
        else:
            failures.append(f"d/dt {name} = {readable(rate)} ≠ 0 on the manifold")
    if failures:
        raise FlatnessError("F is not tangent to the state manifold (the model leaves it):\n  " + "\n  ".join(failures))
    say(f"F tangent to the manifold ({len(space.constraints())} constraints)")
    return methods


def _check_inverse(space: StateSpace, cert: Certificate, seed: int, say: Progress) -> list[str]:
    """A user-given Φ⁻¹: Φ(Φ⁻¹(z)) ≡ z, and Φ⁻¹(z) on M (c(Φ⁻¹(z)) ≡ 0); a
    FlatnessError names the failing component. (That it is the branch through the
    operating point is checked numerically when the coordinates are compiled.)"""
    back = dict(zip(space.xi, cert.inverse, strict=True))
    failures, methods = [], []
    for i, (phi, z) in enumerate(zip(cert.coordinates, cert.inverse_symbols, strict=True)):
        res = test_zero(phi.xreplace(back) - z, seed=seed + i)
        if res.zero:
            methods.append(res.method)
        else:
            where = res.witness()
            failures.append(f"Φ{i + 1}(Φ⁻¹(z)) − {z} = {res.residual}" + (f" (≠ 0 {where})" if where else ""))
    for name, c in space.constraints():
        res = test_zero(c.xreplace(back), seed=seed)
        if res.zero:
            methods.append(res.method)
        else:
            failures.append(f"{name} at Φ⁻¹(z) = {res.residual} ≠ 0: Φ⁻¹ leaves the manifold")
    if failures:
        raise FlatnessError("the given inverse fails:\n  " + "\n  ".join(failures))
    say("inverse Φ⁻¹ verified")
    return methods


def verify(
    system: ContinuousSystem, cert: Certificate, *, seed: int = 0, progress: Progress | None = None
) -> VerifiedCertificate:
    """Check the certificate; raise :class:`FlatnessError` naming the failing components.

    B = ∂(DΦ·F)/∂v must be constant and each row of DΦ·F − Bv a constant combination a·Φ;
    the constants are recovered exactly (:class:`_Fitter`) and the identity
    DΦ·F − (AΦ + Bv) ≡ 0 is decided by :func:`.zero_test.test_zero` (symbolically, by exact
    evaluation at random rational points, or by high-precision evaluation; the
    ``method`` of the result says which). Parameters are symbols throughout, so A may
    depend on them. ``progress`` receives one line per verified component.

    Returns a :class:`VerifiedCertificate` with A, B, the chain lengths, the flat outputs
    and the chart boundary.
    """
    say = progress or (lambda _line: None)
    _check_shapes(system, cert)
    xi = (*system.states, *cert.compensator_states)
    v = cert.new_inputs
    phi = cert.coordinates
    F = extended_vector_field(system, cert)
    D = sp.Matrix(phi).jacobian(xi)
    L = [sp.Add(*(D[i, j] * F[j] for j in range(len(xi)))) for i in range(len(phi))]
    methods: list[str] = []
    coords, P = xi, {}
    L_ambient = L
    space = StateSpace(xi, system.manifolds)
    if system.manifolds:
        # on M only: through a rational parametrization ξ = P(η) of (a dense part of) M, the
        # identity and the tangency of F become identities of rational functions of η
        methods += _check_tangent(space, xi, F, seed, say)
        coords, P = space.parametrization()
        L_ambient = L
        L = [e.xreplace(P) for e in L]
        D = sp.Matrix([e.xreplace(P) for e in phi]).jacobian(coords)
    state_like = set(coords) | set(v)
    fitter = _Fitter(D, coords, v, system.parameters, seed)

    B_rows, bad_B = [], []
    for i, Li in enumerate(L):
        row = []
        for vj in v:
            b = sp.diff(Li, vj)
            c = sp.cancel(sp.together(b)) if not (b.free_symbols & state_like) else fitter.constant(b)
            if c.free_symbols & state_like:
                ok = ZeroTest(False, "symbolic", b)
            else:
                ok = test_zero(b - c, seed=seed + i) if c is not b else ZeroTest(True, "symbolic", c)
            if not ok.zero:
                shown_b = sp.diff(L_ambient[i], vj) if P else b  # in the states, not the parametrization
                bad_B.append(f"{_component(i, phi[i])}: ∂(dz{i + 1}/dt)/∂{vj} = {readable(shown_b)} is not constant")
            else:
                methods.append(ok.method)
            row.append(c)
        B_rows.append(row)
    if bad_B:
        raise FlatnessError(
            "certificate fails: B is not constant (the new input does not enter linearly with "
            "constant coefficients) in component(s):\n  " + "\n  ".join(bad_B)
        )
    B = sp.Matrix(B_rows)
    Bv = B * sp.Matrix(v)
    say(f"B constant ({len(phi)} components)")

    rests = [Li - Bv[i] for i, Li in enumerate(L)]
    fits = fitter.rows(rests)
    say("A fitted")
    A_rows, failures = [], []
    for i, (rest, a) in enumerate(zip(rests, fits, strict=True)):
        if a is None:
            failures.append(
                f"{_component(i, phi[i])}: dz{i + 1}/dt − (Bv){i + 1} = {readable(L_ambient[i] - Bv[i] if P else rest)} "
                "is not a constant linear combination of the coordinates"
            )
            A_rows.append([sp.Integer(0)] * len(phi))
            continue
        A_rows.append(a)
        combo = sum((c * p for c, p in zip(a, phi, strict=True)), sp.Integer(0))
        res = test_zero(rest - (combo.xreplace(P) if system.manifolds else combo), seed=seed + i)
        if not res.zero:
            where = _ambient_witness(res, P, xi) if P else res.witness()
            residual = readable(L_ambient[i] - Bv[i] - combo) if P else res.residual
            failures.append(
                f"{_component(i, phi[i])}: residual = {residual}"
                + (f" (≠ 0 {where})" if where else "")
                + ("" if res.method == "symbolic" else f" [{res.method}]")
            )
        else:
            methods.append(res.method)
        say(f"component {i + 1}/{len(phi)} ({_component(i, phi[i])}): {res.method if res.zero else 'fails'}")
    if failures:
        raise FlatnessError("certificate fails: DΦ·F − (AΦ + Bv) ≠ 0 in component(s):\n  " + "\n  ".join(failures))
    A = sp.Matrix(A_rows)
    values = {
        p: (sp.Rational(repr(float(val))) if val is not None else sp.Integer(1)) for p, val in system.parameters.items()
    }
    An = np.array(A.subs(values), dtype=float)
    Bn = np.array(B.subs(values), dtype=float)
    structure = flat_structure(An, Bn)
    flat_outputs = tuple(
        sp.expand(sum(sp.nsimplify(c, rational=True, tolerance=1e-12) * p for c, p in zip(row, phi, strict=True)))
        for row in structure.L
    )
    if cert.inverse:
        methods += _check_inverse(space, cert, seed, say)
    say("chart boundary")
    boundary = chart_boundary(system, cert, F)
    return VerifiedCertificate(
        system=system,
        certificate=cert,
        xi=xi,
        v=tuple(v),
        F=F,
        A=A,
        B=B,
        structure=structure,
        flat_outputs=flat_outputs,
        chart_boundary=boundary,
        method=_method(methods),
    )
