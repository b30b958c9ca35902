"""``[definitions]``: named subexpressions of a config, ``name = "expression"``.

Each definition is parsed (by the restricted parser) in file order over the symbols the
file declares and the definitions before it, and is substituted *fully* into every
expression that uses it, so the model, the certificate and every check see plain
expressions of the declared symbols; a definition is a notation, never a new symbol.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import sympy as sp

from ..errors import ConfigError
from ..io.limits import MAX_DEFINITIONS
from ..model.expressions import name_problem, parse_expression
from .reader import Reader


class Definitions:
    """The parsed ``[definitions]`` of a file: placeholders for parsing, and their values."""

    def __init__(self, table: Reader | None, symbols: Mapping[str, sp.Symbol]) -> None:
        self.symbols: dict[str, sp.Symbol] = {}
        self._values: dict[sp.Symbol, sp.Expr] = {}
        if table is None:
            return
        if len(table.data) > MAX_DEFINITIONS:
            raise ConfigError(
                f"{table.source}: [definitions] has {len(table.data)} entries, above the limit of {MAX_DEFINITIONS}"
            )
        for name, text in table.data.items():
            where = table.where(name)
            problem = name_problem(name)
            if problem:
                raise ConfigError(f"{where}: {problem}")
            if name in symbols:
                raise ConfigError(f"{where}: '{name}' is already a declared symbol; rename the definition")
            if not isinstance(text, (str, int, float)) or isinstance(text, bool):
                raise ConfigError(f"{where}: expected an expression string, got {type(text).__name__}")
            expr = parse_expression(text, {**symbols, **self.symbols}, where=where)
            placeholder = sp.Dummy(name, real=True)
            self._values[placeholder] = self.expand(expr)
            self.symbols[name] = placeholder

    def expand(self, expr: Any) -> Any:
        """``expr`` (an expression, a tuple of them or None) with every definition substituted."""
        if expr is None or not self._values:
            return expr
        if isinstance(expr, tuple):
            return tuple(self.expand(e) for e in expr)
        used = {p: v for p, v in self._values.items() if p in expr.free_symbols}
        return expr.xreplace(used) if used else expr

    def exprs(self, table: Reader, key: str, symbols: Mapping[str, sp.Symbol], **kw: Any):
        """:meth:`Reader.exprs` with the definitions available, substituted."""
        return self.expand(table.exprs(key, {**symbols, **self.symbols}, **kw))
