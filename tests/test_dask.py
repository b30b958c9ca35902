"""A sweep on a Dask cluster (:mod:`flatdisc.studies.distributed`): against one
LocalCluster of 2 worker processes on 127.0.0.1 shared by the module, the per-sample results
(sweep.csv, byte for byte) and the statistics (sweep.json but its timings) are those of the
in-process sweep with the same seed, with and without an [uncertainty] table, whatever the
chunking; a worker killed mid-sweep loses and duplicates no sample; each worker builds a
sweep's model once; without Dask the option says how to install it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flatdisc as fd
import flatdisc.cli as cli
from flatdisc.errors import ConfigError, InputError
from flatdisc.studies import distributed as dist

distributed = pytest.importorskip("distributed")

DATA = Path(__file__).parent / "data"
GAIN = DATA / "double_integrator_gain.toml"  # [uncertainty]: b ~ U(-1, 9), stable for 0 < b < 5


@pytest.fixture(scope="module")
def client():
    cluster = dist.local_cluster(2)  # 2 processes of one thread each on 127.0.0.1
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def _statistics(result) -> str:
    """sweep.json without its timings (the only part that may differ between two runs)."""
    d = result.to_dict()
    d.pop("timings_seconds")
    return json.dumps(d, sort_keys=True)


def _same(a, b) -> None:
    assert b.table() == a.table()  # every sample's row, bit for bit (shortest round-trip reprs)
    assert _statistics(b) == _statistics(a)


@pytest.mark.parametrize(
    "config, samples, chunk",
    [
        (None, 1201, 300),  # the seed example; the last chunk holds one sample
        (GAIN, 2000, 300),  # [uncertainty]: drawn gains, ~40 % of the samples diverge
    ],
)
def test_dask_gives_the_in_process_results(client, config, samples, chunk):
    a = fd.sweep(config, samples=samples, chunk_size=chunk, progress=False)
    b = fd.sweep(config, samples=samples, chunk_size=chunk, progress=False, scheduler=client)
    _same(a, b)
    if config is GAIN:  # the mismatch is real: the sweep finds the failures
        assert 0 < b.to_dict()["verdicts"]["diverged"] < samples
    # the chunking of the distributed sweep does not change a sample either
    c = fd.sweep(config, samples=samples, chunk_size=chunk * 2 + 1, progress=False, scheduler=client)
    _same(a, c)


def test_given_initial_states_travel_with_their_chunks(client):
    rng = np.random.default_rng(7)
    x = np.array([1.0, 0.0]) + 0.5 * rng.uniform(-1.0, 1.0, size=(701, 2))
    a = fd.sweep(GAIN, initial_states=x, uncertainty=False, chunk_size=100, progress=False)
    b = fd.sweep(GAIN, initial_states=x, uncertainty=False, chunk_size=100, progress=False, scheduler=client)
    _same(a, b)
    np.testing.assert_array_equal(b.x0, x)


def test_the_model_is_built_once_per_worker(client):
    fd.sweep(GAIN, samples=1200, chunk_size=100, seed=11, progress=False, scheduler=client)  # 12 chunks on 2 workers
    counts = client.run(dist.builds)
    assert len(counts) == 2
    assert all(n == 1 for per_worker in counts.values() for n in per_worker.values())
    assert any(per_worker for per_worker in counts.values())


def test_the_command_against_a_scheduler_address(client, tmp_path, capsys):
    args = ["sweep", str(GAIN), "--samples", "900", "--chunk-size", "200", "--seed", "5"]
    assert cli.main([*args, "--out", str(tmp_path / "here")]) == 0
    address = client.scheduler.address
    assert cli.main([*args, "--out", str(tmp_path / "there"), "--scheduler", address]) == 0
    capsys.readouterr()
    here, there = tmp_path / "here", tmp_path / "there"
    assert (there / "sweep.csv").read_bytes() == (here / "sweep.csv").read_bytes()
    a, b = (json.loads((d / "sweep.json").read_text()) for d in (here, there))
    a.pop("timings_seconds"), b.pop("timings_seconds")
    assert a == b


def test_a_killed_worker_loses_and_duplicates_no_sample(client, tmp_path):
    """One worker process exits (os._exit) as it starts its second chunk: Dask reruns that
    chunk, and the chunks the dead worker held, elsewhere; every sample is in sweep.csv once,
    with the in-process values."""
    marker = tmp_path / "killed"
    victim = sorted(client.scheduler_info()["workers"])[0]
    client.run(dist._arm_kill, 1, str(marker), workers=[victim])
    a = fd.sweep(None, samples=1600, chunk_size=100, progress=False)
    b = fd.sweep(None, samples=1600, chunk_size=100, progress=False, scheduler=client)
    assert marker.exists()  # the worker did die mid-sweep
    _same(a, b)
    rows = b.table().splitlines()[1:]
    assert [int(row.split(",", 1)[0]) for row in rows] == list(range(1600))
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it (a fresh process, not armed)


def test_without_dask_the_option_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed raises ImportError
    with pytest.raises(InputError, match=r"pip install 'flatdisc\[dask\]'"):
        fd.sweep(None, samples=4, scheduler="local:2")
    assert cli.main(["sweep", "--samples", "4", "--scheduler", "local:2"]) == 2
    assert "pip install 'flatdisc[dask]'" in capsys.readouterr().err


@pytest.mark.parametrize("scheduler", ["local:0", "local:x", "", 42])
def test_bad_scheduler_arguments_are_refused_before_any_work(scheduler):
    with pytest.raises(ConfigError, match="scheduler"):
        fd.sweep(None, samples=4, scheduler=scheduler)


def test_importing_flatdisc_imports_no_dask():
    code = (
        "import sys, flatdisc, flatdisc.api, flatdisc.cli, flatdisc.studies.distributed\n"
        "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"
