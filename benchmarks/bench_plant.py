"""The sampled-data plant of `flatdisc run` (issue 15 §5): the fixed-step RK4 plant
(``[simulation] plant = { method = "rk4", substeps = 16 }``) against the default
solve_ivp plant (RK45, rtol 1e-10, atol 1e-12), both measured in this run:

    python benchmarks/bench_plant.py [--repeat N]

For the seed example and the PVTOL example it prints one Markdown table:

- per-interval agreement: from every plant state x(kh) of the solve_ivp run under its
  input u[k], one RK4 interval and one RK45 interval (the shipped plant);
  max_i |x_rk4,i − x_rk45,i| / max_i |x_rk45,i|, the largest over the intervals (target:
  within RK45's own tolerance, rtol 1e-10; the issue measured 1.2e-15 on the seed example);
- the run's own accuracy check (``summary.json`` plant.accuracy_check: DOP853 at rtol
  1e-12 on the first, a middle and the last interval) and the tracking errors of the RK4
  run against the solve_ivp run (target: within 1e-9, the same verdict);
- the loop time (the `simulate` of `flatdisc run`: controller, plant, model, B = 1) with
  the RK4 plant over that with solve_ivp, the median of interleaved repeats (target:
  0.27×, the issue's figure), and one plant interval alone.

Finishes in well under a minute on the 2-core machine; progress lines on stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time

import numpy as np

from flatdisc.cli import bundled_example
from flatdisc.config import load
from flatdisc.control.reference import discrete_reference
from flatdisc.simulation.plant import Plant, RK4Plant
from flatdisc.studies.experiment import prepare, problem_plant, run_experiment, simulate_problem, summary

EXAMPLES = ("seed", "pvtol")
SUBSTEPS = 16
AGREEMENT_TARGET = 1e-10  # RK45's rtol: RK4 agrees with it as closely as it can tell
TRACKING_TARGET = 1e-9
LOOP_TARGET = 0.27  # the measurement


def say(text: str) -> None:
    print(f"bench_plant: {text}", file=sys.stderr, flush=True)


def rel(a: np.ndarray, ref: np.ndarray) -> float:
    """max_i |a_i − ref_i| / max_i |ref_i|."""
    return float(np.abs(a - ref).max() / max(np.abs(ref).max(), 1e-300))


def interleaved(fa, fb, repeat: int) -> tuple[float, float]:
    """Medians of ``repeat`` alternating timings of fa and fb (seconds)."""
    ta, tb = [], []
    fa(), fb()  # warm up
    for _ in range(repeat):
        t = time.perf_counter()
        fa()
        ta.append(time.perf_counter() - t)
        t = time.perf_counter()
        fb()
        tb.append(time.perf_counter() - t)
    return statistics.median(ta), statistics.median(tb)


def bench_example(name: str, repeat: int) -> list[tuple[str, ...]]:
    say(f"{name}: runs with the solve_ivp and the RK4 plant")
    base = load(bundled_example(name))
    rk4_problem = dataclasses.replace(
        base, simulation=dataclasses.replace(base.simulation, integrator="rk4", substeps=SUBSTEPS)
    )
    ref_exp = run_experiment(base, progress=False)
    rk4_exp = run_experiment(rk4_problem, progress=False)
    ref_run = ref_exp.result
    h = base.h
    rk45 = Plant(base.system, method=base.simulation.method, rtol=base.simulation.rtol, atol=base.simulation.atol)
    rk4 = RK4Plant(base.system, substeps=SUBSTEPS)
    agreement = max(
        rel(
            rk4.advance_batch(ref_run.x_plant[k][None], ref_run.u[k][None], k * h, h)[0][0],
            rk45.advance(ref_run.x_plant[k], ref_run.u[k], k * h, (k + 1) * h),
        )
        for k in range(ref_run.steps)
    )
    check = rk4_exp.accuracy_check
    a, b = summary(ref_exp), summary(rk4_exp)
    track = max(
        float(np.abs(np.asarray(b[key]) - np.asarray(a[key])).max())
        for key in ("tracking_error_final", "tracking_error_max", "tracking_error_rms")
    )
    same = a["verdict"] == b["verdict"]

    say(f"{name}: loop timings ({repeat} interleaved repeats)")
    vc, model, K, _ = prepare(base)
    steps = int(round(base.simulation.horizon / h))
    ref = discrete_reference(model.linear, vc.structure, base.reference, base.time, steps)
    p_ref, p_rk4 = problem_plant(base), problem_plant(rk4_problem)
    t_ref, t_rk4 = interleaved(
        lambda: simulate_problem(base, model, p_ref, ref, K),
        lambda: simulate_problem(rk4_problem, model, p_rk4, ref, K),
        repeat,
    )
    x0, u0 = ref_run.x_plant[0], ref_run.u[0]
    batch = 50
    i_ref, i_rk4 = interleaved(
        lambda: [rk45.advance(x0, u0, 0.0, h) for _ in range(batch)],
        lambda: [rk4.advance_batch(x0[None], u0[None], 0.0, h) for _ in range(batch)],
        repeat,
    )
    i_ref, i_rk4 = i_ref / batch, i_rk4 / batch
    ratio = t_rk4 / t_ref
    return [
        (
            f"{name}: RK4 ({SUBSTEPS} substeps) vs RK45 rtol 1e-10, max per interval over {ref_run.steps}",
            f"≤ {AGREEMENT_TARGET:g} (issue: 1.2e-15)",
            f"{agreement:.2e}",
            "",
            "",
            "met" if agreement <= AGREEMENT_TARGET else "not met",
        ),
        (
            f"{name}: the run's accuracy check (DOP853 rtol 1e-12; intervals "
            + ", ".join(str(r["interval"]) for r in check["intervals"])
            + ")",
            f"≤ {AGREEMENT_TARGET:g}",
            f"{check['max_relative_difference']:.2e}",
            "",
            "",
            "met" if check["max_relative_difference"] <= AGREEMENT_TARGET else "not met",
        ),
        (
            f"{name}: tracking errors RK4 run − solve_ivp run (final, max, rms), verdict",
            f"≤ {TRACKING_TARGET:g}, same verdict",
            f"{track:.1e}, {b['verdict']}",
            f"{a['verdict']}",
            "",
            "met" if track <= TRACKING_TARGET and same else "not met",
        ),
        (
            f"{name}: loop time ({steps} steps, B = 1), RK4 / solve_ivp",
            f"≤ {LOOP_TARGET}×",
            f"{t_rk4 * 1e3:.1f} ms",
            f"{t_ref * 1e3:.1f} ms",
            f"{ratio:.2f}×",
            "met" if ratio <= LOOP_TARGET else "not met",
        ),
        (
            f"{name}: one plant interval (h = {h:g}), RK4 / solve_ivp",
            "(information)",
            f"{i_rk4 * 1e6:.1f} µs",
            f"{i_ref * 1e6:.1f} µs",
            f"{i_rk4 / i_ref:.2f}×",
            "",
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=9, help="interleaved timing repeats (median; default 9)")
    args = parser.parse_args(argv)
    rows: list[tuple[str, ...]] = []
    for name in EXAMPLES:
        rows.extend(bench_example(name, args.repeat))
    print("| item | target | measured | baseline (same run) | ratio | met / not met |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
