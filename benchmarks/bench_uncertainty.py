"""Issue 16 §1, sweeps with model–plant mismatch: throughput with and without [uncertainty].

    python benchmarks/bench_uncertainty.py [--samples N] [--repeat R]

Measured in this run, median of R runs of ``flatdisc.sweep(..., check=0)``: samples per
second of the batched loop plus the per-sample draws (``timings_seconds`` ``simulate`` +
``draw``; the noise is drawn chunk by chunk inside the loop):

- the seed example (4 states, 200 steps), N samples (default 10⁴): the nominal sweep (the
  baseline, ``uncertainty=False``: the box initial_state ± 0.05) against the same sweep with
  an [uncertainty] table of an initial-state radius 0.05, an input delay of 1 sample and input
  noise of std 0.01 per input (per-sample draws, the delay line, the noise of each chunk);
- the PVTOL example (ε a parameter of the vector field), N/10 samples: nominal against ε
  uniform on [0.05, 0.15] (the vector field f(x, u, p) with p per sample).

Prints one Markdown table: case | samples | nominal [samples/s] | with uncertainty [samples/s] | ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time

import flatdisc as fd
from flatdisc.config.reader import Reader
from flatdisc.config.uncertainty import parse_uncertainty
from flatdisc.examples_path import bundled_example


def say(text: str) -> None:
    print(f"bench_uncertainty: {text}", file=sys.stderr, flush=True)


def spec(problem, table: dict):
    return parse_uncertainty(
        Reader("bench", table, "uncertainty"),
        {p.name: v for p, v in problem.system.parameters.items()},
        [str(s) for s in problem.system.states],
        [str(s) for s in problem.certificate.compensator_states],
        [str(s) for s in problem.system.inputs],
    )


def rate(problem, samples: int, repeat: int, uncertainty) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fd.sweep(problem, samples=samples, check=0, progress=False, uncertainty=uncertainty)
        t = res.to_dict()["timings_seconds"]
        times.append(t["simulate"] + t.get("draw", 0.0))
        say(
            f"{problem.name}, {samples} samples, uncertainty={uncertainty is not False}: {time.perf_counter() - t0:.2f} s"
        )
    return samples / statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rows = []
    seed = fd.load(bundled_example("seed"))
    table = {"initial_state": {"radius": 0.05}, "input_delay": 1, "input_noise": [0.01, 0.01]}
    rows.append(
        (
            "seed example: radius 0.05, delay 1, noise 0.01",
            args.samples,
            rate(seed, args.samples, args.repeat, False),
            rate(seed, args.samples, args.repeat, spec(seed, table)),
        )
    )
    pvtol = fd.load(bundled_example("pvtol"))
    pvtol = dataclasses.replace(pvtol, simulation=dataclasses.replace(pvtol.simulation, horizon=5.0))
    n = max(1, args.samples // 10)
    table = {"parameters": {"eps": {"low": 0.05, "high": 0.15}}, "initial_state": {"radius": 0.05}}
    rows.append(
        (
            "PVTOL (horizon 5 s): eps uniform [0.05, 0.15]",
            n,
            rate(pvtol, n, args.repeat, False),
            rate(pvtol, n, args.repeat, spec(pvtol, table)),
        )
    )
    print("| case | samples | nominal [samples/s] | with uncertainty [samples/s] | ratio |")
    print("|---|---|---|---|---|")
    for case, count, a, b in rows:
        print(f"| {case} | {count:,} | {a:,.0f} | {b:,.0f} | {b / a:.2f} |")


if __name__ == "__main__":
    main()
