"""Command line: ``flatdisc COMMAND``. Parses arguments and calls the library; each
subcommand lives in :mod:`flatdisc.commands`.

Exit codes: 0 success, 2 bad usage or bad input file, 3 a mathematical refusal.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import threading
import traceback
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NoReturn, TextIO

from . import __version__
from .errors import FlatdiscError, OutputError
from .examples_path import bundled_example

__all__ = ["bundled_example", "main"]

COMMANDS = ("check", "run", "plan", "derive", "analyze", "compare", "sweep", "export")


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors (a missing argument, a value its ``type=`` function of
    :mod:`flatdisc.commands.options` rejects) as one line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def _parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; for a command line naming a command (its first argument that is not an
    option), with that command's subparser alone: the other command modules (and what
    they import) are not loaded. Anything else (``--help``, a misspelt command) gets all."""
    parser = _Parser(prog="flatdisc", description="Flatness-preserving discretization of flat systems.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and numerical warnings")
    parser.add_argument("--version", action="version", version=f"flatdisc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    words = list(sys.argv[1:] if argv is None else argv)
    first = next((w for w in words if not w.startswith("-")), None)
    helping = first is not None and {"-h", "--help"} & set(words[: words.index(first)])
    wanted = (first,) if first in COMMANDS and not helping else COMMANDS
    for name in wanted:
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    return parser


def one_line(message: str) -> str:
    """A multi-line message (e.g. one line per failing component) joined into one line."""
    parts = [p.strip() for p in message.splitlines() if p.strip()]
    return "; ".join(parts)


class _StdoutError(OutputError):
    """Internal: standard output cannot be written (printed as an OutputError)."""


class _Stdout:
    """sys.stdout during a command: a failed write or flush (a full disk or ``/dev/full``,
    a closed descriptor) is an :class:`OutputError` (exit 2) instead of an OSError, so the
    command ends with one line on stderr. A vanished reader (BrokenPipeError) stays what it
    is: :func:`main` stops quietly then, as Unix tools do."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        return self._guard(self._stream.write, text)

    def flush(self) -> None:
        self._guard(self._stream.flush)

    def _guard(self, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except BrokenPipeError:
            raise
        except (OSError, ValueError) as exc:  # ValueError: I/O operation on a closed file
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise _StdoutError(f"cannot write to standard output: {reason}") from None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _discard_stdout(stream: TextIO) -> None:
    """Point the descriptor of ``stream`` at /dev/null, so that the interpreter's final
    flush of what is still buffered cannot fail a second time (and print a traceback)
    after the error line."""
    try:
        fd = stream.fileno()
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _error(exc: BaseException, debug: bool, kind: str, message: str, code: int) -> int:
    """Print the one error line (with ``--debug`` after the traceback) and return ``code``:
    ``--debug`` shows where an error came from, it does not change the exit code."""
    if debug:
        traceback.print_exception(exc)
    print(f"flatdisc: error: {kind}: {message}", file=sys.stderr)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; the exit code (0, 2 bad input, 3 a mathematical refusal, 130
    interrupted). Every failure is one line on stderr; ``--debug`` adds the traceback
    and NumPy's warnings, with the same exit code."""
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C while importing the commands or while parsing
        print("flatdisc: interrupted", file=sys.stderr)
        _interrupt_handled()
        return 130
    finally:
        _stop_progress_timers()


def _interrupt_handled() -> None:
    """Clear CPython's flag of an unhandled KeyboardInterrupt (see
    :func:`flatdisc_console.interrupt_handled`), else the exit status is -2, not 130."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0


def _stop_progress_timers() -> None:
    """Cancel the progress timers an interrupted command left pending: a late progress
    line written by a daemon thread while the interpreter shuts down can abort it."""
    from .io.progress import StderrProgress

    for thread in threading.enumerate():
        owner = getattr(getattr(thread, "function", None), "__self__", None)
        if isinstance(thread, threading.Timer) and isinstance(owner, StderrProgress):
            thread.cancel()
            thread.join(timeout=1.0)


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if debug:
        argv.remove("--debug")
    if argv[:1] == ["--version"]:
        # what argparse's version action prints, without building the parser: the
        # subcommands' modules load SymPy and SciPy (a second), the version needs nothing
        print(f"flatdisc {__version__}")
        return 0
    try:
        args = _parser(argv).parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad usage, 0 on --help
        return int(exc.code or 0)
    if sys.stdout is None:  # started with descriptor 1 closed (`flatdisc … >&-`)
        return _error(
            OutputError("standard output is closed"),
            False,
            "OutputError",
            "cannot write to standard output: it is closed",
            2,
        )
    stdout = sys.stdout
    sys.stdout = _Stdout(stdout)  # type: ignore[assignment]
    try:
        with warnings.catch_warnings():
            if not debug:
                # numerical warnings are noise on a terminal: every result is checked for
                # finiteness and a failure is reported as a typed error instead
                warnings.simplefilter("ignore", RuntimeWarning)
            code = args.func(args)
            sys.stdout.flush()  # a full disk is found here, not at the interpreter's exit
            return code
    except FlatdiscError as exc:
        kind = type(exc).__name__
        if isinstance(exc, _StdoutError):
            _discard_stdout(stdout)
            kind = "OutputError"
        return _error(exc, debug, kind, one_line(str(exc)), exc.exit_code)
    except MemoryError as exc:
        return _error(exc, debug, "MemoryError", "the problem is too large for this machine's memory", 2)
    except KeyboardInterrupt:
        print("flatdisc: interrupted", file=sys.stderr)
        _interrupt_handled()
        return 130
    except BrokenPipeError:
        # the reader (e.g. `| head`) went away: stop quietly, as Unix tools do
        _discard_stdout(stdout)
        return 0
    finally:
        if isinstance(sys.stdout, _Stdout):
            sys.stdout = stdout


if __name__ == "__main__":
    sys.exit(main())
