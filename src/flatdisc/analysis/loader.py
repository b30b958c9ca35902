"""Loading a discrete-time system from TOML::

    name = "example"
    [parameters]              # optional: numbers, or "symbolic" (a positive symbol)
    a = 0.5
    [discrete_system]
    states = ["x1", "x2", "x3"]
    inputs = ["u1", "u2"]
    map = ["u1", "u2", "x3 + x1*u2 + x2*u1"]     # x⁺ = f(x, u)
    operating_point = [0.0, 0.0, 0.0]            # optional: where to sample around
    flat_output = ["x3 - x1*x2"]                 # optional: a candidate to check

Every string goes through the restricted parser; every error is a :class:`ConfigError`
naming the file, the key and the text.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sympy as sp

from ..config.reader import Reader, declare_states_inputs, read_header, read_toml
from ..errors import ConfigError
from ..model.system import ContinuousSystem, check_parameter_values
from .discrete import DiscreteSystem


@dataclass(frozen=True)
class DiscreteProblem:
    """A ``[discrete_system]`` file: the system and an optional candidate flat output."""

    system: DiscreteSystem
    candidate: tuple[sp.Expr, ...] | None
    source: str


def is_discrete(data: Mapping[str, Any]) -> bool:
    """Whether parsed config data describe a discrete-time system."""
    return "discrete_system" in data


def load_discrete(path: str | Path) -> DiscreteProblem:
    """Load a ``[discrete_system]`` file."""
    data, source = read_toml(path)
    return discrete_from_dict(data, source=source)


def discrete_from_dict(data: Mapping[str, Any], *, source: str = "config") -> DiscreteProblem:
    """Build a :class:`DiscreteProblem` from parsed TOML data."""
    root = Reader(source, data)
    # a [discrete_system] file is the map alone: a [system] or any continuous-time section
    # beside it would be silently ignored
    if "system" in data:
        raise ConfigError(
            f"{source}: [system] and [discrete_system] exclude each other (a file describes either "
            "x' = f(x, u) or the map x⁺ = f(x, u)); remove one"
        )
    root.only("name", "parameters", "discrete_system")
    taken: dict[str, sp.Symbol] = {}
    name, params, _ = read_header(root, taken, step_symbol=False)
    tab = root.table("discrete_system")
    assert tab is not None
    x, u = declare_states_inputs(tab, taken)
    syms = {s.name: s for s in (*x, *u, *params)}
    f = tab.exprs("map", syms, length=len(x))
    op = tab.numbers("operating_point", default=None)
    if op is not None and len(op) != len(x):
        raise ConfigError(f"{tab.where('operating_point')}: has {len(op)} entries, expected {len(x)}")
    candidate = tab.exprs("flat_output", syms, length=len(u), required=False)
    unknown = set(tab.data) - {"states", "inputs", "map", "operating_point", "flat_output"}
    if unknown:
        raise ConfigError(
            f"{tab.where(sorted(unknown)[0])}: unknown key (allowed: states, inputs, map, operating_point, flat_output)"
        )
    named = [(tab.where("map", i), e) for i, e in enumerate(f)]
    check_parameter_values(named + [(tab.where("flat_output", i), e) for i, e in enumerate(candidate or ())], params)
    system = DiscreteSystem(x, u, f, params, name=name, scheme=None, operating_point=op)
    return DiscreteProblem(system, candidate, source)


@dataclass(frozen=True)
class OriginalProblem:
    """The parts of a continuous config that the Euler/RK4 map of the *original* system
    x' = f(x, u) needs: the system and the step h. No certificate and no flat outputs."""

    name: str
    source: str
    system: ContinuousSystem
    h: float | sp.Symbol


def original_from_dict(data: Mapping[str, Any], *, source: str = "config") -> OriginalProblem:
    """Read [parameters], [system] and the step h of [discretization] (h = "symbolic" in
    [parameters] keeps it symbolic); [linearization] and the experiment sections are not read."""
    root = Reader(source, data)
    taken: dict[str, sp.Symbol] = {}
    name, params, h_symbol = read_header(root, taken)
    sys_t = root.table("system")
    assert sys_t is not None
    x, u = declare_states_inputs(sys_t, taken)
    f = sys_t.exprs("dynamics", {s.name: s for s in (*x, *u, *params)}, length=len(x))
    op = sys_t.numbers("operating_point", default=None)
    if op is not None and len(op) < len(x):
        raise ConfigError(f"{sys_t.where('operating_point')}: has {len(op)} entries, expected at least {len(x)}")
    h: float | sp.Symbol
    if h_symbol is not None:
        h = h_symbol
    else:
        disc = root.table("discretization", required=False)
        if disc is None or "h" not in disc.data:
            raise ConfigError(f"{source}: [discretization] h is needed to discretize the original system")
        h = disc.number("h", positive=True)
    system = ContinuousSystem(x, u, f, params, tuple(op) if op is not None else None, name=name)
    return OriginalProblem(name, source, system, h)
