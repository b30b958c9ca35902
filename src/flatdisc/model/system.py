"""Symbolic models: a continuous-time system x' = f(x, u) and a flatness certificate.

Both are plain values holding SymPy objects; nothing numeric happens here. Their
constructors take SymPy symbols and expressions (or numbers): a ``str`` is an
:class:`~flatdisc.errors.ExpressionTypeError` (also a TypeError), never sympified — text
goes through :func:`flatdisc.model.expressions.parse_expression`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from ..errors import ConfigError, ExpressionTypeError
from ..lazy_import import sympy as sp
from .manifold import Manifold, manifold_dimension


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
    #: blocks of states constrained to a manifold (SO(3), S¹, S², S³); empty: x ∈ Rⁿ
    manifolds: tuple[Manifold, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", _symbol_tuple(self.states, "states"))
        object.__setattr__(self, "manifolds", tuple(self.manifolds))
        object.__setattr__(self, "inputs", _symbol_tuple(self.inputs, "inputs"))
        object.__setattr__(self, "dynamics", _expr_tuple(self.dynamics, "dynamics"))
        _symbol_tuple(tuple(self.parameters), "parameters")
        if len(self.dynamics) != len(self.states):
            raise ConfigError(f"{self.name}: {len(self.dynamics)} dynamics for {len(self.states)} states")
        require_unique_names(self.name, (*self.states, *self.inputs, *self.parameters))
        seen: set[sp.Symbol] = set()
        for b in self.manifolds:
            if not isinstance(b, Manifold):
                raise ExpressionTypeError(f"{self.name}: manifolds: expected Manifold blocks, got {type(b).__name__}")
            bad = [str(q) for q in b.states if q not in self.states or q in seen]
            if bad:
                raise ConfigError(
                    f"{self.name}: {b.kind} block: {', '.join(bad)} not a state, or already in another manifold block"
                )
            seen.update(b.states)

    @property
    def n(self) -> int:
        """The number of (ambient) state coordinates."""
        return len(self.states)

    @property
    def dim(self) -> int:
        """The dimension of the state manifold: n less the constraints of the manifold blocks."""
        return manifold_dimension(self.n, self.manifolds)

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
        values = {p: sp.Rational(repr(float(v))) for p, v in self.parameters.items()}
        check_parameter_values(
            ((f"{self.name}: dynamics[{i}]", e) for i, e in enumerate(self.dynamics)), self.parameters
        )
        return values


def _values(parameters: Mapping[sp.Symbol, float | None]) -> dict[sp.Symbol, sp.Rational]:
    """The numeric parameter values as exact rationals of their decimal text (0.05 → 1/20)."""
    return {p: sp.Rational(repr(float(v))) for p, v in parameters.items() if v is not None}


def _unreal(e: sp.Expr) -> sp.Expr | None:
    """A constant part of ``e`` that is not a real number (or not finite), if any."""
    for node in sp.preorder_traversal(e):
        if node in (sp.zoo, sp.nan, sp.oo, sp.S.NegativeInfinity):
            return node
        if node.is_number and not node.is_Rational and node.is_extended_real is False:
            return node
    return None


def check_parameter_values(items: Iterable[tuple[str, sp.Expr]], parameters: Mapping[sp.Symbol, float | None]) -> None:
    """Each expression (``(where, expr)``) stays real and finite when the numeric parameter
    values are substituted exactly: a value that makes a denominator vanish (k = 0 in
    ``v/k``), a logarithm's argument zero or a root of a negative constant is a
    :class:`ConfigError` naming the parameter(s), their value(s) and the expression.
    Symbolic parameters stay symbols."""
    values = _values(parameters)
    if not values:
        return
    for where, expr in items:
        used = {p: v for p, v in values.items() if p in expr.free_symbols}
        if not used:
            continue
        bad = _unreal(expr.xreplace(used))
        if bad is None:
            continue
        culprits = [p for p, v in used.items() if _unreal(expr.xreplace({p: v})) is not None] or list(used)
        given = ", ".join(f"{p} = {parameters[p]:g}" for p in culprits)
        why = "a denominator vanishes" if bad in (sp.zoo, sp.nan) else f"it contains {sp.sstr(bad)}"
        raise ConfigError(
            f"{where} = {_text(expr)} is not finite and real for the parameter value(s) {given} ({why}); "
            "change the value or the expression"
        )


def with_parameter_values(
    items: Iterable[tuple[str, sp.Expr]], parameters: Mapping[sp.Symbol, float | None], *, what: str = "evaluated"
) -> tuple[sp.Expr, ...]:
    """The expressions with the numeric parameters substituted exactly, for an expression that
    must be evaluated numerically (a reference φ*(t)): a symbolic parameter in one is a
    :class:`ConfigError` naming it, and so is a value that makes it not finite or not real."""
    items = list(items)
    symbolic = {p for p, v in parameters.items() if v is None}
    for where, expr in items:
        kept = sorted(str(p) for p in expr.free_symbols & symbolic)
        if kept:
            raise ConfigError(
                f"{where}: parameter(s) {', '.join(kept)} are symbolic, but this expression is {what}: "
                "give numeric values in [parameters]"
            )
    check_parameter_values(items, parameters)
    values = _values(parameters)
    return tuple(expr.xreplace({p: v for p, v in values.items() if p in expr.free_symbols}) for _, expr in items)


def model_expressions(system: ContinuousSystem, certificate: Certificate, source: str) -> list[tuple[str, sp.Expr]]:
    """(where, expression) of the dynamics and the certificate, for :func:`check_parameter_values`."""
    out = [(f"{source}: [system] dynamics[{i}]", e) for i, e in enumerate(system.dynamics)]
    for key in ("compensator_dynamics", "feedback", "coordinates"):
        out += [(f"{source}: [linearization] {key}[{i}]", e) for i, e in enumerate(getattr(certificate, key))]
    return out


def _text(e: sp.Expr) -> str:
    text = sp.sstr(e)
    return text if len(text) <= 200 else text[:180] + "..."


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
    #: a closed-form Φ⁻¹ given by the user: ξ = (x, y) as expressions in ``inverse_symbols``
    #: (the coordinates z, in the order of ``coordinates``); empty: Φ⁻¹ is computed
    inverse: tuple[sp.Expr, ...] = ()
    inverse_symbols: tuple[sp.Symbol, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "compensator_states", _symbol_tuple(self.compensator_states, "compensator_states"))
        object.__setattr__(self, "new_inputs", _symbol_tuple(self.new_inputs, "new_inputs"))
        for name in ("compensator_dynamics", "feedback", "coordinates", "inverse"):
            object.__setattr__(self, name, _expr_tuple(getattr(self, name), name))
        object.__setattr__(self, "inverse_symbols", _symbol_tuple(self.inverse_symbols, "inverse_symbols"))
        if bool(self.inverse) != bool(self.inverse_symbols):
            raise ExpressionTypeError("inverse and inverse_symbols go together (ξ = Φ⁻¹(z) and the symbols z)")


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
    from .expressions import as_expr  # the parser, loaded where a system is built

    return tuple(as_expr(e) for e in _items(values, what))


def symbols(names: Sequence[str], **assumptions: bool) -> tuple[sp.Symbol, ...]:
    """SymPy symbols for ``names`` (real unless told otherwise); ``names`` is a sequence of
    identifiers (a single ``str`` is an :class:`ExpressionTypeError`: write ``["x1", "x2"]``),
    the names a config may declare (:func:`~flatdisc.model.expressions.name_problem`: ASCII,
    no keyword, no ``E``, ``I``, ``pi``, function name, …)."""
    from .expressions import name_problem

    if isinstance(names, str) or not all(isinstance(n, str) and n.isidentifier() for n in _items(names, "symbols")):
        raise ExpressionTypeError(f"symbols: expected a list of identifiers, got {names!r:.80}")
    for n in names:
        problem = name_problem(n)  # the names a config may declare: printouts parse back
        if problem:
            raise ExpressionTypeError(f"symbols: {problem}")
    assumptions.setdefault("real", True)
    return tuple(sp.Symbol(n, **assumptions) for n in names)
