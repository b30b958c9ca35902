"""Optional compiled loops: generated scalar source compiled by Numba, when it is installed.

Numba is an optional extra (``pip install 'flatdisc[numba]'``); nothing here imports it
before :func:`available` is asked, and every caller keeps its NumPy path for when it is
absent or disabled. ``FLATDISC_NO_NUMBA=1`` in the environment disables it (to compare
the two paths, or where compiling is not wanted). Compiled code evaluates the same
floating-point operations as the ``math`` source it is built from; transcendental functions
come from LLVM's libm bindings and may differ from Python's ``math`` in the last unit.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from functools import cache
from typing import Any

from ..generated import compile_functions

DISABLE_ENV = "FLATDISC_NO_NUMBA"


@cache
def _numba() -> Any | None:
    if os.environ.get(DISABLE_ENV, "").strip() not in ("", "0"):
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


def available() -> bool:
    """Whether compiled loops can be used: Numba imports and ``FLATDISC_NO_NUMBA`` is unset."""
    return _numba() is not None


def njit_source(
    src: str,
    names: list[str],
    *,
    filename: str = "<flatdisc-jit>",
    signatures: dict[str, Any] | None = None,
    **options: Any,
) -> dict[str, Callable]:
    """The functions ``names`` defined by generated source ``src`` (our own, printed from
    SymPy expressions or fixed control flow; never user text), each compiled with
    ``numba.njit(**options)`` in definition order, so that later functions call the
    compiled earlier ones. ``signatures`` (optional) maps a name to a Numba signature
    (a string of Numba's type names, e.g. ``"void(float64[:, ::1])"``): that function is
    compiled now, for that signature only. Raises RuntimeError when Numba is not available."""
    numba = _numba()
    if numba is None:
        raise RuntimeError("Numba is not available (pip install 'flatdisc[numba]', and FLATDISC_NO_NUMBA unset)")
    namespace = compile_functions(src, filename, {"math": math, "nan": math.nan, "inf": math.inf})
    out: dict[str, Callable] = {}
    for name in names:
        sig = (signatures or {}).get(name)
        jitted = numba.njit(**options) if sig is None else numba.njit(sig, **options)
        out[name] = namespace[name] = jitted(namespace[name])
    return out
