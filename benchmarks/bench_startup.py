"""Start-up benchmark of issue 15 §1 (a runnable script, not a test):

    python benchmarks/bench_startup.py [--quick] [--json PATH]

Every figure against its baseline measured in the same run (processes interleaved, so that
the load of a shared machine falls on both alike; medians of the repeats):

- ``flatdisc --version`` against ``python -c pass`` (target ≤ 3×);
- ``flatdisc run`` of the bundled seed example against the hand-written SciPy script of the
  same loop (``peers/scipy_loop.py``, the peer of ``bench.py``) as a whole process: a cache
  miss (a fresh, empty cache folder every round: verify, generate, store, run; target ≤ 3.7×),
  a cache hit with the figure (≤ 2.5×) and with ``--no-figure`` (≤ 1.0×); the outputs of
  the hit and the miss are compared (same bytes, timings aside);
- the run figure drawn with its fixed layout against matplotlib's constrained layout, in
  this process (CPU seconds; the issue's prototype measured 0.73×);
- for information: ``import flatdisc`` now, and the import of what it loaded before its
  names became lazy (``flatdisc.api`` with its eight modules, the schemes, the config).

Prints one Markdown table: target | measured | baseline (same run) | ratio | met / not met.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench import PY  # noqa: E402  (the suite's interpreter: the one flatdisc is installed in)

FLATDISC = str(Path(PY).with_name("flatdisc"))
EAGER = (
    "import flatdisc.api._analyze, flatdisc.api._check, flatdisc.api._compare, flatdisc.api._derive, "
    "flatdisc.api._export, flatdisc.api._plan, flatdisc.api._run, flatdisc.api._sweep, "
    "flatdisc.certificate.verify, flatdisc.config, flatdisc.maps, flatdisc.planning, flatdisc.scheme.lifted, "
    "flatdisc.scheme.linear_scheme, flatdisc.scheme.baselines"
)


def say(text: str) -> None:
    print(f"[bench_startup] {text}", file=sys.stderr, flush=True)


#: every process runs as on a user's machine: Python writes and reuses .pyc files (pip compiles
#: the peer's site-packages at install; a development shell may set PYTHONDONTWRITEBYTECODE)
ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "FLATDISC_NO_CACHE")}


def interleaved(commands: dict[str, tuple], repeat: int) -> dict[str, float]:
    """Median wall seconds of each process, the commands taking turns ``repeat`` times
    (one warm-up round first: the file cache, the .pyc files). A command is (argv, cwd) or
    (argv, cwd, env(round)) with the environment of each round."""
    walls: dict[str, list[float]] = {name: [] for name in commands}
    for r in range(repeat + 1):
        for name, (cmd, cwd, *env) in commands.items():
            t = time.perf_counter()
            subprocess.run(cmd, cwd=cwd, check=True, capture_output=True, env=env[0](r) if env else ENV)
            if r:
                walls[name].append(time.perf_counter() - t)
        if r:
            say(f"round {r}/{repeat}: " + ", ".join(f"{n} {w[-1]:.2f} s" for n, w in walls.items()))
    return {name: statistics.median(w) for name, w in walls.items()}


def figure_layouts(repeat: int) -> dict[str, float]:
    """Median CPU seconds to render the seed run's figure.png: constrained vs fixed layout."""
    import flatdisc
    from flatdisc.figures import render
    from flatdisc.figures import run as run_figure
    from flatdisc.studies.experiment import figure_labels, run_experiment

    exp = run_experiment(flatdisc.load(flatdisc.cli.bundled_example("seed")), progress=False)
    labels = figure_labels(exp)
    draw = run_figure._draw(
        exp.result,
        labels["title"],
        labels["state_names"],
        labels["input_names"],
        labels["flat_names"],
        labels["state_units"],
        labels["input_units"],
    )
    times: dict[str, list[float]] = {"constrained": [], "fixed": []}
    for r in range(repeat + 1):
        for name, layout in (("constrained", None), ("fixed", run_figure.LAYOUT)):
            t = time.process_time()
            render.render_png(draw, figsize=run_figure.FIGSIZE, dpi=200, layout=layout)
            if r:
                times[name].append(time.process_time() - t)
    return {name: statistics.median(t) for name, t in times.items()}


def _same_outputs(a: Path, b: Path) -> str:
    """Whether two run folders hold the same bytes (summary.json without its timings)."""
    for name in ("trajectory.csv", "figure.png"):
        if (a / name).read_bytes() != (b / name).read_bytes():
            return f"differ ({name})"
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    sa.pop("timings_seconds"), sb.pop("timings_seconds")
    return "same bytes" if sa == sb else "differ (summary.json)"


def verdict(ratio: float, target: float) -> str:
    return "met" if ratio <= target else f"not met ({ratio / target:.2f}× the target)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument("--json", type=Path, default=None, help="also write the measurements as JSON here")
    args = parser.parse_args(argv)
    small, large = (3, 1) if args.quick else (15, 5)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        say(f"start-up processes ({small} rounds)")
        start = interleaved(
            {
                "python -c pass": ([PY, "-c", "pass"], tmp),
                "flatdisc --version": ([FLATDISC, "--version"], tmp),
                "import flatdisc": ([PY, "-c", "import flatdisc"], tmp),
                "eager imports": ([PY, "-c", EAGER], tmp),
            },
            small,
        )
        say(f"run processes ({large} rounds)")
        warm = {**ENV, "FLATDISC_CACHE_DIR": str(tmp / "cache")}  # filled by the warm-up round

        def cold(r: int) -> dict[str, str]:  # an empty cache folder: a miss that stores its entry
            return {**ENV, "FLATDISC_CACHE_DIR": str(tmp / f"cold-{r}")}

        runs = interleaved(
            {
                "SciPy peer": ([PY, str(HERE / "peers" / "scipy_loop.py")], HERE / "peers"),
                "run (miss)": ([FLATDISC, "run", "--out", str(tmp / "miss")], tmp, cold),
                "run (hit)": ([FLATDISC, "run", "--out", str(tmp / "hit")], tmp, lambda r: warm),
                "run --no-figure (hit)": (
                    [FLATDISC, "run", "--no-figure", "--out", str(tmp / "b")],
                    tmp,
                    lambda r: warm,
                ),
            },
            large,
        )
        same = _same_outputs(tmp / "miss", tmp / "hit")
    say(f"figure layouts ({large} rounds, in this process)")
    fig = figure_layouts(large)

    peer = runs["SciPy peer"]
    rows = [
        ("`flatdisc --version` ≤ 3× `python -c pass`", start["flatdisc --version"], start["python -c pass"], 3.0, "s"),
        ("`flatdisc run` cache miss ≤ 3.7× SciPy peer", runs["run (miss)"], peer, 3.7, "s"),
        ("`flatdisc run` cache hit, figure ≤ 2.5× SciPy peer", runs["run (hit)"], peer, 2.5, "s"),
        ("`flatdisc run --no-figure` cache hit ≤ 1.0× SciPy peer", runs["run --no-figure (hit)"], peer, 1.0, "s"),
        ("run figure: fixed layout ≤ 0.73× constrained (CPU)", fig["fixed"], fig["constrained"], 0.73, "s CPU"),
    ]
    lines = ["| target | measured | baseline (same run) | ratio | met / not met |", "|---|---|---|---|---|"]
    for what, value, base, target, unit in rows:
        ratio = value / base
        lines.append(f"| {what} | {value:.3f} {unit} | {base:.3f} {unit} | {ratio:.2f}× | {verdict(ratio, target)} |")
    info = start["import flatdisc"] / start["python -c pass"]
    lines.append(
        f"| (information) `import flatdisc` | {start['import flatdisc']:.3f} s | `python -c pass` "
        f"{start['python -c pass']:.3f} s; the imports it made before it was lazy {start['eager imports']:.3f} s "
        f"| {info:.2f}× | |"
    )
    lines.append(f"| (check) outputs of the hit and the miss | {same} | | | |")
    print("\n".join(lines))
    say(f"done in {time.perf_counter() - t0:.0f} s")
    if args.json is not None:
        args.json.write_text(json.dumps({"processes": {**start, **runs}, "figure_cpu_seconds": fig}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
