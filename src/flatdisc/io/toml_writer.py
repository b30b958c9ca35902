"""A small TOML writer for flatdisc's own configs (the standard library only reads TOML).

Top-level keys, then one ``[table]`` per top-level mapping; mappings inside a table are
written inline (``plant = { method = "RK45" }``). Strings are written as TOML basic strings,
SymPy expressions as the string of their ``sstr`` text (which the restricted parser reads back).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import sympy as sp

from ..errors import OutputError


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise OutputError("TOML output of a non-finite number")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON string escapes are valid TOML basic strings
    if isinstance(v, sp.Basic):  # an expression: SymPy's text, which the restricted parser reads back
        if v.has(sp.I, sp.zoo, sp.nan, sp.oo, sp.S.NegativeInfinity):
            raise OutputError(f"TOML output of an expression that is not real and finite: {sp.sstr(v):.80}")
        return json.dumps(sp.sstr(v), ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise OutputError(f"cannot write {type(v).__name__} to TOML")


def toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def dumps(data: Mapping[str, Any], *, header: str = "") -> str:
    """TOML text of a mapping of scalars, lists and (one level of) tables."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for k, v in data.items():
        if not isinstance(v, Mapping):
            lines.append(f"{toml_key(k)} = {toml_value(v)}")
    for k, v in data.items():
        if isinstance(v, Mapping):
            lines += ["", f"[{toml_key(k)}]"]
            lines += [f"{toml_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"
