"""Reading TOML config and data files: bounded, UTF-8, located ConfigErrors; typed
access to tables (:class:`Reader`), symbol declarations and the ``name``/``[parameters]``
header shared by continuous configs and ``[discrete_system]`` files."""

from __future__ import annotations

import math
import stat
import sys
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import sympy as sp

from ..errors import ConfigError
from ..model.expressions import name_problem, parse_expression


def finite_number(value: Any) -> bool:
    """Whether ``value`` is an int or float (not a bool) with a finite double: an integer
    beyond ±1.8e308 is not (``float()`` of it would raise OverflowError)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if isinstance(value, int):
        return abs(value) <= sys.float_info.max
    return math.isfinite(value)


def _short(value: Any) -> str:
    """``repr(value)``, cut to 80 characters (a 400-digit integer is not repeated)."""
    text = repr(value) if not isinstance(value, int) or abs(value) < 10**60 else "a huge integer"
    return text if len(text) <= 80 else text[:77] + "..."


class Reader:
    """Typed access to a TOML table with located error messages."""

    def __init__(self, source: str, data: Mapping[str, Any], section: str = "") -> None:
        self.source, self.data, self.section = source, data, section

    def where(self, key: str, index: int | None = None) -> str:
        sec = f"[{self.section}] " if self.section else ""
        idx = f"[{index}]" if index is not None else ""
        return f"{self.source}: {sec}{key}{idx}"

    def table(self, key: str, *, required: bool = True) -> Reader | None:
        value = self.data.get(key)
        if value is None:
            if required:
                raise ConfigError(f"{self.source}: missing section [{key}]")
            return None
        if not isinstance(value, Mapping):
            raise ConfigError(f"{self.where(key)}: expected a table")
        name = f"{self.section}.{key}" if self.section else key
        return Reader(self.source, value, name)

    def only(self, *allowed: str) -> None:
        """A ConfigError for a key this table does not define (a typo would be ignored)."""
        unknown = sorted(set(self.data) - set(allowed))
        if unknown:
            kind = "section" if isinstance(self.data[unknown[0]], Mapping) and not self.section else "key"
            raise ConfigError(f"{self.where(unknown[0])}: unknown {kind} (allowed: {', '.join(allowed)})")

    def get(self, key: str, default: Any = ...) -> Any:
        if key not in self.data:
            if default is ...:
                raise ConfigError(f"{self.where(key)}: missing key")
            return default
        return self.data[key]

    def str_list(self, key: str, *, required: bool = True, length: int | None = None) -> list[str]:
        value = self.get(key, ... if required else None)
        if value is None:
            return []
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{self.where(key)}: expected a list of strings")
        if length is not None and len(value) != length:
            raise ConfigError(f"{self.where(key)}: has {len(value)} entries, expected {length}")
        return value

    def exprs(self, key: str, symbols: Mapping[str, sp.Symbol], *, length: int | None = None, required: bool = True):
        value = self.get(key, ... if required else None)
        if value is None:
            return None
        if not isinstance(value, list):
            raise ConfigError(f"{self.where(key)}: expected a list of expressions")
        if length is not None and len(value) != length:
            raise ConfigError(f"{self.where(key)}: has {len(value)} entries, expected {length}")
        return tuple(parse_expression(v, symbols, where=self.where(key, i)) for i, v in enumerate(value))

    def number(self, key: str, default: Any = ..., *, positive: bool = False, nonneg: bool = False) -> float:
        value = self.get(key, default)
        if not finite_number(value):
            raise ConfigError(f"{self.where(key)}: expected a finite number, got {_short(value)}")
        if positive and value <= 0:
            raise ConfigError(f"{self.where(key)}: must be positive, got {value}")
        if nonneg and value < 0:
            raise ConfigError(f"{self.where(key)}: must be non-negative, got {value}")
        return float(value)

    def numbers(self, key: str, *, length: int | None = None, default: Any = ...) -> tuple[float, ...]:
        value = self.get(key, default)
        if value is None:
            return None  # type: ignore[return-value]
        if not isinstance(value, list) or not all(finite_number(v) for v in value):
            raise ConfigError(f"{self.where(key)}: expected a list of finite numbers, got {_short(value)}")
        if length is not None and len(value) != length:
            raise ConfigError(f"{self.where(key)}: has {len(value)} entries, expected {length}")
        return tuple(float(v) for v in value)

    def matrix(self, key: str, value: Any = ..., *, shape: tuple[int | None, int | None] = (None, None)):
        if value is ...:
            value = self.get(key)
        rows, cols = shape
        ok = isinstance(value, list) and value and all(isinstance(r, list) for r in value)
        if ok:
            widths = {len(r) for r in value}
            ok = len(widths) == 1 and all(finite_number(x) for r in value for x in r)
        if not ok:
            raise ConfigError(f"{self.where(key)}: expected a matrix (list of equally long lists of numbers)")
        if (rows is not None and len(value) != rows) or (cols is not None and len(value[0]) != cols):
            raise ConfigError(
                f"{self.where(key)}: has shape {len(value)}×{len(value[0])}, expected {rows or '?'}×{cols or '?'}"
            )
        return tuple(tuple(float(x) for x in r) for r in value)


def declare(
    reader: Reader, key: str, names: list[str], taken: dict[str, sp.Symbol], **assumptions
) -> tuple[sp.Symbol, ...]:
    out = []
    for i, name in enumerate(names):
        problem = name_problem(name)  # ASCII identifiers only; no keyword, function or constant
        if problem:
            raise ConfigError(f"{reader.where(key, i)}: {problem}")
        if name in taken:
            raise ConfigError(f"{reader.where(key, i)}: symbol '{name}' is declared twice")
        sym = sp.Symbol(name, **(assumptions or {"real": True}))
        taken[name] = sym
        out.append(sym)
    return tuple(out)


def declare_states_inputs(
    tab: Reader, taken: dict[str, sp.Symbol]
) -> tuple[tuple[sp.Symbol, ...], tuple[sp.Symbol, ...]]:
    """The ``states`` and ``inputs`` of a system table declared as real symbols; a
    ConfigError unless there is at least one of each."""
    x = declare(tab, "states", tab.str_list("states"), taken)
    u = declare(tab, "inputs", tab.str_list("inputs"), taken)
    if not x or not u:
        raise ConfigError(f"{tab.source}: [{tab.section}] needs at least one state and one input")
    return x, u


def read_toml(path: str | Path) -> tuple[dict[str, Any], str]:
    """(parsed data, file name) of a TOML file, with located ConfigErrors."""
    return tomllib_loads(read_text(path), Path(path).name), Path(path).name


MAX_FILE_BYTES = 4_000_000  # a config or data file larger than this is not one of ours


def read_text(path: str | Path, *, what: str = "config file") -> str:
    """The UTF-8 text of a regular file of reasonable size, or a located ConfigError
    (never a hang on /dev/zero or a pipe, never a decode traceback)."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{path}: not a regular file (a {what} is expected)")
    if st.st_size > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: {st.st_size} bytes is too large for a {what}")
    try:
        with path.open("rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: too large for a {what}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file (a {what} is expected)") from None


#: the largest magnitude a number read from a file or the command line may have: every
#: value becomes a double, whose range ends at 1.797…e308
FLOAT_MAX = sys.float_info.max


class _Inexact:
    """What :func:`_parse_float` returns for a literal whose double is 0 or ±inf although
    its text is a nonzero finite number (``1e-400``, ``1e400``): reported with its key."""

    def __init__(self, text: str, why: str) -> None:
        self.text, self.why = text, why


def real_text(text: str) -> float:
    """The double of a decimal literal, or a ValueError when rounding changes its kind:
    a nonzero finite number (``1e-400``, ``1e400``, 1 followed by 400 zeros) whose double
    underflows to 0 or overflows to ±inf. ``inf``, ``nan`` and exact zeros (``0e-999``)
    pass through unchanged (the callers refuse non-finite values where they must)."""
    value = float(text)
    digits = text.strip().lower().replace("_", "")
    mantissa = digits.split("e")[0]
    shown = text.strip() if len(text.strip()) <= 40 else f"{text.strip()[:20]}… ({len(text.strip())} characters)"
    if value == 0.0 and any(c in "123456789" for c in mantissa):
        raise ValueError(f"{shown} underflows to 0 in double precision (the smallest double is 4.9e-324)")
    if math.isinf(value) and "inf" not in digits:
        raise ValueError(f"{shown} overflows a double (the largest is {FLOAT_MAX:.4g})")
    return value


def _parse_float(text: str) -> float | _Inexact:
    try:
        return real_text(text)
    except ValueError as exc:
        return _Inexact(text, str(exc))


def _where(source: str, path: list[str | int]) -> str:
    """``file: [section.sub] key[i][j]`` for the location ``path`` in parsed TOML."""
    names = [str(p) for p in path if isinstance(p, str)]
    index = "".join(f"[{p}]" for p in path if isinstance(p, int))
    if not names:
        return source
    section = ".".join(names[:-1])
    return f"{source}: " + (f"[{section}] " if section else "") + names[-1] + index


def check_numbers(value: Any, source: str, path: list[str | int]) -> None:
    """Every number of parsed TOML is one a double represents: an integer beyond ±1.8e308
    or a float literal that rounds to 0 or ±inf (an :class:`_Inexact`) is a ConfigError
    naming its key."""
    if isinstance(value, dict):
        for key, item in value.items():
            check_numbers(item, source, [*path, key])
    elif isinstance(value, list):
        for i, item in enumerate(value):
            check_numbers(item, source, [*path, i])
    elif isinstance(value, _Inexact):
        raise ConfigError(f"{_where(source, path)}: {value.why}")
    elif isinstance(value, int) and not isinstance(value, bool) and abs(value) > FLOAT_MAX:
        digits = int(value.bit_length() * math.log10(2)) + 1
        raise ConfigError(
            f"{_where(source, path)}: an integer of about {digits} digits is beyond the range of a double "
            f"(at most {FLOAT_MAX:.4g} in magnitude)"
        )


def tomllib_loads(text: str, source: str) -> dict[str, Any]:
    """Parsed TOML with a located ConfigError; a leading UTF-8 byte order mark is skipped,
    and every number is checked by :func:`check_numbers` (no key sees an integer a
    double cannot hold, or a literal that silently became 0 or inf)."""
    text = text.removeprefix("\ufeff")
    try:
        data = tomllib.loads(text, parse_float=_parse_float)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None
    except ValueError as exc:  # an integer literal of more than 4300 digits (int() refuses it)
        raise ConfigError(f"{source}: invalid TOML: {exc}".split(";")[0]) from None
    check_numbers(data, source, [])
    return data


def read_header(
    root: Reader, taken: dict[str, sp.Symbol], *, step_symbol: bool = True
) -> tuple[str, dict[sp.Symbol, float | None], sp.Symbol | None]:
    """``name`` and ``[parameters]``: (name, parameters, the step symbol if h = "symbolic").

    With ``step_symbol`` false, a parameter named h is an ordinary parameter.
    """
    name = root.get("name", Path(root.source).stem)
    if not isinstance(name, str):
        raise ConfigError(f"{root.where('name')}: expected a string")
    params: dict[sp.Symbol, float | None] = {}
    h_symbol: sp.Symbol | None = None
    ptab = root.table("parameters", required=False)
    if ptab is None:
        return name, params, None
    for pname, value in ptab.data.items():
        if pname == "h" and step_symbol:
            # the step kept symbolic, so that "for every h > 0" can be decided
            if value != "symbolic":
                raise ConfigError(
                    f'{ptab.where("h")}: only h = "symbolic" belongs here; a numeric h goes in [discretization]'
                )
            h_symbol = sp.Symbol("h", positive=True)
            taken["h"] = h_symbol
        elif value == "symbolic":
            (sym,) = declare(ptab, pname, [pname], taken, positive=True)
            params[sym] = None
        else:
            val = ptab.number(pname)
            (sym,) = declare(ptab, pname, [pname], taken, real=True)
            params[sym] = val
    return name, params, h_symbol
