"""A user-supplied discretization map D'(q, w) = (D₁(q, w), D₂(q, w)) given as expressions.

Either one expression each in the scalars ``q`` and ``w``, applied componentwise, or one
expression per component in ``q1 … qn`` and ``w1 … wn``. The map is checked against

    (i)  D'(q, 0) = (q, q),     (ii)  ∂D₂/∂w − ∂D₁/∂w = I at w = 0,

symbolically, and must be affine, D_j = q + M_j w, so that the discretized linear
system stays linear (the Theorem's part (i)); a map that fails is a :class:`MapError`.
Its linear pair (A_h, B_h) is the general formula of :func:`flatdisc.maps.base.pair_from_matrices`.

The expressions are SymPy objects (or numbers), ``q`` and ``w`` SymPy symbols: a ``str`` is
an :class:`~flatdisc.errors.ExpressionTypeError` (a TypeError), never evaluated; the TOML
``[discretization] d1/d2`` texts go through the restricted parser of
:func:`flatdisc.model.expressions.parse_expression` before they reach this class.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ExpressionTypeError, MapError
from ..lazy_import import sympy as sp
from .base import DiscretizationMap


class Custom(DiscretizationMap):
    """D'(q, w) from expressions; see the module docstring."""

    name = "custom"

    def __init__(
        self,
        d1: Sequence[sp.Expr],
        d2: Sequence[sp.Expr],
        q: Sequence[sp.Symbol],
        w: Sequence[sp.Symbol],
        *,
        source: str = "custom map",
    ) -> None:
        d1, d2 = _expressions(d1, "d1"), _expressions(d2, "d2")
        q, w = _symbols(q, "q"), _symbols(w, "w")
        if not (len(d1) == len(d2) == len(q) == len(w)) or not d1:
            raise MapError(
                f"{source}: d1, d2 need one expression per component (got {len(d1)} and {len(d2)} "
                f"for {len(q)} components)"
            )
        self.d1, self.d2, self.q, self.w, self.source = d1, d2, q, w, source
        k = len(q)
        eye = sp.eye(k)
        zero_w = {wi: 0 for wi in w}
        bad = sp.Matrix(d1).subs(zero_w) - sp.Matrix(q), sp.Matrix(d2).subs(zero_w) - sp.Matrix(q)
        bad_i = [
            f"D{j + 1}[{i}](q, 0) − q = {sp.simplify(e)}"
            for j, m in enumerate(bad)
            for i, e in enumerate(m)
            if sp.simplify(e) != 0
        ]
        if bad_i:
            raise MapError(f"{source}: axiom (i) D'(q, 0) = (q, q) fails: " + "; ".join(bad_i))
        J1 = sp.Matrix(d1).jacobian(w)
        J2 = sp.Matrix(d2).jacobian(w)
        diff = sp.simplify((J2 - J1).subs(zero_w) - eye)
        if diff != sp.zeros(k, k):
            raise MapError(
                f"{source}: axiom (ii) ∂D₂/∂w − ∂D₁/∂w = I at w = 0 fails: the difference minus I is {diff.tolist()}"
            )
        vars_ = [*q, *w]
        for name, d in (("d1", d1), ("d2", d2)):
            jac = sp.Matrix(d).jacobian(vars_)
            if any(sp.simplify(e).free_symbols & set(vars_) for e in jac):
                raise MapError(
                    f"{source}: {name} is not affine in (q, w); flatdisc needs D' = (q + M₁w, q + M₂w) so "
                    "that the discretized linear system stays linear"
                )
        self._M1 = np.array(J1, dtype=float)
        self._M2 = np.array(J2, dtype=float)

    @classmethod
    def componentwise(
        cls, d1: sp.Expr, d2: sp.Expr, q: sp.Symbol, w: sp.Symbol, n: int, *, source: str = "custom map"
    ) -> Custom:
        """The scalar map (d1, d2)(q, w) applied to each of n components."""
        from ..model.expressions import as_expr  # the parser: only where a map is built from text

        d1, d2 = as_expr(d1), as_expr(d2)
        (q,), (w,) = _symbols([q], "q"), _symbols([w], "w")
        qs = sp.symbols(f"q1:{n + 1}", real=True)
        ws = sp.symbols(f"w1:{n + 1}", real=True)
        return cls(
            [d1.subs({q: qi, w: wi}) for qi, wi in zip(qs, ws, strict=True)],
            [d2.subs({q: qi, w: wi}) for qi, wi in zip(qs, ws, strict=True)],
            qs,
            ws,
            source=source,
        )

    def matrices(self, A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        n = np.shape(A)[0]
        if self._M1.shape != (n, n):
            raise MapError(f"{self.source}: the map has {self._M1.shape[0]} components, the coordinates {n}")
        return self._M1, self._M2

    @property
    def order(self) -> float:
        """2 when M₁ = −I/2 (then A_h = I + hA + h²A²/2 + O(h³), as the midpoint rule), else 1:
        A_h = I + hA − h²AM₁A + O(h³) against e^{Ah} = I + hA + h²A²/2 + …"""
        return 2 if np.allclose(self._M1, -0.5 * np.eye(len(self._M1)), rtol=0, atol=1e-15) else 1

    def params(self) -> dict[str, object]:
        return {"map": "custom", "d1": [sp.sstr(e) for e in self.d1], "d2": [sp.sstr(e) for e in self.d2]}


def _expressions(values: Sequence[sp.Expr], what: str) -> list[sp.Expr]:
    """The components of ``d1``/``d2`` as SymPy expressions; a str (or a sequence of str)
    is an :class:`ExpressionTypeError`, never sympified."""
    from ..model.expressions import as_expr

    return [as_expr(e) for e in _items(values, what, "expressions")]


def _symbols(values: Sequence[sp.Symbol], what: str) -> list[sp.Symbol]:
    """``q``/``w`` as a list of SymPy symbols; anything else is an :class:`ExpressionTypeError`."""
    out = _items(values, what, "symbols")
    bad = [type(s).__name__ for s in out if not isinstance(s, sp.Symbol)]
    if bad:
        raise ExpressionTypeError(f"Custom: {what} must hold SymPy symbols, got {', '.join(bad)}")
    return out


def _items(values: object, what: str, kind: str) -> list:
    """``values`` as a list; a str, bytes or a non-iterable is an :class:`ExpressionTypeError`."""
    try:
        if isinstance(values, (str, bytes)):
            raise TypeError
        return list(values)  # type: ignore[call-overload]
    except TypeError:
        raise ExpressionTypeError(
            f"Custom: {what} must be a sequence of SymPy {kind}, got {type(values).__name__} "
            "(text is parsed by flatdisc.model.expressions.parse_expression)"
        ) from None
