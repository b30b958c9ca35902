"""The continuous plant x' = f(x, u) under a zero-order-hold input, integrated per
sample interval with SciPy's ``solve_ivp``."""

from __future__ import annotations

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

from ..errors import PlantError
from ..model.system import ContinuousSystem

BLOW_UP = 1e8
_ONE_OK = np.ones(1, dtype=bool)  # ``ok`` of a batch of one sample that advanced (read-only)
_ONE_OK.setflags(write=False)


class Plant:
    """x' = f(x, u) with parameters substituted; ``advance`` integrates one interval."""

    def __init__(self, system: ContinuousSystem, *, method: str = "RK45", rtol: float = 1e-10, atol: float = 1e-12):
        values = system.parameter_values()
        f = [e.subs(values) for e in system.dynamics]
        # a plain scalar function: solve_ivp calls it many times per interval
        self._f = sp.lambdify([*system.states, *system.inputs], f, modules="math", cse=True)
        self.n = system.n
        self.method, self.rtol, self.atol = method, rtol, atol
        self._last_step: float | None = None

    def info(self, h: float) -> dict:
        """The integrator's settings, as the sweep reports them."""
        return {"method": "solve_ivp", "solver": self.method, "rtol": self.rtol, "atol": self.atol}

    def advance_batch(
        self, x: np.ndarray, u: np.ndarray, t0: float, h: float
    ) -> tuple[np.ndarray, np.ndarray, list[PlantError | None]]:
        """(x(t0 + h), ok, errors) for a batch (B, n) of states under inputs (B, m), one
        :meth:`advance` per sample in order (the step-size warm start carries over from
        one sample to the next); a failed sample holds NaN and its :class:`PlantError`."""
        if len(x) == 1:  # one sample (``flatdisc run``): the same call, without the batch's arrays
            try:
                return self.advance(x[0], u[0], t0, t0 + h).reshape(1, -1).copy(), _ONE_OK, [None]
            except PlantError as exc:
                return np.full(np.shape(x), np.nan), np.zeros(1, dtype=bool), [exc]
        out = np.full(np.shape(x), np.nan)
        ok = np.ones(len(out), dtype=bool)
        errors: list[PlantError | None] = [None] * len(out)
        for i in range(len(out)):
            try:
                out[i] = self.advance(x[i], u[i], t0, t0 + h)
            except PlantError as exc:
                ok[i], errors[i] = False, exc
        return out, ok, errors

    def advance(self, x: np.ndarray, u: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """x(t1) from x(t0) with u held constant."""
        u = tuple(float(c) for c in u)
        f = self._f
        try:
            # the bare generated function: solve_ivp calls it dozens of times per interval
            # start from the step size the previous interval ended with: saves the initial step
            # selection; the error control is unchanged
            first = min(self._last_step, t1 - t0) if self._last_step else None
            sol = solve_ivp(
                lambda _t, s: f(*s, *u),
                (t0, t1),
                x,
                method=self.method,
                rtol=self.rtol,
                atol=self.atol,
                first_step=first,
            )
        except (ValueError, ZeroDivisionError, OverflowError, TypeError) as exc:
            raise PlantError(f"the plant's vector field cannot be evaluated: {exc}", state=x) from None
        if sol.status != 0:
            raise PlantError(f"plant integration failed: {sol.message}", state=x)
        if len(sol.t) > 2:
            self._last_step = float(sol.t[-2] - sol.t[-3]) if len(sol.t) > 3 else float(sol.t[-1] - sol.t[-2])
        end = sol.y[:, -1]
        if not np.isfinite(end).all() or np.abs(end).max() > BLOW_UP:
            raise PlantError("the plant state blew up (non-finite or larger than 1e8)", state=x)
        return end
