"""`flatdisc analyze CONFIG [--scheme euler|rk4|flat|lie-euler] [--system original|extended] [--json]`."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from .. import api
from ..io.progress import StderrProgress
from .options import integer


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyze",
        help="decide difference (forward) flatness of a discrete system or of a discretization of a continuous one",
    )
    p.add_argument("config", type=Path)
    p.add_argument(
        "--scheme",
        choices=("euler", "rk4", "flat", "lie-euler"),
        default=None,
        help="discretize a continuous config with this scheme first (default: flat; for a model with manifold "
        "states all of flat, lie-euler, euler, rk4, in a local chart where the scheme keeps the manifold)",
    )
    p.add_argument(
        "--system",
        choices=("original", "extended"),
        default=None,
        help="for euler/rk4: discretize x' = f(x, u) (original) or ξ' = F(ξ, v) of the certificate (extended, default)",
    )
    p.add_argument("--seed", type=integer(0), default=0, help="seed of the random points of the generic-rank decisions")
    p.add_argument(
        "--candidate",
        action="append",
        default=None,
        metavar="EXPR",
        help="a component of a candidate flat output to check (repeat once per input)",
    )
    p.add_argument(
        "--precision", type=integer(16, 200), default=None, help="decimal digits of the arithmetic (default: adaptive)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def process_seconds(fallback_start: float) -> float:
    """Wall seconds since this process started (interpreter start-up and imports
    included), from /proc where there is one; else since ``fallback_start`` (perf_counter)."""
    try:
        import os

        with open("/proc/self/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        with open("/proc/uptime", encoding="ascii") as fh:
            uptime = float(fh.read().split()[0])
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")
        elapsed = uptime - started
        if elapsed >= 0:
            return elapsed
    except (OSError, ValueError, IndexError):
        pass
    return time.perf_counter() - fallback_start


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()

    with StderrProgress("analyze") as say:  # closed: no late line from its timer
        result = api.analyze(
            args.config,
            scheme=args.scheme,
            system=args.system,
            seed=args.seed,
            candidate=args.candidate,
            precision=args.precision,
            progress=say,
        )
    report = result.to_dict()
    report["seconds"] = round(process_seconds(t0), 4)  # the whole command's, start-up included
    print(json.dumps(report, indent=2, ensure_ascii=False) if args.json else result.text())
    return 0
