"""Symbolic models: a continuous-time system x' = f(x, u) and a flatness certificate.

Both are plain values holding SymPy objects; nothing numeric happens here. Their
constructors take SymPy symbols and expressions (or numbers): a ``str`` is an
:class:`~flatdisc.errors.ExpressionTypeError` (also a TypeError), never sympified — text
goes through :func:`flatdisc.model.expressions.parse_expression`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import sympy as sp

from ..errors import ConfigError, ExpressionTypeError
from .expressions import as_expr


def require_unique_names(owner: str, symbols: Sequence[sp.Symbol]) -> None:
    """A ConfigError naming the symbols declared more than once."""
    names = [str(s) for s in symbols]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{owner}: symbol(s) declared twice: {', '.join(dup)}")


@dataclass(frozen=True)
class ContinuousSystem:
    """x' = f(x, u) with named states x ∈ Rⁿ, inputs u ∈ Rᵐ and parameters p.

    ``parameters`` maps each parameter symbol to its numeric value, or to ``None`` when
    it is kept symbolic (a positive symbol). Symbolic checks treat every parameter as a
    symbol; numerics substitute the values.
    """

    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    dynamics: tuple[sp.Expr, ...]
    parameters: Mapping[sp.Symbol, float | None] = field(default_factory=dict)
    operating_point: tuple[float, ...] | None = None
    name: str = "system"

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", _symbol_tuple(self.states, "states"))
        object.__setattr__(self, "inputs", _symbol_tuple(self.inputs, "inputs"))
        object.__setattr__(self, "dynamics", _expr_tuple(self.dynamics, "dynamics"))
        _symbol_tuple(tuple(self.parameters), "parameters")
        if len(self.dynamics) != len(self.states):
            raise ConfigError(f"{self.name}: {len(self.dynamics)} dynamics for {len(self.states)} states")
        require_unique_names(self.name, (*self.states, *self.inputs, *self.parameters))

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.inputs)

    def parameter_values(self) -> dict[sp.Symbol, sp.Expr]:
        """Substitution for the numerics; a symbolic parameter here is an error."""
        missing = [str(p) for p, v in self.parameters.items() if v is None]
        if missing:
            raise ConfigError(
                f"{self.name}: parameter(s) {', '.join(missing)} are symbolic; give numeric values to build numerics"
            )
        return {p: sp.Rational(repr(float(v))) for p, v in self.parameters.items()}


@dataclass(frozen=True)
class Certificate:
    """An endogenous dynamic compensator, a feedback and linearizing coordinates.

        y' = g(x, y, v),   u = ψ(x, y, v),   z = Φ(x, y)

    claimed to satisfy DΦ(ξ)·F(ξ, v) = AΦ(ξ) + Bv with ξ = (x, y) and
    F(ξ, v) = (f(x, ψ(x, y, v)), g(x, y, v)). Unverified until passed to
    :func:`flatdisc.certificate.verify`.
    """

    compensator_states: tuple[sp.Symbol, ...]
    new_inputs: tuple[sp.Symbol, ...]
    compensator_dynamics: tuple[sp.Expr, ...]
    feedback: tuple[sp.Expr, ...]
    coordinates: tuple[sp.Expr, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "compensator_states", _symbol_tuple(self.compensator_states, "compensator_states"))
        object.__setattr__(self, "new_inputs", _symbol_tuple(self.new_inputs, "new_inputs"))
        for name in ("compensator_dynamics", "feedback", "coordinates"):
            object.__setattr__(self, name, _expr_tuple(getattr(self, name), name))


def _items(values: object, what: str) -> tuple:
    """``values`` as a tuple; a str, bytes or a non-iterable is an :class:`ExpressionTypeError`."""
    try:
        if isinstance(values, (str, bytes)):
            raise TypeError
        return tuple(values)  # type: ignore[arg-type]
    except TypeError:
        raise ExpressionTypeError(
            f"{what}: expected a sequence of SymPy objects, got {type(values).__name__} "
            "(text is parsed by flatdisc.model.expressions.parse_expression)"
        ) from None


def _symbol_tuple(values: object, what: str) -> tuple[sp.Symbol, ...]:
    out = _items(values, what)
    bad = [type(s).__name__ for s in out if not isinstance(s, sp.Symbol)]
    if bad:
        raise ExpressionTypeError(f"{what}: expected SymPy symbols (flatdisc.symbols), got {', '.join(bad)}")
    return out


def _expr_tuple(values: object, what: str) -> tuple[sp.Expr, ...]:
    return tuple(as_expr(e) for e in _items(values, what))


def symbols(names: Sequence[str], **assumptions: bool) -> tuple[sp.Symbol, ...]:
    """SymPy symbols for ``names`` (real unless told otherwise); ``names`` is a sequence of
    identifiers (a single ``str`` is an :class:`ExpressionTypeError`: write ``["x1", "x2"]``)."""
    if isinstance(names, str) or not all(isinstance(n, str) and n.isidentifier() for n in _items(names, "symbols")):
        raise ExpressionTypeError(f"symbols: expected a list of identifiers, got {names!r:.80}")
    assumptions.setdefault("real", True)
    return tuple(sp.Symbol(n, **assumptions) for n in names)
