"""`flatdisc compare CONFIG [--out DIR] [--json] [--markdown] [--levels N]`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..config import load
from ..examples_path import bundled_example
from ..io.files import json_text
from ..io.progress import Progress, StderrProgress
from ..studies.compare import compare, total_ticks
from ..studies.comparison import markdown_table, write_comparison
from ..studies.experiment import prepare
from ..studies.verdicts import scheme_verdicts
from .analyze import process_seconds
from .options import integer, output_folder


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="compare the flat schemes with Euler and RK4: order, flatness, tracking, cost")
    p.add_argument("config", type=Path, nargs="?", default=None, help="config file (default: the bundled seed example)")
    p.add_argument(
        "--out", type=output_folder, default="flatdisc-compare", help="output folder (default: ./flatdisc-compare)"
    )
    p.add_argument("--json", action="store_true", help="print compare.json on stdout")
    p.add_argument("--markdown", action="store_true", help="print the comparison as a Markdown table")
    p.add_argument(
        "--levels", type=integer(2, 10), default=5, help="number of step sizes, halving from the config's h (default 5)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sympy as sp

    t0 = time.perf_counter()
    problem = load(args.config if args.config is not None else bundled_example("seed"))
    with StderrProgress("compare") as lines:  # closed: no late line from its timer
        lines("verifying the certificate and building the models")
        vc, model, _, _ = prepare(problem, allow_unstable=True)
        verdicts = scheme_verdicts(problem, vc, progress=lines)
        bar = Progress(total_ticks(args.levels, True), "compare")
        say = StderrProgress("compare", delay=float("inf")) if bar.enabled else lines  # the bar instead of lines
        if bar.enabled:
            verdicts = scheme_verdicts(problem, vc, progress=say)
        try:
            results = compare(problem, vc, model, levels=args.levels, verdicts=verdicts, progress=bar, say=say)
        finally:
            bar.close()
    meta = {
        "h": problem.h,
        "levels": args.levels,
        "horizon": problem.simulation.horizon,
        "seconds": process_seconds(t0),  # the whole command's, start-up included
    }
    flat_names = [sp.latex(e) for e in vc.flat_outputs]
    data = write_comparison(args.out, problem.name, results, meta, flat_names)
    if args.json:
        sys.stdout.write(json_text(data))
    elif args.markdown:
        sys.stdout.write(markdown_table(results))
    else:
        sys.stdout.write(markdown_table(results))
        print(f"wrote {args.out}/compare.json, compare.csv, convergence.png, tracking.png ({meta['seconds']:.1f} s)")
    return 0
