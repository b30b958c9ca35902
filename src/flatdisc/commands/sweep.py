"""`flatdisc sweep [CONFIG] (--initial-states FILE | --samples N) [--seed S] [--radius R]
[--integrator rk4|solve_ivp] [--substeps K] [--check M] [--chunk-size C] [--out DIR] [--json] [--allow-unstable]
[--no-uncertainty] [--scheduler ADDRESS|local:N] [--loop auto|numpy|compiled]`; a config's [uncertainty] table makes the plant differ from the model per sample."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import api
from ..examples_path import bundled_example
from ..io.files import json_text
from ..io.limits import MAX_DISTRIBUTED_SAMPLES, MAX_SAMPLES, MAX_SUBSTEPS
from ..io.progress import StderrProgress
from ..simulation.sweep import DEFAULT_CHUNK
from ..studies.monte_carlo import DEFAULT_CHECK, DEFAULT_RADIUS, DEFAULT_SUBSTEPS
from .options import integer, output_folder, real, written

# the flags passed on to api.sweep unchanged (each flag's dest is its keyword)
STUDY_FLAGS = (
    "samples",
    "initial_states",
    "seed",
    "radius",
    "integrator",
    "substeps",
    "check",
    "allow_unstable",
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run the experiment's closed loop from many initial states (batched); write sweep.csv/json/png",
        description=(
            "Run the closed loop of `flatdisc run` from many initial states at once. --samples N draws N "
            "initial states x(0) uniformly from the box initial_state ± R (componentwise, NumPy's default "
            "generator seeded by --seed); the compensator starts at initial_compensator. --initial-states FILE "
            "reads a CSV file with one initial state per row: n numbers (x) or n + r (x, y), optionally a "
            "header row naming the columns (the state names, then optionally the compensator names); "
            "'#' lines are comments. Samples that leave the chart are recorded, never dropped. With an "
            "[uncertainty] table the plant of each sample gets drawn parameters, initial state, compensator, "
            "input delay and input noise (the controller keeps the nominal model); sweep.json then reports the "
            "success rate with its Wilson interval and which drawn quantities predict failure (failures.png)."
        ),
    )
    p.add_argument("config", type=Path, nargs="?", default=None, help="config file (default: the bundled seed example)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--initial-states", type=Path, metavar="FILE", help="CSV file, one initial state per row")
    src.add_argument(
        "--samples",
        type=integer(1, MAX_DISTRIBUTED_SAMPLES),
        metavar="N",
        help=f"draw N initial states from a box (at most {MAX_SAMPLES:,}; {MAX_DISTRIBUTED_SAMPLES:,} with --scheduler)",
    )
    p.add_argument(
        "--seed",
        type=integer(0),
        default=None,
        help="seed of the random draws (default: [uncertainty] seed, else 0)",
    )
    p.add_argument(
        "--radius",
        type=real(0.0),
        default=DEFAULT_RADIUS,
        help=f"half-width of the box around initial_state (default {DEFAULT_RADIUS})",
    )
    p.add_argument(
        "--integrator",
        choices=("rk4", "solve_ivp"),
        default="rk4",
        help="plant integrator: batched fixed-step RK4 (default) or solve_ivp per sample (the plant of `run`)",
    )
    p.add_argument(
        "--substeps",
        type=integer(1, MAX_SUBSTEPS),
        default=DEFAULT_SUBSTEPS,
        help=f"RK4 steps per sample interval (default {DEFAULT_SUBSTEPS})",
    )
    p.add_argument(
        "--check",
        type=integer(0),
        default=DEFAULT_CHECK,
        metavar="M",
        help=f"with rk4: rerun the first M samples with solve_ivp and report the difference (default {DEFAULT_CHECK}; 0 skips)",
    )
    p.add_argument(
        "--chunk-size",
        type=integer(1, MAX_SAMPLES),
        default=DEFAULT_CHUNK,
        metavar="C",
        help=f"samples run together per batch (default {DEFAULT_CHUNK}; the results do not depend on it)",
    )
    p.add_argument("--out", type=output_folder, default="flatdisc-out", help="output folder (default: ./flatdisc-out)")
    p.add_argument("--json", action="store_true", help="print sweep.json to stdout")
    p.add_argument("--allow-unstable", action="store_true", help="run even if A_h + B_h K is not Schur stable")
    p.add_argument(
        "--no-uncertainty",
        action="store_true",
        help="ignore the config's [uncertainty] table: the plant is the nominal model",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the chunks of samples on a Dask cluster: a scheduler address (tcp://host:8786) or local:N "
        "(a local cluster of N worker processes); the same results as in process. Needs pip install 'flatdisc[dask]'",
    )
    p.add_argument(
        "--loop",
        choices=("auto", "numpy", "compiled"),
        default="auto",
        help="the closed loops: compiled by Numba (pip install 'flatdisc[numba]'), batched NumPy, or auto (default: "
        "compiled where Numba is installed, the case is supported and the sweep is large enough; results agree to "
        "rounding)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = args.config if args.config is not None else bundled_example("seed")
    chunk = getattr(args, "chunk_size", DEFAULT_CHUNK)  # a Namespace built without the flag: the default
    uncertain = not getattr(args, "no_uncertainty", False)
    result = api.sweep(
        config,
        **{flag: getattr(args, flag) for flag in STUDY_FLAGS},
        chunk_size=chunk,
        uncertainty=uncertain,
        scheduler=getattr(args, "scheduler", None),
        loop=getattr(args, "loop", "auto"),
    )
    with StderrProgress("sweep") as say:  # a long result takes seconds to write (its figure, its CSV)
        say("writing sweep.csv, sweep.json and sweep.png")
        result.write(args.out)
    summ = result.to_dict()
    if args.json:
        sys.stdout.write(json_text(summ))
    else:
        print(format_sweep(summ, args.out, failures=result.study.uncertainty is not None))
    return 0


def format_sweep(summ: dict, out: Path, *, failures: bool = False) -> str:
    c = summ["counts"]
    lines = [
        f"{summ['name']}: {summ['samples']} closed loops of {summ['steps']} steps of h = {summ['h']} s: "
        f"{c['complete']} complete, {c['chart_exit']} left the chart, {c['plant_failure']} plant failures"
        + (f", {c['model_blow_up']} model blow-ups" if c.get("model_blow_up") else ""),
        f"  scheme: {summ['scheme']}",
        f"  {summ['integrator']['text']}",
    ]
    succ, ver = summ.get("success"), summ.get("verdicts")
    if succ is not None and ver is not None:
        lo, hi = succ["confidence_interval_95"]
        lines.append(
            f"  verdicts: {ver['converged']} converged, {ver['diverged']} diverged, {ver['chart_exit']} chart exits; "
            f"success rate {succ['rate']:.4g} (95% Wilson interval [{lo:.4g}, {hi:.4g}])"
        )
    unc = summ.get("uncertainty")
    if unc is not None:
        drawn = ", ".join(unc["parameters"]) or "no parameters"
        lines.append(
            f"  uncertainty (seed {unc['seed']}): {drawn}; input delay {unc['input_delay']} samples"
            + ("" if unc["input_noise_std"] is None else f"; input noise std {unc['input_noise_std']}")
        )
    ranking = (summ.get("failure_influence") or {}).get("ranking") or []
    if ranking and unc is not None:
        lines.append(
            "  failure predicted by: "
            + ", ".join(
                f"{r['quantity']} (eta2 {r['eta2']:.2f}, d {r['standardized_difference']:+.2f})" for r in ranking[:3]
            )
        )
    st = summ["statistics_complete_samples"]
    for key, label in (("tracking_error_final_max", "final tracking error"), ("relative_error_max", "max rel. error")):
        s = st[key]
        if s is not None:
            lines.append(f"  {label}: median {s['median']:.3e}, 95% {s['p95']:.3e}, max {s['max']:.3e}")
    exits = [p for p in summ["per_sample"] if p["status"] != "complete"]
    for p in exits[:5]:
        lines.append(
            f"  sample {p['index']}: {p['status']} at step {p['exit_step']} (t = {p['exit_time']:.6g} s): {p['reason']}"
        )
    stopped = summ["samples"] - c["complete"]  # per_sample holds the first records only
    if stopped > min(len(exits), 5):
        lines.append(f"  … and {stopped - min(len(exits), 5)} more (see sweep.csv)")
    loop = summ.get("loop") or {}
    if loop.get("kind") == "compiled":
        compile_s = summ["timings_seconds"].get("compile_loop")
        lines.append(
            f"  loop: compiled (Numba), {loop['samples_compiled']} samples"
            + (
                f", {loop['samples_rerun_numpy']} run by the NumPy loop (stopped or checked)"
                if loop["samples_rerun_numpy"]
                else ""
            )
            + ("" if compile_s is None else f"; compiled in {compile_s:.2f} s")
        )
    t = summ["timings_seconds"]
    lines.append(f"  time: build {t['verify_and_build']:.2f} s, closed loops {t['simulate']:.2f} s")
    files = ("sweep.json", "sweep.csv", "sweep.png") + (("failures.png",) if failures else ())
    lines.append("  wrote " + written(out, *files))
    return "\n".join(lines)
