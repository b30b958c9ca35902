"""Point-to-point planning on the difference-flat discrete model: every trajectory of
F_h from the flat-output sequences (:mod:`.parametrization`), bases (:mod:`.basis`), the
planner (:mod:`.plan`) and what a plan asks for (:mod:`.spec`)."""

from .plan import ActiveBound, Plan, plan, plan_spec
from .spec import Bound, PlanSpec

__all__ = ["ActiveBound", "Bound", "Plan", "PlanSpec", "plan", "plan_spec"]
