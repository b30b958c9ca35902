"""Small constructions shared by the tests."""

from __future__ import annotations

import numpy as np


def chart_points(model, count: int, spread: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` states ξ within ``spread``·(1 + |ξ₀|) of the model's operating point and
    inputs v in [−2, 2], drawn with ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    op = np.array(model.operating_point, dtype=float)
    xi = op + spread * rng.uniform(-1, 1, size=(count, model.n_xi)) * (1 + np.abs(op))
    v = rng.uniform(-2, 2, size=(count, model.n_v))
    return xi, v


def brunovsky(kappa):
    """(A, B) in Brunovsky form with chain lengths kappa."""
    n, m = sum(kappa), len(kappa)
    A, B = np.zeros((n, n)), np.zeros((n, m))
    start = 0
    for i, k in enumerate(kappa):
        for j in range(k - 1):
            A[start + j, start + j + 1] = 1
        B[start + k - 1, i] = 1
        start += k
    return A, B


def _as_sympy(value):
    """A SymPy expression from a printed string (restricted parser, its own names as real
    symbols) or from a SymPy object (its symbols replaced by real symbols of the same name)."""
    import re

    import sympy as sp

    from flatdisc.model.expressions import RESERVED, parse_expression

    if isinstance(value, str):
        names = set(re.findall(r"[A-Za-z_]\w*", value)) - set(RESERVED)
        return parse_expression(value, {n: sp.Symbol(n, real=True) for n in names})
    value = sp.sympify(value)  # test helper: SymPy objects and numbers only
    return value.xreplace({s: sp.Symbol(s.name, real=True) for s in value.free_symbols})


def same_expressions(actual, expected) -> bool:
    """Pairwise equal as mathematics, ``simplify(a − b) == 0``, not as printed text."""
    import sympy as sp

    actual, expected = list(actual), list(expected)
    return len(actual) == len(expected) and all(
        sp.simplify(_as_sympy(a) - _as_sympy(b)) == 0 for a, b in zip(actual, expected, strict=True)
    )
