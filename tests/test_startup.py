"""Start-up: ``import flatdisc`` and ``flatdisc --version`` load none of the heavy
dependencies (SymPy, SciPy, NumPy, matplotlib, python-control); the public names still
resolve (lazily, PEP 562) to the objects of the modules that define them. Each check runs
in a fresh interpreter, since this test process has long imported everything."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

import flatdisc
import flatdisc.api

HEAVY = ("sympy", "scipy", "numpy", "matplotlib", "control", "scipy.signal")


def _loaded(code: str) -> list[str]:
    """The heavy modules in sys.modules after running ``code`` in a fresh interpreter."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_flatdisc_loads_no_heavy_dependency():
    assert _loaded("import flatdisc") == []


def test_version_loads_no_heavy_dependency_and_prints_the_version():
    code = (
        "import contextlib, io\nfrom flatdisc.cli import main\nbuf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n    assert main(['--version']) == 0\n"
        "import flatdisc\nassert buf.getvalue() == f'flatdisc {flatdisc.__version__}\\n', buf.getvalue()"
    )
    assert _loaded(code) == []


@pytest.mark.parametrize("argv", [["--version"], ["--debug", "--version"]])
def test_version_of_the_console_script(argv):
    out = subprocess.run([sys.executable, "-m", "flatdisc_console", *argv], capture_output=True, text=True, timeout=60)
    assert (out.returncode, out.stdout, out.stderr) == (0, f"flatdisc {flatdisc.__version__}\n", "")
    code = f"import contextlib, io\nfrom flatdisc_console import main\nwith contextlib.redirect_stdout(io.StringIO()):\n    assert main({argv!r}) == 0"
    assert _loaded(code) == []


def test_api_package_loads_nothing_heavy():
    assert _loaded("import flatdisc.api, flatdisc.cli") == []


def test_a_check_loads_neither_matplotlib_nor_control():
    code = "import flatdisc\nflatdisc.check(flatdisc.cli.bundled_example('seed'))"
    assert not {"matplotlib", "control"} & set(_loaded(code))


@pytest.mark.parametrize("module", [flatdisc, flatdisc.api])
def test_every_public_name_resolves_and_is_listed(module):
    assert set(module.__all__) <= set(dir(module))
    for name in module.__all__:
        value = getattr(module, name)
        home = getattr(value, "__module__", None)
        if home is not None:  # the object of its defining module, not a copy
            assert getattr(importlib.import_module(home), value.__name__) is value


def test_from_imports_and_unknown_names():
    from flatdisc import Alpha, RunResult, run, verify  # noqa: F401

    assert run is flatdisc.api.run and RunResult is flatdisc.api.RunResult
    with pytest.raises(AttributeError):
        flatdisc.no_such_name  # noqa: B018
    with pytest.raises(AttributeError):
        flatdisc.api.no_such_name  # noqa: B018


def test_the_fixed_layout_of_the_run_figure_keeps_its_texts_apart():
    """The run figure is laid out without constrained layout (faster to draw): its y axes
    (tick labels and labels, measured) stay inside the figure and off the other panels,
    and no two titles overlap. The unicycle has two unit groups of states and a twin
    input axis (a label on the right)."""
    fig = flatdisc.run(flatdisc.cli.bundled_example("unicycle"), progress=False).plot()
    assert fig.get_layout_engine() is None
    renderer = fig.canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    frames = [(ax, ax.get_window_extent(renderer)) for ax in fig.axes]
    assert any(ax.yaxis.get_label_position() == "right" for ax in fig.axes)
    for ax, frame in frames:
        box = ax.yaxis.get_tightbbox(renderer)
        assert 0 <= box.x0 and box.x1 <= width and 0 <= box.y0 and box.y1 <= height
        for other, other_frame in frames:
            if other_frame.bounds != frame.bounds:  # a twin shares its frame
                assert not box.overlaps(other_frame), (ax.get_ylabel(), other.get_title())
    titles = [ax.title.get_window_extent(renderer) for ax in fig.axes if ax.get_title()]
    titles.append(fig._suptitle.get_window_extent(renderer))
    for i, a in enumerate(titles):
        assert 0 <= a.x0 and a.x1 <= width and a.y1 <= height
        assert not any(a.overlaps(b) for b in titles[i + 1 :])


def test_run_without_figure_loads_neither_matplotlib_nor_control(tmp_path):
    """`flatdisc run --no-figure` writes the same summary (timings aside) and trajectory as
    the run with its figure, no figure.png, and loads neither matplotlib nor
    python-control (the seed example gives its gain) nor scipy.signal."""
    quiet, drawn = tmp_path / "quiet", tmp_path / "drawn"
    code = (
        "import contextlib, io\nfrom flatdisc.cli import main\n"
        f"with contextlib.redirect_stdout(io.StringIO()):\n    assert main(['run', '--no-figure', '--out', {str(quiet)!r}]) == 0"
    )
    assert not {"matplotlib", "control", "scipy.signal"} & set(_loaded(code))
    flatdisc.cli.main(["run", "--out", str(drawn)])
    assert not (quiet / "figure.png").exists() and (drawn / "figure.png").exists()
    assert (quiet / "trajectory.csv").read_bytes() == (drawn / "trajectory.csv").read_bytes()
    a, b = (json.loads((d / "summary.json").read_text()) for d in (quiet, drawn))
    assert {k: v for k, v in a.items() if k != "timings_seconds"} == {
        k: v for k, v in b.items() if k != "timings_seconds"
    }


@pytest.mark.parametrize("method", ["gbt", "zoh"])
def test_linear_pair_without_scipy_signal_is_cont2discrete_bit_for_bit(method):
    """(A_h, B_h) of the maps, computed without importing scipy.signal, are the bits of
    ``scipy.signal.cont2discrete`` (generalized bilinear transform for α in [0, 1], zero-order
    hold), on random systems of 1 to 7 states, steps from 1e-3 to 0.5."""
    np = pytest.importorskip("numpy")
    from scipy.signal import cont2discrete

    from flatdisc.maps.base import scipy_pair

    rng = np.random.default_rng(15)
    for _ in range(60):
        n, m = (int(k) for k in rng.integers(1, 8, size=2))
        A, B = rng.normal(size=(n, n)) * rng.uniform(0.1, 20.0), rng.normal(size=(n, m))
        h = float(rng.uniform(1e-3, 0.5))
        options = {"alpha": float(rng.choice([0.0, 0.5, 1.0, rng.uniform()]))} if method == "gbt" else {}
        A_h, B_h = scipy_pair(A, B, h, method, **options)
        A_ref, B_ref, *_ = cont2discrete((A, B, np.zeros((1, n)), np.zeros((1, m))), h, method=method, **options)
        assert np.array_equal(A_h, A_ref) and np.array_equal(B_h, B_ref)


def test_the_console_script_skips_the_teardown_only_where_nothing_waits():
    """flatdisc_console._exit_now ends the process at once with the command's code (its
    output flushed), and declines (returns) while another thread still runs."""
    quick = "import flatdisc_console as c\nprint('flushed', end='')\nc._exit_now(3)\nprint('not reached')"
    out = subprocess.run([sys.executable, "-c", quick], capture_output=True, text=True, timeout=60)
    assert out.returncode == 3 and out.stdout == "flushed"
    waits = (
        "import threading, time, flatdisc_console as c\n"
        "t = threading.Thread(target=time.sleep, args=(0.3,)); t.start()\n"
        "c._exit_now(3)\nprint('declined')"
    )
    out = subprocess.run([sys.executable, "-c", waits], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "declined"
