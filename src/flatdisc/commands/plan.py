"""`flatdisc plan CONFIG [--out DIR] [--json] [--no-track] [--no-figure]`: a discrete
point-to-point plan from the config's [plan] table, validated on the plant (open loop
under zero-order hold; closed loop with the [controller] tracking the plan)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io.files import json_text
from .options import output_folder, written


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan a point-to-point motion of the discrete model and validate it on the plant")
    p.add_argument("config", type=Path, help="a config with a [plan] table")
    p.add_argument(
        "--out", type=output_folder, default="flatdisc-plan", help="output folder (default: ./flatdisc-plan)"
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-track", action="store_true", help="skip the closed-loop tracking of the plan")
    p.add_argument("--no-figure", action="store_true", help="do not draw plan.png")
    p.add_argument("--allow-unstable", action="store_true", help="track even if A_h + B_h K is not Schur stable")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..api._plan import plan

    result = plan(args.config, track=not args.no_track, allow_unstable=args.allow_unstable)
    result.write(args.out, figure=not args.no_figure)
    summ = result.to_dict()
    if args.json:
        sys.stdout.write(json_text(summ))
    else:
        print(format_plan(summ, args.out, figure=not args.no_figure))
    return 0


def _vec(values) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


def format_plan(d: dict, out: Path, *, figure: bool = True) -> str:
    act = "; ".join(
        f"{a['name']} {'≥' if a['side'] == 'lower' else '≤'} {a['value']:g} at {a['steps']} step(s) from k = {a['first_step']}"
        for a in d["active_bounds"]
    )
    ol = d["open_loop"]
    lines = [
        f"{d['name']}: plan of {d['steps']} steps of h = {d['h']} s from {_vec(d['start_requested'])} to {_vec(d['goal_requested'])}",
        f"  scheme: {d['scheme']}",
        f"  {d['basis']} basis, {d['decisions']} decisions, {d['cost_kind']} cost {d['cost']:.6g}"
        f" (without bounds {d['cost_unconstrained']:.6g}); solver: {d['solver']}",
        f"  bounds: {d['bounds'] or 'none'}; active: {act or 'none'}",
        f"  trajectory of F_h: max ‖F_h(ξ[k], v[k]) − ξ[k+1]‖/(1 + ‖ξ[k+1]‖) = {d['fh_residual_max']:.2e}",
        f"  largest |u|: {_vec(d['input_max_abs'])}",
    ]
    if ol["complete"]:
        lines.append(
            f"  open loop (planned u held on the plant): end-point error {ol['end_point_error_norm']:.3e}, "
            f"largest deviation per state {_vec(ol['deviation_max_per_state'])}"
        )
    else:
        lines.append(f"  open loop stopped: {ol['error']}")
    if "tracking" in d:
        tr = d["tracking"]
        lines.append(
            f"  tracking the plan: {tr['verdict']}, flat-output error max {_vec(tr['tracking_error_max'])}, "
            f"final {_vec(tr['tracking_error_final'])}"
        )
    lines.append("  wrote " + written(out, "summary.json", "plan.csv", *(["plan.png"] if figure else [])))
    return "\n".join(lines)
