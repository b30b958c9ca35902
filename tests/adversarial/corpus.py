"""The standing adversarial corpus (issue 14): hostile and careless input of every kind
must end in one typed line on stderr with exit code 2 (bad input) or 3 (a mathematical
refusal), or succeed where it is legitimate — never a traceback, a hang or a half-written
result.

Each area has its own ``test_<area>.py`` with a list ``CASES`` of :class:`Case` and one
parametrized test calling :func:`check`. A case is a command line whose ``{config}``
placeholder (if any) is replaced by a file holding ``config`` (full text, or the bundled
seed example with ``replace`` applied), and ``{out}`` by a fresh output folder. Cases that
could hang run in a subprocess with a wall-clock ``timeout``; the rest run in-process.
The corpus grows with every fix: add the failing input as a case first.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from flatdisc.cli import bundled_example, main

SEED = bundled_example("seed").read_text()


@dataclass(frozen=True)
class Case:
    """One hostile input and what must come of it.

    ``argv``: the command line after ``flatdisc`` (``{config}``, ``{out}`` placeholders).
    ``config``: the config text (default: the seed example) with ``replace`` = [(old, new),
    …] applied (each ``old`` must occur). ``code``: the expected exit code; ``message``: a
    regular expression the single stderr line must match (searched). ``timeout``: run in a
    subprocess and fail if it takes longer (seconds); None: in-process. ``outputs``: whether
    the output folder may exist afterwards (only for a successful exit).
    """

    id: str
    argv: Sequence[str]
    code: int
    message: str = ""
    config: str | None = None
    replace: Sequence[tuple[str, str]] = field(default_factory=tuple)
    timeout: float | None = None
    outputs: bool = False
    files: dict[str, str | bytes] = field(default_factory=dict)  # extra files beside the config


def config_text(case: Case) -> str:
    text = SEED if case.config is None else case.config
    for old, new in case.replace:
        assert old in text, f"{case.id}: {old!r} is not in the config"
        text = text.replace(old, new)
    return text


def run_case(case: Case, tmp: Path) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of the case, in-process or in a subprocess."""
    cfg = tmp / "case.toml"
    cfg.write_text(config_text(case), encoding="utf-8")
    for name, content in case.files.items():
        target = tmp / name
        if isinstance(content, bytes):
            target.write_bytes(content)
        else:
            target.write_text(content, encoding="utf-8")
    out = tmp / "out"
    argv = [a.replace("{config}", str(cfg)).replace("{out}", str(out)).replace("{tmp}", str(tmp)) for a in case.argv]
    if case.timeout is None:
        import contextlib
        import io

        o, e = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            code = main(argv)
        return code, o.getvalue(), e.getvalue()
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    try:
        proc = subprocess.run(
            [sys.executable, "-c", "import sys; from flatdisc.cli import main; sys.exit(main())", *argv],
            capture_output=True,
            text=True,
            timeout=case.timeout,
            cwd=tmp,
            env=env,
        )
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{case.id}: no answer within {case.timeout} s") from None
    return proc.returncode, proc.stdout, proc.stderr


def check(case: Case, tmp: Path) -> None:
    """Run the case and assert its exit code, its one stderr line and no partial output."""
    code, _, err = run_case(case, tmp)
    assert "Traceback" not in err, f"{case.id}: traceback\n{err}"
    assert code == case.code, f"{case.id}: exit {code}, expected {case.code}\n{err}"
    if case.code != 0:
        lines = [line for line in err.splitlines() if line.strip() and not line.startswith("flatdisc: warning")]
        # progress lines are timestamped "label: … [t s]"; the error is the last line
        errors = [line for line in lines if line.startswith("flatdisc") or "error" in line.lower()]
        assert len(errors) == 1, f"{case.id}: expected one error line, got\n{err}"
        assert re.search(case.message, errors[0]), f"{case.id}: {case.message!r} not in {errors[0]!r}"
        if not case.outputs:
            assert not (tmp / "out").exists() or not any((tmp / "out").iterdir()), f"{case.id}: partial output"


def all_cases() -> list[Case]:
    """Every case of every area file (for the corpus's size)."""
    import importlib
    import pkgutil

    from . import __path__ as here

    cases: list[Case] = []
    for mod in pkgutil.iter_modules(here):
        if mod.name.startswith("test_"):
            cases += list(getattr(importlib.import_module(f"{__package__}.{mod.name}"), "CASES", []))
    return cases
