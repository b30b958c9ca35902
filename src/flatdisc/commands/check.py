"""`flatdisc check CONFIG [--json]`."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TextIO

from ..certificate.verify import verify
from ..config import load
from ..studies.report import check_report, format_check


class StatusLines:
    """Progress lines on stderr for a verification that takes a while: silent for the
    first ``delay`` seconds, then one line per step with the elapsed time."""

    def __init__(self, label: str, *, delay: float = 2.0, stream: TextIO | None = None) -> None:
        self.label = label
        self.delay = delay
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.perf_counter()

    def __call__(self, line: str) -> None:
        elapsed = time.perf_counter() - self.start
        if elapsed >= self.delay:
            self.stream.write(f"{self.label}: {line} [{elapsed:.1f} s]\n")
            self.stream.flush()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="verify a certificate and print A, B, chains, flat outputs, chart boundary")
    p.add_argument("config", type=Path)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    lines = StatusLines(f"flatdisc check {args.config.name}")
    problem = load(args.config)
    lines("loaded")
    vc = verify(problem.system, problem.certificate, progress=lines)
    lines(f"verified ({vc.method}); building the report")
    report = check_report(problem, vc)
    print(json.dumps(report, indent=2) if args.json else format_check(report))
    return 0
