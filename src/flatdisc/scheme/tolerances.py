"""The tolerances of Φ⁻¹: one set, read by the Python inverse (batched and one-point
Newton, the closed form's guards) and by the C emitter (:mod:`flatdisc.export.c`), so
that the three Newton implementations stop by the same rule.

Newton's method for Φ(ξ) = z, with r(ξ) = Φ(ξ) − z and scale s = 1 + ‖z‖∞:

1. converged when ‖r‖∞ ≤ :data:`NEWTON_TOL`·s, checked before each of at most
   :data:`NEWTON_MAXITER` iterations;
2. DΦ(ξ) counts as singular (a chart exit) when it or r is not finite or its 1-norm
   condition number κ₁ = ‖DΦ‖₁‖DΦ⁻¹‖₁ exceeds :data:`COND_MAX`;
3. the step ξ − t·DΦ⁻¹r is accepted for the first t = 1, 1/2, … (at most
   :data:`LINE_SEARCH_HALVINGS` tries) with a finite ‖r‖∞ < (1 − :data:`ARMIJO`·t)·‖r‖∞;
4. where no t is accepted (no descent step: the residual is at the rounding level of Φ)
   the iterate counts as converged if ‖r‖∞ ≤ :data:`STALL_FACTOR`·:data:`NEWTON_TOL`·s,
   and Newton fails otherwise;
5. a converged iterate is polished by up to :data:`POLISH_STEPS` simplified Newton steps
   ξ ← ξ − DΦ⁻¹r with the DΦ⁻¹ of the last iteration (or of DΦ(ξ) where the guess had
   converged at once, if not singular by rule 2), each kept only if it lowers ‖r‖∞, so
   the iterate reaches Φ⁻¹(z) to rounding and cannot drift.

The closed-form inverse refuses a denominator with |d| ≤ :data:`DENOMINATOR_MIN` and a
result whose round trip misses, ‖Φ(ξ) − z‖∞ > :data:`ROUND_TRIP_TOL`·s.
"""

from __future__ import annotations

NEWTON_TOL = 1e-13  # relative residual tolerance: ‖Φ(ξ) − z‖∞ ≤ NEWTON_TOL·(1 + ‖z‖∞)
NEWTON_MAXITER = 60
LINE_SEARCH_HALVINGS = 30  # step lengths t = 1, 1/2, …, 2⁻²⁹
ARMIJO = 1e-4  # sufficient decrease: ‖r(t)‖∞ < (1 − ARMIJO·t)‖r‖∞
STALL_FACTOR = 100.0  # no descent step: converged if ‖r‖∞ ≤ STALL_FACTOR·NEWTON_TOL·(1 + ‖z‖∞)
POLISH_STEPS = 2  # Newton steps after convergence, each kept only if it lowers the residual
COND_MAX = 1e12  # DΦ counts as singular when its 1-norm condition number exceeds this
DENOMINATOR_MIN = 1e-12  # a denominator of the closed form counts as zero when |d| ≤ this
ROUND_TRIP_TOL = 1e-8  # closed form: ‖Φ(ξ) − z‖∞ ≤ ROUND_TRIP_TOL·(1 + ‖z‖∞)
