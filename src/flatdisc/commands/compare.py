"""`flatdisc compare CONFIG [--out DIR] [--json] [--markdown] [--levels N]`.

For a model with manifold states the table gains the manifold-defect columns and the
defect-growth tables (see :mod:`flatdisc.studies.compare`), and defect.png is written."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .. import api
from ..examples_path import bundled_example
from ..io.files import json_text
from ..io.limits import MAX_COMPARE_LEVELS
from .analyze import process_seconds
from .options import integer, output_folder, written


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="compare the flat schemes with Euler, RK4 (and Lie–Euler): order, flatness, tracking, cost, defect",
    )
    p.add_argument("config", type=Path, nargs="?", default=None, help="config file (default: the bundled seed example)")
    p.add_argument(
        "--out", type=output_folder, default="flatdisc-compare", help="output folder (default: ./flatdisc-compare)"
    )
    p.add_argument("--json", action="store_true", help="print compare.json on stdout")
    p.add_argument("--markdown", action="store_true", help="print the comparison as a Markdown table")
    p.add_argument(
        "--levels",
        type=integer(2, MAX_COMPARE_LEVELS),
        default=5,
        help="number of step sizes, halving from the config's h (default 5)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    result = api.compare(args.config if args.config is not None else bundled_example("seed"), levels=args.levels)
    result.seconds = process_seconds(t0)  # the whole command's, start-up included
    result.write(args.out)
    if args.json:
        sys.stdout.write(json_text(result.to_dict()))
    elif args.markdown:
        sys.stdout.write(result.markdown())
    else:
        sys.stdout.write(result.markdown())
        names = ("compare.json", "compare.csv", "convergence.png", "tracking.png")
        if result.defects:
            names += ("defect.png",)
        print(f"wrote {written(Path(args.out), *names)} ({result.seconds:.1f} s)")
    return 0
