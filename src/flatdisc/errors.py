"""Typed errors of flatdisc.

Every error a user can cause derives from :class:`FlatdiscError`. The command line maps
:class:`InputError` subclasses to exit code 2 (bad usage or bad input file) and
:class:`RefusalError` subclasses to exit code 3 (a mathematical refusal).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Self

if TYPE_CHECKING:
    from .chart_exit import ChartExit


class FlatdiscError(Exception):
    """Base class of every error flatdisc raises on purpose."""

    exit_code = 1


class InputError(FlatdiscError):
    """The input (a file, an argument, a Python value) is malformed: exit code 2."""

    exit_code = 2


class ConfigError(InputError):
    """A configuration file or value is invalid; the message names file, key and text."""


class OutputError(InputError):
    """An output file or folder cannot be written (exit code 2)."""


class FigureError(OutputError):
    """A figure could not be drawn (raised by the Python API's ``plot()``); a command
    warns on stderr and writes its other outputs instead."""


class ExpressionTypeError(InputError, TypeError):
    """A Python value given where flatdisc takes a SymPy expression (or a symbol) is not
    one: a ``str`` above all, which is never evaluated (SymPy's ``sympify`` would ``eval``
    it); text goes through :func:`flatdisc.model.expressions.parse_expression`. Also a
    :class:`TypeError`, as Python's own type errors (exit code 2)."""


class RefusalError(FlatdiscError):
    """The input is well formed but the mathematics refuses it: exit code 3."""

    exit_code = 3


class FlatnessError(RefusalError):
    """A flatness certificate fails: DΦ·F − (AΦ + Bv) is not identically zero, A or B
    is not constant, or (A, B) is not controllable."""


class LocatedError(RefusalError):
    """A refusal that happened at a point of a trajectory.

    Attributes ``reason`` (the message without the location), ``step``, ``time`` and
    ``state`` locate the event when known; :meth:`located` fills in step and time.
    """

    prefix = "refused"

    def __init__(
        self,
        reason: str,
        *,
        step: int | None = None,
        time: float | None = None,
        state: object | None = None,
    ) -> None:
        self.reason = reason
        self.step = step
        self.time = time
        self.state = state
        super().__init__(self._message())

    def _message(self) -> str:
        where = []
        if self.step is not None:
            where.append(f"step {self.step}")
        if self.time is not None:
            where.append(f"t = {self.time:.6g} s")
        if self.state is not None:
            where.append(f"state {_fmt_state(self.state)}")
        prefix = self.prefix
        if where:
            prefix += " at " + ", ".join(where)
        return f"{prefix}: {self.reason}"

    def located(self, *, step: int, time: float) -> Self:
        """A copy of this error with the step and time of the simulation filled in."""
        return type(self)(self.reason, step=step, time=time, **self._kept())

    def _kept(self) -> dict[str, Any]:
        """The constructor's keywords that :meth:`located` carries over unchanged."""
        return {"state": self.state}


class ChartError(LocatedError):
    """A state left the chart of the linearizing coordinates (singular DΦ, a negative
    discriminant of the closed-form inverse, Newton not converging, a vanishing
    denominator of the feedback).

    Attributes ``step``, ``time`` and ``state`` locate the event when known; ``code`` is
    its :class:`flatdisc.chart_exit.ChartExit` kind where known.
    """

    prefix = "left the chart"

    def __init__(self, reason: str, *, code: ChartExit | None = None, **where: Any) -> None:
        """``where``: the location keywords of :class:`LocatedError` (step, time, state)."""
        self.code = code
        super().__init__(reason, **where)

    def _kept(self) -> dict[str, Any]:
        return {**super()._kept(), "code": self.code}


class InverseError(ChartError):
    """Φ⁻¹ failed at a point inside the chart (Newton's method did not converge, or the
    round trip Φ⁻¹(Φ(ξ)) = ξ fails) although no chart boundary factor vanishes there."""

    prefix = "Φ⁻¹ failed inside the chart"


class PlantError(LocatedError):
    """The continuous plant integration failed or blew up during a closed-loop run.

    A refusal about the plant (the simulated "true" system), not about the chart of the
    discrete model: it is not a :class:`ChartError`."""

    prefix = "the plant failed"


class PlanError(RefusalError):
    """A point-to-point plan whose bounds cannot be met (infeasible, or the optimizer
    failed to reach a feasible point); the message names the most violated bound."""


class UnstableGainError(RefusalError):
    """A tracking gain K for which A_h + B_h K is not Schur stable."""


class TrackingError(RefusalError):
    """A complete closed-loop run whose tracking did not converge (``flatdisc run --strict``)."""


class MapError(InputError):
    """A user-supplied discretization map violates the axioms (i) or (ii)."""


def _fmt_state(state: object) -> str:
    try:
        return "[" + ", ".join(f"{float(s):.6g}" for s in state) + "]"  # type: ignore[union-attr]
    except TypeError:
        return str(state)
