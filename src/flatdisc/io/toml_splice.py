"""Edit a TOML file's text in place: replace one table, add one key, keep everything else.

`flatdisc derive --write` turns a config whose ``[linearization]`` gives flat outputs into a
complete config. Re-dumping the parsed data would lose the user's comments and layout, so
the text is spliced instead: the file is cut into statements (table headers, key/value
pairs whose values may span lines — multi-line arrays, inline tables, multi-line strings —
comment lines and blank lines), each key/value statement is given its full key path
(table + dotted key), and

- every statement that defines a key of the replaced table (under its ``[table]`` header,
  as a dotted key ``table.key = …``, or as an inline table ``table = { … }``) is kept as a
  comment (``# `` before each of its lines), so nothing of the input is lost;
- the new body (a comment line, then ``key = value`` lines) goes after the last statement of
  the ``[table]`` section, or into a new ``[table]`` at the end when the file has no header;
- a missing key is added to another table the same way (after its last statement, as a
  dotted key beside the others, or inside its one-line inline table).

The result is parsed again and must equal the intended data; where it does not (a layout
this splicer does not handle), :func:`splice` raises :class:`SpliceError` and the caller
may fall back to :func:`flatdisc.io.toml_writer.dumps`.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import OutputError
from .toml_writer import dumps, toml_key, toml_value


class SpliceError(OutputError):
    """The text could not be edited so that it parses to the intended data."""


@dataclass(frozen=True)
class Statement:
    """One statement of a TOML text: ``text[start:end]`` (including its newline).

    ``kind`` is "table" (``[a.b]``), "array" (``[[a.b]]``), "keyval", "comment" or "blank";
    ``path`` the header's key path, or for a key/value pair its full path (table + key);
    ``value_start``/``value_end`` the value's span for a key/value pair."""

    kind: str
    start: int
    end: int
    path: tuple[str, ...] = ()
    value_start: int = 0
    value_end: int = 0


def _skip_string(text: str, i: int) -> int:
    """The index after the string literal starting at ``text[i]`` (basic, literal, multi-line)."""
    quote = text[i]
    if text.startswith(quote * 3, i):
        close = text.find(quote * 3, i + 3) if quote == "'" else _find_basic_close(text, i + 3, quote * 3)
        if close < 0:
            raise SpliceError("unterminated multi-line string")
        j = close + 3
        while j < len(text) and text[j] == quote and j - close < 5:  # up to two quotes end the content
            j += 1
        return j
    close = text.find("'", i + 1) if quote == "'" else _find_basic_close(text, i + 1, '"')
    if close < 0:
        raise SpliceError("unterminated string")
    return close + 1


def _find_basic_close(text: str, i: int, delim: str) -> int:
    """The index of ``delim`` closing a basic string whose content starts at ``i`` (escapes skipped)."""
    while i < len(text):
        if text[i] == "\\":
            i += 2
            continue
        if text.startswith(delim, i):
            return i
        i += 1
    return -1


def _value_end(text: str, i: int) -> tuple[int, int]:
    """(end of the value starting at ``i``, end of its statement after a comment and newline)."""
    depth = 0
    end = i
    while i < len(text):
        c = text[i]
        if c in "\"'":
            i = _skip_string(text, i)
            end = i
            continue
        if c == "#":
            nl = text.find("\n", i)
            i = len(text) if nl < 0 else nl
            continue
        if c == "\n":
            if depth == 0:
                return end, i + 1
            i += 1
            continue
        if c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        if not c.isspace():
            end = i + 1
        i += 1
    return end, len(text)


def _key_path(key_text: str) -> tuple[str, ...]:
    """The path of a (possibly dotted, quoted) key, by TOML's own parser."""
    try:
        data: Any = tomllib.loads(f"{key_text} = 0")
    except tomllib.TOMLDecodeError as exc:
        raise SpliceError(f"cannot read the key {key_text!r}: {exc}") from None
    path = []
    while isinstance(data, dict):
        ((k, data),) = data.items()
        path.append(k)
    return tuple(path)


def _header_end(text: str, i: int) -> int:
    """The index after the closing bracket(s) of a header starting at ``text[i]``."""
    while i < len(text) and text[i] != "\n":
        c = text[i]
        if c in "\"'":
            i = _skip_string(text, i)
            continue
        if c == "]":
            return i + 2 if text.startswith("]]", i) else i + 1
        i += 1
    raise SpliceError("unterminated table header")


def statements(text: str) -> list[Statement]:
    """The statements of a TOML text, in order; their spans cover the text."""
    out: list[Statement] = []
    table: tuple[str, ...] = ()
    i = 0
    while i < len(text):
        nl = text.find("\n", i)
        line_end = len(text) if nl < 0 else nl + 1
        stripped = text[i:line_end].strip()
        lead = i + len(text[i:line_end]) - len(text[i:line_end].lstrip())
        if not stripped:
            out.append(Statement("blank", i, line_end))
            i = line_end
        elif stripped.startswith("#"):
            out.append(Statement("comment", i, line_end))
            i = line_end
        elif stripped.startswith("["):
            array = stripped.startswith("[[")
            close = _header_end(text, lead)
            inner = text[lead + (2 if array else 1) : close - (2 if array else 1)]
            table = _key_path(inner)
            _, stop = _value_end(text, close)
            out.append(Statement("array" if array else "table", i, stop, table))
            i = stop
        else:
            eq = _find_equals(text, lead)
            key = _key_path(text[lead:eq].strip())
            value = eq + 1
            while value < len(text) and text[value] in " \t":
                value += 1
            value_end, stop = _value_end(text, value)
            out.append(Statement("keyval", i, stop, table + key, value, value_end))
            i = stop
    return out


def _find_equals(text: str, i: int) -> int:
    """The index of the ``=`` after the key starting at ``i`` (quoted keys may contain ``=``)."""
    while i < len(text) and text[i] != "\n":
        if text[i] in "\"'":
            i = _skip_string(text, i)
            continue
        if text[i] == "=":
            return i
        i += 1
    raise SpliceError("a line that is neither a table header, a key/value pair nor a comment")


def _commented(chunk: str, newline: str) -> str:
    """Every line of ``chunk`` as a comment (a trailing newline kept)."""
    body = chunk[:-1] if chunk.endswith("\n") else chunk
    body = body.removesuffix("\r")
    lines = body.split("\n")
    return newline.join("# " + line.removesuffix("\r") for line in lines) + newline


def splice(
    text: str,
    table: str,
    body: Mapping[str, Any],
    *,
    note: Sequence[str] = (),
    add: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """``text`` with table ``table`` replaced by ``body`` and the keys of ``add`` (table → key →
    value) added where missing; every other line unchanged. ``note`` lines are written as
    comments before the new body. Raises SpliceError unless the result parses to the input's
    data with those changes."""
    newline = "\r\n" if "\r\n" in text else "\n"
    try:
        original = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpliceError(f"not a TOML text: {exc}") from None
    stmts = statements(text)
    expected = dict(original)
    expected[table] = dict(body)
    additions: dict[str, dict[str, Any]] = {}
    for tab, keys in (add or {}).items():
        current = original.get(tab)
        if not isinstance(current, dict):
            continue  # no such table: nothing to complete
        missing = {k: v for k, v in keys.items() if k not in current}
        if missing:
            additions[tab] = missing
            expected[tab] = {**current, **missing}

    new_body = [f"# {line}" for line in note] + [f"{toml_key(k)} = {toml_value(v)}" for k, v in body.items()]
    pieces: list[str] = []
    header_seen = False
    body_at: int | None = None  # index in pieces after which the new body goes
    section: tuple[str, ...] = ()
    added_at: dict[str, int] = {}
    dotted_add: dict[str, int] = {}
    inline_add: dict[str, int] = {}
    for st in stmts:
        chunk = text[st.start : st.end]
        if st.kind in ("table", "array"):
            section = st.path if st.kind == "table" else ()
            if st.path[:1] == (table,) and not (st.kind == "table" and st.path == (table,)):
                pieces.append(_commented(chunk, newline))  # a sub-table of the replaced table
                section = (table, "\0")
                continue
            pieces.append(chunk if chunk.endswith("\n") else chunk + newline)
            if st.path == (table,) and st.kind == "table":
                header_seen = True
                body_at = len(pieces)
            if st.kind == "table" and len(st.path) == 1 and st.path[0] in additions:
                added_at[st.path[0]] = len(pieces)
            continue
        if st.kind != "keyval":
            pieces.append(chunk if chunk.endswith("\n") else chunk + newline)
            continue
        if st.path[:1] == (table,):
            pieces.append(_commented(chunk, newline))
            if section == (table,):
                body_at = len(pieces)
            continue
        if st.path[0] in additions:
            tab = st.path[0]
            if len(st.path) == 1 and section == ():
                inline_add[tab] = len(pieces)  # tab = { ... } inline
            elif section == (tab,):
                added_at[tab] = len(pieces) + 1
            elif section == () and len(st.path) > 1:
                dotted_add[tab] = len(pieces) + 1
        pieces.append(chunk if chunk.endswith("\n") else chunk + newline)

    inserts: dict[int, list[str]] = {}

    def insert(at: int, lines: list[str]) -> None:
        inserts.setdefault(at, []).extend(lines)

    for tab, keys in additions.items():
        if tab in inline_add:
            idx = inline_add[tab]
            pieces[idx] = _into_inline(pieces[idx], keys)
        elif tab in added_at:
            insert(added_at[tab], [f"{toml_key(k)} = {toml_value(v)}" for k, v in keys.items()])
        elif tab in dotted_add:
            insert(dotted_add[tab], [f"{toml_key(tab)}.{toml_key(k)} = {toml_value(v)}" for k, v in keys.items()])
        else:
            raise SpliceError(f"cannot find where [{tab}] is defined")
    tail: list[str] = []
    if header_seen and body_at is not None:
        insert(body_at, new_body)
    else:
        tail = ["", f"[{toml_key(table)}]", *new_body]

    out: list[str] = []
    for idx, piece in enumerate(pieces):
        if idx in inserts:
            out.extend(line + newline for line in inserts.pop(idx))
        out.append(piece)
    for idx in sorted(inserts):
        out.extend(line + newline for line in inserts[idx])
    out.extend(line + newline for line in tail)
    result = "".join(out)
    try:
        parsed = tomllib.loads(result)
    except tomllib.TOMLDecodeError as exc:
        raise SpliceError(f"the edited text does not parse: {exc}") from None
    if parsed != expected:
        raise SpliceError("the edited text does not parse to the intended data")
    return result


def _into_inline(chunk: str, keys: Mapping[str, Any]) -> str:
    """A one-line ``tab = { … }`` statement with ``keys`` added before its closing brace."""
    stmt = statements(chunk)[0]
    value = chunk[stmt.value_start : stmt.value_end]
    if not (value.startswith("{") and value.endswith("}")) or "\n" in value:
        raise SpliceError("an inline table spanning lines")
    inner = value[1:-1].strip()
    extra = ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in keys.items())
    new = "{ " + (f"{inner}, {extra}" if inner else extra) + " }"
    return chunk[: stmt.value_start] + new + chunk[stmt.value_end :]


def replace_table(
    text: str,
    table: str,
    body: Mapping[str, Any],
    *,
    note: Sequence[str] = (),
    add: Mapping[str, Mapping[str, Any]] | None = None,
    source: str = "config",
) -> str:
    """:func:`splice` where the layout allows it; otherwise (a warning on stderr) the same data
    re-dumped by :func:`flatdisc.io.toml_writer.dumps` with ``note`` as its header comment."""
    try:
        return splice(text, table, body, note=note, add=add)
    except SpliceError as exc:
        import sys

        print(f"flatdisc: warning: {source}: its layout and comments could not be kept ({exc})", file=sys.stderr)
    data = tomllib.loads(text)
    data[table] = dict(body)
    for tab, keys in (add or {}).items():
        current = data.get(tab)
        if isinstance(current, dict):
            data[tab] = {**current, **{k: v for k, v in keys.items() if k not in current}}
    return dumps(data, header="\n".join(note))
