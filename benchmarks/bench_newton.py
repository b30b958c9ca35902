"""Issue 15 §2, Newton inverses: the lifted step F_h(ξ, v) = Φ⁻¹(A_h Φ(ξ) + B_h v) with a
Newton Φ⁻¹ (warm start from ξ, the fused generated Newton kernel) against explicit Euler
and RK4 of the same extended system ξ' = F(ξ, v) through the same generated code.

    python benchmarks/bench_newton.py [--quick] [--samples B]

Systems: the 6-state 3-D kinematic aircraft (tests/data/aircraft3d.toml) and the crane
example (8 states), both with a Newton inverse. Targets: one point F_h ≤ 1× RK4; a batch
of B = 10⁵ samples ≤ 3× Euler, by the NumPy iteration and (Numba installed, FLATDISC_NO_NUMBA
unset) by the compiled batch loop (flatdisc.scheme.newton_jit), whose compile time is a row
of its own. Every ratio is to a baseline measured in the same run,
interleaved with it (median over repeats of the best of a few calls); the rows "before"
time PhiInverse's own Newton iteration (the path the step took before the fused kernel).
Prints one Markdown table.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from flatdisc.scheme import jit, newton_jit

HERE = Path(__file__).resolve().parent
AIRCRAFT = HERE.parent / "tests" / "data" / "aircraft3d.toml"


def _log(text: str) -> None:
    print(f"bench_newton: {text}", file=sys.stderr, flush=True)


def _model(name: str):
    import flatdisc as fd
    from flatdisc.cli import bundled_example

    problem = fd.load(AIRCRAFT if name == "aircraft3d" else bundled_example(name))
    vc = fd.verify(problem.system, problem.certificate)
    return fd.discretize(vc, problem.map, problem.h)


def _points(model, count: int, seed: int):
    rng = np.random.default_rng(seed)
    op = np.array(model.operating_point, dtype=float)
    xi = op + 0.02 * rng.uniform(-1, 1, size=(count, model.n_xi)) * (1 + np.abs(op))
    v = rng.uniform(-0.5, 0.5, size=(count, model.n_v))
    _, ok, _ = model.step_masked(xi, v)
    assert ok.all(), "benchmark points must lie in the chart"
    return xi, v


def _per_call(fn, number: int) -> float:
    t = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t) / number


def compare(fns: dict, *, min_time: float, repeat: int) -> dict:
    """Seconds per call of each function: interleaved rounds, the median over ``repeat``
    rounds of each round's timing (each at least ``min_time`` long)."""
    numbers = {}
    for k, fn in fns.items():
        fn()
        dt = _per_call(fn, 1)
        numbers[k] = max(1, int(min_time / max(dt, 1e-9)))
    times = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            times[k].append(_per_call(fn, numbers[k]))
    return {k: statistics.median(v) for k, v in times.items()}


def run(quick: bool, samples: int) -> list[tuple[str, str, str, str, str]]:
    mt, rep = (0.05, 3) if quick else (0.2, 7)
    return [row for name in ("aircraft3d", "crane") for row in _system(name, mt, rep, samples)]


def _system(name: str, mt: float, rep: int, samples: int) -> list[tuple[str, str, str, str, str]]:
    rows = []
    _log(f"{name}: building the model")
    model = _model(name)
    euler, rk4 = model.euler(), model.rk4()
    scheme, inv = model.scheme, model.inverse
    kern = scheme.kernel()
    assert inv.method == "newton" and kern.newton is not None

    def before(xi, v, kern=kern, inv=inv):
        return inv.solve(kern.linear(xi, v), xi)

    xi, v = _points(model, 64, seed=1)
    x1, v1 = xi[0], v[0]
    _log(f"{name}: one point")
    t = compare(
        {
            "F_h": lambda: model.step(x1, v1),
            "rk4": lambda: rk4.step(x1, v1),
            "euler": lambda: euler.step(x1, v1),
            "before": lambda: before(x1, v1),
        },
        min_time=mt,
        repeat=rep,
    )
    r = t["F_h"] / t["rk4"]
    rows.append(
        (
            f"{name}: one-point F_h (Newton) ≤ 1× RK4",
            f"{t['F_h'] * 1e6:.1f} µs",
            f"RK4 {t['rk4'] * 1e6:.1f} µs",
            f"{r:.2f}",
            "met" if r <= 1.0 else "not met",
        )
    )
    rb = t["before"] / t["rk4"]
    rows.append(
        (
            f"{name}: one-point, before (PhiInverse Newton), info",
            f"{t['before'] * 1e6:.1f} µs",
            f"RK4 {t['rk4'] * 1e6:.1f} µs (Euler {t['euler'] * 1e6:.1f} µs)",
            f"{rb:.2f}",
            "—",
        )
    )
    xb, vb = _points(model, samples, seed=2)
    _log(f"{name}: batch of {samples} (NumPy iteration)")
    with newton_jit.numpy_only():  # the NumPy batch, whether or not Numba is installed
        t = compare(
            {"F_h": lambda: model.step_masked(xb, vb), "euler": lambda: euler.step_masked(xb, vb)},
            min_time=mt,
            repeat=max(3, rep // 2),
        )
        ref, ref_ok = kern.newton.batch(xb, vb)
    t_numpy = t["F_h"]
    r = t["F_h"] / t["euler"]
    rows.append(
        (
            f"{name}: batched F_h (Newton, NumPy), B = {samples}, ≤ 3× Euler",
            f"{t['F_h'] * 1e3:.1f} ms",
            f"Euler {t['euler'] * 1e3:.1f} ms",
            f"{r:.1f}",
            "met" if r <= 3.0 else "not met",
        )
    )
    rows += _compiled(name, model, kern.newton, xb, vb, ref, ref_ok, t_numpy, mt, rep)
    _log(f"{name}: batch of {samples}, before")
    t = compare(
        {"before": lambda: before(xb, vb), "euler": lambda: euler.step_masked(xb, vb)},
        min_time=mt,
        repeat=3,
    )
    rows.append(
        (
            f"{name}: batched, before (PhiInverse Newton), info",
            f"{t['before'] * 1e3:.1f} ms",
            f"Euler {t['euler'] * 1e3:.1f} ms",
            f"{t['before'] / t['euler']:.1f}",
            "—",
        )
    )
    return rows


def _compiled(name, model, newton, xb, vb, ref, ref_ok, t_numpy, mt, rep) -> list[tuple[str, str, str, str, str]]:
    """The rows of the compiled batch loop (Numba): its compile time, and F_h at B samples
    through it against Euler (the same NumPy Euler, measured again in the same rounds)."""
    samples = xb.shape[0]
    target = f"{name}: batched F_h (Newton, compiled with Numba), B = {samples}, ≤ 3× Euler"
    if not jit.available():
        return [(target, "Numba not available (pip install 'flatdisc[numba]'; FLATDISC_NO_NUMBA unset)", "", "", "—")]
    _log(f"{name}: compiling the batch loop (Numba)")
    fn = newton_jit.compiled(newton)
    if fn is None:
        return [(target, f"not compiled: {newton_jit.failure(newton)}", "", "", "not met")]
    out, ok = newton.batch(xb, vb)  # through the hook: the compiled loop from now on
    scale = 1 + np.abs(ref)
    assert np.array_equal(ok, ref_ok) and np.all(np.abs(out - ref) <= 1e-12 * scale), "compiled ≠ NumPy batch"
    _log(f"{name}: batch of {samples} (compiled)")
    euler = model.euler()
    t = compare(
        {"F_h": lambda: model.step_masked(xb, vb), "euler": lambda: euler.step_masked(xb, vb)},
        min_time=mt,
        repeat=max(3, rep // 2),
    )
    r = t["F_h"] / t["euler"]
    return [
        (
            target,
            f"{t['F_h'] * 1e3:.1f} ms",
            f"Euler {t['euler'] * 1e3:.1f} ms",
            f"{r:.2f}",
            "met" if r <= 3.0 else "not met",
        ),
        (
            f"{name}: compiling the batch loop (Numba, once per kernel), info",
            f"{fn.compile_s:.2f} s",
            f"NumPy batch {t_numpy * 1e3:.1f} ms (B = {samples})",
            f"{fn.compile_s / t_numpy:.0f} NumPy batches; pays after "
            f"{fn.compile_s / max(t_numpy - t['F_h'], 1e-12):.0f} batches",
            "—",
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer, shorter repeats")
    ap.add_argument("--samples", type=int, default=100_000, help="batch size B (default 10⁵)")
    args = ap.parse_args(argv)
    rows = run(args.quick, args.samples)
    print("| target | measured | baseline (same run) | ratio | met / not met |")
    print("|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
