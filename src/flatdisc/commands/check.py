"""`flatdisc check CONFIG [--json]`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .. import api
from ..api._common import StatusLines

__all__ = ["StatusLines", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="verify a certificate and print A, B, chains, flat outputs, chart boundary")
    p.add_argument("config", type=Path)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = api.check(args.config, progress=StatusLines(f"flatdisc check {args.config.name}"))
    print(json.dumps(result.to_dict(), indent=2) if args.json else result.text())
    return 0
