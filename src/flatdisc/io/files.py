"""Atomic file output: each file is written to a temporary file in the same folder and
renamed into place, so an interrupted run never leaves half a file."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OutputError


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename; an :class:`OutputError`
    (exit 2) when the place cannot be written."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates 0600; give the file the permissions of an ordinary new file
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def write_files(out_dir: Path, files: Mapping[str, str | bytes]) -> list[Path]:
    """Write already rendered output files into ``out_dir``, each atomically, in the order
    given (text as UTF-8); their paths."""
    out = []
    for name, content in files.items():
        path = Path(out_dir) / name
        atomic_write_bytes(path, content.encode("utf-8") if isinstance(content, str) else content)
        out.append(path)
    return out


def finite_json(value: Any) -> Any:
    """A JSON-ready copy with NumPy types converted; a non-finite float is an error here,
    because flatdisc never writes NaN or inf."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite_json(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        if not math.isfinite(f):
            raise OutputError("refusing to write a non-finite number")
        return f
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def json_text(obj: Any) -> str:
    return json.dumps(finite_json(obj), indent=2) + "\n"


def csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(
            ["" if c is None else (repr(float(c)) if isinstance(c, (float, np.floating)) else c) for c in row]
        )
    return buf.getvalue()
