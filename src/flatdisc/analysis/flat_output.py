"""Checking a candidate flat output by the rank test, in discrete and in continuous time.

Discrete time: y = φ(x, u, u⁺, …, u^{[p]}) is a flat output of x⁺ = f(x, u) iff, for the
forward shifts y^{[j]} = φ(x_j, u_j, …, u_{j+p}) along x_{j+1} = f(x_j, u_j), there is an N
with

    rank ∂(y, y⁺, …, y^{[N]})/∂(x, u_0, …, u_{N+p}) = m(N + 1)     (the shifts are independent)
    dx, du_0 ∈ span{dy, dy⁺, …, dy^{[N]}}                            (x and u are functions of them)

Continuous time is the same with time derivatives y^{(j)} = (d/dt)^j φ, d/dt = f·∂_x +
Σ u^{(l+1)}·∂_{u^{(l)}}, instead of shifts. Both are decided by generic ranks of the
Jacobians at a random point (seeded, reported); N is searched up to (p + 1)·n + 1, and
the Jacobians of y^{[j]} / y^{(j)} are only built up to the order the decision needs.

Precision. At small h the shifts y, y⁺, … are O(h^j)-close, so the singular values of the
stacked Jacobian span many decades; like the distribution dimensions of the forward-
flatness test, a check whose rank decisions were not clear-cut in double precision is
repeated with 40 and then 80 digits (:data:`~flatdisc.analysis.generic.PRECISIONS`). A
check that is still not clear-cut is reported ``decided = False`` with its margins.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp

from ..errors import ConfigError
from ..model.expressions import as_expr
from ..model.system import ContinuousSystem
from .discrete import DiscreteSystem
from .generic import FLOAT, PRECISIONS, Backend, RankLog, rank_of, rational_point, sample_parameters


@dataclass(frozen=True)
class FlatOutputCheck:
    """``is_flat_output``; ``order`` the N at which x and u became functions of the
    shifts/derivatives; ``ranks`` the rank of the stacked Jacobian for N = 0, 1, …;
    ``decided`` whether every rank decision was clear-cut at the final arithmetic."""

    is_flat_output: bool
    output: tuple[str, ...]
    order: int | None
    ranks: tuple[int, ...]
    reason: str
    seed: int
    point: tuple[str, ...]
    parameters: dict[str, str]
    margins: dict[str, Any] = field(default_factory=dict)
    decided: bool = True

    def as_dict(self) -> dict[str, Any]:
        return {
            "is_flat_output": self.is_flat_output,
            "decided": self.decided,
            "output": list(self.output),
            "order": self.order,
            "ranks": list(self.ranks),
            "reason": self.reason,
            "seed": self.seed,
            "point": list(self.point),
            "parameters": dict(self.parameters),
            "rank_margins": dict(self.margins),
        }


Blocks = Callable[[int], np.ndarray]
"""j ↦ the Jacobian of y^{[j]} (or y^{(j)}) with respect to all variables (m rows)."""


def _decide(
    block: Blocks, count: int, selectors: np.ndarray, m: int, log: RankLog, bk: Backend
) -> tuple[bool, int | None, list[int], str]:
    ranks: list[int] = []
    blocks: list[np.ndarray] = []
    for N in range(count):
        blocks.append(block(N))
        stack = np.vstack(blocks)
        cols = stack.shape[1]
        r = rank_of(stack, log, bk)
        ranks.append(r)
        if r < m * (N + 1):
            return (
                False,
                None,
                ranks,
                f"the components of y and its shifts up to order {N} are dependent (rank {r} < {m * (N + 1)})",
            )
        sel = selectors[:, :cols]
        if rank_of(np.vstack([stack, sel]), log, bk) == r:
            return True, N, ranks, f"x and u are functions of y and its shifts up to order {N}"
    N = count - 1
    return False, None, ranks, f"x and u are not functions of y and its shifts up to order {N} (the search bound)"


def _escalating(
    run: Callable[[Backend], tuple[bool, int | None, list[int], str, RankLog]], precision: int | None
) -> tuple[tuple[bool, int | None, list[int], str], dict[str, Any], bool]:
    """Run a rank check in double precision, then at 40 and 80 digits while its rank
    decisions are not clear-cut; (the decision, its margins, whether it was clear-cut)."""
    ladder = [FLOAT, *(Backend(d) for d in PRECISIONS)] if precision is None else [Backend(precision)]
    history: list[str] = []
    for bk in ladder:
        with bk.context():
            ok, order, ranks, reason, log = run(bk)
        clear = log.clear_cut(bk)
        if clear:
            break
        history.append(f"{bk.name}: {'pass' if ok else 'fail'} ({log.margins()})")
    margins = {**log.as_dict(), "arithmetic": bk.name}
    if history:
        margins["not_clear_cut"] = history
    return (ok, order, ranks, reason), margins, clear


def _checked(
    run: Callable[[Backend], tuple[bool, int | None, list[int], str, RankLog]],
    precision: int | None,
    output: Sequence[sp.Expr],
    seed: int,
    point: Sequence[sp.Expr],
    values: Mapping[sp.Symbol, sp.Expr],
    *,
    derivatives: bool = False,
) -> FlatOutputCheck:
    """The rank check ``run`` decided by :func:`_escalating`, as a :class:`FlatOutputCheck`
    of ``output`` at ``point`` (``derivatives``: the reason speaks of time derivatives, not shifts)."""
    (ok, order, ranks, reason), margins, clear = _escalating(run, precision)
    if derivatives:
        reason = reason.replace("shifts", "time derivatives")
    return FlatOutputCheck(
        ok,
        tuple(sp.sstr(e) for e in output),
        order,
        tuple(ranks),
        reason,
        seed,
        tuple(sp.sstr(c) for c in point),
        {str(k): sp.sstr(v) for k, v in values.items()},
        margins,
        clear,
    )


def check_discrete_flat_output(
    system: DiscreteSystem,
    output: Sequence[sp.Expr],
    *,
    input_shifts: Sequence[Sequence[sp.Symbol]] = (),
    seed: int = 0,
    max_order: int | None = None,
    precision: int | None = None,
) -> FlatOutputCheck:
    """The discrete rank test of the module docstring; ``input_shifts[l]`` are the symbols
    standing for u^{[l+1]} in ``output``. ``precision`` None: adaptive (see the module
    docstring); a number: that many digits."""
    n, m = system.n, system.m
    output = [as_expr(e) for e in output]
    if len(output) != m:
        raise ConfigError(f"{system.name}: a flat output has m = {m} components, got {len(output)}")
    p = len(input_shifts)
    shifts = [tuple(system.inputs), *[tuple(s) for s in input_shifts]]
    allowed = set(system.states) | {s for sh in shifts for s in sh} | set(system.parameters)
    for i, e in enumerate(output):
        bad = e.free_symbols - allowed
        if bad:
            raise ConfigError(f"{system.name}: flat output [{i}] uses undeclared {', '.join(sorted(map(str, bad)))}")
    N_max = (p + 1) * n + 1 if max_order is None else max_order
    rng = random.Random(seed)
    values = sample_parameters(system.parameters, rng)
    subs = dict(values)
    phi = sp.Matrix([e.subs(subs) for e in output])
    args = [*system.states, *[s for sh in shifts for s in sh]]
    exprs = [*phi, *phi.jacobian(args)]
    op = system.operating_point
    spread = 0.1 if op is not None else 0.5
    x0 = rational_point(rng, op[:n] if op is not None else None, n, spread)
    us = [rational_point(rng, None, m, 0.3) for _ in range(N_max + p + 1)]
    point = [*x0, *[c for u in us for c in u]]
    total = n + m * len(us)

    compiled: dict[str, Callable[..., Any]] = {}

    def run(bk: Backend) -> tuple[bool, int | None, list[int], str, RankLog]:
        ev = system.evaluator(values, bk)
        if bk.modules() not in compiled:  # one lambdify per module set, reused by the escalation
            compiled[bk.modules()] = sp.lambdify(args, exprs, modules=bk.modules(), cse=True)
        fn = compiled[bk.modules()]
        eye = np.eye(total)
        E = bk.asarray(eye)
        X = E[:n].copy()
        us_b = [bk.asarray(u) for u in us]
        state = {"x": bk.asarray(x0), "X": X, "j": 0}

        def u_sel(i: int) -> np.ndarray:
            return E[n + m * i : n + m * (i + 1)]

        def block(j: int) -> np.ndarray:
            # the shifts are generated in order: advance the state from j − 1 to j first
            while state["j"] < j:
                k = state["j"]
                fx, Df = ev(state["x"], us_b[k])
                state["X"] = Df[:, :n] @ state["X"] + Df[:, n:] @ u_sel(k)
                state["x"] = fx
                state["j"] = k + 1
            uj = np.concatenate([us_b[j + k] for k in range(p + 1)])
            with np.errstate(all="ignore"):
                out = bk.asarray(list(fn(*state["x"], *uj)))
            J = out[m:].reshape(m, n + m * (p + 1))
            row = J[:, :n] @ state["X"]
            for k in range(p + 1):
                row = row + J[:, n + m * k : n + m * (k + 1)] @ u_sel(j + k)
            if not bk.isfinite(row):
                raise FloatingPointError("non-finite entries in a rank computation")
            return row

        selectors = np.vstack([E[:n], u_sel(0)])
        log = RankLog()
        return (*_decide(block, N_max + 1, selectors, m, log, bk), log)

    return _checked(run, precision, output, seed, point, values)


def input_derivatives(inputs: Sequence[sp.Symbol], order: int) -> list[tuple[sp.Symbol, ...]]:
    """Symbols u^{(1)}, …, u^{(order)} named u_d1, u_d2, …"""
    return [tuple(sp.Symbol(f"{u.name}_d{k}", real=True) for u in inputs) for k in range(1, order + 1)]


def check_continuous_flat_output(
    system: ContinuousSystem,
    output: Sequence[sp.Expr],
    *,
    input_derivative_symbols: Sequence[Sequence[sp.Symbol]] = (),
    seed: int = 0,
    max_order: int | None = None,
    precision: int | None = None,
) -> FlatOutputCheck:
    """The continuous-time rank test (time derivatives instead of shifts). The derivative
    y^{(j)} and its Jacobian are built symbolically only up to the order the decision
    reaches, each once (they are kept across a precision escalation)."""
    n, m = system.n, system.m
    output = [as_expr(e) for e in output]
    if len(output) != m:
        raise ConfigError(f"{system.name}: a flat output has m = {m} components, got {len(output)}")
    p = len(input_derivative_symbols)
    N_max = (p + 1) * n + 1 if max_order is None else max_order
    given = [tuple(system.inputs), *[tuple(s) for s in input_derivative_symbols]]
    extra = input_derivatives(system.inputs, N_max + p + 1)[p:]
    ders = [*given, *extra]
    rng = random.Random(seed)
    values = sample_parameters(system.parameters, rng)
    subs = dict(values)
    f = [e.subs(subs) for e in system.dynamics]

    def ddt(e: sp.Expr) -> sp.Expr:
        out = sum((sp.diff(e, xi) * fi for xi, fi in zip(system.states, f, strict=True)), sp.Integer(0))
        for level in range(len(ders) - 1):
            for a, b in zip(ders[level], ders[level + 1], strict=True):
                out += sp.diff(e, a) * b
        return out

    args = [*system.states, *[s for d in ders for s in d]]
    op = system.operating_point
    spread = 0.1 if op is not None else 0.5
    x0 = rational_point(rng, op[: system.n] if op is not None else None, n, spread)
    us = [rational_point(rng, None, m, 0.3) for _ in ders]
    point = [*x0, *[c for u in us for c in u]]
    total = len(args)
    levels: list[list[sp.Expr]] = [[e.subs(subs) for e in output]]
    jacobians: list[tuple[list[sp.Expr], list[int]]] = []

    def jacobian(j: int) -> tuple[list[sp.Expr], list[int]]:
        while len(jacobians) <= j:
            k = len(jacobians)
            if k > 0 and len(levels) <= k:
                levels.append([ddt(e) for e in levels[k - 1]])
            current = levels[k]
            used = sorted({args.index(s) for e in current for s in e.free_symbols if s in args})
            jacobians.append(([sp.diff(e, args[c]) for e in current for c in used], used))
        return jacobians[j]

    compiled: dict[tuple[int, str], Callable[..., Any]] = {}

    def numeric(j: int, modules: str) -> Callable[..., Any]:
        # one lambdify per order and module set: the escalation to 40 and 80 digits reuses
        # the mpmath function, a repeated order is not compiled again
        key = (j, modules)
        if key not in compiled:
            entries, used = jacobian(j)
            compiled[key] = sp.lambdify([args[c] for c in used], entries, modules=modules, cse=True)
        return compiled[key]

    def run(bk: Backend) -> tuple[bool, int | None, list[int], str, RankLog]:
        values_pt = [bk.number(c) for c in point]

        def block(j: int) -> np.ndarray:
            _, used = jacobian(j)
            row = bk.asarray(np.zeros((m, total)))
            if used:
                fn = numeric(j, bk.modules())
                with np.errstate(all="ignore"):
                    vals = bk.asarray(list(fn(*[values_pt[c] for c in used]))).reshape(m, len(used))
                row[:, used] = vals
            if not bk.isfinite(row):
                raise FloatingPointError("non-finite entries in a rank computation")
            return row

        selectors = bk.asarray(np.eye(n + m, total))
        log = RankLog()
        return (*_decide(block, N_max + 1, selectors, m, log, bk), log)

    return _checked(run, precision, output, seed, point, values, derivatives=True)
