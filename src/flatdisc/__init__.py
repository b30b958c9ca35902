"""flatdisc: flatness-preserving discretization of differentially flat systems.

Data flow: model → certificate (verified) → linear scheme (A_h, B_h) → lifted scheme
F_h → flat tracking controller → closed-loop simulation → results.
"""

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
from .model.system import Certificate, ContinuousSystem, symbols
from .planning import Bound, Plan, PlanSpec
from .scheme.base import Scheme
from .scheme.baselines import EulerScheme, RK4Scheme
from .scheme.coordinates import Coordinates
from .scheme.lifted import DiscreteModel, LiftedScheme, discretize
from .scheme.linear_scheme import LinearScheme, discretize_linear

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
    "LiftedScheme",
    "LinearScheme",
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
