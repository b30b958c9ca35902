"""flatdisc benchmark suite (a runnable script, not a test):

    python benchmarks/bench.py [--quick] [--only step,c,run,sweep,symbolic] [--json PATH] [--targets] [--readme]

Prints a table and writes JSON (default benchmarks/results.json; with --quick
benchmarks/quick-results.json). Every figure is
measured in the same run as its baseline:

- step:     F_h (DiscreteModel.step) per sample-step for B = 1, 10³, 10⁵, against explicit
            Euler and RK4 of the same extended system through the same generated code
            (DiscreteModel.euler()/rk4()) and one solve_ivp call over one step (B = 1;
            RK45, rtol 1e-10, atol 1e-12, as the plant of the seed example);
- c:        the exported C step (cc -O2, no -march), ns per step over 1024 points of the
            chart, against the NumPy B = 1 path;
- run:      `flatdisc run` (no arguments) as a process: wall time split into import,
            load, verify+build, simulate, plot+write; peers: a hand-written SciPy loop
            and python-control's per-interval input_output_response (peers/);
- sweep:    a 1,000-sample sweep of the seed example (batched controller, RK4 plant)
            against the loops one by one with solve_ivp (`simulate` of `flatdisc run`),
            the latter measured on a subset and extrapolated (said in the table);
- symbolic: certificate check + build for chained-form-like systems of n = 4, 8, 16, 32
            states (families.py), with the growth exponent of a log-log fit.
Times are the minimum over repeats (or the median for processes).

``--targets`` then runs the performance issue's target scripts (bench_startup, bench_newton,
bench_sweep, bench_symbolic, bench_plant; each prints target | measured | baseline measured in
the same run | ratio | met / not met) and prints their tables after this one.

``--readme`` (with a full run) writes the tables into README.md between the lines
``<!-- bench:begin -->`` and ``<!-- bench:end -->``: README's performance tables are this
script's output, never typed by hand.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
PY = sys.executable


def best(fn, *, min_time: float = 0.2, repeat: int = 5) -> float:
    """Seconds per call: the best of ``repeat`` batches, each at least ``min_time`` long."""
    fn()
    number = 1
    while True:
        t = time.perf_counter()
        for _ in range(number):
            fn()
        dt = time.perf_counter() - t
        if dt >= min_time / 4 or number > 1e6:
            break
        number *= 4
    number = max(1, int(number * (min_time / max(dt, 1e-9)) / 4) or 1)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t) / number)
    return min(times)


def seed_model():
    import flatdisc as fd
    from flatdisc.cli import bundled_example

    problem = fd.load(bundled_example("seed"))
    vc = fd.verify(problem.system, problem.certificate)
    return problem, fd.discretize(vc, problem.map, problem.h)


def chart_points(model, count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    xi = np.array([0.5, 0.2, 0.1, 0.2, 0.0]) + rng.uniform(-0.05, 0.05, size=(count, 5))
    v = rng.uniform(-0.5, 0.5, size=(count, 2))
    _, ok, _ = model.step_masked(xi, v)
    assert ok.all(), "benchmark points must lie in the chart"
    return xi, v


# ---- step ------------------------------------------------------------------------------
def bench_step(quick: bool) -> dict:
    from scipy.integrate import solve_ivp

    _, model = seed_model()
    euler, rk4 = model.euler(), model.rk4()
    out = {}
    sizes = (1, 1000, 100000)
    for B in sizes:
        xi, v = chart_points(model, B, seed=B)
        if B == 1:
            xi, v = xi[0], v[0]
        mt = 0.05 if quick else 0.3
        t = {
            "F_h": best(lambda xi=xi, v=v: model.step(xi, v), min_time=mt),
            "euler": best(lambda xi=xi, v=v: euler.step(xi, v), min_time=mt),
            "rk4": best(lambda xi=xi, v=v: rk4.step(xi, v), min_time=mt),
        }
        out[str(B)] = {k: val / B for k, val in t.items()}
    xi, v = chart_points(model, 1, seed=7)
    x0, v0 = xi[0], v[0]
    F = model.F_fn
    ivp = best(
        lambda: solve_ivp(lambda _t, s: F(s, v0), (0.0, model.h), x0, rtol=1e-10, atol=1e-12),
        min_time=0.1 if quick else 0.5,
    )
    out["solve_ivp_one_step"] = ivp
    for B in sizes:
        r = out[str(B)]
        r["ratio_euler"] = r["F_h"] / r["euler"]
        r["ratio_rk4"] = r["F_h"] / r["rk4"]
        r["ratio_solve_ivp"] = r["F_h"] / ivp
    return out


# ---- C ---------------------------------------------------------------------------------
HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "flatdisc_model.h"
#include "points.h"

int main(int argc, char **argv)
{
    long steps = argc > 1 ? atol(argv[1]) : 1000000;
    double best = 1e300, check = 0.0;
    for (int rep = 0; rep < 5; ++rep) {
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (long i = 0; i < steps; ++i) {
            double nxt[FLATDISC_NXI];
            const int k = (int)(i & (NPOINTS - 1));
            if (flatdisc_step(XI[k], V[k], nxt) != FLATDISC_OK) return 1;
            check += nxt[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        const double ns = ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / (double)steps;
        if (ns < best) best = ns;
    }
    printf("%.6f %.17g\n", best, check);
    return 0;
}
"""


def bench_c(quick: bool) -> dict:
    from flatdisc.export import write_c

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return {"skipped": "no C compiler"}
    _, model = seed_model()
    xi, v = chart_points(model, 1024, seed=3)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_c(model, tmp)
        rows = lambda a: ",\n".join("{" + ", ".join(repr(float(c)) for c in r) + "}" for r in a)  # noqa: E731
        (tmp / "points.h").write_text(
            f"#define NPOINTS 1024\nstatic const double XI[1024][FLATDISC_NXI] = {{{rows(xi)}}};\n"
            f"static const double V[1024][FLATDISC_NV] = {{{rows(v)}}};\n"
        )
        (tmp / "bench.c").write_text(HARNESS)
        exe = tmp / "bench"
        subprocess.run(
            [cc, "-std=c99", "-O2", "-o", str(exe), str(tmp / "bench.c"), str(tmp / "flatdisc_model.c"), "-lm"],
            check=True,
        )
        steps = 200000 if quick else 2000000
        ns = float(subprocess.run([str(exe), str(steps)], check=True, capture_output=True, text=True).stdout.split()[0])
        version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    x1, v1 = xi[0], v[0]
    numpy_b1 = best(lambda: model.step(x1, v1), min_time=0.1 if quick else 0.3)
    return {
        "ns_per_step": ns,
        "numpy_B1_ns_per_step": numpy_b1 * 1e9,
        "speedup": numpy_b1 * 1e9 / ns,
        "compiler": version,
    }


# ---- run ------------------------------------------------------------------------------
def _wall(cmd: list[str], cwd: Path, repeat: int) -> tuple[float, list[str]]:
    walls, outs = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        res = subprocess.run(cmd, cwd=cwd, check=True, capture_output=True, text=True)
        walls.append(time.perf_counter() - t)
        outs.append(res.stdout)
    return float(np.median(walls)), outs


def bench_run(quick: bool) -> dict:
    repeat = 1 if quick else 3
    flatdisc_bin = str(Path(PY).with_name("flatdisc"))
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        imp, _ = _wall([PY, "-c", "import flatdisc.cli, flatdisc.studies.experiment"], tmp, repeat)
        # without the on-disk cache: every stage measured (bench_startup.py measures hits and misses)
        wall, _ = _wall([flatdisc_bin, "run", "--no-cache", "--out", str(tmp / "o")], tmp, repeat)
        timings = json.loads((tmp / "o" / "summary.json").read_text())["timings_seconds"]
        out["flatdisc_run"] = {"wall": wall, "python_start_and_import": imp, **timings}
        out["flatdisc_run"]["other"] = wall - imp - sum(timings.values())
        for name in ("scipy_loop", "control_loop"):
            w, outs = _wall([PY, str(HERE / "peers" / f"{name}.py")], HERE / "peers", repeat)
            rec = [json.loads(o) for o in outs]
            out[name] = {
                "wall": w,
                "loop_seconds": min(r["loop_seconds"] for r in rec),
                "tracking_error_final": rec[0]["tracking_error_final"],
            }
            if rec[0].get("interconnect_error"):
                out[name]["interconnect_error"] = rec[0]["interconnect_error"]
    # the closed loop of `flatdisc run` alone, in this process, against the peer loop's time
    import flatdisc as fd
    from flatdisc.cli import bundled_example
    from flatdisc.simulation.closed_loop import simulate
    from flatdisc.simulation.plant import Plant
    from flatdisc.studies.experiment import run_experiment

    problem = fd.load(bundled_example("seed"))
    exp = run_experiment(problem, progress=False)
    sim = problem.simulation
    plant = Plant(problem.system, method=sim.method, rtol=sim.rtol, atol=sim.atol)
    x0, y0 = np.array(sim.initial_state), np.array(sim.initial_compensator)
    out["flatdisc_simulate_loop"] = best(
        lambda: simulate(exp.model, plant, exp.reference, exp.K, x0, y0, reset_every=sim.reset_every),
        min_time=0.2 if quick else 1.0,
        repeat=3 if quick else 5,
    )
    out["flatdisc_tracking_error_final"] = exp.result.flat_plant[-1] - exp.result.flat_ref[-1]
    return out


# ---- sweep -----------------------------------------------------------------------------
def bench_sweep(quick: bool) -> dict:
    import flatdisc as fd
    from flatdisc.cli import bundled_example
    from flatdisc.control.controller import TrackingController
    from flatdisc.simulation.closed_loop import simulate
    from flatdisc.simulation.plant import Plant
    from flatdisc.simulation.sweep import box_samples, plant_for, sweep
    from flatdisc.studies.experiment import run_experiment

    problem = fd.load(bundled_example("seed"))
    exp = run_experiment(problem, progress=False)
    sim = problem.simulation
    N = 1000
    x0 = box_samples(sim.initial_state, 0.05, N, 0)
    y0 = np.array(sim.initial_compensator)
    t = time.perf_counter()
    controller = TrackingController(exp.K, exp.reference)
    res = sweep(exp.model, plant_for(problem.system), controller, x0, y0, reset_every=sim.reset_every)
    batched = time.perf_counter() - t
    subset = 5 if quick else 20
    plant = Plant(problem.system, method=sim.method, rtol=sim.rtol, atol=sim.atol)
    t = time.perf_counter()
    for i in range(subset):
        simulate(exp.model, plant, exp.reference, exp.K, x0[i], y0, reset_every=sim.reset_every)
    one_by_one = (time.perf_counter() - t) / subset * N
    # the CLI end to end, as a process (import, check, build, sweep, accuracy check, files)
    cmd = [
        PY,
        "-c",
        "import argparse, sys; from flatdisc.commands import sweep as s; p = argparse.ArgumentParser(); "
        "s.register(p.add_subparsers()); a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))",
        "sweep",
        "--samples",
        str(N),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        wall, _ = _wall([*cmd, "--out", tmp], Path(tmp), 1)
    return {
        "samples": N,
        "batched_rk4_seconds": batched,
        "one_by_one_solve_ivp_seconds_extrapolated": one_by_one,
        "one_by_one_subset": subset,
        "speedup": one_by_one / batched,
        "cli_wall_seconds": wall,
        "counts": res.counts(),
    }


# ---- symbolic --------------------------------------------------------------------------
def bench_symbolic(quick: bool) -> dict:
    from families import chained_like

    import flatdisc as fd

    sizes = (4, 8, 16) if quick else (4, 8, 16, 32)
    rows = {}
    for n in sizes:
        system, cert = chained_like(n)
        t0 = time.perf_counter()
        vc = fd.verify(system, cert)
        t1 = time.perf_counter()
        model = fd.discretize(vc, fd.Alpha(0.0), 0.05, operating_point=[0.1] * n)
        model.step_kernel()
        t2 = time.perf_counter()
        rows[str(n)] = {
            "verify": t1 - t0,
            "build": t2 - t1,
            "total": t2 - t0,
            "method": vc.method,
            "inverse": model.inverse.method,
        }
    ns = np.array(sizes, dtype=float)
    tot = np.array([rows[str(n)]["total"] for n in sizes])
    slope = float(np.polyfit(np.log(ns), np.log(tot), 1)[0])
    return {"sizes": rows, "growth_exponent": slope, "h": 0.05}


# ---- table -----------------------------------------------------------------------------
def table(res: dict) -> str:
    lines = []

    def row(what, value, baseline="", ratio="", target="", verdict=""):
        lines.append(f"| {what} | {value} | {baseline} | {ratio} | {target} | {verdict} |")

    lines.append("| measurement | flatdisc | baseline (same run) | ratio | target | met? |")
    lines.append("|---|---|---|---|---|---|")
    if "step" in res:
        s = res["step"]
        for B in ("1", "1000", "100000"):
            r = s[B]
            row(
                f"F_h step, B = {int(B):,} (per sample)",
                f"{r['F_h'] * 1e9:,.0f} ns",
                f"Euler {r['euler'] * 1e9:,.0f} ns, RK4 {r['rk4'] * 1e9:,.0f} ns",
                f"{r['ratio_euler']:.2f}× Euler, {r['ratio_rk4']:.2f}× RK4",
                "≤ 3× Euler" if B == "100000" else "",
                ("yes" if r["ratio_euler"] <= 3 else f"no ({r['ratio_euler'] / 3:.2f}× over)") if B == "100000" else "",
            )
        row(
            "one solve_ivp call over one step (B = 1)",
            "",
            f"{s['solve_ivp_one_step'] * 1e6:,.0f} µs",
            f"F_h B=1 is {s['1']['ratio_solve_ivp']:.3f}×, B=1e5 {s['100000']['ratio_solve_ivp']:.5f}×",
        )
    if "c" in res and "ns_per_step" in res["c"]:
        c = res["c"]
        row(
            "exported C step (-O2)",
            f"{c['ns_per_step']:.0f} ns",
            f"NumPy B=1 path {c['numpy_B1_ns_per_step']:,.0f} ns",
            f"{c['speedup']:.0f}× faster",
            "< 250 ns",
            "yes" if c["ns_per_step"] < 250 else "no",
        )
    if "run" in res:
        r = res["run"]
        fr = r["flatdisc_run"]
        split = (
            f"import {fr['python_start_and_import']:.2f} + load {fr['load']:.2f} + verify/build "
            f"{fr['verify_and_build']:.2f} + simulate {fr['simulate']:.2f} + plot {fr['plot']:.2f} "
            f"+ other {fr['other']:.2f} s"
        )
        row(
            "`flatdisc run --no-cache` wall (process)",
            f"{fr['wall']:.2f} s ({split})",
            f"SciPy by hand {r['scipy_loop']['wall']:.2f} s; python-control {r['control_loop']['wall']:.2f} s",
            f"{fr['wall'] / r['scipy_loop']['wall']:.1f}× / {fr['wall'] / r['control_loop']['wall']:.1f}×",
            "< 3 s",
            "yes" if fr["wall"] < 3 else f"no (+{fr['wall'] - 3:.2f} s)",
        )
        loop, peer = r["flatdisc_simulate_loop"], r["scipy_loop"]["loop_seconds"]
        row(
            "closed loop of `run` (simulate, 200 steps)",
            f"{loop * 1e3:.1f} ms",
            f"SciPy by hand {peer * 1e3:.1f} ms; python-control {r['control_loop']['loop_seconds'] * 1e3:.1f} ms",
            f"{loop / peer:.2f}×",
            "≤ 1× SciPy loop",
            "yes" if loop <= peer else f"no ({loop / peer:.2f}×)",
        )
    if "sweep" in res:
        w = res["sweep"]
        row(
            f"sweep of {w['samples']:,} samples (batched, RK4 plant)",
            f"{w['batched_rk4_seconds']:.2f} s (CLI process {w['cli_wall_seconds']:.2f} s)",
            f"one by one with solve_ivp {w['one_by_one_solve_ivp_seconds_extrapolated']:.1f} s "
            f"(extrapolated from {w['one_by_one_subset']})",
            f"{w['speedup']:.0f}× faster",
            "< 10 s, ≥ 5× faster",
            "yes" if w["cli_wall_seconds"] < 10 and w["speedup"] >= 5 else "no",
        )
    if "symbolic" in res:
        y = res["symbolic"]
        text = ", ".join(f"n={n}: {v['total']:.2f} s" for n, v in y["sizes"].items())
        row("check + build, chained-form-like", text, "", f"growth ~ n^{y['growth_exponent']:.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and smaller sizes (a smoke run)")
    parser.add_argument("--only", default="step,c,run,sweep,symbolic", help="comma-separated sections")
    parser.add_argument(
        "--json", type=Path, default=None, help="where to write the results (default results.json, quick-results.json)"
    )
    parser.add_argument("--targets", action="store_true", help="also run the target scripts bench_*.py (minutes)")
    parser.add_argument("--readme", action="store_true", help="write the tables into README.md (between its markers)")
    args = parser.parse_args(argv)
    sections = {"step": bench_step, "c": bench_c, "run": bench_run, "sweep": bench_sweep, "symbolic": bench_symbolic}
    res: dict = {
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "numpy": np.__version__,
        },
        "quick": args.quick,
    }
    for name in args.only.split(","):
        name = name.strip()
        t = time.perf_counter()
        print(f"[bench] {name} …", file=sys.stderr, flush=True)
        res[name] = sections[name](args.quick)
        print(f"[bench] {name} done in {time.perf_counter() - t:.1f} s", file=sys.stderr, flush=True)
    tables = [table(res)]
    print(tables[0])
    if args.json is None:
        # a smoke run must not overwrite the recorded full run
        args.json = HERE / ("quick-results.json" if args.quick else "results.json")
    args.json.write_text(json.dumps(res, indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
    print(f"\nwrote {args.json}")
    if args.targets:
        for script in TARGET_SCRIPTS:
            print(f"[bench] {script} …", file=sys.stderr, flush=True)
            out = subprocess.run([sys.executable, str(HERE / script)], capture_output=True, text=True)
            text = f"`{script}`:\n\n{out.stdout.strip()}" + (
                "" if out.returncode == 0 else f"\n(exit {out.returncode})"
            )
            tables.append(text)
            print(f"\n## {text}")
    if args.readme:
        if args.quick:
            print("--readme: not with --quick (a smoke run's numbers do not go into README)", file=sys.stderr)
            return 2
        write_readme(tables)
    return 0


README = HERE.parent / "README.md"
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def write_readme(tables: list[str]) -> None:
    """README.md with the text between its bench markers replaced by ``tables``."""
    text = README.read_text(encoding="utf-8")
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise SystemExit(f"README.md has no {BEGIN} … {END} block")
    stamp = f"(`python benchmarks/bench.py --targets --readme`, {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores)"
    body = "\n\n".join([stamp, *tables])
    README.write_text(text[: start + len(BEGIN)] + "\n" + body + "\n" + text[end:], encoding="utf-8")
    print(f"wrote the tables into {README}", file=sys.stderr)


TARGET_SCRIPTS = ("bench_startup.py", "bench_newton.py", "bench_sweep.py", "bench_symbolic.py", "bench_plant.py")
"""The performance issue's target scripts, each standalone (see its docstring)."""


if __name__ == "__main__":
    sys.exit(main())
