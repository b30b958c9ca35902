"""Atomic file output: a single file and a *set* of files.

**One file** (:func:`atomic_write_bytes`, e.g. ``derive --write``): written to a temporary
file in the same folder, flushed to disk and renamed over the target, so a reader sees the
complete old file or the complete new one, never half a file.

**A set of files** (:func:`write_files`: the outputs of ``run``, ``compare``, ``sweep``,
``plan`` and ``export``): the files belong together (a trajectory.csv and the summary.json
of the same run, a .h and the .c of the same model), so the set is replaced as a whole.
The method is a *staging folder swapped into place*:

1. the files are written into a new hidden folder ``.<out>.flatdisc-<pid>-<random>`` beside
   the output folder (same parent, so the same file system), each flushed to disk; the
   other entries of the output folder (files of other commands, the user's files) are
   hard-linked into it (subfolders are moved in at the swap);
2. when the output folder does not exist, the staging folder is renamed to it; when it
   exists, the two are exchanged in one atomic ``renameat2(RENAME_EXCHANGE)`` (Linux),
   entries created in the old folder meanwhile are moved over, and the old folder, now at
   the staging name, is deleted.

So after a SIGINT or a SIGKILL at any moment the output folder holds the complete previous
set or the complete new one. Ctrl-C (SIGINT) during the writing deletes the staging folder
(nothing is left behind) and is re-raised; during the swap itself it is held back until
the swap is done. A staging folder left by a killed process (SIGKILL) is deleted by the
next write into the same folder (only if it holds no subfolder). Where the swap is not
possible (not Linux, the output folder is the current folder or holds it, is owned by
another user, is a mount point or holds more than :data:`MAX_SWAPPED_ENTRIES` entries, its
parent is not writable, a file system without hard links or ``RENAME_EXCHANGE``) the files are
renamed into place one by one from a staging folder inside the output folder: each file is
still atomic, the set is not.

**Targets** are regular files: an output path that exists and is a symbolic link, a
folder, a device node, a FIFO or a socket is an :class:`OutputError` (exit 2), never
replaced and never written through (replacing ``/dev/null`` or a symlink's target by
accident is worse than a clear refusal; write to a regular file and copy).
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import io
import json
import math
import os
import re
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OutputError

_KINDS = (
    (stat.S_ISLNK, "a symbolic link"),
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def require_regular_target(path: Path) -> None:
    """An :class:`OutputError` when ``path`` exists and is not a regular file (see the
    module docstring: symlinks, folders, devices, FIFOs and sockets are refused)."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    if stat.S_ISREG(mode):
        return
    kind = next((k for test, k in _KINDS if test(mode)), "not a regular file")
    raise OutputError(
        f"cannot write {path}: it is {kind}; flatdisc writes only regular files (it replaces none of these)"
    )


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _new_file_mode() -> int:
    """The permissions of an ordinary new file (mkstemp and mkdtemp create 0600/0700)."""
    return 0o666 & ~_umask()


#: the content of a streamed output file: a function giving its pieces (str as UTF-8, or
#: bytes) afresh at each call, written one by one so the file is never whole in memory
Stream = Callable[[], Iterable[str | bytes]]


def _write_synced(path: str | Path, data: bytes | Stream, mode: int) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as fh:
        if callable(data):
            for piece in data():
                fh.write(piece.encode("utf-8") if isinstance(piece, str) else piece)
        else:
            fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.chmod(path, mode)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename; an :class:`OutputError`
    (exit 2) when the place cannot be written or ``path`` is not a regular file."""
    path = Path(path)
    require_regular_target(path)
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
        os.chmod(tmp, _new_file_mode())
        require_regular_target(path)  # the place may have changed meanwhile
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


# --- sets of files ---------------------------------------------------------------------

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2() -> Any:
    """glibc's renameat2, or None (not Linux, an old C library)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = (ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint)
    fn.restype = ctypes.c_int
    return fn


def _exchange(a: Path, b: Path) -> bool:
    """Swap the paths ``a`` and ``b`` atomically; False where the system cannot."""
    fn = _renameat2()
    if fn is None:
        return False
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (38, 22, 95, 18, 16):  # ENOSYS, EINVAL, EOPNOTSUPP, EXDEV, EBUSY: not here
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def _interrupt_held() -> Iterator[None]:
    """Hold a SIGINT back (in the main thread) until the block is done, then raise it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if got and old is not signal.SIG_IGN:
            if callable(old):
                old(signal.SIGINT, None)
            raise KeyboardInterrupt


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def _remove_stale_stages(parent: Path, name: str) -> None:
    """Delete staging folders of ``name`` left by killed processes (no subfolder inside)."""
    pattern = re.compile(rf"\.{re.escape(name)}\.flatdisc-(\d+)-")
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return
    for entry in entries:
        m = pattern.match(entry.name)
        if not m or not entry.is_dir(follow_symlinks=False) or _alive(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            if not any(e.is_dir(follow_symlinks=False) for e in os.scandir(entry.path)):
                shutil.rmtree(entry.path)


#: a folder with more entries is not swapped (the hard links would cost more than the set's consistency is worth)
MAX_SWAPPED_ENTRIES = 1000


def _swap_possible(out: Path) -> bool:
    """Whether the output folder may be swapped: not the current folder nor above it,
    owned by this user (a swap would change the owner), not a mount point, at most
    :data:`MAX_SWAPPED_ENTRIES` entries (a home folder used as ``--out`` is written one
    file at a time instead)."""
    try:
        cwd = Path.cwd().resolve()
    except OSError:
        return False
    if cwd == out or out in cwd.parents:
        return False
    try:
        st = os.stat(out)
    except FileNotFoundError:
        return True
    except OSError:
        return False
    try:
        if st.st_uid != os.geteuid() or st.st_dev != os.stat(out.parent).st_dev:
            return False
        with os.scandir(out) as entries:
            return sum(1 for _ in zip(entries, range(MAX_SWAPPED_ENTRIES + 1))) <= MAX_SWAPPED_ENTRIES
    except (OSError, AttributeError):
        return False


def write_files(out_dir: Path, files: Mapping[str, str | bytes | Stream]) -> list[Path]:
    """Write already rendered output files (text as UTF-8) into ``out_dir`` as one set:
    afterwards, and after an interruption at any moment, ``out_dir`` holds all the old
    files or all the new ones (see the module docstring); their paths. A file given as a
    :data:`Stream` is written piece by piece into the staging folder (called again if the
    set falls back to the one-by-one writing)."""
    given = Path(out_dir)
    names = list(files)
    for name in names:
        if Path(name).name != name or name in (".", ".."):
            raise OutputError(f"cannot write {name!r}: not a plain file name")
    try:
        if given.is_symlink() or given.exists():
            if not given.is_dir():
                raise OutputError(f"cannot write into {given}: not a folder")
            out = given.resolve()
        else:
            out = Path(os.path.abspath(given))
        for name in names:
            require_regular_target(out / name)
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write into {given}: {exc.strerror or exc}") from None
    data = {n: (c.encode("utf-8") if isinstance(c, str) else c if callable(c) else bytes(c)) for n, c in files.items()}
    _remove_stale_stages(out.parent, out.name)
    swap = _swap_possible(out)
    stage: str | None = None
    try:
        try:
            stage = tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.flatdisc-{os.getpid()}-")
        except OSError:
            swap = False
        if swap and stage is not None:
            try:
                return _write_swapped(Path(stage), out, given, data)
            except _NoSwap:
                pass  # a file system without hard links or exchange: one by one below
        return _write_one_by_one(out, given, data)
    except OSError as exc:
        raise OutputError(f"cannot write into {given}: {exc.strerror or exc}") from None
    finally:
        if stage is not None:
            with contextlib.suppress(OSError):
                shutil.rmtree(stage)


class _NoSwap(Exception):
    """Internal: the staging folder cannot be swapped in; write the files one by one."""


def _write_swapped(stage: Path, out: Path, given: Path, data: Mapping[str, bytes | Stream]) -> list[Path]:
    mode = _new_file_mode()
    for name, content in data.items():
        _write_synced(stage / name, content, mode)
    exists = out.is_dir()
    extras: list[os.DirEntry[str]] = []
    if exists:
        os.chmod(stage, stat.S_IMODE(os.stat(out).st_mode))
        for entry in os.scandir(out):
            if entry.name in data:
                continue
            if entry.is_dir(follow_symlinks=False):
                extras.append(entry)
                continue
            try:
                os.link(entry.path, stage / entry.name, follow_symlinks=False)
            except OSError:
                raise _NoSwap from None
    else:
        os.chmod(stage, 0o777 & ~_umask())
    _fsync_dir(stage)
    with _interrupt_held():
        if not exists:
            os.rename(stage, out)  # stage is gone: the finally of write_files finds nothing
        else:
            moved = []
            try:
                for entry in extras:  # subfolders (of other commands, of the user) go along
                    os.rename(entry.path, stage / entry.name)
                    moved.append(entry.name)
                if not _exchange(stage, out):
                    raise _NoSwap
            except BaseException:
                for name in moved:
                    os.rename(stage / name, out / name)
                raise
            # entries another process created in the old folder since the links were made
            for entry in os.scandir(stage):
                if entry.name not in data and not os.path.lexists(out / entry.name):
                    with contextlib.suppress(OSError):
                        os.rename(entry.path, out / entry.name)
        _fsync_dir(out.parent)
    return [given / name for name in data]


def _write_one_by_one(out: Path, given: Path, data: Mapping[str, bytes | Stream]) -> list[Path]:
    """The fallback: a staging folder inside ``out``, then one rename per file."""
    out.mkdir(parents=True, exist_ok=True)
    inner = Path(tempfile.mkdtemp(dir=out, prefix=f".flatdisc-{os.getpid()}-"))
    try:
        mode = _new_file_mode()
        for name, content in data.items():
            _write_synced(inner / name, content, mode)
        with _interrupt_held():
            for name in data:
                require_regular_target(out / name)
                os.replace(inner / name, out / name)
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(inner)
    return [given / name for name in data]


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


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
