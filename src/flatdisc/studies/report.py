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
