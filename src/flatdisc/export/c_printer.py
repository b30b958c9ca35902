"""SymPy → C99 for the export: the printer, CSE'd statement blocks, literals and the
templates shipped with the package (``export/templates/*.c``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from importlib import resources
from string import Template

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.codeprinter import PrintMethodNotImplementedError

from ..errors import ConfigError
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


def comment(text: str) -> str:
    """``text`` safe inside a C comment."""
    return text.replace("*/", "* /")


class Body:
    """C statements for a block of expressions (CSE'd) over array-element symbols; the
    temporaries of successive blocks are numbered apart."""

    def __init__(self, printer: Printer | None = None) -> None:
        self.p = printer or Printer()
        self.count = 0

    def block(self, targets: Sequence[str], exprs: Sequence[sp.Expr], *, indent: str = "    ") -> list[str]:
        """``const double tK_i = …;`` temporaries, then ``target = …;`` for each target."""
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


def array_syms(syms: Sequence[sp.Symbol], name: str) -> dict[sp.Symbol, sp.Symbol]:
    """sᵢ ↦ the C array element ``name[i]``."""
    return {s: sp.Symbol(f"{name}[{i}]") for i, s in enumerate(syms)}


def matrix_literal(M: np.ndarray) -> str:
    """A C initializer ``{{…}, …}`` with exact (repr) double literals."""
    rows = ["{" + ", ".join(repr(float(c)) for c in row) + "}" for row in np.atleast_2d(M)]
    return "{" + ", ".join(rows) + "}"


def template(name: str, values: Mapping[str, object] | None = None) -> list[str]:
    """The lines of the shipped template ``templates/<name>``, ``${KEY}`` replaced by
    ``values[KEY]`` (every key must be given)."""
    text = resources.files(__package__).joinpath("templates", name).read_text(encoding="utf-8")
    return Template(text).substitute(values or {}).splitlines()
