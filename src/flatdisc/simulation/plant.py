"""The continuous plant x' = f(x, u) under a zero-order-hold input, integrated per
sample interval with SciPy's ``solve_ivp`` (:class:`Plant`, the default and the reference)
or with a fixed-step classical RK4 through the generated vector field (:class:`RK4Plant`,
``[simulation] plant = { method = "rk4", substeps = 16 }``), which checks itself against
``solve_ivp`` on a few intervals of a run (:meth:`RK4Plant.accuracy_check`)."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import ConfigError, PlantError
from ..lazy_import import sympy as sp
from ..scheme.codegen import SCALAR_ERRORS, Program

if TYPE_CHECKING:
    from ..model.system import ContinuousSystem

BLOW_UP = 1e8
_ONE_OK = np.ones(1, dtype=bool)  # ``ok`` of a batch of one sample that advanced (read-only)
_ONE_OK.setflags(write=False)


class Plant:
    """x' = f(x, u) with parameters substituted; ``advance`` integrates one interval."""

    _cacheable = True  # the generated vector field and the settings (flatdisc.io.cache)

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


#: the solve_ivp reference of the RK4 plant's accuracy check (:meth:`RK4Plant.accuracy_check`)
CHECK_SOLVER, CHECK_RTOL, CHECK_ATOL = "DOP853", 1e-12, 1e-14
SOLVE_IVP_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


class RK4Plant:
    """x' = f(x, u) under a zero-order-hold input, integrated per sample interval by the
    classical fourth-order Runge–Kutta method at a fixed step through the generated vector
    field (:class:`~flatdisc.scheme.codegen.VectorFunction`):

        one interval [t0, t0 + h) = ``substeps`` steps of dt = h / substeps, u held:
        k₁ = f(x, u), k₂ = f(x + dt/2 k₁, u), k₃ = f(x + dt/2 k₂, u), k₄ = f(x + dt k₃, u),
        x ← x + dt/6 (k₁ + 2k₂ + 2k₃ + k₄)

    The global error over an interval is O(dt⁴) for smooth f (order 4 in the substep).
    One sample (``flatdisc run``, ``plan``'s validations) runs the scalar ``math`` code of
    the vector field on plain floats; a batch runs its NumPy code (the arithmetic of
    :class:`~flatdisc.simulation.batched_plant.BatchedPlant`, in the same order). The
    interface is :class:`Plant`'s; :meth:`accuracy_check` measures the difference from
    ``solve_ivp`` on chosen intervals of a run."""

    method = "rk4"
    _cacheable = True  # the generated vector field, the settings and the reference plant (flatdisc.io.cache)
    _cache_drop = ("system",)

    def __init__(self, system: ContinuousSystem, *, substeps: int = 16) -> None:
        from .batched_plant import BatchedPlant  # imports this module's BLOW_UP

        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
        self.system = system
        self.batched = BatchedPlant(system, substeps=int(substeps))
        self.n, self.substeps = system.n, int(substeps)
        self._scalar = self.batched.f._scalar  # the vector field on floats (None: NumPy only)
        self._interval = _fused_interval(system, self.batched.f.exprs) if self._scalar is not None else None
        # the solve_ivp reference of :meth:`accuracy_check`, generated here (not from the system later)
        self._reference = Plant(system, method=CHECK_SOLVER, rtol=CHECK_RTOL, atol=CHECK_ATOL)

    def info(self, h: float) -> dict:
        """The integrator's settings, as the sweep and ``summary.json`` report them."""
        return {"method": "rk4", "substeps": self.substeps, "dt": float(h) / self.substeps}

    def _interval_scalar(self, x: list[float], u: list[float], h: float) -> list[float] | None:
        """``substeps`` RK4 steps on floats, or None where the scalar code cannot evaluate
        f (a domain error, a complex power): the NumPy path then yields NaN/inf."""
        f, dt = self._scalar, h / self.substeps
        half, sixth = 0.5 * dt, dt / 6.0
        try:
            if self._interval is not None:  # the loop below, fused into one generated function
                return _floats(self._interval(*x, *u, dt, self.substeps))
            for _ in range(self.substeps):
                k1 = f(*x, *u)
                k2 = f(*[a + half * b for a, b in zip(x, k1)], *u)
                k3 = f(*[a + half * b for a, b in zip(x, k2)], *u)
                k4 = f(*[a + dt * b for a, b in zip(x, k3)], *u)
                x = [a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        except SCALAR_ERRORS:
            return None
        return _floats(x)

    def advance(self, x: np.ndarray, u: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """x(t1) from x(t0) with u held constant (the system is autonomous: only t1 − t0
        matters); a :class:`PlantError` where the state becomes non-finite or exceeds 1e8."""
        return self._advance(x, u, float(t1) - float(t0))

    def _advance(self, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        """x(t0 + h) from x(t0): the scalar code, or the NumPy code where it cannot evaluate f."""
        x = np.asarray(x, dtype=float)
        end = None
        if self._scalar is not None:
            end = self._interval_scalar(x.tolist(), np.asarray(u, dtype=float).tolist(), h)
        if end is None:
            end, _ = self.batched.advance(x, np.asarray(u, dtype=float), h)
            end = end.tolist()
        # |c| ≤ 1e8 is False for NaN too
        if not all(-BLOW_UP <= c <= BLOW_UP for c in end):
            raise PlantError("the plant state blew up (non-finite or larger than 1e8)", state=x)
        return np.array(end, dtype=float)

    def advance_batch(
        self, x: np.ndarray, u: np.ndarray, t0: float, h: float
    ) -> tuple[np.ndarray, np.ndarray, list[PlantError | None]]:
        """(x(t0 + h), ok, errors) like :meth:`Plant.advance_batch`: one sample through
        :meth:`advance`, a batch through the NumPy code of the vector field."""
        if len(x) == 1:
            try:
                return self._advance(x[0], u[0], h).reshape(1, -1), _ONE_OK, [None]
            except PlantError as exc:
                return np.full(np.shape(x), np.nan), np.zeros(1, dtype=bool), [exc]
        return self.batched.advance_batch(x, u, t0, h)

    def accuracy_check(self, x_plant: np.ndarray, u: np.ndarray, h: float, intervals: Sequence[int]) -> dict:
        """The RK4 plant against ``solve_ivp`` (:data:`CHECK_SOLVER`, rtol
        :data:`CHECK_RTOL`, atol :data:`CHECK_ATOL`) on the ``intervals`` k of a run whose
        plant states x(kh) are ``x_plant`` (K+1, n) under the inputs ``u`` (K, ·): from
        x(kh) with u[k] held, the reference x_ref((k+1)h) against the run's own
        x_rk4 = x_plant[k+1], as the relative difference
        max_i |x_rk4,i − x_ref,i| / max_i |x_ref,i| (the absolute difference where
        x_ref = 0). It bounds the RK4 error of the interval up to the reference's own
        error (about rtol). A reference that fails is reported with its message."""
        rows = []
        for k in intervals:
            k = int(k)
            row: dict[str, Any] = {"interval": k, "t0": k * h, "t1": (k + 1) * h}
            ref_plant = copy.copy(self._reference)  # each interval from a cold start (no step-size warm start)
            try:
                ref = ref_plant.advance(np.asarray(x_plant[k], dtype=float), u[k], k * h, (k + 1) * h)
            except PlantError as exc:
                row["max_relative_difference"], row["error"] = None, exc.reason
            else:
                scale = float(np.abs(ref).max())
                diff = float(np.abs(np.asarray(x_plant[k + 1], dtype=float) - ref).max())
                row["max_relative_difference"] = diff / scale if scale > 0 else diff
            rows.append(row)
        worst = [r["max_relative_difference"] for r in rows if r["max_relative_difference"] is not None]
        return {
            "reference": {"method": "solve_ivp", "solver": CHECK_SOLVER, "rtol": CHECK_RTOL, "atol": CHECK_ATOL},
            "definition": "max_i |x_rk4,i - x_ref,i| / max_i |x_ref,i| at the end of each interval, from the run's x(kh)",
            "intervals": rows,
            "max_relative_difference": max(worst) if worst else None,
        }


def _floats(x: Sequence) -> list[float] | None:
    """x as a list of floats, or None where a component is complex (a negative base to a
    fractional power in the scalar code: it stays complex through + and *)."""
    return None if any(type(c) is complex for c in x) else [float(c) for c in x]


def _fused_interval(system: ContinuousSystem, f: Sequence[sp.Expr]):
    """``substeps`` RK4 steps (x, u, dt, substeps) ↦ x(t0 + substeps·dt) as one generated
    scalar function: a loop over the substeps whose body is one step
    x ← x + dt/6 (k₁ + 2k₂ + 2k₃ + k₄) with the four evaluations of the vector field f
    inline (straight-line code with common subexpressions eliminated, as
    :class:`~flatdisc.scheme.codegen.VectorFunction` writes it) and the stage sums written
    in the order of :class:`RK4Plant`'s loop (the same floating-point operations).
    None where the code cannot be generated."""
    xs, us = list(system.states), list(system.inputs)
    dt = sp.Dummy("dt")
    try:
        prog = Program("_rk4_step", [*xs, *us, dt])
        X, DT = [prog.name_of(s) for s in xs], prog.name_of(dt)
        prog.text([], [f"_half = 0.5 * {DT}", f"_sixth = {DT} / 6.0"])
        ks: list[list[str]] = []
        for j, coef in enumerate((None, "_half", "_half", DT)):
            at = xs
            if coef is not None:  # the stage's point x + coef·k_(j-1), written as text
                at = [sp.Dummy(f"s{j}_{i}") for i in range(len(xs))]
                names = [prog.name_of(a) for a in at]
                prog.text([], [f"{a} = {x} + {coef} * {k}" for a, x, k in zip(names, X, ks[-1], strict=True)])
            kj = [sp.Dummy(f"k{j}_{i}") for i in range(len(xs))]
            prog.assign(kj, [e.xreplace(dict(zip(xs, at, strict=True))) for e in f])
            ks.append([prog.name_of(k) for k in kj])
        # x_i ← x_i + dt/6 (…): each update reads only its own x_i and the stages
        prog.text(
            [],
            [
                f"{x} = {x} + _sixth * ({k1} + 2.0 * {k2} + 2.0 * {k3} + {k4})"
                for x, k1, k2, k3, k4 in zip(X, *ks, strict=True)
            ],
        )
        # the one step as the body of a loop over the substeps, compiled by Program (our own
        # generated lines, free of user text: every name is one of the Program's safe locals;
        # the inputs x, u, dt keep their names _a0, _a1, … as the first inputs of ``loop``)
        _, *body, _ = prog.source("math", X).splitlines()
        loop = Program("_rk4_interval", [*xs, *us, dt, sp.Dummy("substeps")])
        loop.text([], [f"for _ in range({loop.inputs[-1]}):", *body])
        return loop.compile("math", X)
    except Exception:  # pragma: no cover - an expression the printer cannot write: the unfused steps
        return None


def check_intervals(steps: int) -> list[int]:
    """The intervals of a run of ``steps`` completed steps that the accuracy check
    integrates: the first, a middle one (steps // 2) and the last (distinct, in order)."""
    return sorted({0, steps // 2, steps - 1}) if steps > 0 else []


def make_plant(
    system: ContinuousSystem,
    *,
    method: str = "RK45",
    rtol: float = 1e-10,
    atol: float = 1e-12,
    substeps: int = 16,
) -> Plant | RK4Plant:
    """The plant of a [simulation] table: ``method = "rk4"`` the fixed-step
    :class:`RK4Plant` with ``substeps`` per interval, otherwise :class:`Plant` (solve_ivp
    ``method`` at ``rtol``, ``atol``)."""
    if method == "rk4":
        return RK4Plant(system, substeps=substeps)
    return Plant(system, method=method, rtol=rtol, atol=atol)
