"""Issue 15 §3, sweeps at 10⁵ samples: chunked batch, streamed CSV, bounded sweep.json.

    python benchmarks/bench_sweep.py [--steps K] [--repeat R] [--scan]

The seed example with its horizon cut to K steps (default 10). Measured in this run:

- per sample-step cost of the batched loop (``flatdisc.simulation.sweep.sweep``, RK4 plant)
  at N = 10⁴ and N = 10⁵, median of R runs: chunked (the default chunk size) and, as the
  baseline, the whole batch at once (chunk size N, the loop before issue 15). Target:
  cost(10⁵)/cost(10⁴) ≤ 1.1 in the same run;
- peak memory (the peak resident set (VmHWM) of a fresh process, and the ``tracemalloc`` peak of its
  sweep and write) of ``flatdisc.sweep(..., samples=10⁵).write(out)``: the shipped path
  (chunked, CSV streamed, sweep.json bounded) against the path before issue 15 (one batch,
  the CSV built as one text, one JSON record per sample). Target ≤ 300 MiB;
- that the chunked and unchunked per-sample results are identical (bitwise);
- with ``--scan``: the per sample-step cost at 10⁵ for several chunk sizes (how the
  default was chosen);
- the compiled loop (``loop="compiled"``, Numba; :mod:`flatdisc.simulation.compiled_loop`)
  against the chunked NumPy loop, per sample-step at N = 10⁵: over the seed example's own
  horizon (200 steps; the NumPy loop once, the compiled one median of R) and over the K
  steps above (and at 10⁴), after its one compilation; the import of Numba and the compile
  time are reported apart, with the break-even N·K they give (how ``loop="auto"``'s
  threshold was chosen) and the largest difference of the per-sample figures of merit from
  the NumPy loop's. Target: compiled ≤ 0.1× the NumPy loop. "not measured" without Numba.

Prints one Markdown table: target | measured | baseline (same run) | ratio | met / not met.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "examples" / "seed.toml"


def say(text: str) -> None:
    print(f"bench_sweep: {text}", file=sys.stderr, flush=True)


def short_config(folder: Path, steps: int) -> Path:
    """The seed example with [simulation] horizon = steps·h (h = 0.05)."""
    text = SEED.read_text()
    old = "horizon = 10.0\ninitial_state"
    assert old in text, "examples/seed.toml changed: update bench_sweep.py"
    path = folder / "seed_short.toml"
    path.write_text(text.replace(old, f"horizon = {steps * 0.05!r}\ninitial_state"))
    return path


def loop_parts(config: Path):
    import flatdisc as fd
    from flatdisc.control.controller import TrackingController
    from flatdisc.studies.experiment import run_experiment

    problem = fd.load(config)
    exp = run_experiment(problem, progress=False)
    return problem, exp, TrackingController(exp.K, exp.reference)


def timed_sweep(
    problem, exp, controller, count: int, chunk: int, repeat: int, loop: str = "numpy"
) -> tuple[float, object]:
    """Median seconds per sample-step of ``repeat`` sweeps of ``count`` samples (``loop``:
    the NumPy or the compiled loop; a compiled loop is compiled before the first timed run)."""
    from flatdisc.simulation.sweep import box_samples, plant_for, sweep

    sim = problem.simulation
    x0 = box_samples(sim.initial_state, 0.05, count, 0)
    y0 = np.array(sim.initial_compensator)
    plant = plant_for(problem.system)
    times, res = [], None
    if loop != "numpy":  # compile once, outside the timing
        sweep(exp.model, plant, controller, x0[:2], y0, reset_every=sim.reset_every, loop=loop)
    for _ in range(repeat):
        t = time.perf_counter()
        res = sweep(exp.model, plant, controller, x0, y0, reset_every=sim.reset_every, chunk_size=chunk, loop=loop)
        times.append(time.perf_counter() - t)
    return float(np.median(times)) / (count * controller.steps), res


CHILD = r"""
import json, resource, sys, time, tracemalloc
from pathlib import Path
import flatdisc as fd
from flatdisc.io.files import json_text, write_files
from flatdisc.studies import monte_carlo as mc

config, out, mode, count = sys.argv[1], Path(sys.argv[2]), sys.argv[3], int(sys.argv[4])
fd.sweep(config, samples=8, progress=False)  # imports and the build, outside the peak
tracemalloc.start()
t = time.perf_counter()
if mode == "new":
    res = fd.sweep(config, samples=count, check=0, progress=False)
    res.write(out)
else:  # before issue 15: one batch, the CSV as one text, every per-sample record in sweep.json
    mc.PER_SAMPLE_JSON = count
    res = fd.sweep(config, samples=count, check=0, progress=False, chunk_size=count)
    study = res.study
    summ = mc.study_summary(study)
    write_files(out, {"sweep.csv": mc.study_table(study), "sweep.json": json_text(summ)})
wall = time.perf_counter() - t
_, peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
# the peak resident set of this process image: VmHWM (ru_maxrss on Linux keeps the peak of
# the parent forked before exec, which is the benchmark's own after its big timing runs)
try:
    rss = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")) / 1024
except (OSError, StopIteration):
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
print(json.dumps({"rss_mib": rss, "traced_mib": peak / 2**20, "seconds": wall,
                  "json_bytes": (out / "sweep.json").stat().st_size, "csv_bytes": (out / "sweep.csv").stat().st_size}))
"""


def memory(config: Path, mode: str, count: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "MPLBACKEND": "Agg"}
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(config), str(Path(tmp) / "out"), mode, str(count)],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
    return json.loads(out.stdout.strip().splitlines()[-1])


def same(a, b) -> bool:
    keys = ("tracking_error_final", "relative_error_max", "flatness_residual_max", "steps_completed", "exit_step")
    return a.status == b.status and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in keys)


def differences(a, b) -> float:
    """The largest difference of the figures of merit of b from a's, relative to
    max(|a|, 10⁻³ · (1 + max over the samples of |a|)) per figure (the tracking and model
    errors are themselves small differences); inf where the statuses or steps differ."""
    if a.status != b.status or not np.array_equal(a.steps_completed, b.steps_completed):
        return float("inf")
    worst = 0.0
    keys = ("tracking_error_final", "relative_error_max", "tracking_error_max", "tracking_error_window_max")
    for k in keys:
        x, y = getattr(a, k), getattr(b, k)
        scale = np.maximum(np.abs(x), 1e-3 * (1.0 + np.abs(x).max()))
        worst = max(worst, float((np.abs(x - y) / scale).max()))
    return worst


def compiled_rows(problem, exp, controller, c_small: float, c_big: float, r_big, small: int, big: int, repeat: int):
    """The rows of the compiled loop (see the module docstring); one row "not measured"
    without Numba."""
    from flatdisc.scheme import jit
    from flatdisc.simulation import compiled_loop as cl

    t = time.perf_counter()
    if not jit.available():
        return [("compiled loop (Numba) ≤ 0.1× of today", "Numba not available here", "", "", "not measured")]
    t_import = time.perf_counter() - t
    from flatdisc.simulation.sweep import plant_for

    say(f"compiled loop: compiling, then {small:,} and {big:,} samples × {controller.steps} steps, {repeat} runs each")
    loop = cl.CompiledLoop(exp.model, plant_for(problem.system), controller, problem.simulation.reset_every)
    compile_s = loop.compile_seconds  # the first compilation in this process (then cached)
    k_small, _ = timed_sweep(problem, exp, controller, small, 8192, repeat, loop="compiled")
    k_big, r_cbig = timed_sweep(problem, exp, controller, big, 8192, repeat, loop="compiled")
    diff = differences(r_big, r_cbig)
    full, full_exp, full_ctl = loop_parts(SEED)  # the example's horizon (the same compiled source)
    say(f"the seed example's horizon: {big:,} samples × {full_ctl.steps} steps, NumPy once, compiled {repeat} runs")
    f_numpy, r_fnumpy = timed_sweep(full, full_exp, full_ctl, big, 8192, 1)
    f_comp, r_fcomp = timed_sweep(full, full_exp, full_ctl, big, 8192, repeat, loop="compiled")
    diff = max(diff, differences(r_fnumpy, r_fcomp))
    saved = f_numpy - f_comp
    even = (t_import + compile_s) / saved if saved > 0 else float("inf")
    us = 1e6
    ratio, ratio_k = f_comp / f_numpy, k_big / c_big
    return [
        (
            f"compiled loop (Numba) ≤ 0.1× of today (per sample-step at 10⁵, {full_ctl.steps} steps)",
            f"{f_comp * us:.3f} µs",
            f"{f_numpy * us:.3f} µs (NumPy loop, chunked)",
            f"{ratio:.3f}",
            "met" if ratio <= 0.1 else "not met",
        ),
        (
            f"compiled loop ≤ 0.1× per sample-step at 10⁵, {controller.steps} steps",
            f"{k_big * us:.3f} µs",
            f"{c_big * us:.3f} µs",
            f"{ratio_k:.3f}",
            "met" if ratio_k <= 0.1 else "not met",
        ),
        (
            f"compiled loop per sample-step at 10⁴, {controller.steps} steps",
            f"{k_small * us:.3f} µs",
            f"{c_small * us:.3f} µs",
            f"{k_small / c_small:.3f}",
            "",
        ),
        (
            "compiled loop: Numba import + compile (not in the costs above)",
            f"{t_import:.2f} s + {compile_s:.2f} s",
            "",
            "",
            "",
        ),
        (
            "compiled loop: break-even N·K (import + compile) / (cost saved per sample-step)",
            f"{even:,.0f} sample-steps",
            f"auto threshold {cl.AUTO_MIN_SAMPLE_STEPS:,}",
            f"{cl.AUTO_MIN_SAMPLE_STEPS / even:.2f}",
            "",
        ),
        (
            "compiled vs NumPy figures of merit at 10⁵, both horizons (max relative difference)",
            f"{diff:.1e}",
            "",
            "",
            "met" if diff <= 1e-9 else "not met",
        ),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--scan", action="store_true", help="also time chunk sizes 2k..32k at 10⁵")
    args = parser.parse_args(argv)
    from flatdisc.simulation.sweep import DEFAULT_CHUNK

    small, big = 10_000, 100_000
    with tempfile.TemporaryDirectory() as tmp:
        config = short_config(Path(tmp), args.steps)
        problem, exp, controller = loop_parts(config)
        say(f"timing the loop: {small:,} and {big:,} samples × {controller.steps} steps, {args.repeat} runs each")
        c_small, r_small = timed_sweep(problem, exp, controller, small, DEFAULT_CHUNK, args.repeat)
        b_small, u_small = timed_sweep(problem, exp, controller, small, small, args.repeat)
        c_big, r_big = timed_sweep(problem, exp, controller, big, DEFAULT_CHUNK, args.repeat)
        b_big, u_big = timed_sweep(problem, exp, controller, big, big, args.repeat)
        identical = same(r_small, u_small) and same(r_big, u_big)
        compiled = compiled_rows(problem, exp, controller, c_small, c_big, r_big, small, big, args.repeat)
        scan = {}
        if args.scan:
            for chunk in (2048, 4096, 8192, 16384, 32768):
                say(f"chunk {chunk}")
                scan[chunk], _ = timed_sweep(problem, exp, controller, big, chunk, args.repeat)
        say(f"peak memory of a {big:,}-sample sweep and its files, in fresh processes (new, before)")
        new = memory(config, "new", big)
        old = memory(config, "old", big)

    us = 1e6
    rows = [
        (
            "per sample-step cost 10⁵ / 10⁴ ≤ 1.1",
            f"{c_big / c_small:.2f} ({c_big * us:.3f} / {c_small * us:.3f} µs)",
            f"{b_big / b_small:.2f} ({b_big * us:.3f} / {b_small * us:.3f} µs), one batch",
            f"{(c_big / c_small) / (b_big / b_small):.2f}",
            "met" if c_big / c_small <= 1.1 else "not met",
        ),
        (
            "per sample-step cost at 10⁵ (chunked vs one batch)",
            f"{c_big * us:.3f} µs",
            f"{b_big * us:.3f} µs",
            f"{c_big / b_big:.2f}",
            "",
        ),
        (
            "peak memory (VmHWM) at 10⁵ ≤ 300 MiB",
            f"{new['rss_mib']:.0f} MiB",
            f"{old['rss_mib']:.0f} MiB (one batch, whole CSV, full JSON)",
            f"{new['rss_mib'] / old['rss_mib']:.2f}",
            "met" if new["rss_mib"] <= 300 else "not met",
        ),
        (
            "tracemalloc peak of sweep + write at 10⁵",
            f"{new['traced_mib']:.0f} MiB",
            f"{old['traced_mib']:.0f} MiB",
            f"{new['traced_mib'] / old['traced_mib']:.2f}",
            "",
        ),
        (
            "sweep + write at 10⁵ (wall)",
            f"{new['seconds']:.1f} s",
            f"{old['seconds']:.1f} s",
            f"{new['seconds'] / old['seconds']:.2f}",
            "",
        ),
        (
            "sweep.json size at 10⁵",
            f"{new['json_bytes'] / 1e6:.2f} MB",
            f"{old['json_bytes'] / 1e6:.1f} MB",
            f"{new['json_bytes'] / old['json_bytes']:.3f}",
            "",
        ),
        (
            "per-sample results chunked = one batch (10⁴, 10⁵)",
            "bitwise identical" if identical else "DIFFERENT",
            "",
            "",
            "met" if identical else "not met",
        ),
        *compiled,
    ]
    for chunk, cost in scan.items():
        rows.append(
            (
                f"per sample-step cost at 10⁵, chunk {chunk}",
                f"{cost * us:.3f} µs",
                f"{b_big * us:.3f} µs",
                f"{cost / b_big:.2f}",
                "",
            )
        )
    print(f"sweep benchmark: seed example, {controller.steps} steps, RK4 plant (4 substeps), chunk {DEFAULT_CHUNK}")
    print()
    print("| target | measured | baseline (same run) | ratio | verdict |")
    print("|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
