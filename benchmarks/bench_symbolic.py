"""Symbolic pipeline past n = 32 (issue 15, section 4): check + build of long chains.

    python benchmarks/bench_symbolic.py [--old-64] [--json PATH]

Measures, in this run, ``verify`` (the certificate check) + ``discretize`` + the step
kernel (the build) of the chained-form-like family of ``families.py`` (two chains of
n/2 states, z_j = x_j + sin x_{j−1}) at n = 16, 32, 48, 64, and of the integrator chain
x_i' = x_{i+1}, x_n' = u at n = 32, 64, each size in a fresh process after a warm-up at
n = 4 (import and code-generation start-up are not counted). The target is the growth
t(64)/t(32) ≤ 4.5 (n² growth gives 4, n³ gives 8). The baseline is the code before the
change (the package as it was at :data:`BASE`, whole: later changes of other modules would not
fit its closed_form.py and verify.py), measured in the same run at n = 16, 32 (and 64 with ``--old-64``: about 1–4 minutes on
its own on a shared 2-core machine). Times are the CPU time of the process (the work is
single-threaded; on a shared machine wall time also counts the other users, and is in
the JSON as ``wall``). Small sizes are the median of 3 processes, 48 and 64 one process
each. Prints one Markdown table; progress on stderr.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BASE = "2d1d1f9"  # the last commit before issue 15's symbolic changes
TARGET = 4.5


def _chain(n: int):
    import flatdisc as fd

    x = fd.symbols([f"x{i}" for i in range(1, n + 1)])
    u, v = fd.symbols(["u1"]), fd.symbols(["v1"])
    system = fd.ContinuousSystem(tuple(x), tuple(u), (*x[1:], u[0]), name=f"chain{n}")
    return system, fd.Certificate((), tuple(v), (), tuple(v), tuple(x))


def worker(family: str, n: int) -> dict:
    """check + build of one system (after a warm-up at n = 4), in this process."""
    sys.path.insert(0, str(HERE))
    from families import chained_like

    import flatdisc as fd

    make = chained_like if family == "chained" else _chain

    def once(k: int) -> dict:
        system, cert = make(k)
        w0, t0 = time.perf_counter(), time.process_time()
        vc = fd.verify(system, cert)
        t1 = time.process_time()
        model = fd.discretize(vc, fd.Alpha(0.0), 0.05, operating_point=[0.1] * k)
        model.step_kernel()
        t2, w2 = time.process_time(), time.perf_counter()
        return {
            "check": t1 - t0,
            "build": t2 - t1,
            "total": t2 - t0,
            "wall": w2 - w0,
            "method": vc.method,
            "inverse": model.inverse.method,
        }

    once(4)
    return once(n)


def _old_tree(tmp: Path) -> Path | None:
    """The package as it was at :data:`BASE` (the whole of ``src/flatdisc``, so that its
    modules fit together; None without git)."""
    try:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", BASE, "src/flatdisc"], check=True, capture_output=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(tmp, filter="data")
    return tmp / "src"


def measure(family: str, n: int, *, path: Path | None, repeat: int, label: str) -> dict:
    """Median over ``repeat`` fresh processes of check + build."""
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = str(path) + os.pathsep + env.get("PYTHONPATH", "")
    runs = []
    for k in range(repeat):
        print(f"bench_symbolic: {label} {family} n = {n} ({k + 1}/{repeat}) …", file=sys.stderr, flush=True)
        out = subprocess.run(
            [sys.executable, __file__, "--worker", family, str(n)], env=env, check=True, capture_output=True, text=True
        ).stdout
        runs.append(json.loads(out.strip().splitlines()[-1]))
    best = sorted(runs, key=lambda r: r["total"])[len(runs) // 2]
    best["runs"] = [r["total"] for r in runs]
    print(
        f"bench_symbolic:   {best['total']:.2f} s CPU, {best['wall']:.2f} s wall ({best['inverse']}, {best['method']})",
        file=sys.stderr,
    )
    return best


def table(res: dict) -> str:
    new, old, chain = res["new"], res["old"], res["chain"]
    rows = ["| target (CPU s) | measured | baseline (same run) | ratio | met / not met |", "|---|---|---|---|---|"]
    t32, t64 = new["32"]["total"], new["64"]["total"]
    r = t64 / t32
    rows.append(
        f"| chained-like check + build: t(64)/t(32) ≤ {TARGET} | t(64) = {t64:.2f} s | t(32) = {t32:.2f} s "
        f"| {r:.2f} (n^{math.log2(r):.2f}) | {'met' if r <= TARGET else 'not met'} |"
    )
    for n in ("16", "32", "64"):
        if n in old:
            a, b = new[n]["total"], old[n]["total"]
            rows.append(
                f"| chained-like n = {n}: check + build vs the code before (≤ 1×) | {a:.2f} s "
                f"(check {new[n]['check']:.2f} + build {new[n]['build']:.2f}) | {b:.2f} s "
                f"(check {old[n]['check']:.2f} + build {old[n]['build']:.2f}) | {a / b:.3f}× "
                f"| {'met' if a <= b else 'not met'} |"
            )
    if "64" in old:
        o = old["64"]["total"] / old["32"]["total"]
        rows.append(
            f"| the code before: t(64)/t(32) (information) | t(64) = {old['64']['total']:.2f} s "
            f"| t(32) = {old['32']['total']:.2f} s | {o:.2f} (n^{math.log2(o):.2f}) | |"
        )
    else:
        rows.append("| chained-like n = 64 before (not run; `--old-64`) | | | | |")
    t48 = new["48"]["total"]
    rows.append(
        f"| chained-like growth (information) | t(16) {new['16']['total']:.2f} s, t(48) {t48:.2f} s "
        f"| | t(48)/t(32) = {t48 / t32:.2f} | |"
    )
    c32, c64 = chain["32"]["total"], chain["64"]["total"]
    rc = c64 / c32
    rows.append(
        f"| integrator chain check + build: t(64)/t(32) ≤ {TARGET} | t(64) = {c64:.2f} s | t(32) = {c32:.2f} s "
        f"| {rc:.2f} | {'met' if rc <= TARGET else 'not met'} |"
    )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worker", nargs=2, metavar=("FAMILY", "N"), help=argparse.SUPPRESS)
    parser.add_argument("--old-64", action="store_true", help="also time the old code at n = 64 (minutes)")
    parser.add_argument("--json", type=Path, help="write the measurements as JSON")
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker[0], int(args.worker[1]))))
        return 0
    res: dict = {"new": {}, "old": {}, "chain": {}}
    for n in (16, 32, 48, 64):
        res["new"][str(n)] = measure("chained", n, path=None, repeat=3 if n <= 32 else 1, label="now")
    for n in (32, 64):
        res["chain"][str(n)] = measure("chain", n, path=None, repeat=1, label="now")
    with tempfile.TemporaryDirectory() as tmp:
        old_src = _old_tree(Path(tmp))
        if old_src is None:
            print("bench_symbolic: no git checkout: the code before is not measured", file=sys.stderr)
        else:
            for n in (16, 32, 64) if args.old_64 else (16, 32):
                res["old"][str(n)] = measure("chained", n, path=old_src, repeat=3 if n <= 16 else 1, label="before")
    res["ratio_64_32"] = res["new"]["64"]["total"] / res["new"]["32"]["total"]
    res["met"] = res["ratio_64_32"] <= TARGET
    print(table(res))
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
