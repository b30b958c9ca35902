"""flatdisc: flatness-preserving discretization of differentially flat systems.

Data flow: model → certificate (verified) → linear scheme (A_h, B_h) → lifted scheme
F_h → flat tracking controller → closed-loop simulation → results.
"""

from __future__ import annotations

import importlib

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (a few ms of start-up)

if TYPE_CHECKING:  # for type checkers and IDEs; at run time these names load on first use
    from .api import (
        AnalyzeResult,
        CheckResult,
        CompareResult,
        DeriveResult,
        ExportResult,
        PlanResult,
        RunResult,
        SweepResult,
        analyze,
        check,
        compare,
        derive,
        export_code,
        plan,
        run,
        sweep,
    )
    from .certificate.verify import VerifiedCertificate, verify
    from .config import Problem, load
    from .errors import (
        ChartError,
        ConfigError,
        ExpressionTypeError,
        FigureError,
        FlatdiscError,
        FlatnessError,
        InputError,
        InverseError,
        MapError,
        OutputError,
        PlanError,
        PlantError,
        RefusalError,
        TrackingError,
        UnstableGainError,
    )
    from .maps import Alpha, Custom, DiscretizationMap, Exact
    from .model.manifold import Manifold, StateSpace
    from .model.system import Certificate, ContinuousSystem, symbols
    from .planning import Bound, Plan, PlanSpec
    from .scheme.base import Scheme
    from .scheme.baselines import EulerScheme, LieEulerScheme, RK4Scheme
    from .scheme.coordinates import Coordinates
    from .scheme.lifted import DiscreteModel, LiftedScheme, discretize
    from .scheme.linear_scheme import LinearScheme, discretize_linear

_LAZY: dict[str, str] = {
    **dict.fromkeys(
        (
            "ChartError",
            "ConfigError",
            "ExpressionTypeError",
            "FigureError",
            "FlatdiscError",
            "FlatnessError",
            "InputError",
            "InverseError",
            "MapError",
            "OutputError",
            "PlanError",
            "PlantError",
            "RefusalError",
            "TrackingError",
            "UnstableGainError",
        ),
        ".errors",
    ),
    **dict.fromkeys(
        (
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
        ),
        ".api",
    ),
    "VerifiedCertificate": ".certificate.verify",
    "verify": ".certificate.verify",
    "Problem": ".config",
    "load": ".config",
    **dict.fromkeys(("Alpha", "Custom", "DiscretizationMap", "Exact"), ".maps"),
    **dict.fromkeys(("Certificate", "ContinuousSystem", "symbols"), ".model.system"),
    **dict.fromkeys(("Manifold", "StateSpace"), ".model.manifold"),
    **dict.fromkeys(("Bound", "Plan", "PlanSpec"), ".planning"),
    "Scheme": ".scheme.base",
    "EulerScheme": ".scheme.baselines",
    "LieEulerScheme": ".scheme.baselines",
    "RK4Scheme": ".scheme.baselines",
    "Coordinates": ".scheme.coordinates",
    **dict.fromkeys(("DiscreteModel", "LiftedScheme", "discretize"), ".scheme.lifted"),
    "LinearScheme": ".scheme.linear_scheme",
    "discretize_linear": ".scheme.linear_scheme",
}
"""Public name → the module that defines it. Importing :mod:`flatdisc` loads nothing
(SymPy, SciPy, NumPy, matplotlib and python-control cost seconds, even ``typing`` is
noticeable in ``flatdisc --version``); a name of this table is imported on first access by
:func:`__getattr__` (PEP 562) and then cached."""

_SUBPACKAGES = frozenset(
    (
        "analysis",
        "api",
        "certificate",
        "chart_exit",
        "cli",
        "commands",
        "config",
        "control",
        "errors",
        "examples_path",
        "export",
        "figures",
        "io",
        "maps",
        "model",
        "planning",
        "scheme",
        "simulation",
        "studies",
    )
)


def __getattr__(name: str) -> object:
    """The public name ``name`` (or subpackage), imported on first access."""
    module = _LAZY.get(name)
    if module is not None:
        value = getattr(importlib.import_module(module, __name__), name)
    elif name in _SUBPACKAGES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__version__ = "0.1.0"

__all__ = [
    "Alpha",
    "AnalyzeResult",
    "Bound",
    "Certificate",
    "ChartError",
    "CheckResult",
    "CompareResult",
    "ConfigError",
    "ContinuousSystem",
    "Coordinates",
    "Custom",
    "DeriveResult",
    "DiscreteModel",
    "DiscretizationMap",
    "EulerScheme",
    "Exact",
    "ExpressionTypeError",
    "ExportResult",
    "FigureError",
    "FlatdiscError",
    "FlatnessError",
    "InputError",
    "InverseError",
    "LieEulerScheme",
    "LiftedScheme",
    "LinearScheme",
    "Manifold",
    "MapError",
    "OutputError",
    "Plan",
    "PlanError",
    "PlanResult",
    "PlanSpec",
    "PlantError",
    "Problem",
    "RK4Scheme",
    "RefusalError",
    "RunResult",
    "Scheme",
    "StateSpace",
    "SweepResult",
    "TrackingError",
    "UnstableGainError",
    "VerifiedCertificate",
    "analyze",
    "check",
    "compare",
    "derive",
    "discretize",
    "discretize_linear",
    "export_code",
    "load",
    "plan",
    "run",
    "sweep",
    "symbols",
    "verify",
]
