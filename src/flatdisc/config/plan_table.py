"""The ``[plan]`` table of a config: a point-to-point problem for ``flatdisc plan``.

[plan]
start = [x…] or [x…, y…]      # boundary states (y optional: then chosen by the cost)
goal = [x…] or [x…, y…]
steps = 200                   # or horizon = 10.0 (seconds, a multiple of h)
start_input = [v…]            # optional: v[0];  goal_input: v[N], the input held at the goal
cost = "input"                # or "smooth"
basis = "auto"                # "free", "polynomial", "bspline"; coefficients = 24
weights = [1.0, …]            # input cost: Σ‖diag(weights)·v[k]‖²
compensator_guess = [y…]      # where the search for free end values of y starts
[plan.bounds]
u1 = [-1.5, 1.5]              # lower, upper; -inf / inf for one side only
"""

from __future__ import annotations

import math

from ..errors import ConfigError
from ..planning.spec import Bound, PlanSpec
from .reader import Reader

MAX_STATE = 1e8  # as config.loader.MAX_STATE: a boundary state beyond it is a blown-up plant

KEYS = (
    "start",
    "goal",
    "steps",
    "horizon",
    "start_input",
    "goal_input",
    "cost",
    "basis",
    "coefficients",
    "weights",
    "compensator_guess",
    "bounds",
)


def _bounds(tab: Reader | None) -> tuple[Bound, ...]:
    if tab is None:
        return ()
    out = []
    for name, val in tab.data.items():
        ok = (
            isinstance(val, list)
            and len(val) == 2
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) and not math.isnan(c) for c in val)
        )
        if not ok:
            raise ConfigError(f"{tab.where(name)}: expected [lower, upper] (numbers; -inf or inf for no bound)")
        out.append(Bound(name, float(val[0]), float(val[1])))
    return tuple(out)


def plan_table(
    tab: Reader | None, h: float, n: int, r: int, m: int, *, compensator_guess: tuple[float, ...] | None = None
) -> PlanSpec | None:
    """The :class:`PlanSpec` of ``[plan]`` (None without the table); n states, r
    compensator states, m new inputs; ``compensator_guess``: the default start of the
    search for free end values of y (e.g. [simulation] initial_compensator)."""
    if tab is None:
        return None
    tab.only(*KEYS)
    ends = {}
    for key in ("start", "goal"):
        vals = tab.numbers(key)
        if len(vals) not in (n, n + r):
            expected = f"{n} (x) or {n + r} (x, y)" if r else f"{n}"
            raise ConfigError(f"{tab.where(key)}: has {len(vals)} entries, expected {expected}")
        big = [c for c in vals if abs(c) > MAX_STATE]
        if big:
            raise ConfigError(f"{tab.where(key)}: {big[0]:g} exceeds {MAX_STATE:g}, where the plant counts as blown up")
        ends[key] = vals
    if ("steps" in tab.data) == ("horizon" in tab.data):
        raise ConfigError(f"{tab.source}: [plan] needs exactly one of steps and horizon")
    if "steps" in tab.data:
        steps = tab.get("steps")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ConfigError(f"{tab.where('steps')}: expected a positive integer, got {steps!r}")
    else:
        horizon = tab.number("horizon", positive=True)
        steps = round(horizon / h)
        if steps < 1 or abs(steps * h - horizon) > 1e-9 * max(1.0, horizon):
            raise ConfigError(f"{tab.where('horizon')}: {horizon:g} is not a positive multiple of h = {h:g}")
    coeff = tab.get("coefficients", None)
    if coeff is not None and (isinstance(coeff, bool) or not isinstance(coeff, int)):
        raise ConfigError(f"{tab.where('coefficients')}: expected a positive integer, got {coeff!r}")
    for key in ("cost", "basis"):
        if key in tab.data and not isinstance(tab.data[key], str):
            raise ConfigError(f"{tab.where(key)}: expected a string, got {tab.data[key]!r}")
    guess = tab.numbers("compensator_guess", length=r, default=None)
    try:
        return PlanSpec(
            start=ends["start"],
            goal=ends["goal"],
            steps=int(steps),
            cost=tab.get("cost", "input"),
            basis=tab.get("basis", "auto"),
            coefficients=coeff,
            weights=tab.numbers("weights", length=m, default=None),
            start_input=tab.numbers("start_input", length=m, default=None),
            goal_input=tab.numbers("goal_input", length=m, default=None),
            bounds=_bounds(tab.table("bounds", required=False)),
            compensator_guess=guess if guess is not None else compensator_guess,
        )
    except ConfigError as exc:
        raise ConfigError(f"{tab.source}: [plan] {exc}") from None
