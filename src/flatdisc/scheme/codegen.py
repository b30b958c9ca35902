"""Generated numerics: SymPy expressions → straight-line NumPy and scalar functions.

Expressions are compiled once, with common-subexpression elimination, into Python source
that is executed twice: with NumPy (arrays of any batch shape; no Python loop over the
batch) and with the ``math`` module (one point, plain floats: a few microseconds per call
instead of the dozens a NumPy call on tiny arrays costs). The source is written by SymPy's
own printers (``NumPyPrinter``, ``PythonCodePrinter``) after SymPy's codegen rewrite
``create_expand_pow_optimization`` (integer powers as products, parenthesized by the
printers), so every generated function evaluates what SymPy evaluates for the same
expression, up to rounding; floats are printed with full precision. Transcendental
functions (sin, exp, …) may differ between NumPy and libm in the last unit of precision.
Where the ``math`` code meets a domain error (log or sqrt of a negative number, a division
by zero, an overflow, a complex power) the scalar path returns None and the caller uses
the NumPy one, which yields NaN/inf.

A compiled :class:`VectorFunction` takes arrays whose last axis holds the components of
each argument vector and any leading axes as a batch, and returns (…, k).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from functools import cache
from typing import Any

import numpy as np

from ..errors import InputError
from ..generated import compile_functions
from ..lazy_import import sympy as sp  # the printing side only: compiled functions run without SymPy

MAX_PRODUCT_POWER = 16  # x**k for integer 2 ≤ |k| ≤ this is written as a product
SCALAR_ERRORS = (ValueError, ZeroDivisionError, OverflowError, TypeError)


@cache
def _printing() -> tuple[Any, type]:
    """SymPy's power rewrite and the :class:`_Product` class (built on first use, so that
    importing this module does not import SymPy)."""
    from sympy.codegen.rewriting import create_expand_pow_optimization
    from sympy.printing.precedence import PRECEDENCE

    class _Product(sp.UnevaluatedExpr):
        """SymPy's ``UnevaluatedExpr`` of a product x·x·…·x, declared commutative like its
        factors, so that the printers write x⁻² as a denominator, ``v/(x*x)``, rather than as
        the slower ``v*(x*x)**(-1)``. Its precedence is below that of a sum, so it is
        parenthesized wherever it is an operand: SymPy's Mul printer compares the precedence
        of a denominator with that of the whole product, which is a sum's for a negative one
        (``-v/x**3`` would otherwise read ``-v/x*x*x``)."""

        is_commutative = True
        precedence = PRECEDENCE["Add"] - 1

    return create_expand_pow_optimization(MAX_PRODUCT_POWER), _Product


def _powers_as_products(e: sp.Expr) -> sp.Expr:
    expand_pow, product = _printing()
    e = expand_pow(e)
    return e.replace(lambda a: type(a) is sp.UnevaluatedExpr, lambda a: product(a.args[0]))


def _is_compound_power(e: sp.Basic) -> bool:
    return bool(e.is_Pow and e.exp.is_Integer and 2 <= abs(int(e.exp)) <= MAX_PRODUCT_POWER and not e.base.is_Symbol)


def straight_line(
    exprs: Sequence[sp.Expr], symbols: Iterator[sp.Symbol]
) -> tuple[list[tuple[sp.Symbol, sp.Expr]], list[sp.Expr]]:
    """Straight-line form of ``exprs``: (assignments, outputs) with every value equal to
    SymPy's.

    Common subexpressions are eliminated (``sympy.cse``); the base of an integer power
    xᵏ, 2 ≤ |k| ≤ MAX_PRODUCT_POWER, gets a name of its own when it is not a symbol; then
    SymPy's ``create_expand_pow_optimization`` writes xᵏ as x·x·…·x (a reciprocal for
    k < 0) inside an ``UnevaluatedExpr``, which SymPy's printers parenthesize by its
    precedence. Later assignments use only earlier names and the inputs.
    """
    repl, reduced = sp.cse(list(exprs), symbols=symbols, optimizations=None)
    names: dict[sp.Expr, sp.Symbol] = {}
    out: list[tuple[sp.Symbol, sp.Expr]] = []

    def name_base(p: sp.Pow) -> sp.Expr:
        # ``replace`` works bottom-up: p.base already has its own powers named
        if p.base not in names:
            names[p.base] = next(symbols)
            out.append((names[p.base], _powers_as_products(p.base)))
        return sp.Pow(names[p.base], p.exp)

    def lower(e: sp.Expr) -> sp.Expr:
        return _powers_as_products(e.replace(_is_compound_power, name_base))

    for sym, e in repl:
        e = lower(e)  # may first append named bases
        out.append((sym, e))
    return out, [lower(e) for e in reduced]


class FloatRepr:
    """Floats printed with full precision (``repr``: the shortest text that reads back
    as the same double); shared by the NumPy, math and C printers."""

    def _print_Float(self, expr: sp.Float) -> str:
        return repr(float(expr))


class _Printers:
    """``PRINTERS[backend]``: SymPy's NumPy and Python code printers with :class:`FloatRepr`
    (the classes are made on first use: importing this module does not import SymPy)."""

    @staticmethod
    @cache
    def _classes() -> dict[str, type]:
        from sympy.printing.numpy import NumPyPrinter
        from sympy.printing.pycode import PythonCodePrinter

        class _NumPy(FloatRepr, NumPyPrinter):
            pass

        class _Math(FloatRepr, PythonCodePrinter):
            pass

        return {"numpy": _NumPy, "math": _Math}

    def __getitem__(self, backend: str) -> type:
        return self._classes()[backend]


PRINTERS = _Printers()


class Program:
    """Straight-line code over named inputs, built from blocks of assignments.

    ``assign`` adds a block of symbolic assignments (jointly CSE'd); ``text`` adds lines
    written per backend. ``compile(backend, outputs)`` returns a function of the inputs
    (positional) returning the tuple of outputs.
    """

    def __init__(self, name: str, inputs: Sequence[sp.Symbol]) -> None:
        self.name = name
        self._rename: dict[sp.Symbol, sp.Symbol] = {}
        self.inputs = [self.local(s, f"_a{i}") for i, s in enumerate(inputs)]
        self._blocks: list[object] = []
        self._count = 0

    def local(self, sym: sp.Symbol, name: str | None = None) -> sp.Symbol:
        """A safe local name for ``sym`` (created on first use)."""
        if sym not in self._rename:
            self._rename[sym] = sp.Symbol(name or f"_l{len(self._rename)}")
        return self._rename[sym]

    def name_of(self, sym: sp.Symbol) -> str:
        return str(self.local(sym))

    def assign(self, targets: Sequence[sp.Symbol], exprs: Sequence[sp.Expr]) -> None:
        # constants may come as Python numbers; everything else is already SymPy
        exprs = [(e if isinstance(e, sp.Basic) else sp.Number(e)).xreplace(self._rename) for e in exprs]
        # only the safe local names may be printed: a stray symbol would be printed by its
        # name, and a name is user text that must never become Python code (exec below)
        known = set(self._rename.values())
        stray = sorted({str(s) for e in exprs for s in e.free_symbols if s not in known})
        if stray:
            raise InputError(
                f"{self.name}: the expressions depend on {', '.join(repr(n[:40]) for n in stray[:5])}, "
                "which is not one of the declared symbols"
            )
        names = [self.local(t) for t in targets]
        self._count += 1
        repl, reduced = straight_line(exprs, sp.numbered_symbols(f"_c{self._count}_"))
        self._blocks.append((repl, list(zip(names, reduced, strict=True))))

    def text(self, numpy_lines: Sequence[str], math_lines: Sequence[str]) -> None:
        self._blocks.append({"numpy": list(numpy_lines), "math": list(math_lines)})

    def source(self, backend: str, outputs: Sequence[str]) -> str:
        printer = PRINTERS[backend]({"fully_qualified_modules": True, "inline": True, "allow_unknown_functions": False})
        lines = [f"def {self.name}({', '.join(map(str, self.inputs))}):"]
        for block in self._blocks:
            if isinstance(block, dict):
                lines.extend(f"    {ln}" for ln in block[backend])
                continue
            repl, assigns = block
            for sym, e in repl:
                lines.append(f"    {sym} = {printer.doprint(e)}")
            for sym, e in assigns:
                lines.append(f"    {sym} = {printer.doprint(e)}")
        lines.append(f"    return ({', '.join(outputs)}{',' if len(outputs) == 1 else ''})")
        return "\n".join(lines) + "\n"

    def compile(self, backend: str, outputs: Sequence[str]):
        return compile_functions(self.source(backend, outputs), f"<flatdisc-{self.name}-{backend}>")[self.name]


class VectorFunction:
    """(a₁, …, a_p) ↦ (e₁, …, e_k), each aᵢ of shape (…, len(argsᵢ)), result (…, k)."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    def __init__(self, args: Sequence[Sequence[sp.Symbol]], exprs: Sequence[sp.Expr], *, name: str = "f") -> None:
        self.arg_sizes = tuple(len(a) for a in args)
        self.size = len(exprs)
        self.name = name
        self.exprs = tuple(exprs)
        flat = [s for a in args for s in a]
        self.n_inputs = len(flat)
        try:
            prog = Program("_" + "".join(c if c.isalnum() else "_" for c in name), flat)
            outs = [sp.Symbol(f"_o{j}") for j in range(self.size)]
            prog.assign(outs, self.exprs)
            names = [prog.name_of(o) for o in outs]
            self._fn = prog.compile("numpy", names)
        except Exception:  # an expression the straight-line printer cannot write: SymPy's lambdify
            prog = None
            self._fn = sp.lambdify(flat, list(exprs), modules="numpy", cse=True)
        self._scalar = None
        if prog is not None:
            try:
                self._scalar = prog.compile("math", names)
            except Exception:  # no scalar version; the NumPy one serves single points too
                self._scalar = None

    def scalar(self, values: Sequence[float]) -> tuple[float, ...] | None:
        """The function at one point given as a flat sequence of floats (all arguments
        concatenated), or None where the scalar code cannot evaluate it (a domain error,
        a division by zero): the caller then uses the array path, which yields NaN/inf."""
        if self._scalar is None:
            return None
        try:
            out = self._scalar(*values)
        except SCALAR_ERRORS:
            return None
        if any(type(o) is complex for o in out):
            return None
        return out

    def __call__(self, *arrays: np.ndarray) -> np.ndarray:
        if len(arrays) != len(self.arg_sizes):
            raise InputError(f"{self.name} takes {len(self.arg_sizes)} array arguments, got {len(arrays)}")
        if self._scalar is not None and all(
            isinstance(a, np.ndarray) and a.shape == (k,) and a.dtype == np.float64
            for a, k in zip(arrays, self.arg_sizes, strict=True)
        ):
            values = [c for a in arrays for c in a.tolist()]
            out = self.scalar(values)
            if out is not None:
                return np.array(out, dtype=float)
        cols: list[np.ndarray] = []
        batch: tuple[int, ...] = ()
        for a, k in zip(arrays, self.arg_sizes, strict=True):
            a = np.asarray(a, dtype=float)
            if a.shape[-1:] != (k,):
                raise InputError(f"{self.name}: argument with last axis {a.shape[-1:]} where {k} was expected")
            batch = np.broadcast_shapes(batch, a.shape[:-1])
            cols.extend(a[..., j] for j in range(k))
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            out = self._fn(*cols)
        result = np.empty(batch + (self.size,))
        for j, o in enumerate(out):
            result[..., j] = o
        return result
