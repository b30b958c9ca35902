"""C99 export of a discrete model: ``flatdisc_model.h`` and ``flatdisc_model.c``.

The generated code needs only ``<math.h>`` (link with ``-lm``); it allocates nothing,
keeps no state and is re-entrant. Every expression is printed by SymPy's C99 printer
after the straight-line form of :func:`flatdisc.scheme.codegen.straight_line` (CSE,
integer powers as products by SymPy's ``create_expand_pow_optimization``, the same as in
the NumPy code) with floats as exact literals, so it evaluates what SymPy evaluates.

Functions (ξ: FLATDISC_NXI entries, z: FLATDISC_NZ, v: FLATDISC_NV, u: FLATDISC_NU):

    void flatdisc_phi(const double xi[], double z[]);              z = Φ(ξ)
    void flatdisc_phi_jacobian(const double xi[], double J[]);     J = DΦ(ξ), NZ × NXI row-major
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

States on manifolds (SO(3), S¹, S², S³; :mod:`flatdisc.model.manifold`): ξ holds the
ambient coordinates (FLATDISC_NXI entries, R row-major for SO(3)) and z = Φ(ξ) the
FLATDISC_NZ < FLATDISC_NXI coordinates of the state manifold M, so A_h is NZ × NZ, B_h
NZ × NV and K NV × NZ. The step is z = Φ(ξ), w = A_h z + B_h v, ξ⁺ = Φ⁻¹(w), decided as
:class:`flatdisc.scheme.kernel.StepKernel` and :class:`~flatdisc.scheme.inverse.PhiInverse`
decide it. A user-given closed-form Φ⁻¹ is emitted as any closed form (guards in order,
finiteness, round trip over the NZ entries of z); it lands on M by construction (for the
quadrotor R = [x_B y_B z_B] from the flat flag). Without one, Φ⁻¹ is Newton on M
(``templates/newton_manifold.c``), Python's iteration step for step: the guess projected
onto M (q/‖q‖; for SO(3) the polar factor by Newton's iteration R ← (R + R⁻ᵀ)/2, where
Python takes it from the SVD: equal to rounding), the square system DΦ(ξ)·T(ξ) d = Φ(ξ) − z
in the tangent coordinates of T(ξ), and the step ξ ⊕ (−t d) by the retraction R·cay(−t d/2)
on SO(3), (q − tT d)/‖q − tT d‖ on a sphere, so every iterate, and ξ⁺, lies on M to
rounding. A guess with an SO(3) block of det R ≤ 0 (no rotation near it; Python projects
it through the SVD regardless) is refused with FLATDISC_ERR_NO_GUESS.
``tests/test_export_manifold.py`` checks the step against Python (quadrotor, unicycle on
S¹) and the defect over 10⁴ C steps. A Euclidean export has the text it had before the
manifold support, with the one line ``#define FLATDISC_NZ`` (= FLATDISC_NXI) added.

Each C function has its emitter below; :func:`c_sources` puts them together.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import sympy as sp

from ..certificate.chart_boundary import shown_boundary
from ..chart_exit import ChartExit
from ..errors import ConfigError
from ..io.files import write_files
from ..maps.names import ascii_scheme_name
from ..model.display import shown_text
from ..model.manifold import StateSpace, hat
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


def _zdim(model: DiscreteModel) -> str:
    """The macro of the length of z in declarations: FLATDISC_NZ on a manifold (z has
    n_z < n_xi entries), FLATDISC_NXI elsewhere (the two are equal; the text of a
    Euclidean export is kept as it was)."""
    return "FLATDISC_NZ" if model.n_z != model.n_xi else "FLATDISC_NXI"


def _manifold_lines(model: DiscreteModel) -> list[str]:
    """The header's lines on the state manifold (none for a Euclidean model)."""
    space = model.coords.space
    if space.is_euclidean:
        return []
    blocks = [f"{b.kind} ({', '.join(map(str, b.states))})" for b in space.blocks]
    return [
        "state manifold: " + ", ".join(blocks) + "; SO3 states are R row-major (R11, R12, ..., R33)",
        f"xi holds {model.n_xi} ambient coordinates, z = phi(xi) the {model.n_z} coordinates of the manifold",
    ]


def _header(model: DiscreteModel, has_control: bool, title: str) -> str:
    vc = model.certificate
    n, closed = model.n_xi, model.inverse.closed_form
    zdim = _zdim(model)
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
        *_manifold_lines(model),
    ]
    control = [
        "/* tracking gain: v = v_ref + K (z - z_ref) */",
        f"extern const double flatdisc_K[FLATDISC_NV][{zdim}];",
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
        f"#define FLATDISC_NZ {model.n_z}   /* coordinates z = phi(xi) (the dimension of the state space) */",
        f"#define FLATDISC_NV {model.n_v}    /* new inputs v */",
        f"#define FLATDISC_NU {model.n_u}    /* plant inputs u */",
        f"#define FLATDISC_H {model.h!r}   /* step h in seconds */",
        f"#define FLATDISC_CLOSED_FORM_INVERSE {int(closed is not None)}",
        f"#define FLATDISC_HAS_CONTROL {int(has_control)}",
        "",
        *error_macros(),
        "",
        "/* z+ = A_h z + B_h v, the discrete linear system */",
        f"extern const double flatdisc_A_h[{zdim}][{zdim}];",
        f"extern const double flatdisc_B_h[{zdim}][FLATDISC_NV];",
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


def emit_tables(A_h: np.ndarray, B_h: np.ndarray, K: np.ndarray | None, zdim: str = "FLATDISC_NXI") -> list[str]:
    """The constant matrices A_h (n_z × n_z), B_h (n_z × m) and the gain K (m × n_z);
    ``zdim``: the macro of n_z in the declarations."""
    out = [
        f"const double flatdisc_A_h[{zdim}][{zdim}] = {matrix_literal(A_h)};",
        f"const double flatdisc_B_h[{zdim}][FLATDISC_NV] = {matrix_literal(B_h)};",
    ]
    if K is not None:
        out.append(f"const double flatdisc_K[FLATDISC_NV][{zdim}] = {matrix_literal(np.asarray(K, dtype=float))};")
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
    """``flatdisc_phi_inverse`` in closed form, as :class:`~flatdisc.scheme.kernel.StepKernel`
    and :class:`~flatdisc.scheme.inverse.PhiInverse` decide it: the guards g (in z, checked
    in order: a discriminant g ≥ 0, a denominator |g| > DENOMINATOR_MIN), ξ = Φ⁻¹(z)
    (n_xi entries: on a manifold the ambient coordinates, on M by construction of the
    user-given inverse), all finite, and the round trip ‖Φ(ξ) − z‖∞ ≤ ROUND_TRIP_TOL·(1 + ‖z‖∞)
    over the n_z entries of z."""
    closed, n, nz = model.inverse.closed_form, model.n_xi, model.n_z
    assert closed is not None
    guards = list(closed.guards)
    to_z = array_syms(model.z_syms, "z")
    c = [
        "int flatdisc_phi_inverse(const double z[], const double guess[], double xi[])",
        "{",
        "    (void)guess;",
        *([f"    double g[{len(guards)}];"] if guards else []),
        f"    double s[{n}], r[{nz}];",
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
        *body.block([f"r[{i}]" for i in range(nz)], [e.xreplace(to_s) for e in model.phi_fn.exprs]),
        f"    for (int i = 0; i < {nz}; ++i) r[i] -= z[i];",
        f"    if (!(max_abs(r, {nz}) <= {_lit(tol.ROUND_TRIP_TOL)} * (1.0 + max_abs(z, {nz})))) "
        f"return {ChartExit.BRANCH.c_name};",
        f"    for (int i = 0; i < {n}; ++i) xi[i] = s[i];",
        "    return FLATDISC_OK;",
        "}",
        "",
    ]


def _newton_values(newton_tol: float, maxiter: int) -> dict[str, object]:
    """The constants of :mod:`flatdisc.scheme.tolerances` in the Newton templates."""
    return {
        "TOL": _lit(newton_tol),
        "MAXITER": int(maxiter),
        "COND_MAX": _lit(tol.COND_MAX),
        "HALVINGS": int(tol.LINE_SEARCH_HALVINGS),
        "ARMIJO": _lit(tol.ARMIJO),
        "STALL": _lit(tol.STALL_FACTOR),
        "POLISH": int(tol.POLISH_STEPS),
    }


def _lu_functions(n: int) -> str:
    """``lu_apply`` and ``lu_factor`` (``templates/lu.c``) for n × n matrices."""
    return "\n".join(template("lu.c", {"N": n, "COND_MAX": _lit(tol.COND_MAX)}))


def emit_newton_inverse(n: int, *, newton_tol: float = tol.NEWTON_TOL, maxiter: int = tol.NEWTON_MAXITER) -> list[str]:
    """``flatdisc_phi_inverse`` by Newton's method: the template ``templates/newton.c``
    with the constants of :mod:`flatdisc.scheme.tolerances` (LU, polishing, the iteration)."""
    values = {"N": n, **_newton_values(newton_tol, maxiter), "LU": _lu_functions(n)}
    return [*template("newton.c", values), ""]


def emit_manifold_newton_inverse(
    space: StateSpace, *, newton_tol: float = tol.NEWTON_TOL, maxiter: int = tol.NEWTON_MAXITER
) -> list[str]:
    """``flatdisc_phi_inverse`` by Newton's method on the state manifold M, as
    :class:`~flatdisc.scheme.inverse.PhiInverse` iterates there: the guess projected onto
    M, the square system DΦ(ξ)·T(ξ) d = Φ(ξ) − z in the tangent coordinates of T(ξ)
    (:meth:`StateSpace.tangent`), the step ξ ⊕ (−t d) by the retraction
    (:meth:`StateSpace.retract`), and the same rule (tolerance, line search, stall,
    polishing): ``templates/newton_manifold.c`` after the helpers of
    :func:`emit_manifold_helpers`."""
    nz, nxi = space.dim, space.N
    values = {"NZ": nz, "NXI": nxi, **_newton_values(newton_tol, maxiter), "LU": _lu_functions(nz)}
    return [*emit_manifold_helpers(space), *template("newton_manifold.c", values), ""]


def _gather(name: str, idx: Sequence[int]) -> str:
    return "{" + ", ".join(f"{name}[{int(i)}]" for i in idx) + "}"


def emit_manifold_helpers(space: StateSpace) -> list[str]:
    """The static C functions the manifold Newton iteration calls, for the blocks of
    ``space`` (only the kinds present: an unused static function would not compile with
    ``-Wall -Werror``):

    - ``tangent_basis(x, T)``: T(ξ), n_xi × d row-major (d = n_z): 1 for a Euclidean
      entry; R·Êᵢ (row-major, i = 1, 2, 3) for an SO(3) block; the Householder basis of q⊥
      for a sphere (:meth:`Manifold.tangent_basis`);
    - ``manifold_retract(x, d, t, out)``: out = ξ ⊕ (−t d): ξᵢ − t dⱼ, R·cay(−t d/2),
      (q − tT d)/‖q − tT d‖ (:meth:`Manifold.retract`);
    - ``manifold_project(x)``: each block onto its manifold in place: q/‖q‖, and for SO(3)
      the orthogonal polar factor by Newton's iteration R ← (R + R⁻ᵀ)/2 (Python takes it
      from the SVD; the two agree to rounding); 0 where a block has det R ≤ 0 (no
      rotation near it: the inverse then returns FLATDISC_ERR_NO_GUESS).
    """
    nz, nxi = space.dim, space.N
    kinds = {b.kind for b in space.blocks}
    out: list[str] = []
    if "SO3" in kinds:
        out += [*template("so3.c"), ""]
    if kinds - {"SO3"}:
        out += [*template("sphere.c"), ""]
    basis = [
        f"/* T(x): the tangent basis, {nxi} x {nz} row-major (ambient entry i, tangent coordinate j) */",
        "static void tangent_basis(const double x[], double T[])",
        "{",
        f"    for (int i = 0; i < {nxi * nz}; ++i) T[i] = 0.0;",
        *(f"    T[{i * nz + j}] = 1.0;" for i, j in space.euclidean),
    ]
    retract = [
        "/* out = x (+) (-t d): the retraction of the state manifold */",
        "static void manifold_retract(const double x[], const double d[], double t, double out[])",
        "{",
        *(f"    out[{i}] = x[{i}] - t * d[{j}];" for i, j in space.euclidean),
    ]
    project = [
        "/* x <- its projection onto the state manifold; 0 where there is none near it */",
        "static int manifold_project(double x[])",
        "{",
    ]
    hats = [np.array(hat(e).tolist(), dtype=int) for e in np.eye(3, dtype=int)]
    for kind, k, j in space.columns:
        if kind != "b":
            continue
        b, idx = space.blocks[k], [int(i) for i in space.block_index[k]]
        scatter = [f"        out[{i}] = q[{a}];" for a, i in enumerate(idx)]
        if b.kind == "SO3":
            for c, E in enumerate(hats):  # column j + c: the entries of R·Ê_c
                for a in range(3):
                    for col in range(3):
                        terms = [(int(E[dd, col]), idx[3 * a + dd]) for dd in range(3) if E[dd, col] != 0]
                        if terms:
                            ((sign, src),) = terms
                            row = idx[3 * a + col]
                            val = f"x[{src}]" if sign > 0 else f"-x[{src}]"
                            basis.append(f"    T[{row * nz + j + c}] = {val};")
            retract += [
                "    {",
                f"        const double R[9] = {_gather('x', idx)};",
                f"        const double s[3] = {{{', '.join(f'-(t * d[{j + c}]) / 2.0' for c in range(3))}}};",
                "        double q[9];",
                "        so3_cayley_mul(R, s, q);",
                *scatter,
                "    }",
            ]
            project += [
                "    {",
                f"        double q[9] = {_gather('x', idx)};",
                "        if (!so3_project(q)) return 0;",
                *(f"        x[{i}] = q[{a}];" for a, i in enumerate(idx)),
                "    }",
            ]
        else:
            kk = b.ambient_dim
            basis += [
                "    {",
                f"        const double q[{kk}] = {_gather('x', idx)};",
                f"        double B[{kk * (kk - 1)}];",
                f"        sphere_basis(q, {kk}, B);",
                *(
                    f"        T[{idx[a] * nz + j + c}] = B[{a * (kk - 1) + c}];"
                    for a in range(kk)
                    for c in range(kk - 1)
                ),
                "    }",
            ]
            retract += [
                "    {",
                f"        const double p[{kk}] = {_gather('x', idx)};",
                f"        const double eta[{kk - 1}] = {{{', '.join(f'-(t * d[{j + c}])' for c in range(kk - 1))}}};",
                f"        double q[{kk}];",
                f"        sphere_retract(p, {kk}, eta, q);",
                *scatter,
                "    }",
            ]
            project += [
                "    {",
                f"        double q[{kk}] = {_gather('x', idx)};",
                f"        sphere_project(q, {kk});",
                *(f"        x[{i}] = q[{a}];" for a, i in enumerate(idx)),
                "    }",
            ]
    return [*out, *basis, "}", "", *retract, "}", "", *project, "    return 1;", "}", ""]


def emit_step(model: DiscreteModel) -> list[str]:
    """``flatdisc_step``: z = Φ(ξ) (n_z entries), w = A_h z + B_h v, ξ⁺ = Φ⁻¹(w) (n_xi
    entries) with ξ as Newton's guess."""
    nz, m = model.n_z, model.n_v
    rows = linear_text(
        model.linear.A_h, model.linear.B_h, [f"z[{i}]" for i in range(nz)], [f"v[{k}]" for k in range(m)]
    )
    return [
        "int flatdisc_step(const double xi[], const double v[], double xi_next[])",
        "{",
        f"    double z[{nz}], w[{nz}];",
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
    """``flatdisc_control``: v = v_ref + K (z − z_ref), z of n (= n_z) entries."""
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
    c = [
        "/* flatdisc_model.c: generated by flatdisc; see flatdisc_model.h. */",
        '#include "flatdisc_model.h"',
        "",
        *_PRELUDE,
        *emit_tables(model.linear.A_h, model.linear.B_h, K, _zdim(model)),
        "",
        *template("helpers.c"),
        "",
        *(line for name in _XI_FUNCTIONS for line in emit_xi_function(body, name, exprs[name], xi_syms)),
        *_inverse(body, model),
        *emit_step(model),
        *emit_feedback(body, model),
        *(emit_control(model.n_z, model.n_v) if K is not None else []),
        *emit_strerror(),
    ]
    return {"flatdisc_model.h": _header(model, K is not None, title), "flatdisc_model.c": "\n".join(c)}


def _inverse(body: Body, model: DiscreteModel) -> list[str]:
    """``flatdisc_phi_inverse``: closed form, Newton, or Newton on the state manifold."""
    inverse, space = model.inverse, model.coords.space
    if inverse.closed_form is not None:
        return emit_closed_inverse(body, model)
    if not space.is_euclidean:
        if model.n_z != space.dim:
            raise ConfigError(
                f"the model cannot be written in C99: z has {model.n_z} entries but the state manifold "
                f"has dimension {space.dim}"
            )
        return emit_manifold_newton_inverse(space, newton_tol=inverse.tol, maxiter=inverse.maxiter)
    return emit_newton_inverse(model.n_xi, newton_tol=inverse.tol, maxiter=inverse.maxiter)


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
