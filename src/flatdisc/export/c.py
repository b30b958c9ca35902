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
FLATDISC_ERR_* code where the model leaves its chart; they then leave their output
untouched, never writing NaN. The codes and the texts of ``flatdisc_strerror`` are those
of :class:`flatdisc.chart_exit.ChartExit`, which the Python model returns too. The
acceptance tests and the Newton iteration are the Python implementation's, with the
thresholds of :mod:`flatdisc.scheme.tolerances`, read here: a denominator of the closed
form or of ψ counts as zero below 1e-12, the closed form's round trip must meet
‖Φ(ξ) − z‖∞ ≤ 1e-8(1 + ‖z‖∞); Newton (the template ``templates/newton.c``): tolerance
1e-13(1 + ‖z‖∞), at most 60 iterations, DΦ singular when not finite or when its 1-norm
condition number exceeds 1e12 (exact, from the LU factorisation with partial pivoting;
Python computes the same κ₁ from DΦ⁻¹), a backtracking line search of 30 halvings with
sufficient decrease, an iterate without a descent step accepted within 100·tol, then up
to two polishing steps with the factors of the last iteration, each kept only if it lowers
the residual, so the result is Φ⁻¹(z) to rounding. ``tests/test_export.py`` checks the
exported functions against the Python model to 1e-12, and ``tests/test_newton_rule.py``
the Newton outcome of C and Python on both sides of the stall threshold.

Each C function has its emitter below; :func:`c_sources` puts them together.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import sympy as sp

from ..certificate.chart_boundary import shown_boundary
from ..chart_exit import ChartExit
from ..io.files import write_files
from ..maps.names import ascii_scheme_name
from ..model.display import shown_text
from ..scheme import tolerances as tol
from ..scheme.kernel import linear_text
from ..scheme.lifted import DiscreteModel
from .c_printer import Body, array_syms, comment, matrix_literal, template

C_FILES = ("flatdisc_model.h", "flatdisc_model.c")

#: macro name → (value, ``flatdisc_strerror`` text), generated from :class:`ChartExit`
ERROR_CODES = {kind.c_name: (int(kind), kind.message) for kind in ChartExit}

_XI_FUNCTIONS = {  # the functions of ξ alone: name → (output array, header comment)
    "phi": ("z", "z = phi(xi)"),
    "phi_jacobian": ("J", "J = D phi(xi), row-major: J[i*FLATDISC_NXI + j] = d z_i / d xi_j"),
    "flat_outputs": ("y", "the continuous flat outputs at xi"),
}


def _lit(x: float) -> str:
    """An exact C double literal."""
    return repr(float(x))


def error_macros() -> list[str]:
    """``#define FLATDISC_OK 0`` … one macro per :class:`ChartExit`, with its text."""
    return [f"#define {name} {code}   /* {comment(text)} */" for name, (code, text) in ERROR_CODES.items()]


def _header(model: DiscreteModel, has_control: bool, title: str) -> str:
    vc = model.certificate
    n, closed = model.n_xi, model.inverse.closed_form
    params = vc.system.parameters  # expressions with the numeric parameter values substituted
    boundary, notes = shown_boundary(vc.chart_boundary, params)
    info = [
        f"system: {title or vc.system.name}",
        f"states x = ({', '.join(map(str, vc.system.states))}), compensator y = "
        f"({', '.join(map(str, vc.certificate.compensator_states))}), xi = (x, y)",
        f"new inputs v = ({', '.join(map(str, vc.v))}), inputs u = ({', '.join(map(str, vc.system.inputs))})",
        f"map: {ascii_scheme_name(model.map)}, h = {model.h!r} s, inverse of phi: {model.inverse.method}",
        "z = phi(xi) = (" + ", ".join(shown_text(e, params) for e in vc.phi) + ")",
        "flat outputs: " + ", ".join(shown_text(e, params) for e in vc.flat_outputs),
        "chart boundary: " + (", ".join(f"{b} = 0" for b in boundary) or "none"),
        *(f"  ({note})" for note in notes),
    ]
    control = [
        "/* tracking gain: v = v_ref + K (z - z_ref) */",
        "extern const double flatdisc_K[FLATDISC_NV][FLATDISC_NXI];",
    ]
    control_fn = [
        "/* v = v_ref + K (z - z_ref) */",
        "void flatdisc_control(const double z[], const double z_ref[], const double v_ref[], double v[]);",
    ]
    xi_fns = [
        line
        for name, (out, what) in _XI_FUNCTIONS.items()
        for line in (f"/* {what} */", f"void flatdisc_{name}(const double xi[], double {out}[]);")
    ]
    h = [
        "/* flatdisc_model.h: generated by flatdisc; C99, depends only on <math.h> (link with -lm).",
        *(f" * {comment(line)}" for line in info),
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
        f"#define FLATDISC_NX {vc.system.n}    /* plant states x */",
        f"#define FLATDISC_NY {n - vc.system.n}    /* compensator states y */",
        f"#define FLATDISC_NXI {n}   /* extended state xi = (x, y) */",
        f"#define FLATDISC_NV {model.n_v}    /* new inputs v */",
        f"#define FLATDISC_NU {model.n_u}    /* plant inputs u */",
        f"#define FLATDISC_H {model.h!r}   /* step h in seconds */",
        f"#define FLATDISC_CLOSED_FORM_INVERSE {int(closed is not None)}",
        f"#define FLATDISC_HAS_CONTROL {int(has_control)}",
        "",
        *error_macros(),
        "",
        "/* z+ = A_h z + B_h v, the discrete linear system */",
        "extern const double flatdisc_A_h[FLATDISC_NXI][FLATDISC_NXI];",
        "extern const double flatdisc_B_h[FLATDISC_NXI][FLATDISC_NV];",
        *(control if has_control else []),
        "",
        *xi_fns,
        "/* xi = phi^-1(z); guess: the current state (needed by Newton; may be NULL for the closed form) */",
        "int flatdisc_phi_inverse(const double z[], const double guess[], double xi[]);",
        "/* xi_next = F_h(xi, v) = phi^-1(A_h phi(xi) + B_h v) */",
        "int flatdisc_step(const double xi[], const double v[], double xi_next[]);",
        "/* u = psi(x, y, v) */",
        "int flatdisc_feedback(const double xi[], const double v[], double u[]);",
        *(control_fn if has_control else []),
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
    return "\n".join(h)


def emit_tables(A_h: np.ndarray, B_h: np.ndarray, K: np.ndarray | None) -> list[str]:
    """The constant matrices A_h, B_h (and the gain K)."""
    out = [
        f"const double flatdisc_A_h[FLATDISC_NXI][FLATDISC_NXI] = {matrix_literal(A_h)};",
        f"const double flatdisc_B_h[FLATDISC_NXI][FLATDISC_NV] = {matrix_literal(B_h)};",
    ]
    if K is not None:
        out.append(
            f"const double flatdisc_K[FLATDISC_NV][FLATDISC_NXI] = {matrix_literal(np.asarray(K, dtype=float))};"
        )
    return out


def emit_xi_function(body: Body, name: str, exprs: Sequence[sp.Expr], xi_syms: Sequence[sp.Symbol]) -> list[str]:
    """``void flatdisc_<name>(const double xi[], double out[])``: out = exprs(ξ)."""
    out = _XI_FUNCTIONS[name][0]
    to_xi = array_syms(xi_syms, "xi")
    return [
        f"void flatdisc_{name}(const double xi[], double {out}[])",
        "{",
        "    (void)xi;  /* unused where the result is constant */",
        *body.block([f"{out}[{i}]" for i in range(len(exprs))], [e.xreplace(to_xi) for e in exprs]),
        "}",
        "",
    ]


def emit_closed_inverse(body: Body, model: DiscreteModel) -> list[str]:
    """``flatdisc_phi_inverse`` in closed form: the guards, ξ, the round trip."""
    closed, n = model.inverse.closed_form, model.n_xi
    assert closed is not None
    guards = list(closed.guards)
    to_z = array_syms(model.z_syms, "z")
    c = [
        "int flatdisc_phi_inverse(const double z[], const double guess[], double xi[])",
        "{",
        "    (void)guess;",
        *([f"    double g[{len(guards)}];"] if guards else []),
        f"    double s[{n}], r[{n}];",
        *body.block(
            [*(f"g[{j}]" for j in range(len(guards))), *(f"s[{i}]" for i in range(n))],
            [*(g.expr.xreplace(to_z) for g in guards), *(e.xreplace(to_z) for e in closed.numeric)],
        ),
    ]
    for j, g in enumerate(guards):
        text = comment(sp.sstr(g.expr))
        if g.kind == "nonnegative":
            c.append(f"    if (!(g[{j}] >= 0.0)) return {ChartExit.DISCRIMINANT.c_name};  /* {text} >= 0 */")
        else:
            test = f"fabs(g[{j}]) > {_lit(tol.DENOMINATOR_MIN)}"
            c.append(f"    if (!({test})) return {ChartExit.SINGULAR_INVERSE.c_name};  /* {text} != 0 */")
    to_s = array_syms(list(model.certificate.xi), "s")
    return c + [
        f"    if (!all_finite(s, {n})) return {ChartExit.NOT_FINITE.c_name};",
        *body.block([f"r[{i}]" for i in range(n)], [e.xreplace(to_s) for e in model.phi_fn.exprs]),
        f"    for (int i = 0; i < {n}; ++i) r[i] -= z[i];",
        f"    if (!(max_abs(r, {n}) <= {_lit(tol.ROUND_TRIP_TOL)} * (1.0 + max_abs(z, {n})))) "
        f"return {ChartExit.BRANCH.c_name};",
        f"    for (int i = 0; i < {n}; ++i) xi[i] = s[i];",
        "    return FLATDISC_OK;",
        "}",
        "",
    ]


def emit_newton_inverse(n: int, *, newton_tol: float = tol.NEWTON_TOL, maxiter: int = tol.NEWTON_MAXITER) -> list[str]:
    """``flatdisc_phi_inverse`` by Newton's method: the template ``templates/newton.c``
    with the constants of :mod:`flatdisc.scheme.tolerances` (LU, polishing, the iteration)."""
    values = {
        "N": n,
        "TOL": _lit(newton_tol),
        "MAXITER": int(maxiter),
        "COND_MAX": _lit(tol.COND_MAX),
        "HALVINGS": int(tol.LINE_SEARCH_HALVINGS),
        "ARMIJO": _lit(tol.ARMIJO),
        "STALL": _lit(tol.STALL_FACTOR),
        "POLISH": int(tol.POLISH_STEPS),
    }
    return [*template("newton.c", values), ""]


def emit_step(model: DiscreteModel) -> list[str]:
    """``flatdisc_step``: ξ⁺ = Φ⁻¹(A_h Φ(ξ) + B_h v) with ξ as Newton's guess."""
    n, m = model.n_xi, model.n_v
    rows = linear_text(model.linear.A_h, model.linear.B_h, [f"z[{i}]" for i in range(n)], [f"v[{k}]" for k in range(m)])
    return [
        "int flatdisc_step(const double xi[], const double v[], double xi_next[])",
        "{",
        f"    double z[{n}], w[{n}];",
        "    flatdisc_phi(xi, z);",
        *(f"    w[{i}] = {row};" for i, row in enumerate(rows)),
        "    return flatdisc_phi_inverse(w, xi, xi_next);",
        "}",
        "",
    ]


def emit_feedback(body: Body, model: DiscreteModel) -> list[str]:
    """``flatdisc_feedback``: u = ψ(ξ, v), refusing a vanishing denominator of ψ."""
    nu = model.n_u
    to_args = {**array_syms(list(model.certificate.xi), "xi"), **array_syms(list(model.certificate.v), "v")}
    dens = [sp.denom(sp.together(e)) for e in model.psi_fn.exprs]
    dens = sorted({d for d in dens if not d.is_number}, key=sp.default_sort_key)
    test = f"> {_lit(tol.DENOMINATOR_MIN)}"
    return [
        "int flatdisc_feedback(const double xi[], const double v[], double u[])",
        "{",
        "    (void)xi;",
        "    (void)v;",
        *([f"    double d[{len(dens)}];"] if dens else []),
        f"    double out[{nu}];",
        *body.block([f"d[{j}]" for j in range(len(dens))], [d.xreplace(to_args) for d in dens]),
        *(
            f"    if (!(fabs(d[{j}]) {test})) return {ChartExit.FEEDBACK_SINGULAR.c_name};  /* {comment(sp.sstr(dd))} != 0 */"
            for j, dd in enumerate(dens)
        ),
        *body.block([f"out[{i}]" for i in range(nu)], [e.xreplace(to_args) for e in model.psi_fn.exprs]),
        f"    if (!all_finite(out, {nu})) return {ChartExit.FEEDBACK_NOT_FINITE.c_name};",
        f"    for (int i = 0; i < {nu}; ++i) u[i] = out[i];",
        "    return FLATDISC_OK;",
        "}",
        "",
    ]


def emit_control(n: int, m: int) -> list[str]:
    """``flatdisc_control``: v = v_ref + K (z − z_ref)."""
    return [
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


def emit_strerror() -> list[str]:
    """``flatdisc_strerror``: the :class:`ChartExit` text of a code."""
    return [
        "const char *flatdisc_strerror(int code)",
        "{",
        "    switch (code) {",
        *(f'    case {name}: return "{text}";' for name, (_, text) in ERROR_CODES.items()),
        '    default: return "unknown flatdisc error code";',
        "    }",
        "}",
        "",
    ]


_PRELUDE = ["#include <math.h>", "#include <stddef.h>", ""]


def c_sources(model: DiscreteModel, *, K: np.ndarray | None = None, title: str = "") -> dict[str, str]:
    """The header and source text, keyed by file name (see the module docstring)."""
    body = Body()
    xi_syms = list(model.certificate.xi)
    exprs = {"phi": model.phi_fn.exprs, "phi_jacobian": model.jac_fn.exprs, "flat_outputs": model.flat_fn.exprs}
    inverse = model.inverse
    c = [
        "/* flatdisc_model.c: generated by flatdisc; see flatdisc_model.h. */",
        '#include "flatdisc_model.h"',
        "",
        *_PRELUDE,
        *emit_tables(model.linear.A_h, model.linear.B_h, K),
        "",
        *template("helpers.c"),
        "",
        *(line for name in _XI_FUNCTIONS for line in emit_xi_function(body, name, exprs[name], xi_syms)),
        *(
            emit_closed_inverse(body, model)
            if inverse.closed_form is not None
            else emit_newton_inverse(model.n_xi, newton_tol=inverse.tol, maxiter=inverse.maxiter)
        ),
        *emit_step(model),
        *emit_feedback(body, model),
        *(emit_control(model.n_xi, model.n_v) if K is not None else []),
        *emit_strerror(),
    ]
    return {"flatdisc_model.h": _header(model, K is not None, title), "flatdisc_model.c": "\n".join(c)}


def newton_source(phi: Sequence[sp.Expr], jacobian: Sequence[sp.Expr], xi_syms: Sequence[sp.Symbol]) -> str:
    """One C translation unit with ``flatdisc_phi``, ``flatdisc_phi_jacobian`` (row-major
    ``jacobian``, which need not be DΦ) and the Newton ``flatdisc_phi_inverse`` of the
    export: the exported iteration for any Φ, to test it against the Python one."""
    body = Body()
    lines = [
        *_PRELUDE,
        *error_macros(),
        "",
        *template("helpers.c"),
        "",
        *emit_xi_function(body, "phi", phi, xi_syms),
        *emit_xi_function(body, "phi_jacobian", jacobian, xi_syms),
        *emit_newton_inverse(len(xi_syms)),
    ]
    return "\n".join(lines)


def write_c(model: DiscreteModel, out_dir: Path, *, K: np.ndarray | None = None, title: str = "") -> list[Path]:
    """Write flatdisc_model.h and flatdisc_model.c into ``out_dir`` (atomically); return their paths."""
    files = c_sources(model, K=K, title=title)
    return write_files(out_dir, {name: files[name] for name in C_FILES})
