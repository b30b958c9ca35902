"""The on-disk cache of `flatdisc run` (flatdisc.io.cache, flatdisc.io.codec): a hit gives
the same bytes as a miss, without SymPy; corrupt, tampered or stale entries are ignored and
rebuilt; the codec stores data and generated source only."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.chart_exit import ChartExit
from flatdisc.cli import bundled_example
from flatdisc.errors import UnstableGainError
from flatdisc.io import cache as store
from flatdisc.io.codec import DROPPED, CacheIncomplete, Decoder, Encoder, NotCacheable
from flatdisc.scheme.codegen import VectorFunction

SEED = bundled_example("seed").read_text()


@pytest.fixture
def cache_dir(tmp_path, monkeypatch) -> Path:
    """The cache switched on, in a folder of this test's own."""
    folder = tmp_path / "cache"
    monkeypatch.delenv("FLATDISC_NO_CACHE", raising=False)
    monkeypatch.setenv(store.CACHE_ENV, str(folder))
    return folder


def _entries(folder: Path) -> list[Path]:
    return sorted(folder.glob("run-*.json")) if folder.exists() else []


def _outputs(out: Path) -> dict[str, bytes]:
    """The run's files, summary.json without its wall-clock timings (the one part that differs)."""
    files = {p.name: p.read_bytes() for p in sorted(out.iterdir())}
    summ = json.loads(files["summary.json"])
    summ.pop("timings_seconds")
    files["summary.json"] = json.dumps(summ, sort_keys=True).encode()
    return files


def _run_twice(config: Path, tmp_path: Path, *, figure: bool = True) -> tuple[fd.RunResult, fd.RunResult]:
    first = fd.run(config, progress=False)
    first.write(tmp_path / "miss", figure=figure)
    second = fd.run(config, progress=False)
    second.write(tmp_path / "hit", figure=figure)
    return first, second


def test_hit_writes_the_same_bytes_as_the_miss(cache_dir, tmp_path):
    config = tmp_path / "seed.toml"
    config.write_text(SEED)
    first, second = _run_twice(config, tmp_path)
    assert first.cache.startswith("miss, stored") and second.cache.startswith("hit")
    assert len(_entries(cache_dir)) == 1
    assert _outputs(tmp_path / "miss") == _outputs(tmp_path / "hit")
    assert set(_outputs(tmp_path / "hit")) == {"summary.json", "trajectory.csv", "figure.png"}
    # the numbers themselves: the identity of the flat step holds on the hit's trajectory
    assert second.to_dict()["flatness_residual_max"] < 1e-12
    np.testing.assert_array_equal(first.states, second.states)
    np.testing.assert_array_equal(first.K, second.K)
    assert "cache_read" in second.to_dict()["timings_seconds"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        "crane",  # Newton Φ⁻¹ (the fused Newton kernel)
        "unicycle_s1",  # a state on S¹
    ],
)
def test_hit_equals_miss_on_newton_and_manifold_examples(cache_dir, tmp_path, name):
    config = tmp_path / f"{name}.toml"
    config.write_text(bundled_example(name).read_text())
    first, second = _run_twice(config, tmp_path, figure=False)
    assert second.cache.startswith("hit")
    assert _outputs(tmp_path / "miss") == _outputs(tmp_path / "hit")


def test_rk4_plant_and_its_accuracy_check_from_the_cache(cache_dir, tmp_path):
    config = tmp_path / "seed_rk4.toml"
    rk4 = SEED.replace(
        'plant = { method = "RK45", rtol = 1e-10, atol = 1e-12 }', 'plant = { method = "rk4", substeps = 16 }'
    )
    assert rk4 != SEED
    config.write_text(rk4)
    first, second = _run_twice(config, tmp_path, figure=False)
    assert second.cache.startswith("hit")
    check = second.to_dict()["plant"]["accuracy_check"]
    assert check == first.to_dict()["plant"]["accuracy_check"]
    assert check["max_relative_difference"] < 1e-9  # RK4 at dt = h/16 against DOP853
    assert _outputs(tmp_path / "miss") == _outputs(tmp_path / "hit")


def test_a_hit_imports_neither_sympy_nor_the_config_loader(cache_dir, tmp_path):
    config = tmp_path / "seed.toml"
    config.write_text(SEED)
    fd.run(config, progress=False)  # the miss, in this process
    probe = (
        "import sys, flatdisc as fd\n"
        f"r = fd.run({str(config)!r}, progress=False)\n"
        f"r.write({str(tmp_path / 'out')!r}, figure=False)\n"
        "print(r.cache.split()[0], ' '.join(m for m in ('sympy', 'mpmath', 'flatdisc.config', 'matplotlib') "
        "if m in sys.modules))\n"
    )
    env = {**os.environ, store.CACHE_ENV: str(cache_dir)}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == ["hit"]


def test_result_problem_and_model_are_rebuilt_on_a_hit(cache_dir, tmp_path):
    config = tmp_path / "seed.toml"
    config.write_text(SEED)
    first, second = _run_twice(config, tmp_path, figure=False)
    assert second.cache.startswith("hit")
    assert second.problem.name == first.problem.name
    assert [str(e) for e in second.certificate.flat_outputs] == [str(e) for e in first.certificate.flat_outputs]
    xi = np.array([0.5, 0.2, 0.1, 0.2, 0.0])
    np.testing.assert_array_equal(second.model.phi(xi), first.model.phi(xi))
    assert second.model.certificate is not DROPPED


def test_changed_config_version_or_no_cache_is_a_miss(cache_dir, tmp_path, monkeypatch, cli):
    config = tmp_path / "seed.toml"
    config.write_text(SEED)
    assert fd.run(config, progress=False).cache.startswith("miss")
    config.write_text(SEED + "\n# one more line\n")  # another byte: another entry
    assert fd.run(config, progress=False).cache.startswith("miss")
    assert len(_entries(cache_dir)) == 2
    import flatdisc.api._run_cache as run_cache

    monkeypatch.setattr(run_cache, "__version__", "0.0.0-other")  # another flatdisc: another key
    assert fd.run(config, progress=False).cache.startswith("miss")
    assert len(_entries(cache_dir)) == 3
    monkeypatch.undo()
    monkeypatch.delenv("FLATDISC_NO_CACHE", raising=False)
    monkeypatch.setenv(store.CACHE_ENV, str(cache_dir))
    assert fd.run(config, progress=False).cache.startswith("hit")
    assert fd.run(config, progress=False, cache=False).cache == "off"
    code, out, _ = cli("run", str(config), "--out", str(tmp_path / "o"), "--no-figure", "--no-cache")
    assert code == 0 and "cache:" not in out
    code, out, _ = cli("run", str(config), "--out", str(tmp_path / "o"), "--no-figure")
    assert code == 0 and "cache: hit (" in out
    assert len(_entries(cache_dir)) == 3


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty", "wrong_key"])
def test_a_corrupt_entry_is_ignored_and_rebuilt(cache_dir, tmp_path, damage):
    config = tmp_path / "seed.toml"
    config.write_text(SEED)
    fd.run(config, progress=False).write(tmp_path / "good", figure=False)
    (entry,) = _entries(cache_dir)
    raw = entry.read_bytes()
    bad = {
        "truncate": raw[: len(raw) // 2],
        "flip": raw[:-100] + bytes([raw[-100] ^ 0x01]) + raw[-99:],
        "garbage": b"\x00\xff not json",
        "empty": b"",
        "wrong_key": raw.replace(entry.stem.split("-", 1)[1].encode(), b"0" * 64, 1),
    }[damage]
    entry.write_bytes(bad)
    again = fd.run(config, progress=False)
    assert again.cache.startswith("miss, stored")  # ignored, built again and stored again
    again.write(tmp_path / "again", figure=False)
    assert _outputs(tmp_path / "again") == _outputs(tmp_path / "good")
    assert fd.run(config, progress=False).cache.startswith("hit")


def test_a_tampered_entry_that_names_other_code_is_refused(cache_dir, tmp_path):
    """An entry with a valid checksum whose objects are not flatdisc's cacheable classes is
    not decoded (nothing outside flatdisc is imported, no class is instantiated)."""
    config = tmp_path / "seed.toml"
    config.write_text(SEED)
    fd.run(config, progress=False)
    (entry,) = _entries(cache_dir)
    header, _, payload = entry.read_bytes().partition(b"\n")
    for target in ("os:system", "subprocess:Popen", "flatdisc.io.files:Path", "flatdisc.config.loader:load"):
        data = json.loads(payload)
        data["value"]["$o"][0] = target
        text = json.dumps(data).encode()
        head = json.loads(header)
        head["sha256"] = __import__("hashlib").sha256(text).hexdigest()
        entry.write_bytes(json.dumps(head).encode() + b"\n" + text)
        key = entry.stem.split("-", 1)[1]
        assert store.load_entry("run", key) is None, target


def test_unstable_gain_is_refused_on_a_hit_too(cache_dir, tmp_path):
    config = tmp_path / "unstable.toml"
    config.write_text(
        SEED.replace("gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]", "gain = [[1, 0, 0, 0, 0], [0, 0, 0, 1, 0]]")
    )
    with pytest.raises(UnstableGainError):
        fd.run(config, progress=False)
    assert _entries(cache_dir) == []  # a refused run stores nothing
    assert fd.run(config, progress=False, allow_unstable=True).cache.startswith("miss, stored")
    with pytest.raises(UnstableGainError):  # the stored eigenvalues are tested again
        fd.run(config, progress=False)
    assert fd.run(config, progress=False, allow_unstable=True).cache.startswith("hit")


@pytest.mark.slow
def test_a_chart_exit_on_a_hit_is_explained_like_a_miss(cache_dir, tmp_path):
    # the gain of test_run's chart exit: the hit needs the symbolic side to explain it and runs as a miss
    config = tmp_path / "exit.toml"
    config.write_text(
        SEED.replace("initial_state = [0.5, 0.2, 0.1, 0.2]", "initial_state = [0.5, 0.2, -0.5, 1.0]").replace(
            "gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]", "gain = [[-20, -20, -20, 0, 0], [0, 0, 0, -20, -20]]"
        )
    )
    first, second = _run_twice(config, tmp_path, figure=False)
    assert not first.complete and "negative discriminant" in str(first.error)
    assert second.cache.startswith("miss")
    assert str(second.error) == str(first.error)
    assert _outputs(tmp_path / "miss") == _outputs(tmp_path / "hit")


def test_an_unwritable_cache_folder_warns_and_runs(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.delenv("FLATDISC_NO_CACHE", raising=False)
    monkeypatch.setenv(store.CACHE_ENV, str(blocker / "cache"))
    config = tmp_path / "seed.toml"
    config.write_text(SEED)
    r = fd.run(config, progress=False)
    assert r.cache.startswith("miss, not stored") and r.complete
    assert "the cache was not written" in capsys.readouterr().err


def test_prune_keeps_the_most_recently_used(tmp_path):
    for i in range(5):
        store.store_entry("run", f"{i:064d}", {"i": i}, tmp_path)
        os.utime(tmp_path / f"run-{i:064d}.json", (1000 + i, 1000 + i))
    store.prune(tmp_path, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"run-{3:064d}.json", f"run-{4:064d}.json"]


def test_default_cache_folder_follows_the_platform(monkeypatch, tmp_path):
    monkeypatch.delenv(store.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    if sys.platform.startswith("linux"):
        assert store.cache_dir() == tmp_path / "flatdisc"
    monkeypatch.setenv(store.CACHE_ENV, str(tmp_path / "mine"))
    assert store.cache_dir() == tmp_path / "mine"


# -- the codec -----------------------------------------------------------------------------


def _roundtrip(value):
    enc = Encoder()
    data = enc.encode(value)
    text = json.dumps({"value": data, "sources": enc.sources}, allow_nan=False)  # strict JSON
    back = json.loads(text)
    return Decoder(back["sources"]).decode(back["value"])


def test_codec_round_trips_data_exactly():
    rng = np.random.default_rng(0)
    value = {
        "floats": [0.1, -0.0, math.inf, -math.inf, 1e-310, 2.0**-1074],
        "nan": math.nan,
        "arrays": (rng.standard_normal((3, 4)), np.arange(5, dtype=np.int8), np.array([True, False]), np.zeros((0, 2))),
        "fortran": np.asfortranarray(rng.standard_normal((2, 3))),
        "scalar": np.float64(1 / 3),
        "bytes_keys": {(b"\x00\x01", b"A"): "k"},
        "enum": ChartExit.NEWTON,
        "nested": [None, True, "text", (1, (2, [3]))],
    }
    back = _roundtrip(value)
    assert back["floats"][:2] == [0.1, -0.0] and math.copysign(1, back["floats"][1]) == -1
    assert back["floats"][2:] == value["floats"][2:] and math.isnan(back["nan"])
    for a, b in zip(value["arrays"], back["arrays"], strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    np.testing.assert_array_equal(back["fortran"], value["fortran"])
    assert back["scalar"] == value["scalar"] and type(back["scalar"]) is np.float64
    assert back["bytes_keys"] == value["bytes_keys"] and back["enum"] is ChartExit.NEWTON
    assert back["nested"] == value["nested"]


def test_codec_generated_functions_agree_with_sympy():
    """A generated function read back from its stored source evaluates what SymPy evaluates
    (mpmath at 30 digits), at random points; its symbolic side is not stored."""
    import sympy as sp

    x, y = sp.symbols("x y", real=True)
    exprs = [sp.sin(x) * y**3 - sp.exp(-(x**2)) / (1 + y**2), sp.sqrt(1 + x**2) * sp.cos(x * y)]
    f = _roundtrip(VectorFunction([(x, y)], exprs, name="probe"))
    assert f.exprs is not None and all(e is DROPPED for e in f.exprs)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-2, 2, size=(20, 2))
    got = f(pts)
    for p, row in zip(pts, got, strict=True):
        ref = [complex(sp.N(e.subs({x: sp.Float(p[0], 30), y: sp.Float(p[1], 30)}), 30)).real for e in exprs]
        np.testing.assert_allclose(row, ref, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(np.array(f.scalar(list(pts[0]))), got[0], rtol=0, atol=0)


def test_codec_keeps_shared_objects_shared_and_refuses_the_rest():
    from flatdisc.scheme.closed_form import Guard

    g = Guard(DROPPED, "nonzero", "d")
    back = _roundtrip([g, g])
    assert back[0] is back[1] and back[0].kind == "nonzero" and back[0].label == "d"
    with pytest.raises(NotCacheable):
        Encoder().encode(object())
    with pytest.raises(NotCacheable):
        Encoder().encode(lambda t: t)
    with pytest.raises(NotCacheable):
        Encoder().encode(np.array(["a"], dtype=object))
    with pytest.raises(CacheIncomplete):
        str(DROPPED)
    with pytest.raises(CacheIncomplete):
        DROPPED.free_symbols  # noqa: B018


def test_an_edited_flatdisc_is_another_key(tmp_path):
    """flatdisc's own source files are part of the key (an edited install keeps its version)."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    (pkg / "sub" / "notes.txt").write_text("not source")
    before = store.source_stamp(pkg)
    (pkg / "sub" / "notes.txt").write_text("still not source")
    assert store.source_stamp(pkg) == before
    os.utime(pkg / "sub" / "b.py", ns=(10**18, 10**18))
    assert store.source_stamp(pkg) != before
