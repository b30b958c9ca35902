"""C99 export of a discrete model: ``flatdisc_model.h`` and ``flatdisc_model.c``.

The generated code needs only ``<math.h>`` (link with ``-lm``); it allocates nothing,
keeps no state and is re-entrant. Every expression is printed by SymPy's C99 printer
after the straight-line form of :func:`flatdisc.scheme.codegen.straight_line` (CSE,
integer powers as products by SymPy's ``create_expand_pow_optimization``, the same as in
the NumPy code) with floats as exact literals, so it evaluates what SymPy evaluates.

Functions (n = FLATDISC_NXI, m = FLATDISC_NV = FLATDISC_NU):

    void flatdisc_phi(const double xi[], double z[]);              z = Φ(ξ)
    void flatdisc_phi_jacobian(const double xi[], double J[]);     J = DΦ(ξ), row-major
    void flatdisc_flat_outputs(const double xi[], double y[]);     continuous flat outputs
    int  flatdisc_phi_inverse(const double z[], const double guess[], double xi[]);
    int  flatdisc_step(const double xi[], const double v[], double xi_next[]);
                                                                  ξ⁺ = Φ⁻¹(A_h Φ(ξ) + B_h v)
    int  flatdisc_feedback(const double xi[], const double v[], double u[]);   u = ψ(ξ, v)
    void flatdisc_control(const double z[], const double z_ref[], const double v_ref[],
                          double v[]);    v = v* + K (z − z*)      (only with a gain)
    const char *flatdisc_strerror(int code);

Functions returning ``int`` return FLATDISC_OK (0) on success and a positive
FLATDISC_ERR_* code where the model leaves its chart (a negative discriminant or a
vanishing denominator of the closed-form inverse, a failed round trip Φ(ξ⁺) ≈ z, Newton
not converging or meeting a singular DΦ, a vanishing denominator of ψ, a non-finite
value); they then leave their output untouched, never writing NaN. The acceptance tests
are those of the Python implementation (thresholds 1e-12 on denominators, 1e-8(1+‖z‖∞)
on the round trip; Newton: tolerance 1e-13(1+‖z‖∞), at most 60 iterations, backtracking
line search of 30 halvings, then up to two polishing Newton steps, each kept only if it
lowers the residual, so the result is Φ⁻¹(z) to rounding). One difference: Python declares
DΦ singular when its 2-norm condition number exceeds 1e12, C when its 1-norm condition
number (exact, from an LU factorisation with partial pivoting) does.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.codeprinter import PrintMethodNotImplementedError

from ..errors import ConfigError
from ..io.files import atomic_write_text
from ..scheme.codegen import FloatRepr, straight_line
from ..scheme.inverse import POLISH_STEPS
from ..scheme.lifted import DiscreteModel, _linear_text

C_FILES = ("flatdisc_model.h", "flatdisc_model.c")

ERROR_CODES = {
    "FLATDISC_OK": (0, "ok"),
    "FLATDISC_ERR_DISCRIMINANT": (1, "negative discriminant of the closed-form inverse (left the chart)"),
    "FLATDISC_ERR_SINGULAR_INVERSE": (2, "vanishing denominator of the closed-form inverse (on the chart boundary)"),
    "FLATDISC_ERR_NOT_FINITE": (3, "the inverse is not finite here"),
    "FLATDISC_ERR_BRANCH": (4, "the inverse does not satisfy phi(xi) = z (another branch of the inverse)"),
    "FLATDISC_ERR_NEWTON": (5, "Newton's method for the inverse did not converge"),
    "FLATDISC_ERR_NEWTON_SINGULAR": (6, "singular Jacobian of phi during Newton's method (on the chart boundary)"),
    "FLATDISC_ERR_FEEDBACK_SINGULAR": (7, "vanishing denominator of the feedback psi (on the chart boundary)"),
    "FLATDISC_ERR_FEEDBACK_NOT_FINITE": (8, "the feedback psi is not finite"),
    "FLATDISC_ERR_NO_GUESS": (9, "Newton's method for the inverse needs a guess (the current state)"),
}


class _Printer(FloatRepr, C99CodePrinter):
    """SymPy's C99 printer with exact float literals, and three departures from it, each
    so that the C evaluates what SymPy evaluates and compiles with ``-std=c99 -pedantic``:

    - constants (π, e, √2, …) as double literals, not ``M_PI`` … (not in C99's <math.h>);
    - x**(1/3) as ``pow(x, 1.0/3.0)``, not ``cbrt(x)``: SymPy's x^(1/3) is the principal
      (complex) root for x < 0, where ``pow`` gives NaN (an error code) and ``cbrt`` a
      real number;
    - integers beyond the range of ``int`` as double literals (``2147483648.0``), never as
      integer constants that overflow.
    """

    def __init__(self) -> None:
        super().__init__({"math_macros": {}, "inline": True})

    def _print_Integer(self, expr: sp.Integer) -> str:
        n = int(expr)
        return f"{n}.0" if abs(n) > 2**31 - 1 else str(n)

    def _print_Pow(self, expr: sp.Pow) -> str:
        if expr.exp == sp.Rational(1, 3):
            return f"pow({self._print(expr.base)}, 1.0/3.0)"
        return super()._print_Pow(expr)


def _comment(text: str) -> str:
    return text.replace("*/", "* /")


class _Body:
    """C statements for a block of expressions (CSE'd) over array-element symbols."""

    def __init__(self, printer: _Printer) -> None:
        self.p = printer
        self.count = 0

    def block(self, targets: Sequence[str], exprs: Sequence[sp.Expr], *, indent: str = "    ") -> list[str]:
        self.count += 1
        repl, reduced = straight_line(exprs, sp.numbered_symbols(f"t{self.count}_"))
        try:
            lines = [f"{indent}const double {s} = {self.p.doprint(e)};" for s, e in repl]
            lines += [f"{indent}{t} = {self.p.doprint(e)};" for t, e in zip(targets, reduced, strict=True)]
        except PrintMethodNotImplementedError as exc:
            bad = next((sp.sstr(e) for e in exprs if not self._printable(e)), "")
            where = f" (in {bad if len(bad) <= 200 else bad[:200] + ' …'})" if bad else ""
            raise ConfigError(f"the model cannot be written in C99: {str(exc).splitlines()[0]}{where}") from None
        return lines

    def _printable(self, e: sp.Expr) -> bool:
        try:
            self.p.doprint(e)
        except PrintMethodNotImplementedError:
            return False
        return True


def _array_syms(syms: Sequence[sp.Symbol], name: str) -> dict[sp.Symbol, sp.Symbol]:
    return {s: sp.Symbol(f"{name}[{i}]") for i, s in enumerate(syms)}


def _matrix_literal(M: np.ndarray) -> str:
    rows = ["{" + ", ".join(repr(float(c)) for c in row) + "}" for row in np.atleast_2d(M)]
    return "{" + ", ".join(rows) + "}"


def c_sources(model: DiscreteModel, *, K: np.ndarray | None = None, title: str = "") -> dict[str, str]:
    """The header and source text, keyed by file name (see the module docstring)."""
    vc = model.certificate
    n, m, nu = model.n_xi, model.n_v, model.n_u
    nx = vc.system.n
    xi_syms, v_syms = list(vc.xi), list(vc.v)
    to_xi = _array_syms(xi_syms, "xi")
    to_v = _array_syms(v_syms, "v")
    to_z = _array_syms(model.z_syms, "z")
    printer = _Printer()
    body = _Body(printer)
    A_h, B_h = model.linear.A_h, model.linear.B_h
    closed = model.inverse.closed_form
    method = "closed-form" if closed is not None else "newton"
    has_control = K is not None

    # ---- header -----------------------------------------------------------------------
    info = [
        f"system: {title or vc.system.name}",
        f"states x = ({', '.join(map(str, vc.system.states))}), compensator y = "
        f"({', '.join(map(str, vc.certificate.compensator_states))}), xi = (x, y)",
        f"new inputs v = ({', '.join(map(str, v_syms))}), inputs u = ({', '.join(map(str, vc.system.inputs))})",
        f"map: {model.map!r}, h = {model.h!r} s, inverse of phi: {method}",
        "z = phi(xi) = (" + ", ".join(sp.sstr(e) for e in model.phi_fn.exprs) + ")",
        "flat outputs: " + ", ".join(sp.sstr(e) for e in vc.flat_outputs),
        "chart boundary: " + (", ".join(f"{sp.sstr(e)} = 0" for e in vc.chart_boundary) or "none"),
    ]
    h = [
        "/* flatdisc_model.h: generated by flatdisc; C99, depends only on <math.h> (link with -lm).",
        *(f" * {_comment(line)}" for line in info),
        " *",
        " * Functions returning int return FLATDISC_OK (0) on success or a FLATDISC_ERR_* code,",
        " * and then leave their output untouched (no NaN is ever written).",
        " * flatdisc_step returns int (not void) so that it can report leaving the chart.",
        " */",
        "#ifndef FLATDISC_MODEL_H",
        "#define FLATDISC_MODEL_H",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        f"#define FLATDISC_NX {nx}    /* plant states x */",
        f"#define FLATDISC_NY {n - nx}    /* compensator states y */",
        f"#define FLATDISC_NXI {n}   /* extended state xi = (x, y) */",
        f"#define FLATDISC_NV {m}    /* new inputs v */",
        f"#define FLATDISC_NU {nu}    /* plant inputs u */",
        f"#define FLATDISC_H {model.h!r}   /* step h in seconds */",
        f"#define FLATDISC_CLOSED_FORM_INVERSE {int(closed is not None)}",
        f"#define FLATDISC_HAS_CONTROL {int(has_control)}",
        "",
        *(f"#define {name} {code}   /* {_comment(text)} */" for name, (code, text) in ERROR_CODES.items()),
        "",
        "/* z+ = A_h z + B_h v, the discrete linear system */",
        "extern const double flatdisc_A_h[FLATDISC_NXI][FLATDISC_NXI];",
        "extern const double flatdisc_B_h[FLATDISC_NXI][FLATDISC_NV];",
        *(
            [
                "/* tracking gain: v = v_ref + K (z - z_ref) */",
                "extern const double flatdisc_K[FLATDISC_NV][FLATDISC_NXI];",
            ]
            if has_control
            else []
        ),
        "",
        "/* z = phi(xi) */",
        "void flatdisc_phi(const double xi[], double z[]);",
        "/* J = D phi(xi), row-major: J[i*FLATDISC_NXI + j] = d z_i / d xi_j */",
        "void flatdisc_phi_jacobian(const double xi[], double J[]);",
        "/* the continuous flat outputs at xi */",
        "void flatdisc_flat_outputs(const double xi[], double y[]);",
        "/* xi = phi^-1(z); guess: the current state (needed by Newton; may be NULL for the closed form) */",
        "int flatdisc_phi_inverse(const double z[], const double guess[], double xi[]);",
        "/* xi_next = F_h(xi, v) = phi^-1(A_h phi(xi) + B_h v) */",
        "int flatdisc_step(const double xi[], const double v[], double xi_next[]);",
        "/* u = psi(x, y, v) */",
        "int flatdisc_feedback(const double xi[], const double v[], double u[]);",
        *(
            [
                "/* v = v_ref + K (z - z_ref) */",
                "void flatdisc_control(const double z[], const double z_ref[], const double v_ref[], double v[]);",
            ]
            if has_control
            else []
        ),
        "/* a message for a return code */",
        "const char *flatdisc_strerror(int code);",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        "#endif /* FLATDISC_MODEL_H */",
        "",
    ]

    # ---- source -----------------------------------------------------------------------
    phi = [e.xreplace(to_xi) for e in model.phi_fn.exprs]
    jac = model.jac_fn.exprs  # DΦ row-major, as the Python model's Newton uses it
    c = [
        "/* flatdisc_model.c: generated by flatdisc; see flatdisc_model.h. */",
        '#include "flatdisc_model.h"',
        "",
        "#include <math.h>",
        "#include <stddef.h>",
        "",
        f"const double flatdisc_A_h[FLATDISC_NXI][FLATDISC_NXI] = {_matrix_literal(A_h)};",
        f"const double flatdisc_B_h[FLATDISC_NXI][FLATDISC_NV] = {_matrix_literal(B_h)};",
    ]
    if has_control:
        c.append(f"const double flatdisc_K[FLATDISC_NV][FLATDISC_NXI] = {_matrix_literal(np.asarray(K, dtype=float))};")
    c += [
        "",
        "static double max_abs(const double a[], int k)",
        "{",
        "    double out = 0.0;",
        "    for (int i = 0; i < k; ++i) {",
        "        const double x = fabs(a[i]);",
        "        if (!(x <= out)) out = x; /* propagates NaN */",
        "    }",
        "    return out;",
        "}",
        "",
        "static int all_finite(const double a[], int k)",
        "{",
        "    for (int i = 0; i < k; ++i)",
        "        if (!isfinite(a[i])) return 0;",
        "    return 1;",
        "}",
        "",
        "void flatdisc_phi(const double xi[], double z[])",
        "{",
        "    (void)xi;  /* unused where the result is constant */",
        *body.block([f"z[{i}]" for i in range(n)], phi),
        "}",
        "",
        "void flatdisc_phi_jacobian(const double xi[], double J[])",
        "{",
        "    (void)xi;  /* unused where the result is constant */",
        *body.block([f"J[{k}]" for k in range(n * n)], [e.xreplace(to_xi) for e in jac]),
        "}",
        "",
        "void flatdisc_flat_outputs(const double xi[], double y[])",
        "{",
        "    (void)xi;  /* unused where the result is constant */",
        *body.block(
            [f"y[{i}]" for i in range(len(model.flat_fn.exprs))], [e.xreplace(to_xi) for e in model.flat_fn.exprs]
        ),
        "}",
        "",
    ]
    if closed is not None:
        guards = [g for g in closed.guards]
        gnames = [f"g[{j}]" for j in range(len(guards))]
        c += [
            "int flatdisc_phi_inverse(const double z[], const double guess[], double xi[])",
            "{",
            "    (void)guess;",
            *([f"    double g[{len(guards)}];"] if guards else []),
            f"    double s[{n}], r[{n}];",
        ]
        to_s = _array_syms(xi_syms, "s")
        c += body.block(
            [*gnames, *(f"s[{i}]" for i in range(n))],
            [*(g.expr.xreplace(to_z) for g in guards), *(e.xreplace(to_z) for e in closed.numeric)],
        )
        for j, g in enumerate(guards):
            if g.kind == "nonnegative":
                c.append(
                    f"    if (!(g[{j}] >= 0.0)) return FLATDISC_ERR_DISCRIMINANT;  /* {_comment(sp.sstr(g.expr))} >= 0 */"
                )
            else:
                c.append(
                    f"    if (!(fabs(g[{j}]) > 1e-12)) return FLATDISC_ERR_SINGULAR_INVERSE;  /* {_comment(sp.sstr(g.expr))} != 0 */"
                )
        c += [
            f"    if (!all_finite(s, {n})) return FLATDISC_ERR_NOT_FINITE;",
            *body.block([f"r[{i}]" for i in range(n)], [e.xreplace(to_s) for e in model.phi_fn.exprs]),
            f"    for (int i = 0; i < {n}; ++i) r[i] -= z[i];",
            f"    if (!(max_abs(r, {n}) <= 1e-8 * (1.0 + max_abs(z, {n})))) return FLATDISC_ERR_BRANCH;",
            f"    for (int i = 0; i < {n}; ++i) xi[i] = s[i];",
            "    return FLATDISC_OK;",
            "}",
            "",
        ]
    else:
        tol, maxiter = model.inverse.tol, model.inverse.maxiter
        c += [
            "/* LU with partial pivoting in place (row-major n x n); returns 0 if singular or",
            " * if the 1-norm condition number exceeds 1e12 (computed from the inverse). */",
            "static int lu_solve(double J[], double b[])",
            "{",
            f"    enum {{ N = {n} }};",
            "    int piv[N];",
            "    double norm1 = 0.0;",
            "    for (int j = 0; j < N; ++j) {",
            "        double col = 0.0;",
            "        for (int i = 0; i < N; ++i) col += fabs(J[i * N + j]);",
            "        if (col > norm1) norm1 = col;",
            "    }",
            "    for (int k = 0; k < N; ++k) {",
            "        int p = k;",
            "        for (int i = k + 1; i < N; ++i)",
            "            if (fabs(J[i * N + k]) > fabs(J[p * N + k])) p = i;",
            "        piv[k] = p;",
            "        if (!(J[p * N + k] != 0.0)) return 0;",
            "        if (p != k)",
            "            for (int j = 0; j < N; ++j) {",
            "                const double t = J[k * N + j]; J[k * N + j] = J[p * N + j]; J[p * N + j] = t;",
            "            }",
            "        for (int i = k + 1; i < N; ++i) {",
            "            const double f = J[i * N + k] / J[k * N + k];",
            "            J[i * N + k] = f;",
            "            for (int j = k + 1; j < N; ++j) J[i * N + j] -= f * J[k * N + j];",
            "        }",
            "    }",
            "    /* 1-norm of the inverse, column by column */",
            "    double inv1 = 0.0;",
            "    for (int c = 0; c < N; ++c) {",
            "        double e[N];",
            "        for (int i = 0; i < N; ++i) e[i] = 0.0;",
            "        e[c] = 1.0;",
            "        for (int k = 0; k < N; ++k) { const double t = e[k]; e[k] = e[piv[k]]; e[piv[k]] = t; }",
            "        for (int i = 0; i < N; ++i) for (int j = 0; j < i; ++j) e[i] -= J[i * N + j] * e[j];",
            "        for (int i = N - 1; i >= 0; --i) {",
            "            for (int j = i + 1; j < N; ++j) e[i] -= J[i * N + j] * e[j];",
            "            e[i] /= J[i * N + i];",
            "        }",
            "        double col = 0.0;",
            "        for (int i = 0; i < N; ++i) col += fabs(e[i]);",
            "        if (col > inv1) inv1 = col;",
            "    }",
            "    if (!(norm1 * inv1 <= 1e12)) return 0;",
            "    for (int k = 0; k < N; ++k) { const double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }",
            "    for (int i = 0; i < N; ++i) for (int j = 0; j < i; ++j) b[i] -= J[i * N + j] * b[j];",
            "    for (int i = N - 1; i >= 0; --i) {",
            "        for (int j = i + 1; j < N; ++j) b[i] -= J[i * N + j] * b[j];",
            "        b[i] /= J[i * N + i];",
            "    }",
            "    return 1;",
            "}",
            "",
            "/* Newton steps from a converged iterate, each kept only if it lowers the residual:",
            " * the iterate polished to rounding, without drift (as the Python inverse). */",
            "static void newton_polish(double x[], double r[], double *norm, const double z[])",
            "{",
            f"    enum {{ N = {n} }};",
            "    double J[N * N], dx[N], trial[N], tr[N];",
            f"    for (int k = 0; k < {POLISH_STEPS} && *norm > 0.0; ++k) {{",
            "        flatdisc_phi_jacobian(x, J);",
            "        if (!all_finite(J, N * N)) return;",
            "        for (int i = 0; i < N; ++i) dx[i] = r[i];",
            "        if (!lu_solve(J, dx)) return;",
            "        for (int i = 0; i < N; ++i) trial[i] = x[i] - dx[i];",
            "        flatdisc_phi(trial, tr);",
            "        for (int i = 0; i < N; ++i) tr[i] -= z[i];",
            "        const double tn = max_abs(tr, N);",
            "        if (!(tn < *norm)) return;",
            "        for (int i = 0; i < N; ++i) { x[i] = trial[i]; r[i] = tr[i]; }",
            "        *norm = tn;",
            "    }",
            "}",
            "",
            "int flatdisc_phi_inverse(const double z[], const double guess[], double xi[])",
            "{",
            f"    enum {{ N = {n} }};",
            "    double x[N], r[N], J[N * N], dx[N], trial[N], tr[N];",
            "    if (guess == NULL) return FLATDISC_ERR_NO_GUESS;",
            "    const double scale = 1.0 + max_abs(z, N);",
            "    for (int i = 0; i < N; ++i) x[i] = guess[i];",
            "    flatdisc_phi(x, r);",
            "    for (int i = 0; i < N; ++i) r[i] -= z[i];",
            "    double norm = max_abs(r, N);",
            f"    for (int it = 0; it < {maxiter}; ++it) {{",
            f"        if (norm <= {tol!r} * scale) {{",
            "            newton_polish(x, r, &norm, z);",
            "            for (int i = 0; i < N; ++i) xi[i] = x[i];",
            "            return FLATDISC_OK;",
            "        }",
            "        flatdisc_phi_jacobian(x, J);",
            "        if (!all_finite(J, N * N) || !all_finite(r, N)) return FLATDISC_ERR_NEWTON_SINGULAR;",
            "        for (int i = 0; i < N; ++i) dx[i] = r[i];",
            "        if (!lu_solve(J, dx)) return FLATDISC_ERR_NEWTON_SINGULAR;",
            "        double t = 1.0;",
            "        int accepted = 0;",
            "        for (int ls = 0; ls < 30; ++ls) {",
            "            for (int i = 0; i < N; ++i) trial[i] = x[i] - t * dx[i];",
            "            flatdisc_phi(trial, tr);",
            "            for (int i = 0; i < N; ++i) tr[i] -= z[i];",
            "            const double tn = max_abs(tr, N);",
            "            if (isfinite(tn) && tn < (1.0 - 1e-4 * t) * norm) {",
            "                for (int i = 0; i < N; ++i) { x[i] = trial[i]; r[i] = tr[i]; }",
            "                norm = tn;",
            "                accepted = 1;",
            "                break;",
            "            }",
            "            t /= 2.0;",
            "        }",
            "        if (!accepted) {",
            f"            if (!(norm <= {tol!r} * scale * 10.0)) return FLATDISC_ERR_NEWTON;",
            "            /* no descent, but within 10 tol: converged */",
            "            newton_polish(x, r, &norm, z);",
            "            for (int i = 0; i < N; ++i) xi[i] = x[i];",
            "            return FLATDISC_OK;",
            "        }",
            "    }",
            "    return FLATDISC_ERR_NEWTON;",
            "}",
            "",
        ]
    zn = [f"z[{i}]" for i in range(n)]
    vn = [f"v[{k}]" for k in range(m)]
    c += [
        "int flatdisc_step(const double xi[], const double v[], double xi_next[])",
        "{",
        f"    double z[{n}], w[{n}];",
        "    flatdisc_phi(xi, z);",
        *(f"    w[{i}] = {row};" for i, row in enumerate(_linear_text(A_h, B_h, zn, vn))),
        "    return flatdisc_phi_inverse(w, xi, xi_next);",
        "}",
        "",
    ]
    psi = [e.xreplace({**to_xi, **to_v}) for e in model.psi_fn.exprs]
    dens = [sp.denom(sp.together(e)) for e in model.psi_fn.exprs]
    dens = sorted({d for d in dens if not d.is_number}, key=sp.default_sort_key)
    c += [
        "int flatdisc_feedback(const double xi[], const double v[], double u[])",
        "{",
        "    (void)xi;",
        "    (void)v;",
        *([f"    double d[{len(dens)}];"] if dens else []),
        f"    double out[{nu}];",
        *body.block([f"d[{j}]" for j in range(len(dens))], [d.xreplace({**to_xi, **to_v}) for d in dens]),
        *(
            f"    if (!(fabs(d[{j}]) > 1e-12)) return FLATDISC_ERR_FEEDBACK_SINGULAR;  /* {_comment(sp.sstr(dd))} != 0 */"
            for j, dd in enumerate(dens)
        ),
        *body.block([f"out[{i}]" for i in range(nu)], psi),
        f"    if (!all_finite(out, {nu})) return FLATDISC_ERR_FEEDBACK_NOT_FINITE;",
        f"    for (int i = 0; i < {nu}; ++i) u[i] = out[i];",
        "    return FLATDISC_OK;",
        "}",
        "",
    ]
    if has_control:
        c += [
            "void flatdisc_control(const double z[], const double z_ref[], const double v_ref[], double v[])",
            "{",
            f"    for (int k = 0; k < {m}; ++k) {{",
            "        double s = v_ref[k];",
            f"        for (int i = 0; i < {n}; ++i) s += flatdisc_K[k][i] * (z[i] - z_ref[i]);",
            "        v[k] = s;",
            "    }",
            "}",
            "",
        ]
    c += [
        "const char *flatdisc_strerror(int code)",
        "{",
        "    switch (code) {",
        *(f'    case {name}: return "{text}";' for name, (_, text) in ERROR_CODES.items()),
        '    default: return "unknown flatdisc error code";',
        "    }",
        "}",
        "",
    ]
    return {"flatdisc_model.h": "\n".join(h), "flatdisc_model.c": "\n".join(c)}


def write_c(model: DiscreteModel, out_dir: Path, *, K: np.ndarray | None = None, title: str = "") -> list[Path]:
    """Write flatdisc_model.h and flatdisc_model.c into ``out_dir`` (atomically); return their paths."""
    files = c_sources(model, K=K, title=title)
    out = []
    for name in C_FILES:
        path = Path(out_dir) / name
        atomic_write_text(path, files[name])
        out.append(path)
    return out
