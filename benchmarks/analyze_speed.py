"""Wall time of `flatdisc analyze` and `flatdisc compare` against the targets of issue 10 §4.

Targets (2-core machine): `analyze` under 30 s and `compare` under 120 s, for every shipped
example and for 4–8-state systems at h from 0.005 to 0.1. Each command runs as its own
process (start-up and imports included, as a user sees it); the script prints the seconds,
the ratio to the target, the verdict line of `analyze`, and a summary.

    python benchmarks/analyze_speed.py                    # shipped examples + the 4/8-state systems, all h
    python benchmarks/analyze_speed.py --only flexjoint --h 0.01 --no-compare
    python benchmarks/analyze_speed.py --json out.json

The 4–8-state systems are the single-link flexible-joint robot (Spong 1987, 4 states,
1 input, static, chain 4) and python-control's PVTOL with m = 4, J = 0.0475, r = 0.25
(6 states + 2 compensator states), both under tests/data/.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "src" / "flatdisc" / "examples"
SYSTEMS = {
    "flexjoint": ROOT / "tests" / "data" / "flexjoint.toml",
    "pvtol_pc": ROOT / "tests" / "data" / "pvtol_pc.toml",
}
STEPS = (0.005, 0.01, 0.05, 0.1)
TARGET = {"analyze": 30.0, "compare": 120.0}


def with_step(path: Path, h: float, folder: Path) -> Path:
    """A copy of the config with [discretization] h replaced."""
    text = re.sub(r"(?m)^h = [0-9.eE+-]+$", f"h = {h!r}", path.read_text())
    out = folder / f"{path.stem}_h{h:g}.toml"
    out.write_text(text)
    return out


def timed(argv: list[str], timeout: float) -> tuple[float, int, str, str]:
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, "-c", "import sys; from flatdisc.cli import main; sys.exit(main(sys.argv[1:]))", *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return time.perf_counter() - t0, 124, "", "timed out"
    return time.perf_counter() - t0, proc.returncode, proc.stdout, proc.stderr


def verdict_of(stdout: str) -> str:
    for line in stdout.splitlines():
        if line.strip().startswith("verdict:"):
            return line.strip()[len("verdict: ") :]
    return ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", action="append", help="run only these names (example or system)")
    ap.add_argument("--h", type=float, action="append", help="steps for the 4–8-state systems (default: all)")
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--no-examples", action="store_true")
    ap.add_argument("--levels", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    cases: list[tuple[str, Path, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if not args.no_examples:
            for path in sorted(EXAMPLES.glob("*.toml")):
                cases.append((path.stem, path, "as shipped"))
        for name, path in SYSTEMS.items():
            for h in args.h or STEPS:
                cases.append((name, with_step(path, h, folder), f"h = {h:g}"))
        if args.only:
            cases = [c for c in cases if c[0] in args.only]
        rows = []
        print(f"{'case':<34} {'command':<8} {'seconds':>8} {'/target':>8}  rc  verdict")
        for name, path, label in cases:
            text = path.read_text()
            commands = ["analyze"]
            if not args.no_compare and "[reference]" in text and "[discrete_system]" not in text:
                commands.append("compare")
            for cmd in commands:
                argv = [cmd, str(path)]
                if cmd == "compare":
                    argv += ["--out", str(folder / f"cmp_{path.stem}"), "--levels", str(args.levels)]
                secs, rc, out, err = timed(argv, 4 * TARGET[cmd])
                verdict = verdict_of(out) if cmd == "analyze" else ""
                if rc != 0:
                    verdict = (err.strip().splitlines() or [""])[-1][:100]
                ratio = secs / TARGET[cmd]
                rows.append(
                    {
                        "case": f"{name} ({label})",
                        "command": cmd,
                        "seconds": secs,
                        "ratio": ratio,
                        "rc": rc,
                        "verdict": verdict,
                    }
                )
                print(
                    f"{name + ' (' + label + ')':<34} {cmd:<8} {secs:8.1f} {ratio:8.2f} {rc:3d}  {verdict}", flush=True
                )
    worst = {cmd: max((r["ratio"] for r in rows if r["command"] == cmd), default=0.0) for cmd in TARGET}
    failures = [r for r in rows if r["rc"] != 0 or r["ratio"] > 1.0]
    print(
        f"worst ratio to target: analyze {worst['analyze']:.2f}, compare {worst['compare']:.2f}; "
        f"{len(failures)} case(s) over target or failing"
    )
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
