"""Start-up benchmark of issue 15 §1 (a runnable script, not a test):

    python benchmarks/bench_startup.py [--quick] [--json PATH]

Every figure against its baseline measured in the same run (processes interleaved, so that
the load of a shared machine falls on both alike; medians of the repeats):

- ``flatdisc --version`` against ``python -c pass`` (target ≤ 3×);
- ``flatdisc run`` of the bundled seed example, with its figure and with ``--no-figure``,
  against the hand-written SciPy script of the same loop (``peers/scipy_loop.py``, the
  peer of ``bench.py``) as a whole process (targets: cache miss ≤ 3.7×, cache hit with the
  figure ≤ 2.5×, ``--no-figure`` cache hit ≤ 1.0×). flatdisc has no on-disk cache yet: every
  run is a miss, and the "hit" rows measure that same run against the hit targets;
- the run figure drawn with its fixed layout against matplotlib's constrained layout, in
  this process (CPU seconds; the issue's prototype measured 0.73×);
- for information: ``import flatdisc`` now, and the import of what it loaded before its
  names became lazy (``flatdisc.api`` with its eight modules, the schemes, the config).

Prints one Markdown table: target | measured | baseline (same run) | ratio | met / not met.
"""

from __future__ import annotations

import argparse
import json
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


def interleaved(commands: dict[str, tuple[list[str], Path]], repeat: int) -> dict[str, float]:
    """Median wall seconds of each process, the commands taking turns ``repeat`` times
    (one warm-up round first: the file cache, the .pyc files)."""
    walls: dict[str, list[float]] = {name: [] for name in commands}
    for r in range(repeat + 1):
        for name, (cmd, cwd) in commands.items():
            t = time.perf_counter()
            subprocess.run(cmd, cwd=cwd, check=True, capture_output=True)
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
        runs = interleaved(
            {
                "SciPy peer": ([PY, str(HERE / "peers" / "scipy_loop.py")], HERE / "peers"),
                "run": ([FLATDISC, "run", "--out", str(tmp / "a")], tmp),
                "run --no-figure": ([FLATDISC, "run", "--no-figure", "--out", str(tmp / "b")], tmp),
            },
            large,
        )
    say(f"figure layouts ({large} rounds, in this process)")
    fig = figure_layouts(large)

    peer = runs["SciPy peer"]
    rows = [
        ("`flatdisc --version` ≤ 3× `python -c pass`", start["flatdisc --version"], start["python -c pass"], 3.0, "s"),
        ("`flatdisc run` cache miss ≤ 3.7× SciPy peer", runs["run"], peer, 3.7, "s"),
        ("`flatdisc run` cache hit, figure ≤ 2.5× SciPy peer (no cache yet: a miss)", runs["run"], peer, 2.5, "s"),
        (
            "`flatdisc run --no-figure` cache hit ≤ 1.0× SciPy peer (no cache yet: a miss)",
            runs["run --no-figure"],
            peer,
            1.0,
            "s",
        ),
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
    print("\n".join(lines))
    say(f"done in {time.perf_counter() - t0:.0f} s")
    if args.json is not None:
        args.json.write_text(json.dumps({"processes": {**start, **runs}, "figure_cpu_seconds": fig}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
