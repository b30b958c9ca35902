"""Discrete-time systems x⁺ = f(x, u) as plain values.

A :class:`DiscreteSystem` holds the symbolic map f (SymPy expressions in the states,
inputs and parameters) and an *evaluator*: a compiled function returning f(x, u) and the
Jacobian Df(x, u) = [∂f/∂x, ∂f/∂u] at a numeric point. The analysis only ever evaluates
f and Df at points (generic-rank decisions), so a scheme whose symbolic map is too large
to differentiate (RK4 of a rational vector field) supplies a structured evaluator that
applies the chain rule stage by stage instead.

Parameters (the step h when it is kept symbolic, physical constants) are symbols; the
numerics substitute their values, and a parameter without value is sampled at a random
positive rational, which the analysis reports.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from ..errors import ConfigError
from ..model.expressions import as_expr
from ..model.system import require_unique_names
from .generic import FLOAT, Backend

Evaluator = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""(x, u) ↦ (f(x, u), Df(x, u)) with Df of shape (n, n + m)."""

EvaluatorFactory = Callable[[Mapping[sp.Symbol, sp.Expr], Backend], Evaluator]
"""Builds an evaluator once the parameter values (exact rationals) and the arithmetic are fixed."""


@dataclass(frozen=True)
class DiscreteSystem:
    """x⁺ = f(x, u) with named states x ∈ Rⁿ, inputs u ∈ Rᵐ and parameters p.

    ``map`` is the symbolic f, or None where it is only available through ``factory``
    (it is then built on demand by :meth:`symbolic_map` where that is possible).
    ``parameters`` maps each parameter symbol to its value or to None (symbolic).
    ``scheme`` names how the system was produced ("euler of the extended system", …) or
    is None for a system given directly. ``inverse`` optionally gives, for fixed inputs
    ``inverse_inputs``, the states x as expressions in the next states (the symbols of
    ``states``): the map x ↦ f(x, u*)⁻¹, used to push vector fields forward symbolically.
    """

    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    map: tuple[sp.Expr, ...] | None
    parameters: Mapping[sp.Symbol, float | None] = field(default_factory=dict)
    name: str = "system"
    scheme: str | None = None
    operating_point: tuple[float, ...] | None = None
    factory: EvaluatorFactory | None = None
    inverse: tuple[sp.Expr, ...] | None = None
    inverse_inputs: tuple[sp.Expr, ...] | None = None
    known_flat_output: tuple[sp.Expr, ...] | None = None  # what the construction of the scheme guarantees

    def __post_init__(self) -> None:
        if self.map is not None and len(self.map) != len(self.states):
            raise ConfigError(f"{self.name}: {len(self.map)} map components for {len(self.states)} states")
        if self.map is None and self.factory is None:
            raise ConfigError(f"{self.name}: a discrete system needs a map or an evaluator")
        require_unique_names(self.name, (*self.states, *self.inputs, *self.parameters))
        if self.map is not None:
            allowed = set(self.states) | set(self.inputs) | set(self.parameters)
            for i, e in enumerate(self.map):
                bad = e.free_symbols - allowed
                if bad:
                    raise ConfigError(f"{self.name}: map[{i}] uses undeclared {', '.join(sorted(map(str, bad)))}")

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.inputs)

    def symbolic_parameters(self) -> tuple[sp.Symbol, ...]:
        """Parameters without a numeric value (sampled by the numerics)."""
        return tuple(p for p, v in self.parameters.items() if v is None)

    def evaluator(self, values: Mapping[sp.Symbol, sp.Expr | float], backend: Backend = FLOAT) -> Evaluator:
        """The compiled (f, Df) for the given parameter values (every parameter needs one)."""
        missing = [str(p) for p in self.parameters if p not in values]
        if missing:
            raise ConfigError(f"{self.name}: no value for parameter(s) {', '.join(missing)}")
        exact = {p: as_rational(v) for p, v in values.items()}
        if self.factory is not None:
            return self.factory(exact, backend)
        return symbolic_evaluator(self.states, self.inputs, self.map, exact, backend)  # type: ignore[arg-type]


def as_rational(value: sp.Expr | float) -> sp.Expr:
    """An exact number: SymPy numbers stay, floats become the rational of their shortest repr."""
    if isinstance(value, sp.Basic):
        return value
    return sp.Rational(repr(float(value)))


def symbolic_evaluator(
    states: Sequence[sp.Symbol],
    inputs: Sequence[sp.Symbol],
    exprs: Sequence[sp.Expr],
    values: Mapping[sp.Symbol, sp.Expr | float],
    backend: Backend = FLOAT,
) -> Evaluator:
    """(f, Df) compiled from expressions with ``sympy.lambdify`` (common subexpressions shared)."""
    subs = {p: as_rational(v) for p, v in values.items()}
    f = sp.Matrix([as_expr(e).subs(subs) for e in exprs])
    J = f.jacobian([*states, *inputs])
    n, k = len(states), len(states) + len(inputs)
    fn = sp.lambdify([*states, *inputs], [*f, *J], modules=backend.modules(), cse=True)

    def evaluate(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(all="ignore"):
            out = backend.asarray(fn(*x, *u))
        return out[:n], out[n:].reshape(n, k)

    return evaluate
