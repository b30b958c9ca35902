"""Plain-value reports of a verified certificate and its discretization (for the CLI)."""

from __future__ import annotations

from typing import Any

import numpy as np
import sympy as sp

from ..certificate.chart_boundary import shown_boundary
from ..certificate.verify import VerifiedCertificate
from ..config import Problem
from ..model.display import shown as shown_expr
from ..model.display import shown_text
from ..scheme.linear_scheme import discretize_linear


def _num(x: float) -> float | int:
    x = float(x)
    return int(x) if x.is_integer() and abs(x) < 2**53 else x


def matrix_list(M: Any) -> list[list[float | int]]:
    return [[_num(e) for e in row] for row in np.asarray(M, dtype=float)]


def _coef(c: float) -> sp.Expr:
    """An integer when the coefficient is one to rounding, else a 12-digit float."""
    return sp.Integer(round(c)) if abs(c - round(c)) < 1e-12 else sp.Float(c, 12)


def linear_form(row: np.ndarray, terms: list[sp.Expr]) -> str:
    """Σ c_i·term_i as text, e.g. 'z1 - 0.05*z2' or 'x1 - x2**2 - 0.05*x2'."""
    form = sp.expand(sum((_coef(c) * t for c, t in zip(row, terms, strict=True) if abs(c) > 1e-14), sp.Integer(0)))
    # products with the decimals of substituted parameters: 12 digits, like the coefficients
    return sp.sstr(form.xreplace({f: sp.Float(f, 12) for f in form.atoms(sp.Float)}))


def check_report(problem: Problem, vc: VerifiedCertificate) -> dict[str, Any]:
    """The facts `flatdisc check` prints: A, B, chains, flat outputs, discrete flat
    outputs for the configured map, chart boundary."""
    numeric_params = {
        p: sp.Rational(repr(float(val))) for p, val in problem.system.parameters.items() if val is not None
    }

    def shown(M: sp.Matrix) -> list[list[Any]]:
        """Entries with the numeric parameter values substituted (symbolic ones stay)."""
        return [[_num(e) if e.is_number else sp.sstr(e) for e in row] for row in M.subs(numeric_params).tolist()]

    params = problem.system.parameters  # expressions are shown with the numeric values substituted
    boundary, boundary_notes = shown_boundary(vc.chart_boundary, params)
    report: dict[str, Any] = {
        "name": problem.name,
        "verified": True,
        "verification": vc.method,
        "states": [str(s) for s in vc.xi],
        "new_inputs": [str(s) for s in vc.v],
        "coordinates": [shown_text(p, params) for p in vc.phi],
        "A": shown(vc.A),
        "B": shown(vc.B),
        "controllability_indices": list(vc.kappa),
        "flat_outputs": [shown_text(e, params) for e in vc.flat_outputs],
        "chart_boundary": list(boundary),
        "chart_boundary_notes": list(boundary_notes),
        "scheme": {**problem.map.params(), "h": problem.h if not isinstance(problem.h, sp.Symbol) else "symbolic"},
    }
    numeric = not isinstance(problem.h, sp.Symbol)
    if numeric and all(val is not None for val in problem.system.parameters.values()):
        A, B = vc.numeric_AB()
        lin = discretize_linear(A, B, problem.h, problem.map, reference_rows=vc.structure.L)
        znames = [sp.Symbol(f"z{i + 1}") for i in range(len(vc.phi))]
        rows = lin.structure.L
        report["A_h"] = matrix_list(lin.A_h)
        report["B_h"] = matrix_list(lin.B_h)
        report["discrete_controllability_indices"] = list(lin.structure.kappa)
        report["discrete_flat_outputs"] = [linear_form(r, znames) for r in rows]
        report["discrete_flat_outputs_in_states"] = [
            linear_form(r, [shown_expr(p, params) for p in vc.phi]) for r in rows
        ]
    if problem.system.manifolds:  # only for manifold models: the report of the others is unchanged
        report.update(manifold_report(problem, vc))
    return report


def format_check(report: dict[str, Any]) -> str:
    """Human-readable text of a check report."""

    def mat(M):
        return "\n".join("    [" + ", ".join(f"{e!s:>8}" for e in row) + "]" for row in M)

    lines = [
        f"{report['name']}: certificate verified ({report['verification']})",
        f"  extended state ξ = ({', '.join(report['states'])}), new inputs v = ({', '.join(report['new_inputs'])})",
        "  z = Φ(ξ) = (" + ", ".join(report["coordinates"]) + ")",
        "  A =",
        mat(report["A"]),
        "  B =",
        mat(report["B"]),
        f"  chain lengths (controllability indices): {report['controllability_indices']}",
        "  flat outputs: " + ", ".join(report["flat_outputs"]),
        "  chart boundary: " + (", ".join(f"{b} = 0" for b in report["chart_boundary"]) or "none"),
        *(f"    ({note})" for note in report.get("chart_boundary_notes", ())),
    ]
    if "state_manifold" in report:
        lines[2:2] = manifold_lines(report)
    if "discrete_flat_outputs" in report:
        s = report["scheme"]
        label = ", ".join(f"{k} = {v}" for k, v in s.items() if k not in ("d1", "d2"))
        lines += [
            f"  discretization: {label}",
            "  A_h =",
            mat(report["A_h"]),
            "  B_h =",
            mat(report["B_h"]),
            "  discrete flat outputs: " + ", ".join(report["discrete_flat_outputs"]),
            "    in the states: " + ", ".join(report["discrete_flat_outputs_in_states"]),
        ]
    return "\n".join(lines)


# -- manifold models ---------------------------------------------------------------------

MANIFOLD_NAMES = {"SO3": "SO(3)", "S1": "S¹", "S2": "S²", "S3": "S³"}
"""How a block kind is written in a printout."""

_PARAMETRIZATION = {
    "SO3": "Cayley's R = (I − η̂)⁻¹(I + η̂)",
    "S1": "the inverse stereographic projection from −e₁",
    "S2": "the inverse stereographic projection from −e₁",
    "S3": "the inverse stereographic projection from −e₁",
}


def _plural(count: int, word: str) -> str:
    return f"{count} {word}{'' if count == 1 else 's'}"


def block_coordinates(kind: str, states: list[str]) -> str:
    """What the ambient states of a block are, in their names."""
    if kind == "SO3":
        rows = ", ".join("[" + ", ".join(states[3 * i : 3 * i + 3]) + "]" for i in range(3))
        return f"R = [{rows}] (row-major)"
    if kind == "S1":
        return f"({', '.join(states)}) = (cos θ, sin θ)"
    if kind == "S3":
        return f"({', '.join(states)}) a unit quaternion (w, x, y, z)"
    return f"({', '.join(states)}) a unit vector"


def block_constraints(kind: str, states: list[str]) -> str:
    """The constraint equations of a block, in words."""
    if kind == "SO3":
        return "6 constraints RᵀR = I, and det R = +1"
    return "1 constraint " + " + ".join(f"{q}²" for q in states) + " = 1"


_SUPERSCRIPT = str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹")


def euclidean_factor(k: int) -> str:
    """Rᵏ as text: R, R², R³, …, R¹²."""
    return "R" if k == 1 else "R" + str(k).translate(_SUPERSCRIPT)


def manifold_factors(
    states: tuple[sp.Symbol, ...], manifolds, units: tuple[str, ...] | None = None
) -> list[tuple[str, list[str]]]:
    """The state manifold as a product, factor by factor in the order of the states:
    (factor, its states). A manifold block is one factor (SO(3), S¹, S², S³) where its first
    state stands; the other states form Euclidean factors Rᵏ of consecutive states of one
    unit (one factor per run between blocks when there are no units): (r, v, R, ω) of a
    quadrotor is R³ × R³ × SO(3) × R³."""
    block_of = {q: b for b in manifolds for q in b.states}
    out: list[tuple[str, list[str]]] = []
    run: list[str] = []
    run_unit: str | None = None

    def flush() -> None:
        if run:
            out.append((euclidean_factor(len(run)), list(run)))
            run.clear()

    for i, s in enumerate(states):
        b = block_of.get(s)
        if b is not None:
            flush()
            run_unit = None
            if s == b.states[0]:
                out.append((MANIFOLD_NAMES[b.kind], [str(q) for q in b.states]))
            continue
        unit = units[i] if units and i < len(units) else ""
        if run and unit != run_unit:
            flush()
        run.append(str(s))
        run_unit = unit
    flush()
    return out


def manifold_report(problem: Problem, vc: VerifiedCertificate) -> dict[str, Any]:
    """The keys a manifold model adds to the check report: the blocks, the product and its
    dimension counted on the manifold, n − Σ (k_b − d_b) (+ r compensator states = Σ κᵢ),
    how the identity and the tangency of F were decided on M, and the given Φ⁻¹'s checks."""
    system, cert = problem.system, vc.certificate
    blocks = system.manifolds
    factors = manifold_factors(system.states, blocks, problem.state_units)
    constraints = sum(b.ambient_dim - b.dim for b in blocks)
    r = len(cert.compensator_states)
    out: dict[str, Any] = {
        "state_manifold": {
            "product": " × ".join(f for f, _ in factors),
            "factors": [{"factor": f, "states": st} for f, st in factors],
            "blocks": [
                {
                    "kind": b.kind,
                    "states": [str(q) for q in b.states],
                    "ambient_dim": b.ambient_dim,
                    "dim": b.dim,
                    "constraints": b.ambient_dim - b.dim,
                    "coordinates": block_coordinates(b.kind, [str(q) for q in b.states]),
                    "constraint_equations": block_constraints(b.kind, [str(q) for q in b.states]),
                }
                for b in blocks
            ],
            "ambient_entries": system.n,
            "constraints": constraints,
            "dim": system.dim,
            "compensator_states": [str(y) for y in cert.compensator_states],
            "extended_dim": system.dim + r,
        },
        "manifold_verification": {
            "tangency": f"F tangent to M: d/dt g(ξ) = Dg·F ≡ 0 on M for the {_plural(constraints, 'constraint')} g(ξ) = 0",
            "identity": "DΦ·F ≡ AΦ + Bv on M",
            "parametrization": [f"{MANIFOLD_NAMES[b.kind]}: {_PARAMETRIZATION[b.kind]}" for b in blocks],
            "method": vc.method,
        },
    }
    if cert.inverse:
        out["inverse"] = {
            "given": True,
            "verified": True,
            "components": len(cert.inverse),
            "checks": [
                f"Φ(Φ⁻¹(z)) ≡ z ({len(cert.coordinates)} components)",
                f"Φ⁻¹(z) on the manifold ({_plural(constraints, 'constraint')})",
            ],
        }
    return out


def manifold_lines(report: dict[str, Any]) -> list[str]:
    """The printout lines of a manifold model (after the extended state)."""
    m = report["state_manifold"]
    r = len(m["compensator_states"])
    comp = ""
    if r:
        chains = ", ".join(str(k) for k in report["controllability_indices"])
        comp = (
            f"; with {_plural(r, 'compensator state')} ({', '.join(m['compensator_states'])}):"
            f" {m['extended_dim']} = chains ({chains})"
        )
    lines = [
        f"  state manifold {m['product']}, dimension {m['dim']} = {m['ambient_entries']} ambient entries"
        f" − {_plural(m['constraints'], 'constraint')}{comp}",
    ]
    for b in m["blocks"]:
        lines.append(f"    {MANIFOLD_NAMES[b['kind']]}: {b['coordinates']}; {b['constraint_equations']}")
    v = report["manifold_verification"]
    lines.append(
        f"  verified on the manifold, through the rational parametrization ξ = P(η) ({'; '.join(v['parametrization'])}):"
    )
    lines.append(f"    {v['tangency']}; {v['identity']}")
    if "inverse" in report:
        lines.append("    given inverse Φ⁻¹: " + "; ".join(report["inverse"]["checks"]))
    where = "" if v["method"] == "symbolic" else " (where not symbolic)"
    lines.append(f"    decided: {v['method']}{where}")
    return lines
