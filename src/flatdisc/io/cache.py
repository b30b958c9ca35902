"""The on-disk cache of what `flatdisc run` derives from a config before its loop: the
verified certificate's compiled numerics (Φ, DΦ, Φ⁻¹, ψ and the fused step as generated
source), A_h, B_h, K, the discrete references, the plant's generated vector field.

- **Where**: ``$FLATDISC_CACHE_DIR`` if set, else the platform's user cache directory
  (``$XDG_CACHE_HOME/flatdisc`` or ``~/.cache/flatdisc`` on Linux,
  ``~/Library/Caches/flatdisc`` on macOS, ``%LOCALAPPDATA%\\flatdisc\\Cache`` on Windows).
- **Key**: SHA-256 of the config file's bytes and name, flatdisc's version and the size and
  modification time of each of its source files (an edited or reinstalled flatdisc with the
  same version number is another flatdisc), Python's version, and those of NumPy, SciPy and
  SymPy (:func:`cache_key`): another version, or one changed byte of the config, is another
  entry; the old one is never read again and is pruned.
- **Entry**: one file ``run-<key>.json``: a header line (format, key, SHA-256 of the
  payload) and the payload, JSON of data and generated source (:mod:`.codec`), never
  pickled objects. Written atomically (a temporary file renamed into place); an entry that
  does not parse, whose checksum or key does not match, or that cannot be decoded is
  ignored (and replaced by the next miss), never trusted.
- At most :data:`MAX_ENTRIES` entries are kept (the least recently used go first).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

from .codec import Decoder, Encoder

CACHE_ENV = "FLATDISC_CACHE_DIR"
FORMAT = 1
MAX_ENTRIES = 256
_DEPENDENCIES = ("numpy", "scipy", "sympy")


def cache_dir() -> Path:
    """The cache directory (not created here)."""
    env = os.environ.get(CACHE_ENV, "").strip()
    if env:
        return Path(env).expanduser()
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
        return Path(base) / "flatdisc" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "flatdisc"
    base = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(base) if base else Path.home() / ".cache") / "flatdisc"


def _version(name: str) -> str:
    """The installed version of ``name``: its ``__version__`` when it is imported, else
    the name of its ``.dist-info`` folder (SymPy is not imported for this), else
    ``importlib.metadata``'s answer."""
    module = sys.modules.get(name)
    if isinstance(getattr(module, "__version__", None), str):
        return module.__version__
    try:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin:
            site = Path(spec.origin).resolve().parent.parent
            found = sorted(p.name for p in site.glob(f"{name}-*.dist-info"))
            if len(found) == 1:
                return found[0][len(name) + 1 : -len(".dist-info")]
    except (ImportError, ValueError, OSError):
        pass
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


def source_stamp(package: Path) -> str:
    """SHA-256 of the relative path, size and modification time (ns) of every ``.py`` file
    under ``package`` (a stat per file, no reading)."""
    h = hashlib.sha256()
    stack = [package]
    files: list[tuple[str, int, int]] = []
    while stack:
        folder = stack.pop()
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for e in entries:
            if e.is_dir(follow_symlinks=False) and e.name != "__pycache__":
                stack.append(Path(e.path))
            elif e.name.endswith(".py"):
                st = e.stat()
                files.append((os.path.relpath(e.path, package), st.st_size, st.st_mtime_ns))
    for rel, size, mtime in sorted(files):
        h.update(f"{rel}\0{size}\0{mtime}\0".encode())
    return h.hexdigest()


def cache_key(kind: str, content: bytes, name: str, version: str) -> str:
    """The hex SHA-256 of ``kind`` (what is cached), the config's bytes and file name
    (a config without ``name`` is named after its file), flatdisc's ``version`` and
    :func:`source_stamp` of its package, and the versions of Python, NumPy, SciPy and SymPy."""
    h = hashlib.sha256()
    parts = [
        f"flatdisc-cache/{FORMAT}",
        kind,
        name,
        version,
        source_stamp(Path(__file__).resolve().parent.parent),
        sys.implementation.name,
        ".".join(map(str, sys.version_info[:3])),
        *(f"{d}={_version(d)}" for d in _DEPENDENCIES),
    ]
    for p in parts:
        h.update(p.encode("utf-8") + b"\0")
    h.update(content)
    return h.hexdigest()


def entry_path(kind: str, key: str, directory: Path | None = None) -> Path:
    """Where the entry of ``key`` is (or would be) stored."""
    return (directory or cache_dir()) / f"{kind}-{key}.json"


def load_entry(kind: str, key: str, directory: Path | None = None) -> Any | None:
    """The cached value of ``key``, or None where there is no entry or it is unusable
    (unreadable, corrupt, another key or format, or not decodable)."""
    path = entry_path(kind, key, directory)
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    try:
        header_line, _, payload = raw.partition(b"\n")
        header = json.loads(header_line)
        if (
            header.get("format") != FORMAT
            or header.get("key") != key
            or header.get("sha256") != hashlib.sha256(payload).hexdigest()
        ):
            return None
        data = json.loads(payload)
        value = Decoder(data["sources"]).decode(data["value"])
    except Exception:  # noqa: BLE001 - a corrupt entry of any kind is a miss, never an error
        return None
    try:
        os.utime(path)  # recently used: pruned last
    except OSError:
        pass
    return value


def store_entry(kind: str, key: str, value: Any, directory: Path | None = None) -> Path:
    """Write ``value`` as the entry of ``key`` (atomically) and prune old entries; the
    entry's path. Raises :class:`~.codec.NotCacheable` for a value the codec cannot store
    and OSError where the directory cannot be written (nothing is left behind)."""
    enc = Encoder()
    encoded = enc.encode(value, "value")
    payload = json.dumps({"value": encoded, "sources": enc.sources}, separators=(",", ":")).encode("utf-8")
    header = json.dumps({"format": FORMAT, "key": key, "sha256": hashlib.sha256(payload).hexdigest()})
    directory = directory or cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    path = entry_path(kind, key, directory)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(header.encode("utf-8") + b"\n" + payload)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    prune(directory)
    return path


def prune(directory: Path, keep: int = MAX_ENTRIES) -> None:
    """Remove all but the ``keep`` most recently used entries (and stale temporary files)."""
    try:
        entries = [p for p in directory.iterdir() if p.suffix == ".json" and not p.name.startswith(".")]
    except OSError:
        return
    if len(entries) <= keep:
        return
    entries.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for p in entries[keep:]:
        p.unlink(missing_ok=True)
