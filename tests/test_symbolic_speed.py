"""The faster symbolic pipeline (issue 15, section 4) gives the same results as before.

The closed-form solver now substitutes a solved unknown only into the equations that
contain it, keeps each equation's candidates until it changes, and back-substitutes with
only the entries that occur; the verifier solves J·DΦ⁻¹ over ℚ by a sparse row reduction
and forms F only where an input occurs. Each is compared here with the algorithm it
replaced (kept below as the reference: the code before the change), on integrator chains,
the chained-form-like family of benchmarks/families.py, and every shipped example and
test configuration: the same closed-form inverse (solution, floating-point form, guards,
as expressions), the same J·DΦ⁻¹ at every point the fitter draws, hence the same A, B and
verdicts. Speed is measured by benchmarks/bench_symbolic.py, not here.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
from pathlib import Path

import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.certificate import verify as verify_module
from flatdisc.scheme import closed_form as cf
from flatdisc.scheme.coordinates import full_operating_point
from flatdisc.scheme.tolerances import ROUND_TRIP_TOL

ROOT = Path(__file__).resolve().parents[1]


def _chained_like(n: int):
    spec = importlib.util.spec_from_file_location("families", ROOT / "benchmarks" / "families.py")
    families = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(families)
    return families.chained_like(n)


def _chain(n: int):
    x = fd.symbols([f"x{i}" for i in range(1, n + 1)])
    u, v = fd.symbols(["u1"]), fd.symbols(["v1"])
    system = fd.ContinuousSystem(tuple(x), tuple(u), (*x[1:], u[0]), name=f"chain{n}")
    return system, fd.Certificate((), tuple(v), (), tuple(v), tuple(x))


# ------------------------------------------------------------------ the reference algorithms


def _reference_closed_form(phi, xi, z, operating_point):
    """solve_closed_form as it was: candidates of every equation each iteration, the root
    substituted into every remaining equation, back-substitution with the whole dict."""
    xi = list(xi)
    point_xi = None if operating_point is None else dict(zip(xi, map(float, operating_point), strict=True))
    point_z = None
    if point_xi is not None:
        values = [p.subs(point_xi) for p in phi]
        point_z = (
            {zi: float(val) for zi, val in zip(z, values, strict=True)}
            if all(val.is_number for val in values)
            else None
        )
        if point_z is None:
            point_xi = None
    eqs = [sp.numer(sp.together(p - zi)) for p, zi in zip(phi, z, strict=True)]
    guards = [cf.Guard(sp.denom(sp.together(p)), "nonzero") for p in phi if not sp.denom(sp.together(p)).is_number]
    unknowns = list(xi)
    steps = []
    while unknowns:
        cands = cf._candidates(eqs, unknowns)
        if not cands:
            return None
        i, var, degree = cands[0]
        coeffs = cf._coeffs(eqs[i], var)
        if degree == 1:
            c1, c0 = coeffs
            if not c1.is_number:
                guards.append(cf.Guard(c1, "nonzero"))
            root = sp.cancel(-c0 / c1)
            roots = [cf._Root(root, root)]
        else:
            a, b, c = coeffs
            s0 = 1
            if point_z is not None:
                s0 = -1 if float(b.subs(point_z)) < 0 else 1
            guards.append(cf.Guard(sp.expand(b**2 - 4 * a * c), "nonnegative"))
            roots = [cf.quadratic_root(a, b, c, -s0, s0), cf.quadratic_root(a, b, c, s0, s0)]
        steps.append((var, roots))
        unknowns.remove(var)
        del eqs[i]
        if len(roots) > 1 and any(e.has(var) for e in eqs):
            return None
        eqs = [sp.numer(sp.together(e.subs(var, roots[0].symbolic))) for e in eqs]
    if sum(1 for e in eqs if sp.simplify(e) != 0):
        return None
    combos = list(itertools.product(*[range(len(r)) for _, r in steps]))[: cf.MAX_BRANCHES]
    best, best_num, best_guards = None, {}, []
    for combo in combos:
        sol, num, branch_guards = {}, {}, []
        for (var, roots), pick in reversed(list(zip(steps, combo, strict=True))):
            sol[var] = roots[pick].symbolic.subs(sol)
            num[var] = roots[pick].numeric.subs(num)
            branch_guards.extend(roots[pick].guards)
        if point_xi is None:
            if len(combos) == 1:
                best, best_num, best_guards = sol, num, branch_guards
            break
        try:
            values = [complex(sol[x].subs(point_z)) for x in xi]
        except (TypeError, ZeroDivisionError):
            continue
        err = max(abs(val - point_xi[x]) for val, x in zip(values, xi, strict=True))
        if err < ROUND_TRIP_TOL * (1 + max(abs(p) for p in point_xi.values())):
            best, best_num, best_guards = sol, num, branch_guards
            break
    if best is None:
        return None
    back = [cf.Guard(g.expr.subs(best_num), g.kind, g.text) for g in (*guards, *best_guards)]
    numeric = tuple(best_num[x] for x in xi)
    symbolic = tuple(best[x] for x in xi)
    return cf.ClosedForm(symbolic, tuple(back), () if numeric == symbolic else numeric)


def _reference_solve(D0: sp.Matrix, J0: sp.Matrix) -> sp.Matrix:
    """J0·D0⁻¹ as it was: SymPy's LUsolve, each entry cancelled."""
    return D0.T.LUsolve(J0.T).T.applyfunc(lambda c: sp.cancel(sp.together(c)))


def _reference_F(system, cert):
    subs = dict(zip(system.inputs, cert.feedback, strict=True))
    return tuple(f.subs(subs, simultaneous=True) for f in system.dynamics) + tuple(cert.compensator_dynamics)


# ------------------------------------------------------------------ comparisons


def _same_closed_form(phi, xi, point) -> cf.ClosedForm | None:
    z = sp.symbols(f"z1:{len(xi) + 1}", real=True)
    new = cf.solve_closed_form(phi, xi, z, point)
    old = _reference_closed_form(phi, xi, z, point)
    assert (new is None) == (old is None)
    if new is not None:
        assert new.solution == old.solution
        assert new.evaluation == old.evaluation
        assert [(g.expr, g.kind, g.text) for g in new.guards] == [(g.expr, g.kind, g.text) for g in old.guards]
    return new


def _verify_compared(system, cert, monkeypatch) -> fd.VerifiedCertificate:
    """verify, with every J·DΦ⁻¹ the fitter computes checked against LUsolve."""
    solved = []
    fast = verify_module._solve_transposed

    def checked(D0, J0):
        try:
            expected = _reference_solve(D0, J0)
        except (ValueError, ZeroDivisionError, sp.matrices.exceptions.NonInvertibleMatrixError):
            expected = None  # singular: the new solve must refuse it too
        try:
            got = fast(D0, J0)
        except verify_module.DMNonInvertibleMatrixError:
            assert expected is None
            raise
        assert expected is not None and got == expected
        solved.append(D0.shape)
        return got

    monkeypatch.setattr(verify_module, "_solve_transposed", checked)
    vc = fd.verify(system, cert)
    assert solved  # the fitter went through the solve
    assert vc.F == _reference_F(system, cert)
    return vc


@pytest.mark.parametrize("n", [4, 8, 16])
@pytest.mark.parametrize("family", ["chain", "chained-like"])
def test_chains_give_the_same_certificate_and_inverse(family, n, monkeypatch):
    system, cert = (_chain if family == "chain" else _chained_like)(n)
    vc = _verify_compared(system, cert, monkeypatch)
    assert vc.method == "symbolic"
    A, B = vc.numeric_AB()
    assert vc.kappa == ((n,) if family == "chain" else (n // 2, n // 2))
    closed = _same_closed_form(list(vc.phi), list(vc.xi), [0.1] * n)
    assert closed is not None
    # the inverse inverts: Φ(Φ⁻¹(z)) = z at a point (the mathematics, not only the old answer)
    z = sp.symbols(f"z1:{n + 1}", real=True)
    point = {zi: sp.Rational(k + 1, 7 * n) for k, zi in enumerate(z)}
    inv = {x: e.xreplace(point) for x, e in zip(vc.xi, closed.solution, strict=True)}
    for p, zi in zip(vc.phi, z, strict=True):
        assert math.isclose(float(p.xreplace(inv)), float(point[zi]), rel_tol=1e-12, abs_tol=1e-12)
    assert A.shape == (n, n) and B.shape == (n, 1 if family == "chain" else 2)


def test_the_next_candidate_is_the_first_of_all_candidates():
    """_Equations.best (candidates cached per equation, substitution only where the unknown
    occurs) picks what _candidates ranks first among all equations, and leaves the same
    equations, through a solve with mixed degrees and single- and many-unknown equations."""
    x1, x2, x3, x4, z1, z2, z3, z4 = sp.symbols("x1 x2 x3 x4 z1 z2 z3 z4", real=True)
    eqs = [x1 * x2 + x3 - z1, x2**2 + x2 - z2, x1 + x3 * x2 - z3 + x4, 2 * x4 - z4]
    system = cf._Equations(eqs, [x1, x2, x3, x4])
    unknowns, remaining = [x1, x2, x3, x4], list(eqs)
    while unknowns:
        i, var, degree = cf._candidates(remaining, unknowns)[0]
        j, var_new, degree_new = system.best()
        assert (var_new, degree_new) == (var, degree) and system.eqs[j] == remaining[i]
        coeffs = cf._coeffs(remaining[i], var)
        root = sp.cancel(-coeffs[1] / coeffs[0]) if degree == 1 else cf.quadratic_root(*coeffs, 1).symbolic
        system.solved(j, var)
        system.substitute(var, root)
        del remaining[i]
        unknowns.remove(var)
        remaining = [sp.numer(sp.together(e.subs(var, root))) for e in remaining]
        assert list(system.eqs.values()) == remaining
    assert system.best() is None


def _configs():
    files = sorted((ROOT / "src" / "flatdisc" / "examples").glob("*.toml"))
    files += sorted((ROOT / "tests" / "data").glob("*.toml"))
    return [f for f in files if "[discrete_system]" not in f.read_text()]


@pytest.mark.slow
@pytest.mark.parametrize("path", _configs(), ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_configs_give_the_same_certificate_and_inverse(path, monkeypatch):
    problem = fd.load(path)
    vc = _verify_compared(problem.system, problem.certificate, monkeypatch)
    point = problem.system.operating_point
    if point is None and problem.simulation is not None:
        point = tuple(problem.simulation.initial_state) + tuple(problem.simulation.initial_compensator)
    if vc.system.manifolds:
        return  # states on a manifold: Φ is not square, its inverse is given (tests/test_manifold.py)
    values = vc.system.parameter_values()
    phi = [p.subs(values) for p in vc.phi]
    _same_closed_form(phi, list(vc.xi), full_operating_point(vc, point))
