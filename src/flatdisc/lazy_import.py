"""Modules imported on first use: ``from ..lazy_import import sympy as sp`` in a module
whose numerics must load without SymPy (a ``flatdisc run`` served from the on-disk cache
never imports it); the first attribute looked up imports the real module."""

from __future__ import annotations

import importlib
import sys
from types import ModuleType
from typing import Any


class LazyModule:
    """A stand-in for the module ``name``: attribute access imports it (once) and returns
    the real module's attribute."""

    __slots__ = ("_name", "_module")

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str) -> Any:
        module = self._module
        if module is None:
            module = self._module = importlib.import_module(self._name)
        return getattr(module, attr)

    def __repr__(self) -> str:
        state = "imported" if self._module is not None or self._name in sys.modules else "not imported"
        return f"<lazy module {self._name!r} ({state})>"


sympy: Any = LazyModule("sympy")
