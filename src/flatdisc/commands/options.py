"""argparse ``type=`` functions: every command-line value is checked while the arguments
are parsed, before any computation starts.

A rejected value is an :class:`argparse.ArgumentTypeError`; the parser of
:mod:`flatdisc.cli` prints it as one line ``flatdisc COMMAND: error: argument --flag: …``
and exits with code 2 (bad usage), like every other usage error.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from ..errors import OutputError
from ..io.files import require_regular_target


def integer(minimum: int | None = None, maximum: int | None = None) -> Callable[[str], int]:
    """A type function for an integer in [minimum, maximum] (either bound may be open)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = _integral(text)
            if value is None:
                raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"must be an integer {_range(minimum, maximum)}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def real(minimum: float | None = None) -> Callable[[str], float]:
    """A type function for a finite real number ≥ minimum (no bound when None)."""

    def parse(text: str) -> float:
        from ..config.reader import real_text  # the config reader: not at start-up

        try:
            value = real_text(text)
        except ValueError as exc:
            if "double" in str(exc):  # 1e-400 underflows to 0, 1e400 overflows: not what was typed
                raise argparse.ArgumentTypeError(str(exc)) from None
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or (minimum is not None and value < minimum):
            bound = "" if minimum is None else f" ≥ {minimum:g}"
            raise argparse.ArgumentTypeError(f"must be a finite number{bound}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def output_folder(text: str) -> Path:
    """A folder that exists and is writable, or that can be created (its nearest existing
    ancestor is a writable folder). Checked before the command computes anything; the
    final writes still report an :class:`~flatdisc.errors.OutputError` if the place
    changed meanwhile."""
    path = Path(text)
    _require_writable_place(path)
    return path


def output_file(text: str) -> Path:
    """A file that can be written: an existing writable regular file, or a new name in a
    folder that exists or can be created. A symbolic link, a folder, a device node, a FIFO
    or a socket is refused (flatdisc replaces only regular files: see
    :mod:`flatdisc.io.files`)."""
    path = Path(text)
    if path.is_dir() and not path.is_symlink():
        raise argparse.ArgumentTypeError(f"cannot write {path}: it is a folder")
    try:
        require_regular_target(path)
    except OutputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if path.exists():
        if not os.access(path, os.W_OK):
            raise argparse.ArgumentTypeError(f"cannot write {path}: permission denied")
        return path
    _require_writable_place(path.parent)
    return path


def _require_writable_place(path: Path) -> None:
    if path.exists():
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"cannot write {path}: not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"cannot write {path}: permission denied")
        return
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {path}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write {path}: permission denied in {ancestor}")


def _range(minimum: int | None, maximum: int | None) -> str:
    if minimum is not None and maximum is not None:
        return f"from {minimum} to {maximum}"
    return f"≥ {minimum}" if minimum is not None else f"≤ {maximum}"


def _integral(text: str) -> int | None:
    """An integer written as a float (``1e5``, ``2.0e3``) when it is one exactly, else None."""
    try:
        value = float(text)
    except ValueError:
        return None
    if not math.isfinite(value) or value != int(value) or abs(value) > 2**53:
        return None
    return int(value)


def written(out: Path, *names: str) -> str:
    """The files of ``names`` that exist in ``out`` after a write (a figure that could not be
    drawn is not listed), as one comma-separated list of paths."""
    return ", ".join(str(out / n) for n in names if (out / n).exists())
