"""Issue 16 §2, sweeps on a Dask cluster: throughput in process, on LocalCluster(1) and on
LocalCluster(2), same seed, identical results asserted.

    python benchmarks/bench_dask.py [--samples N] [--chunk-size C]

The paper's example (the bundled seed config, its defaults: RK4 with 4 substeps, the first
2 samples checked against solve_ivp), N samples (default 10⁶, the limit of a sweep on a
cluster, ``MAX_DISTRIBUTED_SAMPLES``; in process a sweep stops at ``MAX_SAMPLES`` = 10⁵, which
this benchmark lifts for its baseline only), seed 0, measured in this run:

- in process: ``fd.sweep(...)`` then ``write`` (sweep.csv formatted on the client);
- LocalCluster(W), W = 1 and 2 worker processes of one thread each on 127.0.0.1
  (:func:`flatdisc.studies.distributed.local_cluster`, as ``--scheduler local:W``; started
  before the clock, and warmed by a sweep of a few samples so that each worker has built
  the model, as it does once per sweep): ``fd.sweep(..., scheduler=client)`` then ``write``
  (sweep.csv rows formatted on the workers and streamed to the client).

Per case: the wall time of sweep + write, samples per second, and the ``simulate`` stage
alone; the ratio to the in-process baseline and the scaling from 1 to 2 workers. The
sweep.csv files are byte-identical and sweep.json equal but its timings (asserted).
Note that the processes share this machine's cores with the client and with each other:
the scaling is bounded by the cores free, printed with the table.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import flatdisc as fd
from flatdisc.examples_path import bundled_example
from flatdisc.io.limits import MAX_DISTRIBUTED_SAMPLES
from flatdisc.studies.distributed import local_cluster


def say(text: str) -> None:
    print(f"bench_dask: {text}", file=sys.stderr, flush=True)


def run(samples: int, chunk: int, client=None) -> tuple[float, float, str, str]:
    """(wall seconds of sweep + write, simulate seconds, sha256 of sweep.csv, sweep.json without timings)."""
    t0 = time.perf_counter()
    res = fd.sweep(bundled_example("seed"), samples=samples, seed=0, chunk_size=chunk, progress=False, scheduler=client)
    with tempfile.TemporaryDirectory() as out:
        res.write(out)
        wall = time.perf_counter() - t0
        digest = hashlib.sha256(Path(out, "sweep.csv").read_bytes()).hexdigest()
        summ = json.loads(Path(out, "sweep.json").read_text())
    simulate = summ.pop("timings_seconds")["simulate"]
    return wall, simulate, digest, json.dumps(summ, sort_keys=True)


def main() -> None:
    from distributed import Client

    from flatdisc.simulation.sweep import DEFAULT_CHUNK

    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=MAX_DISTRIBUTED_SAMPLES)
    ap.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK)
    args = ap.parse_args()
    n, chunk = args.samples, args.chunk_size
    rows = []
    say(f"in process, {n:,} samples")
    import flatdisc.api._sweep as api_sweep
    import flatdisc.studies.monte_carlo as mc

    saved = (api_sweep.MAX_SAMPLES, mc.MAX_SAMPLES, mc.MAX_SAMPLE_STEPS, mc.MAX_RK4_SUBSTEPS)
    # the in-process baseline at the cluster's size: the limits lifted for this measurement only
    api_sweep.MAX_SAMPLES = mc.MAX_SAMPLES = max(n, mc.MAX_SAMPLES)
    mc.MAX_SAMPLE_STEPS, mc.MAX_RK4_SUBSTEPS = saved[2] * 10, saved[3] * 10
    try:
        base = run(n, chunk)
    finally:
        api_sweep.MAX_SAMPLES, mc.MAX_SAMPLES, mc.MAX_SAMPLE_STEPS, mc.MAX_RK4_SUBSTEPS = saved
    rows.append(("in process", *base[:2]))
    for workers in (1, 2):
        t0 = time.perf_counter()
        cluster = local_cluster(workers)
        client = Client(cluster)
        start = time.perf_counter() - t0
        t1 = time.perf_counter()
        run(4 * workers, 1, client)  # each worker builds the model of this config (the same payload)
        warm = time.perf_counter() - t1
        say(f"LocalCluster({workers}): started in {start:.1f} s, workers warmed in {warm:.1f} s; {n:,} samples")
        got = run(n, chunk, client)
        client.close()
        cluster.close()
        assert got[2] == base[2], "sweep.csv differs from the in-process one"
        assert got[3] == base[3], "sweep.json differs from the in-process one"
        rows.append((f"LocalCluster({workers})", *got[:2]))
    print(f"seed example, {n:,} samples, chunks of {chunk:,}, seed 0; {os.cpu_count()} CPUs on this machine")
    print("sweep.csv byte-identical and sweep.json (but timings) equal in all three cases")
    print("| case | sweep + write [s] | samples/s | simulate [s] | samples/s (simulate) | vs in process |")
    print("|---|---|---|---|---|---|")
    for case, wall, sim in rows:
        print(f"| {case} | {wall:.2f} | {n / wall:,.0f} | {sim:.2f} | {n / sim:,.0f} | {rows[0][1] / wall:.2f} |")
    print(f"scaling 1 -> 2 workers (sweep + write): {rows[1][1] / rows[2][1]:.2f}")
    print(f"scaling 1 -> 2 workers (simulate): {rows[1][2] / rows[2][2]:.2f}")


if __name__ == "__main__":
    main()
