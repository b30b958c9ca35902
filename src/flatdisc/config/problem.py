"""What a config file declares: the :class:`Problem` (system, certificate, map, step,
reference, controller, simulation, plan) and the :class:`SimulationSpec` of its experiment."""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from ..control.spec import ControllerSpec
from ..maps import DiscretizationMap
from ..model.system import Certificate, ContinuousSystem
from ..planning.spec import PlanSpec
from ..simulation.spec import SimulationSpec
from .uncertainty import UncertaintySpec


@dataclass(frozen=True)
class Problem:
    """Everything a config file declares."""

    name: str
    source: str
    system: ContinuousSystem
    certificate: Certificate
    map: DiscretizationMap
    h: float | sp.Symbol  # a positive Symbol when [parameters] h = "symbolic"
    reference: tuple[sp.Expr, ...] | None = None
    time: sp.Symbol = field(default_factory=lambda: sp.Symbol("t", real=True))
    controller: ControllerSpec | None = None
    simulation: SimulationSpec | None = None
    state_units: tuple[str, ...] | None = None
    input_units: tuple[str, ...] | None = None
    derived: bool = False  # the certificate was derived from flat outputs alone
    plan: PlanSpec | None = None  # a [plan] table
    reference_plan: bool = False  # [reference] plan = true: track the plan of [plan]
    uncertainty: UncertaintySpec | None = None  # an [uncertainty] table (flatdisc sweep)
