"""The Python API: one function per `flatdisc` command, each returning a result object
with the arrays and the summary (``to_dict()``: exactly what the command prints with
``--json`` or writes as its JSON file), ``write(out_dir)`` (the command's files, each
atomically), ``plot()`` (a :class:`matplotlib.figure.Figure`, no pyplot) where the command
draws a figure, and a concise ``repr``. (``export_code``, not ``export``: the name
``flatdisc.export`` is the C generator's package.) The commands of :mod:`flatdisc.commands` are thin
shells over these functions.

===================  ======================  ===========================================
function             result                  command
===================  ======================  ===========================================
:func:`check`        :class:`CheckResult`    ``flatdisc check`` (LaTeX in Jupyter)
:func:`run`          :class:`RunResult`      ``flatdisc run`` (``to_control()``)
:func:`plan`         :class:`PlanResult`     ``flatdisc plan`` (also on a DiscreteModel)
:func:`compare`      :class:`CompareResult`  ``flatdisc compare``
:func:`analyze`      :class:`AnalyzeResult`  ``flatdisc analyze``
:func:`derive`       :class:`DeriveResult`   ``flatdisc derive``
:func:`sweep`        :class:`SweepResult`    ``flatdisc sweep``
:func:`export_code`  :class:`ExportResult`   ``flatdisc export``
===================  ======================  ===========================================
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # for type checkers and IDEs; at run time each name loads on first use
    from ._analyze import AnalyzeResult, analyze
    from ._check import CheckResult, check
    from ._compare import CompareResult, compare
    from ._derive import DeriveResult, derive
    from ._export import ExportResult, export_code
    from ._plan import PlanResult, plan
    from ._run import RunResult, run
    from ._sweep import SweepResult, sweep

_LAZY: dict[str, str] = {
    "AnalyzeResult": "._analyze",
    "analyze": "._analyze",
    "CheckResult": "._check",
    "check": "._check",
    "CompareResult": "._compare",
    "compare": "._compare",
    "DeriveResult": "._derive",
    "derive": "._derive",
    "ExportResult": "._export",
    "export_code": "._export",
    "PlanResult": "._plan",
    "plan": "._plan",
    "RunResult": "._run",
    "run": "._run",
    "SweepResult": "._sweep",
    "sweep": "._sweep",
}
"""Public name → its module: a command imports only what it runs (``flatdisc check`` does
not load the figures, python-control or the sweep), by :func:`__getattr__` (PEP 562)."""


def __getattr__(name: str) -> Any:
    """The function or result class ``name``, imported from its module on first access."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "AnalyzeResult",
    "CheckResult",
    "CompareResult",
    "DeriveResult",
    "ExportResult",
    "PlanResult",
    "RunResult",
    "SweepResult",
    "analyze",
    "check",
    "compare",
    "derive",
    "export_code",
    "plan",
    "run",
    "sweep",
]
