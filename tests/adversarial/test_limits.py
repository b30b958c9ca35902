"""Resource limits (issue 14, "Hangs"): every limit of :mod:`flatdisc.io.limits` refuses an
input just beyond it up front — one ConfigError line naming the limit, exit 2, within
seconds — where the unlimited command ran for minutes to hours without a word; inputs
within a limit that finish fast still succeed. Every case runs in a subprocess with a
60 s timeout, since a missing check would hang it. README's "Limits" section lists each
limit with its value (checked below)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from flatdisc.io import limits

from .corpus import Case, check

ROOT = Path(__file__).resolve().parents[2]
T = 60  # seconds: a refusal takes a few (the interpreter's start-up)


def _q(names: list[str]) -> str:
    return "[" + ", ".join(f'"{s}"' for s in names) + "]"


def chain(n: int, *, h: float = 1.0, compensator: bool = False, flat_outputs: bool = False) -> str:
    """The integrator chain x_i' = x_{i+1}, x_n' = u (flat output x1, coordinates x), or with
    ``compensator`` the chain prolonged by y' = v, u = y (n + 1 states of ξ)."""
    xs = [f"x{i}" for i in range(1, n + 1)]
    dyn = xs[1:] + ["u1"]
    if flat_outputs:
        lin = 'flat_outputs = ["x1"]\n'
    elif compensator:
        lin = (
            'compensator_states = ["y"]\nnew_inputs = ["v1"]\ncompensator_dynamics = ["v1"]\nfeedback = ["y"]\n'
            f"coordinates = {_q([*xs, 'y'])}\n"
        )
    else:
        lin = f'new_inputs = ["v1"]\nfeedback = ["v1"]\ncoordinates = {_q(xs)}\n'
    return (
        f'name = "chain{n}"\n[system]\nstates = {_q(xs)}\ninputs = ["u1"]\ndynamics = {_q(dyn)}\n'
        f'[linearization]\n{lin}[discretization]\nmap = "alpha"\nalpha = 0.0\nh = {h}\n'
    )


def shift(n: int) -> str:
    """The discrete shift x_i⁺ = x_{i+1}, x_n⁺ = u (flat, well conditioned)."""
    xs = [f"x{i}" for i in range(1, n + 1)]
    return f'name = "shift{n}"\n[discrete_system]\nstates = {_q(xs)}\ninputs = ["u1"]\nmap = {_q(xs[1:] + ["u1"])}\n'


def horizon(seconds: str) -> list[tuple[str, str]]:
    return [("horizon = 10.0", f"horizon = {seconds}")]


ROW = "0.5,0.2,0.1,0.2\n"
N_MAX, S_MAX, A_MAX = limits.MAX_STATES, limits.MAX_SAMPLES, limits.MAX_ANALYZE_STATES
RUN, OUT = ["run", "{config}", "--out", "{out}"], ["--out", "{out}"]

CASES = [
    # run: horizon / h ≤ MAX_STEPS (seed: h = 0.05, 20 steps a second)
    Case(
        "lim-run-horizon-1e7",
        RUN,
        2,
        r"1e\+07 steps exceed the limit of 200,000",
        replace=horizon("500000.0"),
        timeout=T,
    ),
    Case(
        "lim-run-horizon-just-beyond",
        RUN,
        2,
        r"200020 steps exceed the limit of 200,000",
        replace=horizon("10001.0"),
        timeout=T,
    ),
    # sweep: samples, samples × steps, samples × steps × substeps, solve_ivp intervals, CSV rows
    Case(
        "lim-sweep-samples-1e6",
        ["sweep", "--samples", "1000000", *OUT],
        2,
        "limit of 100,000 per sweep in one process; run it on a Dask cluster",
        timeout=T,
    ),
    Case(
        "lim-sweep-samples-just-beyond",
        ["sweep", "--samples", str(S_MAX + 1), *OUT],
        2,
        "limit of 100,000 per sweep in one process",
        timeout=T,
    ),
    Case(
        "lim-sweep-samples-beyond-a-cluster",
        ["sweep", "--samples", str(limits.MAX_DISTRIBUTED_SAMPLES + 1), *OUT],
        2,
        "from 1 to 1000000",
        timeout=T,
    ),
    Case(
        "lim-sweep-substeps", ["sweep", "--samples", "1", "--substeps", "10001", *OUT], 2, "from 1 to 10000", timeout=T
    ),
    Case(
        "lim-sweep-work-1e5-samples-1e4-substeps",
        ["sweep", "--samples", "100000", "--substeps", "10000", *OUT],
        2,
        "200,000,000,000 RK4 steps exceed the limit of 1,000,000,000",
        timeout=T,
    ),
    Case(
        "lim-sweep-rk4-just-beyond",  # 1000 × 200 × 5001 = 1.0002e9
        ["sweep", "--samples", "1000", "--substeps", "5001", *OUT],
        2,
        "1,000,200,000 RK4 steps exceed the limit of 1,000,000,000",
        timeout=T,
    ),
    Case(
        "lim-sweep-sample-steps",  # 1001 samples × 20,000 steps
        ["sweep", "{config}", "--samples", "1001", *OUT],
        2,
        "20,020,000 sample-steps exceed the limit of 20,000,000",
        replace=horizon("1000.0"),
        timeout=T,
    ),
    Case(
        "lim-sweep-solve-ivp",  # 1001 samples × 200 steps by solve_ivp
        ["sweep", "--samples", "1001", "--integrator", "solve_ivp", *OUT],
        2,
        "200,200 solve_ivp intervals exceed the limit of 200,000",
        timeout=T,
    ),
    Case(
        "lim-sweep-check",  # --check 1001 of 2000 samples × 200 steps by solve_ivp
        ["sweep", "--samples", "2000", "--check", "1001", *OUT],
        2,
        r"rerun by solve_ivp \(--check\).*exceed the limit of 200,000",
        timeout=T,
    ),
    Case(
        "lim-sweep-csv-200k-rows",
        ["sweep", "--initial-states", "{tmp}/x0.csv", *OUT],
        2,
        "200,000 initial states exceed the limit of 100,000 samples",
        files={"x0.csv": ROW * 200_000},
        timeout=T,
    ),
    Case(
        "lim-sweep-csv-just-beyond",
        ["sweep", "--initial-states", "{tmp}/x0.csv", *OUT],
        2,
        "100,001 initial states exceed the limit of 100,000 samples",
        files={"x0.csv": "x1,x2,x3,x4\n" + ROW * (S_MAX + 1)},
        timeout=T,
    ),
    Case(
        "lim-sweep-solve-ivp-within",
        ["sweep", "--samples", "2", "--integrator", "solve_ivp", *OUT],
        0,
        outputs=True,
        timeout=T,
    ),
    # symbolic verification: n + r ≤ MAX_STATES
    Case(
        "lim-check-64-chain-beyond",
        ["check", "{config}"],
        2,
        "n = 65 states exceed the limit of 64",
        config=chain(N_MAX + 1),
        timeout=T,
    ),
    Case(
        "lim-check-n-plus-r",  # 64 states and one compensator state
        ["check", "{config}"],
        2,
        "n \\+ r = 65 states exceed the limit of 64",
        config=chain(N_MAX, compensator=True),
        timeout=T,
    ),
    Case(
        "lim-derive-states",
        ["derive", "{config}"],
        2,
        "n = 65 states exceed the limit of 64",
        config=chain(N_MAX + 1, flat_outputs=True),
        timeout=T,
    ),
    Case(
        "lim-export-states",
        ["export", "{config}", "--lang", "c", *OUT],
        2,
        "n = 65 states exceed the limit of 64",
        config=chain(N_MAX + 1),
        timeout=T,
    ),
    Case("lim-check-within", ["check", "{config}"], 0, config=chain(16), timeout=T),
    # the difference-flatness test: n ≤ MAX_ANALYZE_STATES for the system tested
    Case(
        "lim-analyze-40-chain",
        ["analyze", "{config}"],
        2,
        "40 states exceeds the limit of 8",
        config=chain(40, h=0.05),
        timeout=T,
    ),
    Case(
        "lim-analyze-just-beyond",
        ["analyze", "{config}"],
        2,
        "9 states exceeds the limit of 8",
        config=chain(A_MAX + 1),
        timeout=T,
    ),
    Case(
        "lim-analyze-extended",  # 8 states and one compensator state: ξ has 9
        ["analyze", "{config}"],
        2,
        "9 states exceeds the limit of 8",
        config=chain(A_MAX, compensator=True),
        timeout=T,
    ),
    Case(
        "lim-analyze-original",
        ["analyze", "{config}", "--scheme", "euler", "--system", "original"],
        2,
        "9 states exceeds the limit of 8",
        config=chain(A_MAX + 1),
        timeout=T,
    ),
    Case(
        "lim-analyze-discrete",
        ["analyze", "{config}"],
        2,
        "9 states exceeds the limit of 8",
        config=shift(A_MAX + 1),
        timeout=T,
    ),
    Case("lim-analyze-discrete-within", ["analyze", "{config}"], 0, config=shift(A_MAX), timeout=T),
    # compare: its verdicts (n + r ≤ 8), its finest level, its levels
    Case(
        "lim-compare-states",
        ["compare", "{config}", *OUT],
        2,
        "9 states exceeds the limit of 8",
        config=chain(A_MAX + 1),
        timeout=T,
    ),
    Case(
        "lim-compare-finest-level",  # 20,000 steps × 2^4
        ["compare", "{config}", *OUT],
        2,
        r"compare --levels 5 .*320000 steps exceed the limit of 150,000",
        replace=horizon("1000.0"),
        timeout=T,
    ),
    Case("lim-compare-levels", ["compare", "--levels", "11", *OUT], 2, "from 2 to 10", timeout=T),
    # plan: steps ≤ MAX_PLAN_STEPS
    Case(
        "lim-plan-steps",
        ["plan", "{config}", *OUT],
        2,
        "plan steps = 200,020 exceeds the limit of 200,000 samples",
        replace=[("horizon = 5.0\ncost", "horizon = 10001.0\ncost")],
        timeout=T,
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_case(case, tmp_path):
    check(case, tmp_path)


def test_readme_lists_every_limit_with_its_value():
    """README's Limits section names each constant of flatdisc.io.limits with its value."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Limits") :]
    section = section[: section.index("\n## ", 1)]
    names = [n for n in vars(limits) if n.startswith("MAX_")]
    assert len(names) >= 11
    for name in names:
        value = getattr(limits, name)
        row = next((line for line in section.splitlines() if f"`{name}`" in line), None)
        assert row is not None, f"{name} is not in README's Limits section"
        assert f"{value:,}" in row, f"{name} = {value:,} is not shown in its README row: {row}"


def test_progress_prints_lines_where_there_is_no_terminal():
    """Off a terminal, Progress writes 'label: done/total (p%) [t s, eta s]' lines (at most one
    per interval), so a long loop is never silent; the bar's ``enabled`` stays off."""
    import io

    from flatdisc.io.progress import Progress

    out = io.StringIO()
    bar = Progress(50, "closed loop", stream=out, line_delay=0.0, interval=0.0)
    for k in range(1, 51):
        bar(k)
    bar.close()
    lines = out.getvalue().splitlines()
    assert not bar.enabled and len(lines) == 49  # every call but the last (done = total)
    done = [int(re.match(r"closed loop: (\d+)/50 \(\d+%\) \[", line).group(1)) for line in lines]
    assert done == list(range(1, 50))


def test_the_flatness_test_reports_each_distribution(tmp_path):
    """analyze's progress names each D_k as the test reaches it (the slow part grows with k)."""
    from flatdisc import api

    cfg = tmp_path / "shift.toml"
    cfg.write_text(shift(4), encoding="utf-8")
    said: list[str] = []
    result = api.analyze(cfg, progress=said.append)
    ks = [int(m.group(1)) for line in said if (m := re.search(r"D_(\d+) \(at most 5\)", line))]
    report = result.to_dict()
    # the shift gains one dimension per step: dim D_k = k up to n = 4, one line per D_k computed
    assert report["flat"] and report["test"]["dimensions"] == [1, 2, 3, 4]
    assert ks == [1, 2, 3, 4]
