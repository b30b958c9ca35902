"""Signals and files (issue 14): Ctrl-C is one line and exit 130 (also during the imports),
``--debug`` keeps the exit code, argparse errors and a closed or full stdout are one line
(exit 2), and the *set* of output files is all old or all new after SIGINT or SIGKILL at
any moment, with no staging folder left behind after SIGINT (see flatdisc.io.files).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from flatdisc.cli import main
from flatdisc.examples_path import bundled_example
from flatdisc.io import files as io_files
from flatdisc.io.files import write_files

from .corpus import SEED, Case, check

CASES = [
    Case("sig-argparse-unknown-option", ["run", "--bogus"], 2, r"^flatdisc: error: unrecognized arguments: --bogus"),
    Case("sig-argparse-missing-command", [], 2, r"^flatdisc: error: the following arguments are required: command"),
    Case("sig-argparse-newline-in-value", ["sweep", "--samples", "1\n2"], 2, r"^flatdisc sweep: error: argument --samples"),
    Case("sig-argparse-bad-choice", ["export", "--lang", "d\n#include"], 2, r"^flatdisc export: error: argument --lang"),
    Case("sig-argparse-debug-first", ["--debug", "check"], 2, r"^flatdisc check: error: the following arguments"),
    # in a subprocess: the whole of stderr is the one line (nothing printed at exit)
    Case("sig-argparse-subprocess", ["run", "--out"], 2, r"^flatdisc run: error: argument --out: expected one", timeout=60),
    Case("sig-argparse-subprocess-type", ["sweep", "--samples", "0"], 2, r"^flatdisc sweep: error: argument --samples",
         timeout=60),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_case(case, tmp_path):
    check(case, tmp_path)


ENV = {**os.environ, "PYTHONWARNINGS": "ignore", "MPLBACKEND": "Agg"}
CONSOLE = [sys.executable, "-m", "flatdisc_console"]


def _only_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- Ctrl-C, --debug, stdout ----------------------------------------------------------


def test_console_script_is_the_wrapper():
    import tomllib

    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    assert pyproject["project"]["scripts"]["flatdisc"] == "flatdisc_console:main"


@pytest.mark.parametrize("delay", [0.3, 0.5, 0.6, 0.7, 0.8])
def test_ctrl_c_during_the_imports_is_one_line(delay, tmp_path):
    """SIGINT while flatdisc (SymPy, SciPy, matplotlib) is still being imported."""
    proc = subprocess.Popen(
        [*CONSOLE, "run", "--out", str(tmp_path / "out")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env=ENV,
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert _only_line(err) == "flatdisc: interrupted"
    assert not (tmp_path / "out").exists()


def test_debug_keeps_the_exit_code(tmp_path, capsys):
    code = main(["--debug", "check", str(tmp_path / "missing.toml")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" in err
    assert err.splitlines()[-1].startswith("flatdisc: error: ConfigError: ")
    cfg = tmp_path / "bad.toml"
    cfg.write_text(SEED.replace('"(v2 - y*v1 + (1 + x3)*y**3)/', '"(v2 + y*v1 - (1 + x3)*y**3)/'))
    code = main(["--debug", "check", str(cfg)])
    err = capsys.readouterr().err
    assert code == 3 and "Traceback" in err
    assert err.splitlines()[-1].startswith("flatdisc: error: FlatnessError: ")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
@pytest.mark.parametrize("json_flag", [[], ["--json"]], ids=["text", "json"])
def test_stdout_full_is_one_output_error(json_flag):
    """`flatdisc check --json > /dev/full`: writes fail with ENOSPC (at the final flush)."""
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [*CONSOLE, "check", str(bundled_example("seed")), *json_flag],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
            timeout=120,
        )
    assert proc.returncode == 2, proc.stderr
    assert _only_line(proc.stderr).startswith("flatdisc: error: OutputError: cannot write to standard output")


def test_stdout_closed_is_one_output_error():
    """`flatdisc check CONFIG >&-`: no descriptor 1 at all."""
    cmd = " ".join([*CONSOLE, "check", str(bundled_example("seed"))])
    proc = subprocess.run(f"exec {cmd} >&-", shell=True, stderr=subprocess.PIPE, text=True, env=ENV, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert _only_line(proc.stderr) == "flatdisc: error: OutputError: cannot write to standard output: it is closed"


# --- the set of files, deterministic --------------------------------------------------

OLD = {"a.csv": "old a\n", "b.json": '{"old": 1}\n', "c.png": b"old c"}
NEW = {"a.csv": "new a\n" * 1000, "b.json": '{"new": 2}\n', "c.png": b"new c" * 1000}


def _content(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.name in OLD}


def _encoded(files: dict[str, str | bytes]) -> dict[str, bytes]:
    return {k: v.encode() if isinstance(v, str) else v for k, v in files.items()}


def _no_staging(parent: Path) -> None:
    hidden = [p for p in parent.rglob(".*")]
    assert not hidden, hidden


@pytest.fixture
def old_out(tmp_path) -> Path:
    out = tmp_path / "out"
    write_files(out, OLD)
    (out / "notes.txt").write_text("the user's")
    (out / "sub").mkdir()
    (out / "sub" / "kept.txt").write_text("kept")
    return out


def _extras_kept(out: Path) -> None:
    assert (out / "notes.txt").read_text() == "the user's" and (out / "sub" / "kept.txt").read_text() == "kept"


@pytest.mark.parametrize("k", [0, 1, 2])
def test_ctrl_c_while_writing_keeps_the_old_set(old_out, monkeypatch, k):
    real = io_files._write_synced
    calls = []

    def interrupted(path, data, mode):
        calls.append(path)
        if len(calls) > k:
            raise KeyboardInterrupt
        real(path, data, mode)

    monkeypatch.setattr(io_files, "_write_synced", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_files(old_out, NEW)
    assert _content(old_out) == _encoded(OLD)
    _extras_kept(old_out)
    _no_staging(old_out.parent)


def test_a_failing_file_keeps_the_old_set(old_out, monkeypatch):
    """A full disk on the second file (an OutputError) replaces nothing."""
    import errno

    from flatdisc.errors import OutputError

    real, calls = io_files._write_synced, []

    def full(path, data, mode):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        real(path, data, mode)

    monkeypatch.setattr(io_files, "_write_synced", full)
    with pytest.raises(OutputError, match="No space left"):
        write_files(old_out, NEW)
    assert _content(old_out) == _encoded(OLD)
    _extras_kept(old_out)
    _no_staging(old_out.parent)


COMMAND_FILES = {
    "export": (["export", "--lang", "c"], ("flatdisc_model.h", "flatdisc_model.c")),
    "plan": (["plan", str(bundled_example("seed")), "--no-track"], ("summary.json", "plan.csv", "plan.png")),
    "sweep": (["sweep", "--samples", "2"], ("sweep.csv", "sweep.png", "sweep.json")),
    "compare": (["compare"], ("compare.csv", "convergence.png", "tracking.png", "compare.json")),
}


@pytest.mark.slow
@pytest.mark.parametrize("command", list(COMMAND_FILES))
def test_every_command_writes_its_files_as_one_set(command, tmp_path, monkeypatch, capsys):
    """Ctrl-C while the second output file is written: exit 130, one line, every previous
    file of the command unchanged, nothing left behind."""
    argv, names = COMMAND_FILES[command]
    out = tmp_path / "out"
    out.mkdir()
    for name in names:
        (out / name).write_text(f"old {name}")
    real, calls = io_files._write_synced, []

    def interrupted(path, data, mode):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(path, data, mode)

    monkeypatch.setattr(io_files, "_write_synced", interrupted)
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 130 and [line for line in err.splitlines() if line.startswith("flatdisc")] == [
        "flatdisc: interrupted"
    ]
    assert len(calls) == 2 and {p.name for p in calls} <= set(names)
    assert {p.name: p.read_text() for p in out.iterdir()} == {n: f"old {n}" for n in names}
    _no_staging(tmp_path)


def test_ctrl_c_during_the_swap_is_held_until_the_new_set_is_in_place(old_out, monkeypatch):
    real = io_files._exchange

    def signalled(a, b):
        os.kill(os.getpid(), signal.SIGINT)  # arrives while the swap is under way
        return real(a, b)

    monkeypatch.setattr(io_files, "_exchange", signalled)
    with pytest.raises(KeyboardInterrupt):
        write_files(old_out, NEW)
    assert _content(old_out) == _encoded(NEW)
    _extras_kept(old_out)
    _no_staging(old_out.parent)


def test_a_file_created_during_the_swap_is_kept(old_out, monkeypatch):
    real = io_files._exchange

    def creating(a, b):
        (b / "late.txt").write_text("late")  # another process, after the links were made
        return real(a, b)

    monkeypatch.setattr(io_files, "_exchange", creating)
    write_files(old_out, NEW)
    assert _content(old_out) == _encoded(NEW) and (old_out / "late.txt").read_text() == "late"
    _extras_kept(old_out)
    _no_staging(old_out.parent)


def test_a_large_folder_is_written_one_by_one(old_out, monkeypatch):
    monkeypatch.setattr(io_files, "MAX_SWAPPED_ENTRIES", 2)
    inode = old_out.stat().st_ino
    write_files(old_out, NEW)
    assert old_out.stat().st_ino == inode  # not swapped
    assert _content(old_out) == _encoded(NEW)
    _extras_kept(old_out)
    _no_staging(old_out.parent)


def test_write_into_a_new_folder_and_over_a_set(tmp_path):
    out = tmp_path / "deep" / "out"
    write_files(out, OLD)
    assert _content(out) == _encoded(OLD)
    write_files(out, NEW)
    assert _content(out) == _encoded(NEW)
    assert sorted(p.name for p in out.iterdir()) == sorted(NEW)
    _no_staging(tmp_path)


def test_write_into_the_current_folder_falls_back_to_one_by_one(old_out, monkeypatch):
    monkeypatch.chdir(old_out)
    write_files(Path("."), NEW)
    assert _content(old_out) == _encoded(NEW)
    _extras_kept(old_out)
    _no_staging(old_out.parent)


_KILLER = textwrap.dedent(
    """
    import os, signal, sys
    from pathlib import Path
    from flatdisc.io import files as io
    where, k = sys.argv[2], int(sys.argv[3])
    if where == "write":
        real, calls = io._write_synced, []
        def hook(path, data, mode):
            calls.append(path)
            if len(calls) > k:
                os.kill(os.getpid(), signal.SIGKILL)
            real(path, data, mode)
        io._write_synced = hook
    else:
        real_x = io._exchange
        def hook(a, b):
            done = real_x(a, b)
            os.kill(os.getpid(), signal.SIGKILL)  # after the swap, before the old folder is removed
            return done
        io._exchange = hook
    io.write_files(Path(sys.argv[1]), {"a.csv": "new a\\n" * 1000, "b.json": '{"new": 2}\\n', "c.png": b"new c" * 1000})
    """
)


@pytest.mark.parametrize("where, k", [("write", 0), ("write", 2), ("swap", 0)])
def test_sigkill_while_writing_leaves_one_complete_set(old_out, where, k):
    proc = subprocess.run([sys.executable, "-c", _KILLER, str(old_out), where, str(k)], env=ENV, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert _content(old_out) == _encoded(NEW if where == "swap" else OLD)
    _extras_kept(old_out)
    # the killed process's staging folder is removed by the next write into the folder
    write_files(old_out, NEW)
    assert _content(old_out) == _encoded(NEW)
    _extras_kept(old_out)
    _no_staging(old_out.parent)


# --- real signals during `flatdisc run` -----------------------------------------------

RUN_FILES = ("summary.json", "trajectory.csv", "figure.png")


def _signature(folder: Path) -> dict[str, object]:
    """What identifies each output of a run (the summary without its timings)."""
    summary = json.loads((folder / "summary.json").read_text())
    summary.pop("timings_seconds", None)
    return {
        "summary.json": summary,
        "trajectory.csv": (folder / "trajectory.csv").read_bytes(),
        "figure.png": (folder / "figure.png").read_bytes(),
    }


def _run(config: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*CONSOLE, "run", str(config), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=out.parent,
        env=ENV,
    )


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """The old set (a 5 s horizon) and the new one (the seed example) with the new run's time."""
    root = tmp_path_factory.mktemp("refs")
    old_cfg, new_cfg = root / "old.toml", root / "new.toml"
    old_cfg.write_text(SEED.replace("horizon = 10.0\ninitial_state", "horizon = 5.0\ninitial_state"))
    new_cfg.write_text(SEED)
    for cfg, name in ((old_cfg, "old"), (new_cfg, "new")):
        start = time.monotonic()
        proc = _run(cfg, root / name)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        if name == "new":
            seconds = time.monotonic() - start
    old, new = _signature(root / "old"), _signature(root / "new")
    assert all(old[n] != new[n] for n in RUN_FILES)
    return root, new_cfg, old, new, seconds


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
@pytest.mark.parametrize("fraction", [0.5, 0.8, 0.9, 0.97, 1.03])
def test_run_interrupted_at_any_moment_leaves_one_complete_set(references, tmp_path, signum, fraction):
    """`flatdisc run` into a folder holding a previous complete run, SIGINT or SIGKILL at a
    fraction of the run's time: every file is the old one or every file the new one."""
    root, new_cfg, old, new, seconds = references
    out = tmp_path / "out"
    shutil.copytree(root / "old", out)
    proc = _run(new_cfg, out)
    time.sleep(fraction * seconds)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=300)
    assert sorted(p.name for p in out.iterdir()) == sorted(RUN_FILES), list(out.iterdir())
    got = _signature(out)
    assert got == old or got == new, {n: (got[n] == old[n], got[n] == new[n]) for n in RUN_FILES}
    assert "Traceback" not in err
    if signum == signal.SIGINT:
        assert proc.returncode in (0, 130), err
        if proc.returncode == 130:
            assert [line for line in err.splitlines() if line.startswith("flatdisc")] == ["flatdisc: interrupted"]
        _no_staging(tmp_path)
    else:
        assert proc.returncode in (0, -signal.SIGKILL), err
        io_files._remove_stale_stages(tmp_path, "out")
        _no_staging(tmp_path)
