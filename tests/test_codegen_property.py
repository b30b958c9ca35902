"""Property test: every generated numeric path evaluates what SymPy evaluates.

Random expression trees — integer, negative and rational powers, nested quotients, sqrt,
exp, log, trigonometric and inverse trigonometric functions, atan2, abs — real and
finite on the sampled box by construction (the argument of log or sqrt is a positive form
such as 1 + s², that of asin or acos is tanh(s)/2, …) go into certificates

    x1' = x2 + H(x1),   x2' = G(x1, x2)·u − H'(x1)·(x2 + H(x1)),
    Φ = (x1, x2 + H(x1)),   ψ = v / G(x1, x2)         (then z1' = z2, z2' = v),

which are verified and discretized through the public API. The NumPy batch path, the
scalar (``math``) path, the Jacobian DΦ (also as Newton uses it), the vector field F and
the compiled C of the real export (``cc``, ctypes) are compared at random points with an
mpmath evaluation, at 30 digits, of the SymPy expression the model compiled (cross-checked
against SymPy's own ``evalf``); the C is never compared with another printer's output.

Tolerance: |computed − exact| ≤ 1e-12·|exact| + 64·u·M + 1e-300, where u = 2⁻⁵³ and M is
a first-order bound of the rounding error of *any* IEEE evaluation of the tree, in units
of u (a sum of terms of size T, or a function of an argument carrying an error, cannot be
computed better than u·T or |f'|·error). For a tree without cancellation M ≈ |exact|, so
the test is 1e-12 relative; M only matters where terms cancel.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

import flatdisc as fd
from flatdisc.export import write_c
from flatdisc.scheme.codegen import VectorFunction

CC = shutil.which("cc") or shutil.which("gcc")
C_FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
DP = ctypes.POINTER(ctypes.c_double)
EPS = mpmath.mpf(2) ** -53
DPS = 30
REL = 1e-12
# more examples: FLATDISC_PROPERTY_EXAMPLES=200 python -m pytest tests/test_codegen_property.py
SCALE = int(os.environ.get("FLATDISC_PROPERTY_EXAMPLES", "0"))

X1, X2 = fd.symbols(["x1", "x2"])
(U,) = fd.symbols(["u"])
(V,) = fd.symbols(["v"])


# ---- mpmath reference with an error bound ---------------------------------------------


_FUNCTIONS = {
    sp.sin: (mpmath.sin, mpmath.cos),
    sp.cos: (mpmath.cos, lambda a: -mpmath.sin(a)),
    sp.tan: (mpmath.tan, lambda a: 1 + mpmath.tan(a) ** 2),
    sp.exp: (mpmath.exp, mpmath.exp),
    sp.log: (mpmath.log, lambda a: 1 / a),
    sp.asin: (mpmath.asin, lambda a: 1 / mpmath.sqrt(1 - a**2)),
    sp.acos: (mpmath.acos, lambda a: -1 / mpmath.sqrt(1 - a**2)),
    sp.atan: (mpmath.atan, lambda a: 1 / (1 + a**2)),
    sp.sinh: (mpmath.sinh, mpmath.cosh),
    sp.cosh: (mpmath.cosh, mpmath.sinh),
    sp.tanh: (mpmath.tanh, lambda a: 1 - mpmath.tanh(a) ** 2),
    sp.Abs: (mpmath.fabs, mpmath.sign),
}


class Reference:
    """Exact value (30 digits) and rounding-error bound M (units of u) of SymPy
    expressions at one point; inputs are exact unless ``input_error`` says otherwise."""

    def __init__(self, point: dict[sp.Symbol, float], input_error: dict[sp.Symbol, mpmath.mpf] | None = None):
        self.point = point
        self.input_error = input_error or {}
        self.memo: dict[sp.Basic, tuple[mpmath.mpf, mpmath.mpf]] = {}

    def __call__(self, e: sp.Basic) -> tuple[mpmath.mpf, mpmath.mpf]:
        if e not in self.memo:
            self.memo[e] = self._eval(e)
        return self.memo[e]

    def _eval(self, e: sp.Basic) -> tuple[mpmath.mpf, mpmath.mpf]:
        if e.is_Symbol:
            return mpmath.mpf(self.point[e]), self.input_error.get(e, mpmath.mpf(0))
        if e.is_Integer:
            val = mpmath.mpf(int(e))
            return val, (mpmath.mpf(0) if abs(int(e)) <= 2**53 else abs(val))
        if e.is_Rational:
            val = mpmath.mpf(e.p) / e.q
            return val, abs(val)
        if e.is_Float:
            return mpmath.mpf(e), mpmath.mpf(0)  # a double: printed exactly (repr)
        if e.is_NumberSymbol:
            val = mpmath.mpf(e.evalf(DPS + 10))
            return val, abs(val)
        args = [self(a) for a in e.args]
        vals = [a[0] for a in args]
        mags = [a[1] for a in args]
        if e.is_Add:
            return mpmath.fsum(vals), mpmath.fsum(mags) + len(vals) * mpmath.fsum(abs(x) for x in vals)
        if e.is_Mul:
            val = mpmath.fprod(vals)
            mag = mpmath.fsum(
                m * mpmath.fprod(abs(x) for j, x in enumerate(vals) if j != i) for i, m in enumerate(mags)
            )
            return val, mag + len(vals) * abs(val)
        if e.is_Pow:
            (b, mb), (p, mp_) = args
            if e.exp.is_Integer:
                k = int(e.exp)
                val = b**k
                return val, abs(k) * abs(b) ** (k - 1) * mb + (abs(k) + 2) * abs(val)
            if b <= 0:
                raise ValueError(f"{e}: a real power of a non-positive base {b}")
            val = b**p
            return val, abs(p * b ** (p - 1)) * mb + abs(val * mpmath.log(b)) * (mp_ + abs(p)) + 4 * abs(val)
        if isinstance(e, sp.atan2):
            (y, my), (x, mx) = args
            val = mpmath.atan2(y, x)
            if x < 0 and abs(y) <= 1e3 * EPS * my:
                return val, mpmath.inf  # the branch cut: the rounding decides ±π
            r2 = x**2 + y**2
            return val, (abs(x) * my + abs(y) * mx) / r2 + 4 * abs(val)
        if isinstance(e, sp.sign):
            (a, ma) = args[0]
            return mpmath.sign(a), (mpmath.inf if abs(a) <= 1e3 * EPS * ma else mpmath.mpf(0))
        if e.func in _FUNCTIONS and len(args) == 1:
            f, df = _FUNCTIONS[e.func]
            (a, ma) = args[0]
            val = f(a)
            if isinstance(val, mpmath.mpc):
                raise ValueError(f"{e}: not real at the point")
            return val, abs(df(a)) * ma + 4 * abs(val)
        raise NotImplementedError(f"no reference for {e.func} in {e}")


def references(exprs: Sequence[sp.Expr], point: dict[sp.Symbol, float], **kw) -> list[tuple[mpmath.mpf, mpmath.mpf]]:
    with mpmath.workdps(DPS):
        ref = Reference(point, **kw)
        return [ref(sp.sympify(e)) for e in exprs]


def cross_check_with_evalf(exprs: Sequence[sp.Expr], point: dict[sp.Symbol, float]) -> None:
    """The reference is SymPy's value: it agrees with ``evalf`` (30 digits)."""
    refs = references(exprs, point)
    subs = {s: sp.Float(x, precision=53) for s, x in point.items()}
    for e, (val, mag) in zip(exprs, refs, strict=True):
        sym = sp.sympify(e).evalf(DPS, subs=subs)
        with mpmath.workdps(DPS):
            assert abs(mpmath.mpf(sp.Float(sym, DPS)) - val) <= 1e-18 * (abs(val) + EPS * mag) + 1e-28, (e, sym, val)


def assert_close(label: str, got: Sequence[float], refs: Sequence[tuple], exprs: Sequence[sp.Expr]) -> int:
    """|got − exact| within the tolerance of the module docstring; returns how many
    components were decided (not at an ill-conditioned point)."""
    decided = 0
    with mpmath.workdps(DPS):
        for j, (g, (val, mag)) in enumerate(zip(got, refs, strict=True)):
            if mag == mpmath.inf:
                continue
            tol = REL * abs(val) + 64 * EPS * mag + mpmath.mpf(1e-300)
            assert np.isfinite(g) and abs(mpmath.mpf(float(g)) - val) <= tol, (
                f"{label}[{j}] = {float(g)!r}, SymPy: {mpmath.nstr(val, 20)} (tolerance {mpmath.nstr(tol, 3)}) "
                f"for {exprs[j]}"
            )
            decided += 1
    return decided


# ---- random expression trees -----------------------------------------------------------

_BOUNDED_LEAVES = [sp.Integer(2), sp.Integer(3), sp.Rational(1, 2), sp.Rational(5, 3), sp.pi / 2, sp.Rational(9, 7)]
_SIGNED_CONSTANTS = [sp.Integer(-1), sp.Integer(2), sp.Rational(-3, 4), sp.Rational(7, 5)]
_FLOATS = [sp.Float(0.1), sp.Float(1 / 3), sp.Float(-2.718281828459045), sp.Float(1e-3)]
_INT_POWERS = [2, 3, -1, -2, -3]
_BIG_POWERS = [5, 16, 17, -17]  # ≤ 16: products; 17: pow
_RATIONAL_POWERS = [sp.Rational(1, 2), sp.Rational(-1, 2), sp.Rational(3, 2), sp.Rational(-3, 2), sp.Rational(1, 3)]
_RATIONAL_POWERS += [sp.Rational(-2, 3), sp.Rational(5, 2)]


def trees(variables: Sequence[sp.Symbol], depth: int, floats: bool = False):
    """(positive, bounded, signed) strategies of trees over ``variables``: positive trees
    are > 0 everywhere, bounded ones in about [0.25, 4], signed ones real."""
    if depth == 0:
        xs = st.sampled_from(list(variables))
        bounded = st.one_of(
            xs.map(lambda x: 2 + sp.sin(x)),
            xs.map(lambda x: 3 + sp.cos(2 * x)),
            xs.map(lambda x: sp.exp(x / 3)),
            st.sampled_from(_BOUNDED_LEAVES),
        )
        positive = st.one_of(bounded, xs.map(lambda x: 1 + x**2), xs.map(lambda x: x**2 + sp.Rational(1, 4)))
        constants = _SIGNED_CONSTANTS + (_FLOATS if floats else [])
        c = st.sampled_from(constants)
        signed = st.one_of(
            xs,
            st.tuples(xs, xs).map(lambda t: t[0] - 2 * t[1]),
            st.tuples(c, xs, c).map(lambda t: t[0] * t[1] + t[2]),
            c,
        )
        return positive, bounded, signed
    p, b, s = trees(variables, depth - 1, floats)
    bounded = st.one_of(
        b,
        s.map(lambda a: 2 + sp.sin(a)),
        s.map(lambda a: 2 + sp.cos(a)),
        s.map(lambda a: 2 + sp.tanh(a)),
        s.map(lambda a: sp.exp(sp.tanh(a))),
        s.map(lambda a: sp.acos(sp.tanh(a) / 2)),
        s.map(lambda a: 1 + sp.asin(sp.tanh(a) / 2)),
        s.map(lambda a: 2 + sp.atan(a)),
        s.map(lambda a: 2 + sp.tan(sp.tanh(a))),
        s.map(lambda a: sp.cosh(sp.tanh(a))),
        s.map(lambda a: 2 + sp.sinh(sp.tanh(a))),
        s.map(lambda a: 1 + sp.tanh(a) ** 2),
        b.map(lambda a: sp.log(3 + a)),
        st.tuples(b, b).map(lambda t: 1 + sp.atan2(*t)),
        b.map(sp.sqrt),
        st.tuples(b, st.sampled_from(_RATIONAL_POWERS)).map(lambda t: t[0] ** t[1]),
        st.tuples(b, b).map(lambda t: t[0] / t[1] / (1 + t[0] / t[1])),  # nested quotient
    )
    positive = st.one_of(
        p,
        bounded,
        st.tuples(p, p).map(lambda t: t[0] + t[1]),
        st.tuples(p, p).map(lambda t: t[0] * t[1]),
        st.tuples(p, p).map(lambda t: t[0] / t[1]),
        st.tuples(p, st.sampled_from(_INT_POWERS)).map(lambda t: t[0] ** t[1]),
        st.tuples(b, st.sampled_from(_BIG_POWERS)).map(lambda t: t[0] ** t[1]),
        st.tuples(p, st.sampled_from(_RATIONAL_POWERS)).map(lambda t: t[0] ** t[1]),
        p.map(sp.sqrt),
        p.map(lambda a: 1 / sp.sqrt(a)),
        s.map(lambda a: 1 + a**2),
        st.tuples(s, b).map(lambda t: b_over(t[1], 1 + t[0] ** 2)),
        p.map(lambda a: sp.log(1 + a)),
        st.tuples(p, s).map(lambda t: sp.atan2(*t)),
        s.map(lambda a: 1 + real_abs(a)),
        st.tuples(s, p).map(lambda t: real_abs(t[0]) + t[1]),
    )
    signed = st.one_of(
        s,
        p,
        p.map(lambda a: -a),
        st.tuples(s, p).map(lambda t: t[0] * t[1]),
        st.tuples(s, p).map(lambda t: t[0] / t[1]),
        st.tuples(s, s).map(lambda t: t[0] + t[1]),
        st.tuples(s, p).map(lambda t: t[0] - t[1]),
        s.map(sp.tanh),
        s.map(sp.atan),
        s.map(sp.sin),
        s.map(sp.cos),
        s.map(lambda a: sp.asin(sp.tanh(a) / 2)),
        s.map(lambda a: sp.acos(sp.tanh(a) * sp.Rational(3, 4)) - 1),
        st.tuples(s, p).map(lambda t: sp.atan2(*t)),
        p.map(sp.log),
        s.map(real_abs),
        s.map(lambda a: a**3),
        st.tuples(s, b).map(lambda t: t[0] * t[1] ** -3),
    )
    return positive, bounded, signed


def real_abs(a: sp.Expr) -> sp.Expr:
    """|a| where SymPy knows a is real (so that d|a| = sign(a)·da), else |tanh(x)| of a
    symbol x of a."""
    if a.is_extended_real:
        return sp.Abs(a)
    x = sorted(a.free_symbols, key=str)
    return sp.Abs(sp.tanh(x[0] if x else sp.Integer(1)))


def b_over(b: sp.Expr, q: sp.Expr) -> sp.Expr:
    """b/q**2, a power in a denominator (the form that was printed without parentheses)."""
    return b / q**2


_P2, _B2, _S2 = trees((X1, X2), 2)
_P1, _B1, _S1 = trees((X1,), 1)
_H2 = trees((X1,), 2)[2]
_POWERS = st.sampled_from([2, 3, 4, -2, -3, 17, sp.Rational(3, 2), sp.Rational(-1, 2)])
# every G and H has a power in a denominator (of ψ = v/G, and of H' in DΦ and F)
_G = st.tuples(_P2, _B2, _POWERS).map(lambda t: t[0] * t[1] ** t[2])
_H = st.tuples(_H2, _S1, _P1, st.sampled_from([2, 3])).map(lambda t: t[0] + t[1] / t[2] ** t[3])


def certificate(G: sp.Expr, H: sp.Expr) -> tuple[fd.ContinuousSystem, fd.Certificate]:
    """z = (x1, x2 + H(x1)) linearizes x1' = x2 + H, x2' = G·u − H'·(x2 + H) with u = v/G."""
    z2 = X2 + H
    f = (z2, G * U - sp.diff(H, X1) * z2)
    system = fd.ContinuousSystem(states=(X1, X2), inputs=(U,), dynamics=f, operating_point=(0.3, 0.2), name="random")
    cert = fd.Certificate(
        compensator_states=(), new_inputs=(V,), compensator_dynamics=(), feedback=(V / G,), coordinates=(X1, z2)
    )
    return system, cert


class Case:
    """A random certificate, its verified model, sample points and their references."""

    def __init__(self, G: sp.Expr, H: sp.Expr, seed: int, n_points: int = 5) -> None:
        self.G, self.H = G, H
        system, cert = certificate(G, H)
        self.vc = fd.verify(system, cert)
        self.model = fd.discretize(self.vc, fd.Alpha(0.0), 0.05)
        rng = np.random.default_rng(seed)
        xi = rng.uniform(-2.0, 2.0, size=(n_points, 2))
        v = rng.uniform(-2.0, 2.0, size=(n_points, 1))
        m = self.model
        self.groups = {  # name: (expressions the model compiled, the same mathematics written here)
            "phi": (m.phi_fn.exprs, (X1, X2 + H)),
            "dphi": (m.jac_fn.exprs, tuple(sp.Matrix([X1, X2 + H]).jacobian([X1, X2]))),
            "psi": (m.psi_fn.exprs, (V / G,)),
            "F": (m.F_fn.exprs, (X2 + H, V - sp.diff(H, X1) * (X2 + H))),
            "flat": (m.flat_fn.exprs, (X1,)),
        }
        dens = [sp.denom(sp.together(e)) for e in m.psi_fn.exprs]
        keep, self.refs = [], []
        for i in range(n_points):
            point = {X1: xi[i, 0], X2: xi[i, 1], V: v[i, 0]}
            den = references(dens, point)
            if not all(abs(d) > 1e-9 and abs(d) < 1e100 for d, _ in den):
                continue  # at (or numerically on) the chart boundary
            refs = {k: references(exprs, point) for k, (exprs, _) in self.groups.items()}
            if not all(abs(r) < 1e100 for rs in refs.values() for r, _ in rs):
                continue
            if i == 0 or not self.refs:
                self._same_mathematics(point, refs)
            keep.append(i)
            self.refs.append(refs)
        assume(len(keep) >= 2)
        self.xi, self.v = xi[keep], v[keep]

    def _same_mathematics(self, point, refs) -> None:
        for name, (exprs, mine) in self.groups.items():
            cross_check_with_evalf(exprs, point)
            with mpmath.workdps(DPS):
                for (a, ma), (b, _) in zip(refs[name], references(mine, point), strict=True):
                    assert abs(a - b) <= 1e-20 * (abs(a) + EPS * ma) + 1e-28, (name, a, b)


def _settings(n: int, *, shrink: bool = True):
    phases = list(Phase) if shrink else [Phase.explicit, Phase.reuse, Phase.generate]
    return settings(
        phases=phases,
        max_examples=max(n, SCALE),
        deadline=None,
        derandomize=SCALE == 0,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


# ---- VectorFunction directly: many small trees, cheap ---------------------------------

_P3, _B3, _S3 = trees((X1, X2), 3, floats=True)


@pytest.mark.slow
@_settings(40)
@given(exprs=st.lists(st.one_of(_S3, _P3), min_size=1, max_size=3), seed=st.integers(0, 2**32 - 1))
def test_vector_function_numpy_and_scalar_equal_sympy(exprs, seed):
    exprs = [sp.sympify(e) for e in exprs]
    grads = [sp.diff(e, x) for e in exprs for x in (X1, X2)]
    f = VectorFunction([[X1, X2]], exprs, name="f")
    df = VectorFunction([[X1], [X2]], grads, name="df")  # two arguments
    pts = np.random.default_rng(seed).uniform(-2.0, 2.0, size=(4, 2))
    refs = [references(exprs + grads, {X1: a, X2: b}) for a, b in pts]
    assume(all(abs(r) < 1e100 for rs in refs for r, _ in rs))
    batch_f, batch_df = f(pts), df(pts[:, :1], pts[:, 1:])
    k = len(exprs)
    for i, (a, b) in enumerate(pts):
        rf, rdf = refs[i][:k], refs[i][k:]
        scalar = f.scalar([a, b])
        assert scalar is not None, f.exprs
        assert_close("scalar f", scalar, rf, exprs)
        assert_close("f(1-D)", f(pts[i]), rf, exprs)
        assert_close("NumPy f", batch_f[i], rf, exprs)
        assert_close("scalar df", df(pts[i, :1], pts[i, 1:]), rdf, grads)
        assert_close("NumPy df", batch_df[i], rdf, grads)


# ---- through the public API: verify, discretize, phi, jacobian, feedback, Newton --------

_CASES = st.tuples(_G, _H, st.integers(0, 2**32 - 1))


@pytest.mark.slow
@_settings(10, shrink=False)  # a shrink step costs a verification; the failing trees are printed
@given(case=_CASES)
def test_model_paths_equal_sympy(case):
    c = Case(*case)
    m = c.model
    batch = {
        "phi": m.phi(c.xi),
        "dphi": m.jacobian(c.xi).reshape(len(c.xi), -1),
        "psi": m.feedback(c.xi, c.v),
        "F": m.F_fn(c.xi, c.v),
        "flat": m.flat_outputs(c.xi),
    }
    for i, refs in enumerate(c.refs):
        xi, v = c.xi[i], c.v[i]
        single = {
            "phi": m.phi(xi),
            "dphi": m.jacobian(xi).reshape(-1),
            "psi": m.feedback(xi, v),
            "F": m.F_fn(xi, v),
            "flat": m.flat_outputs(xi),
        }
        for name, (exprs, _) in c.groups.items():
            assert_close(f"NumPy {name}", batch[name][i], refs[name], exprs)
            assert_close(f"scalar {name}", single[name], refs[name], exprs)
    # Newton with the generated Jacobian finds the point again (z exact to rounding)
    newton = fd.discretize(c.vc, fd.Alpha(0.0), 0.05, inverse="newton")
    z = np.array([[float(r) for r, _ in refs["phi"]] for refs in c.refs])
    back = newton.inverse(z, c.xi + 1e-3)
    slope = np.abs(np.array([[float(r) for r, _ in refs["dphi"]][2] for refs in c.refs]))
    bound = 1e-9 * (1 + slope) * (1 + np.abs(z).max(axis=1))
    assert np.all(np.abs(back - c.xi).max(axis=1) <= bound), (back, c.xi)


# ---- the C export, compiled ------------------------------------------------------------


class CModels:
    """Exports of several models compiled into one shared library (one ``cc`` run): each
    model's public names get the prefix ``m<k>_`` through a wrapper translation unit."""

    def __init__(self, models: Sequence[fd.DiscreteModel], folder: Path) -> None:
        units = []
        self.prefixes = []
        for k, model in enumerate(models):
            sub = folder / f"m{k}"
            write_c(model, sub)
            source = (sub / "flatdisc_model.c").read_text()
            names = sorted(set(re.findall(r"\bflatdisc_\w+\b", source)) - {"flatdisc_model"})
            prefix = f"m{k}_"
            unit = folder / f"m{k}.c"
            unit.write_text(
                "".join(f"#define {n} {prefix}{n}\n" for n in names) + f'#include "m{k}/flatdisc_model.c"\n'
            )
            units.append(str(unit))
            self.prefixes.append(prefix)
        lib = folder / "libmodels.so"
        done = subprocess.run(
            [CC, *C_FLAGS, "-shared", "-fPIC", "-o", str(lib), *units, "-lm"], capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr[-4000:]
        self.lib = ctypes.CDLL(str(lib))

    def fn(self, k: int, name: str, n_args: int, returns_int: bool):
        f = getattr(self.lib, self.prefixes[k] + name)
        f.argtypes = [DP] * n_args
        f.restype = ctypes.c_int if returns_int else None
        return f


def call(f, out_size: int, *arrays: np.ndarray) -> tuple[int | None, np.ndarray]:
    args = [np.ascontiguousarray(a, dtype=float) for a in arrays]
    out = np.full(out_size, 12345.0)
    code = f(*(a.ctypes.data_as(DP) for a in args), out.ctypes.data_as(DP))
    return code, out


def check_c(models: CModels, k: int, c: Case) -> None:
    """C phi, phi_jacobian, flat_outputs, feedback and phi_inverse of model k against SymPy."""
    m = c.model
    phi = models.fn(k, "flatdisc_phi", 2, False)
    jac = models.fn(k, "flatdisc_phi_jacobian", 2, False)
    flat = models.fn(k, "flatdisc_flat_outputs", 2, False)
    feedback = models.fn(k, "flatdisc_feedback", 3, True)
    inverse = models.fn(k, "flatdisc_phi_inverse", 3, True)
    closed = m.inverse.closed_form
    for i, refs in enumerate(c.refs):
        xi, v = c.xi[i], c.v[i]
        for name, f, size in (("phi", phi, 2), ("dphi", jac, 4), ("flat", flat, 1)):
            _, out = call(f, size, xi)
            assert_close(f"C {name}", out, refs[name], c.groups[name][0])
        code, u = call(feedback, 1, xi, v)
        assert code == 0
        assert_close("C psi", u, refs["psi"], c.groups["psi"][0])
        # Φ⁻¹ at z = Φ(ξ) (z rounded to doubles, then exact inputs)
        z = np.array([float(r) for r, _ in refs["phi"]])
        code, back = call(inverse, 2, z, xi + 1e-3)
        assert code == 0
        if closed is not None:
            point = {s: z[j] for j, s in enumerate(m.z_syms)}
            assert_close("C phi_inverse", back, references(closed.solution, point), closed.solution)
        else:  # Newton in C: Φ(back) = z
            res = references(c.groups["phi"][0], {X1: back[0], X2: back[1]})
            assert max(abs(float(r) - zj) for (r, _), zj in zip(res, z, strict=True)) <= 1e-11 * (1 + abs(z).max())


@pytest.mark.slow
@pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
@_settings(3, shrink=False)  # a shrink step costs a compilation; the failing trees are printed
@given(cases=st.lists(_CASES, min_size=3, max_size=3))
def test_c_export_equals_sympy(cases, tmp_path_factory):
    built = [Case(*c) for c in cases]
    models = CModels([c.model for c in built], tmp_path_factory.mktemp("c"))
    for k, c in enumerate(built):
        check_c(models, k, c)
