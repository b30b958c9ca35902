"""`flatdisc derive CONFIG [--json] [--write OUT.toml]`: a certificate from flat outputs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .. import api
from ..io.files import atomic_write_text
from .options import output_file


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("derive", help="derive compensator, feedback and coordinates from the flat outputs")
    p.add_argument("config", type=Path, help="a config whose [linearization] gives flat_outputs only")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--write", type=output_file, metavar="OUT.toml", help="write a complete config that check and run accept"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = api.derive(args.config)
    problem, d = result.problem, result.derivation
    c = result.certificate.certificate
    linearization = result.linearization
    report = result.to_dict()
    if args.write is not None:
        # the input's text with its [linearization] body replaced (its lines kept as comments) and
        # a missing [simulation] initial_compensator added: comments and layout are kept
        # y0 consistent with the initial state and the reference (filled in by the loader)
        y0 = problem.simulation.initial_compensator if problem.simulation is not None else ()
        y0 = [float(v) for v in y0] or [0.0] * len(c.compensator_states)
        note = (
            f"Derived by `flatdisc derive` from {Path(args.config).name}: flat outputs {', '.join(report['flat_outputs'])}",
            f"chains {tuple(d.chains)}, {d.prolongations} compensator state(s); certificate verified",
        )
        from ..io.toml_splice import replace_table  # SymPy's printer: not at start-up

        text = replace_table(
            Path(args.config).read_text(encoding="utf-8"),
            "linearization",
            linearization,
            note=note,
            add={"simulation": {"initial_compensator": y0}},
            source=problem.source,
        )
        atomic_write_text(args.write, text)
        report["written"] = str(args.write)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_derive(report))
    return 0


def format_derive(r: dict) -> str:
    lines = [
        f"{r['name']}: certificate derived from flat outputs ({', '.join(r['flat_outputs'])}) and verified",
        f"  chains {tuple(r['chains'])}, compensator states: {', '.join(r['compensator_states']) or 'none (static feedback)'}",
    ]
    for s, g in zip(r["compensator_states"], r["compensator_dynamics"], strict=True):
        lines.append(f"  {s}' = {g}")
    lines.append("  feedback u = ψ(x, y, v): " + "; ".join(r["feedback"]))
    lines.append("  coordinates z = Φ(x, y): " + "; ".join(r["coordinates"]))
    lines.append("  chart boundary: " + (", ".join(f"{b} = 0" for b in r["chart_boundary"]) or "none"))
    lines += [f"    ({note})" for note in r.get("chart_boundary_notes", ())]
    lines += [f"  - {s}" for s in r["steps"]]
    if "written" in r:
        lines.append(f"  wrote {r['written']}")
    return "\n".join(lines)
