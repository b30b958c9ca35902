"""Executing flatdisc's own generated source: the namespace it runs in and the one place
it is compiled (:func:`compile_functions`), for the code printers of
:mod:`flatdisc.scheme.codegen` and for the source the on-disk cache read back
(:mod:`flatdisc.io.codec`)."""

from __future__ import annotations

import math

import numpy as np

NAMESPACE = {"numpy": np, "math": math, "nan": math.nan, "inf": math.inf}


def compile_functions(src: str, filename: str, namespace: dict[str, object] | None = None) -> dict[str, object]:
    """The functions defined by generated source ``src`` (with :data:`NAMESPACE`, or the
    given ``namespace``: the ``math`` names of a stored ``lambdify`` function, Numba's
    scalar namespace), by name; this is flatdisc's one ``exec``. Only for our own source, printed from SymPy expressions whose symbols are all
    safe local names (as :meth:`flatdisc.scheme.codegen.Program.assign` ensures), plus
    fixed control flow (:class:`flatdisc.scheme.kernel.NewtonKernel`), or read back from
    the on-disk cache that stored such source. Each function defined by the source keeps
    it as ``.source`` (what the cache stores)."""
    namespace = dict(NAMESPACE if namespace is None else namespace)
    exec(compile(src, filename, "exec"), namespace)  # our own generated code
    for obj in namespace.values():
        code = getattr(obj, "__code__", None)
        if code is not None and code.co_filename == filename:
            obj.source = src
    return namespace
