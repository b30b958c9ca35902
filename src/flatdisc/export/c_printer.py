"""SymPy → C99 for the export: the printer, CSE'd statement blocks, literals and the
templates shipped with the package (``export/templates/*.c``)."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from importlib import resources
from string import Template

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.codeprinter import PrintMethodNotImplementedError

from ..errors import ConfigError
from ..model.expressions import as_expr
from ..scheme.codegen import FloatRepr, straight_line


class Printer(FloatRepr, C99CodePrinter):
    """SymPy's C99 printer with exact float literals, and three departures from it, each
    so that the C evaluates what SymPy evaluates and compiles with ``-std=c99 -pedantic``:

    - constants (π, e, √2, …) as double literals, not ``M_PI`` … (not in C99's <math.h>);
    - x**(1/3) as ``pow(x, 1.0/3.0)``, not ``cbrt(x)``: SymPy's x^(1/3) is the principal
      (complex) root for x < 0, where ``pow`` gives NaN (an error code) and ``cbrt`` a
      real number;
    - integers beyond the range of ``int`` as double literals (``2147483648.0``), never as
      integer constants that overflow.
    """

    def __init__(self) -> None:
        super().__init__({"math_macros": {}, "inline": True})

    def _print_Integer(self, expr: sp.Integer) -> str:
        n = int(expr)
        return f"{n}.0" if abs(n) > 2**31 - 1 else str(n)

    def _print_Pow(self, expr: sp.Pow) -> str:
        if expr.exp == sp.Rational(1, 3):
            return f"pow({self._print(expr.base)}, 1.0/3.0)"
        return super()._print_Pow(expr)


def comment(text: object) -> str:
    """``text`` (user-supplied: a name, a unit, an expression's text) safe inside a C
    comment ``/* … */`` on one line, compiled with ``-std=c99`` (trigraphs on) and
    ``-Wall -Wextra -Werror``, by any compiler:

    - printable ASCII only: every other character (a line break, a control character, a
      bidirectional override, any non-ASCII letter) becomes ``<U+XXXX>``, so no text can
      start a new line (a ``#include``, a ``#define``) or hide with bidi controls;
    - no backslash (it becomes ``<backslash>``): a backslash before a line end would
      splice the next line into this one;
    - no trigraph: ``??`` becomes ``? ?`` (``??/`` is a backslash under ``-std=c99``);
    - no ``*/`` (ends the comment) and no ``/*`` (``-Wcomment``): a space between the two.
    """
    out = []
    for ch in str(text):
        if ch == "\\":
            out.append("<backslash>")
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            out.append(f"<U+{ord(ch):04X}>")
    safe = re.sub(r"\?(?=\?)", "? ", "".join(out))
    while "*/" in safe or "/*" in safe:
        safe = safe.replace("*/", "* /").replace("/*", "/ *")
    return safe


class Body:
    """C statements for a block of expressions (CSE'd) over array-element symbols; the
    temporaries of successive blocks are numbered apart."""

    def __init__(self, printer: Printer | None = None) -> None:
        self.p = printer or Printer()
        self.count = 0

    def block(self, targets: Sequence[str], exprs: Sequence[sp.Expr], *, indent: str = "    ") -> list[str]:
        """``const double tK_i = …;`` temporaries, then ``target = …;`` for each target."""
        _require_array_symbols(exprs)
        self.count += 1
        repl, reduced = straight_line(exprs, sp.numbered_symbols(f"t{self.count}_"))
        try:
            lines = [f"{indent}const double {s} = {self.p.doprint(e)};" for s, e in repl]
            lines += [f"{indent}{t} = {self.p.doprint(e)};" for t, e in zip(targets, reduced, strict=True)]
        except PrintMethodNotImplementedError as exc:
            bad = next((sp.sstr(e) for e in exprs if not self._printable(e)), "")
            where = f" (in {bad if len(bad) <= 200 else bad[:200] + ' …'})" if bad else ""
            raise ConfigError(f"the model cannot be written in C99: {str(exc).splitlines()[0]}{where}") from None
        return lines

    def _printable(self, e: sp.Expr) -> bool:
        try:
            self.p.doprint(e)
        except PrintMethodNotImplementedError:
            return False
        return True


class CArrayElement(sp.Symbol):
    """The C array element ``name[i]`` (a function argument or a local array of the
    generated code) standing for a symbol of the model. The only symbols the printer may
    write: no identifier of the generated C comes from a user-supplied name."""


def array_syms(syms: Sequence[sp.Symbol], name: str) -> dict[sp.Symbol, sp.Symbol]:
    """sᵢ ↦ the C array element ``name[i]`` (``name`` one of the generated code's own arrays)."""
    assert re.fullmatch(r"[a-z][a-z_]*", name), name
    return {s: CArrayElement(f"{name}[{i}]") for i, s in enumerate(syms)}


def _require_array_symbols(exprs: Sequence[sp.Expr]) -> None:
    """A :class:`ConfigError` if an expression to be printed still holds a symbol that is
    not a :class:`CArrayElement` (a symbolic parameter, a stray symbol of a hand-built
    model): it would be printed as a C identifier taken from a user-supplied name."""
    stray = sorted({str(s) for e in exprs for s in as_expr(e).free_symbols if not isinstance(s, CArrayElement)})
    if stray:
        raise ConfigError(
            "the model cannot be written in C99: it depends on "
            + ", ".join(comment(n)[:40] for n in stray[:5])
            + " besides the state, the coordinates and the inputs (give every parameter a numeric value)"
        )


def matrix_literal(M: np.ndarray) -> str:
    """A C initializer ``{{…}, …}`` with exact (repr) double literals."""
    rows = ["{" + ", ".join(repr(float(c)) for c in row) + "}" for row in np.atleast_2d(M)]
    return "{" + ", ".join(rows) + "}"


def template(name: str, values: Mapping[str, object] | None = None) -> list[str]:
    """The lines of the shipped template ``templates/<name>``, ``${KEY}`` replaced by
    ``values[KEY]`` (every key must be given)."""
    text = resources.files(__package__).joinpath("templates", name).read_text(encoding="utf-8")
    return Template(text).substitute(values or {}).splitlines()
