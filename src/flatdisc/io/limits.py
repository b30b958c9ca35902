"""The resource limits of every command, in one place (README "Limits" lists them and why).

Each limit is what finishes within a few minutes on a 2-core machine (times measured on
one, with the bundled examples and integrator chains; README gives them). Anything beyond
a limit is refused *before* the heavy work starts, with a :class:`ConfigError` that names
the limit and how to stay within it; anything within a limit that takes longer than a
few seconds prints progress lines on stderr.

The cost models behind the limits (N samples, K = horizon/h steps, S RK4 substeps):

- ``run`` and the tracking of ``plan``: one ``solve_ivp`` interval per step, about
  0.3 ms each, and the trajectory in memory and in trajectory.csv (≈ 600 bytes a step):
  K ≤ :data:`MAX_STEPS`.
- ``run`` with the RK4 plant (``[simulation] plant = { method = "rk4", substeps = S }``,
  also ``plan``'s validations): one sample's scalar RK4, about 1–2 µs per substep:
  K·S ≤ :data:`MAX_RUN_SUBSTEPS`, S ≤ :data:`MAX_SUBSTEPS`.
- ``sweep``: the batched controller and model per sample and step (≈ 1–4 µs) and the
  batched RK4 per substep (≈ 0.1 µs): N ≤ :data:`MAX_SAMPLES` (also the rows of an
  initial-states file; the sweep runs in chunks and streams sweep.csv, sweep.json keeps the statistics
  and the first 1000 records),
  N·K ≤ :data:`MAX_SAMPLE_STEPS`, N·K·S ≤ :data:`MAX_RK4_SUBSTEPS`,
  S ≤ :data:`MAX_SUBSTEPS`; the samples integrated with ``solve_ivp`` (all of them with
  ``--integrator solve_ivp``, the first ``--check`` M otherwise) cost a ``solve_ivp``
  interval each step: (their number)·K ≤ :data:`MAX_STEPS`.
- ``compare``: the finest of its step sizes h/2^(L−1) runs every scheme and an accurate
  ODE solution over the horizon: K·2^(L−1) ≤ :data:`MAX_COMPARE_STEPS`,
  L ≤ :data:`MAX_COMPARE_LEVELS`.
- symbolic verification (``check``, ``derive``, ``export``, and the first step of every
  command): check + build grew like (n + r)^3.7 to n + r = 64 and now like (n + r)^1.8–2.1
  (benchmarks/bench_symbolic.py; derivation from flat outputs grows faster): n + r ≤ :data:`MAX_STATES`.
- the numerical difference-flatness test (``analyze``, the verdicts of ``compare``): the
  fibres of the k-fold map in up to 80-digit arithmetic, whose map evaluations double with
  each k (exponential in n): n ≤ :data:`MAX_ANALYZE_STATES` for the discrete system tested.
- ``plan``: :data:`MAX_PLAN_STEPS` samples (the sparse direct solve), at most
  :data:`MAX_BOUNDED_DECISIONS` decisions of a bounded plan (dense SLSQP, O(d³)).
"""

from __future__ import annotations

from ..errors import ConfigError

MAX_STEPS = 200_000  # run: ~1 min, ~0.9 GB, a 120 MB trajectory.csv on 2 cores
MAX_SAMPLES = 100_000  # sweep: samples or initial-state rows (chunked: ~230 MiB peak, sweep.json 0.6 MB)
MAX_DISTRIBUTED_SAMPLES = 1_000_000  # sweep --scheduler: the client keeps ~200 B per sample (~200 MB); work ×10
MAX_SAMPLE_STEPS = 20_000_000  # sweep: samples × steps (~80 s at 10⁵ × 200)
MAX_RK4_SUBSTEPS = 1_000_000_000  # sweep: samples × steps × substeps (~2 min)
MAX_SUBSTEPS = 10_000  # sweep --substeps; [simulation] plant = { method = "rk4", substeps }
MAX_RUN_SUBSTEPS = 50_000_000  # run/plan with the RK4 plant: steps × substeps (~1–2 min of scalar RK4)
MAX_COMPARE_STEPS = 150_000  # compare: steps of the finest level (seed, 10 levels: 102,400 steps, ~1 min)
MAX_COMPARE_LEVELS = 10  # compare --levels
MAX_DEFINITIONS = 200  # [definitions]: named subexpressions (each substituted fully)
MAX_STATES = 64  # n + r for symbolic verification (check + build of a 64-state chained system ~4 s CPU)
MAX_ANALYZE_STATES = 8  # analyze: states of the discrete system tested (8-chain ~35 s)
MAX_PLAN_STEPS = 200_000  # plan: the sparse direct solve stays within seconds and ~1 GB
MAX_BOUNDED_DECISIONS = 2_000  # plan with bounds: SLSQP is dense, O(decisions³) per iteration


def require_steps(
    steps: float,
    where: str,
    *,
    limit: int = MAX_STEPS,
    what: str = "steps",
    hint: str = "shorten the horizon or increase h",
) -> None:
    """Refuse ``steps`` > ``limit``: ``where`` locates the value, ``hint`` says how to stay within."""
    if steps > limit:
        raise ConfigError(
            f"{where}: {steps:.6g} {what} exceed the limit of {limit:,} (at most that many finish within minutes); {hint}"
        )


def require_states(n: int, where: str, *, limit: int = MAX_STATES, what: str = "n + r") -> None:
    """Refuse a state dimension ``n`` > ``limit`` (symbolic cost)."""
    if n > limit:
        raise ConfigError(
            f"{where}: {what} = {n} states exceed the limit of {limit} (the symbolic work grows faster than "
            f"n^2 and is not measured beyond it); split the model or reduce it to at most {limit} states"
        )


def require_analyze_states(n: int, where: str) -> None:
    """Refuse the numerical difference-flatness test of a system with n > MAX_ANALYZE_STATES states."""
    if n > MAX_ANALYZE_STATES:
        raise ConfigError(
            f"{where}: the difference-flatness test of a discrete system with {n} states exceeds the limit "
            f"of {MAX_ANALYZE_STATES} states (its cost grows steeply with n: 8 states take about half a minute, "
            f"10 more than two and a half minutes); `flatdisc check` verifies a certificate of up to {MAX_STATES} states"
        )
