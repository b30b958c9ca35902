"""Command line: ``flatdisc COMMAND``. Parses arguments and calls the library; each
subcommand lives in :mod:`flatdisc.commands`.

Exit codes: 0 success, 2 bad usage or bad input file, 3 a mathematical refusal.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Sequence
from typing import NoReturn

from . import __version__
from .errors import FlatdiscError
from .examples_path import bundled_example

__all__ = ["bundled_example", "main"]

COMMANDS = ("check", "run", "plan", "derive", "analyze", "compare", "sweep", "export")


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors (a missing argument, a value its ``type=`` function of
    :mod:`flatdisc.commands.options` rejects) as one line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="flatdisc", description="Flatness-preserving discretization of flat systems.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and numerical warnings")
    parser.add_argument("--version", action="version", version=f"flatdisc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    return parser


def one_line(message: str) -> str:
    """A multi-line message (e.g. one line per failing component) joined into one line."""
    parts = [p.strip() for p in message.splitlines() if p.strip()]
    return "; ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if debug:
        argv.remove("--debug")
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad usage, 0 on --help
        return int(exc.code or 0)
    try:
        with warnings.catch_warnings():
            if not debug:
                # numerical warnings are noise on a terminal: every result is checked for
                # finiteness and a failure is reported as a typed error instead
                warnings.simplefilter("ignore", RuntimeWarning)
            return args.func(args)
    except FlatdiscError as exc:
        if debug:
            raise
        print(f"flatdisc: error: {type(exc).__name__}: {one_line(str(exc))}", file=sys.stderr)
        return exc.exit_code
    except MemoryError:
        if debug:
            raise
        print("flatdisc: error: MemoryError: the problem is too large for this machine's memory", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flatdisc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader (e.g. `| head`) went away: stop quietly, as Unix tools do
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keeps interpreter shutdown from failing again
        return 0


if __name__ == "__main__":
    sys.exit(main())
