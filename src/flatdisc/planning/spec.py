"""What a point-to-point plan asks for (a config's ``[plan]`` table or :func:`~.plan.plan`'s
keywords): boundary states, horizon, cost, basis and bounds."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError
from ..io.limits import MAX_PLAN_STEPS

COSTS = ("input", "smooth")
BASES = ("auto", "free", "polynomial", "bspline")


@dataclass(frozen=True)
class Bound:
    """lower ≤ s[k] ≤ upper for the signal named ``name`` (a state x, a compensator state y,
    an input u or a new input v) at every sample it is defined at; ±inf: no bound."""

    name: str
    lower: float = -math.inf
    upper: float = math.inf

    def __post_init__(self) -> None:
        lo, hi = float(self.lower), float(self.upper)
        if math.isnan(lo) or math.isnan(hi) or lo > hi:
            raise ConfigError(f"bound on {self.name}: lower {self.lower} must not exceed upper {self.upper}")
        if lo == -math.inf and hi == math.inf:
            raise ConfigError(f"bound on {self.name}: at least one of lower and upper must be finite")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)


@dataclass(frozen=True)
class PlanSpec:
    """A discrete point-to-point problem on N = ``steps`` samples of step h.

    ``start``/``goal``: the plant state x, or the extended state ξ = (x, y) when the
    compensator states are given too (else they are chosen to minimise the cost).
    ``start_input``/``goal_input``: optionally the new inputs v[0] and v[N] (the input
    held at the goal). ``cost``: ``"input"`` (Σ‖W v[k]‖²) or ``"smooth"`` (Σ over the
    flat outputs of the squared (κ_i+1)-th differences of η_i divided by h^{κ_i+1}).
    ``basis``: ``"auto"`` (``"free"`` without bounds: the exact optimum over all
    trajectories; ``"bspline"`` with bounds: SLSQP is fast on tens of decisions and slow
    on hundreds), ``"free"`` (every value η_i[k] is a decision), ``"polynomial"``
    (Chebyshev polynomials in k with ``coefficients`` terms per flat output, like
    python-control's ``PolyFamily``) or ``"bspline"`` (clamped B-splines of degree κ_i + 2).
    """

    start: tuple[float, ...]
    goal: tuple[float, ...]
    steps: int
    cost: str = "input"
    basis: str = "auto"
    coefficients: int | None = None
    weights: tuple[float, ...] | None = None
    start_input: tuple[float, ...] | None = None
    goal_input: tuple[float, ...] | None = None
    bounds: tuple[Bound, ...] = ()
    compensator_guess: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.cost not in COSTS:
            raise ConfigError(f"plan cost must be one of {', '.join(COSTS)}, not {self.cost!r}")
        if self.basis not in BASES:
            raise ConfigError(f"plan basis must be one of {', '.join(BASES)}, not {self.basis!r}")
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ConfigError(f"plan steps must be a positive integer, not {self.steps!r}")
        if self.steps > MAX_PLAN_STEPS:
            raise ConfigError(
                f"plan steps = {self.steps:,} exceeds the limit of {MAX_PLAN_STEPS:,} samples; "
                "shorten the plan's horizon or increase h"
            )
        if self.coefficients is not None and (
            isinstance(self.coefficients, bool) or not isinstance(self.coefficients, int) or self.coefficients < 1
        ):
            raise ConfigError(f"plan coefficients must be a positive integer, not {self.coefficients!r}")
        if self.coefficients is not None and self.basis == "free":
            raise ConfigError("plan coefficients apply to basis = 'polynomial' or 'bspline', not 'free'")
        if self.weights is not None and any(not (math.isfinite(w) and w > 0) for w in self.weights):
            raise ConfigError(f"plan weights must be positive numbers, got {list(self.weights)}")
        for key in ("start", "goal", "start_input", "goal_input", "compensator_guess"):
            val = getattr(self, key)
            if val is not None and not all(math.isfinite(float(c)) for c in val):
                raise ConfigError(f"plan {key} must be finite numbers, got {list(val)}")
        names = [b.name for b in self.bounds]
        if len(set(names)) != len(names):
            raise ConfigError(f"plan bounds name a signal twice: {names}")

    @property
    def resolved_basis(self) -> str:
        """The basis ``"auto"`` stands for (see the class docstring)."""
        if self.basis != "auto":
            return self.basis
        return "bspline" if self.bounds else "free"
