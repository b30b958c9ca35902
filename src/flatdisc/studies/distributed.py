"""A sweep on a Dask cluster (``flatdisc sweep --scheduler ADDRESS``, ``fd.sweep(...,
scheduler=...)``): the chunks of samples of :func:`flatdisc.simulation.sweep.sweep` run as
``dask.distributed`` tasks.

The client prepares the sweep as in process (:func:`.monte_carlo.run_study`: the model is
verified, the initial states and the plant parameters are drawn); task c then runs the
samples c·C, …, min((c + 1)·C, N) − 1 (C the chunk size) with their initial states and
drawn parameters, the input noise drawn on the worker from each sample's own stream (a
function of (seed, i) only). Each worker process builds the model, the controller and the
plant once per sweep (:data:`_CACHE`, keyed by the SHA-256 of the pickled problem and
options, which travel with the task: the workers read no file) and reuses them for every
chunk. A chunk runs the same batched loop on the same rows as in process, so each sample's
result is the in-process one bit for bit, and the task is pure: a chunk whose worker was
lost is run again by Dask, and a chunk that arrives twice is kept once (by its index).

Results stream back (``as_completed``): the rows of ``sweep.csv`` are formatted on the
worker, and written in sample order to a temporary file as soon as every earlier chunk has
arrived; at most :data:`IN_FLIGHT_PER_WORKER` chunks per worker are submitted ahead of the
first chunk not yet written, so the chunks held out of order are bounded whatever N. The
client keeps the per-sample columns of the statistics of ``sweep.json`` (as the in-process
sweep does), so the statistics are computed by the same functions from the same values.

Dask is an optional dependency (``pip install 'flatdisc[dask]'``), imported only here and
only when a scheduler is given.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import pickle
import tempfile
import uuid
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from ..control.controller import TrackingController
from ..control.reference import discrete_reference
from ..errors import ConfigError, FlatdiscError, InputError
from ..simulation.batched_plant import ParametricPlant
from ..simulation.sweep import SweepResult, chunk_count, plant_for, sweep
from .experiment import prepare

INSTALL = "pip install 'flatdisc[dask]'"
#: chunks submitted per worker ahead of the first chunk not yet written to sweep.csv
IN_FLIGHT_PER_WORKER = 2
#: the most worker processes ``local:N`` starts
MAX_LOCAL_WORKERS = 256
#: the models a worker process keeps (the most recent sweeps)
CACHE_SIZE = 4

#: per worker process: the built model, controller and plant of a sweep, by payload key
_CACHE: dict[str, _Context] = {}
#: per worker process: how many times each payload key's model was built
BUILDS: Counter[str] = Counter()
#: a test hook (:func:`_arm_kill`): this process exits after that many chunks
_KILL: dict[str, Any] = {}


def require_dask() -> None:
    """An :class:`InputError` saying how to install Dask where ``dask.distributed`` is not importable."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError(f"a sweep on a Dask cluster (--scheduler) needs dask.distributed: {INSTALL}") from None


def check_scheduler(scheduler: Any) -> None:
    """Refuse a scheduler argument that is neither an address string, ``"local:N"`` (1 ≤ N ≤
    :data:`MAX_LOCAL_WORKERS`) nor a ``distributed.Client``, before any work; and refuse any
    where Dask is not installed (:func:`require_dask`)."""
    require_dask()
    from distributed import Client

    if isinstance(scheduler, Client):
        return
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ConfigError(
            f"scheduler must be a Dask scheduler address, 'local:N' or a distributed.Client, got {scheduler!r:.80}"
        )
    if scheduler.startswith("local:"):
        _local_workers(scheduler)


def _local_workers(scheduler: str) -> int:
    text = scheduler[len("local:") :]
    if not (text.isdigit() and 1 <= int(text) <= MAX_LOCAL_WORKERS):
        raise ConfigError(f"--scheduler {scheduler!r}: N of local:N must be an integer from 1 to {MAX_LOCAL_WORKERS}")
    return int(text)


@contextlib.contextmanager
def connect(scheduler: Any) -> Iterator[Any]:
    """A ``distributed.Client`` for ``scheduler``: the given Client (left open), a new
    LocalCluster of N worker processes with one thread each on 127.0.0.1 for
    ``"local:N"`` (closed afterwards), or a connection to the scheduler at that address
    (closed afterwards); an :class:`InputError` where it cannot be reached."""
    check_scheduler(scheduler)
    from distributed import Client

    if isinstance(scheduler, Client):
        yield scheduler
        return
    if scheduler.startswith("local:"):
        cluster = local_cluster(_local_workers(scheduler))
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    try:
        client = Client(scheduler, timeout="30s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot connect to the Dask scheduler at {scheduler!r}: {exc}") from None
    try:
        yield client
    finally:
        client.close()


def local_cluster(workers: int) -> Any:
    """A ``distributed.LocalCluster`` of ``workers`` processes of one thread each on
    127.0.0.1, without the dashboard, whose workers keep glibc's own heap trimming: Dask
    sets ``MALLOC_TRIM_THRESHOLD_=65536`` in its workers by default, which turns every
    large temporary array of the batched loop into an mmap/munmap pair and halved the
    sweep's throughput per worker here (measured: 8,192 samples of the seed example 1.1 s
    per chunk without it, 2.3 s with it, in one process). Give a cluster of your own the
    same setting (unset ``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_``)."""
    import dask
    from distributed import LocalCluster

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        return LocalCluster(
            n_workers=int(workers), threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        )


@dataclasses.dataclass
class _Context:
    """What a worker builds once per sweep: the problem, the discrete model, the
    controller, the plant (or the per-sample plant with [uncertainty]) and the options."""

    problem: Any
    model: Any
    controller: TrackingController
    plant: Any
    parametric: ParametricPlant | None
    spec: Any
    seed: int
    steps: int


def _context(key: str, payload: bytes) -> _Context:
    """The cached context of ``key`` in this process, built from ``payload`` on first use."""
    ctx = _CACHE.get(key)
    if ctx is not None:
        return ctx
    from .monte_carlo import _steps

    problem, spec, seed, opts = pickle.loads(payload)
    vc, model, K, _ = prepare(problem, allow_unstable=opts["allow_unstable"])
    steps = _steps(problem)
    ref = discrete_reference(model.linear, vc.structure, problem.reference, problem.time, steps)
    sim = problem.simulation
    plant_opts = {"method": sim.method, "rtol": sim.rtol, "atol": sim.atol}
    integrator, substeps = opts["integrator"], opts["substeps"]
    plant = parametric = None
    if spec is None:
        plant = plant_for(problem.system, integrator, substeps=substeps, **plant_opts)
    else:
        parametric = ParametricPlant(
            problem.system, spec.parameter_names, integrator=integrator, substeps=substeps, **plant_opts
        )
    ctx = _Context(problem, model, TrackingController(K, ref), plant, parametric, spec, seed, steps)
    while len(_CACHE) >= CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = ctx
    BUILDS[key] += 1
    return ctx


def builds() -> dict[str, int]:
    """How many times this worker process built each sweep's model (run on the workers with ``client.run``)."""
    return dict(BUILDS)


def _arm_kill(after: int, marker: str) -> None:
    """Test hook: this worker process writes ``marker`` and exits (``os._exit``) when it
    starts its chunk number ``after`` + 1, as a worker lost mid-sweep."""
    _KILL.update(after=int(after), marker=marker, started=0)


def run_chunk(
    key: str,
    payload: bytes,
    c: int,
    start: int,
    total: int,
    x0: np.ndarray,
    y0: np.ndarray,
    drawn: np.ndarray | None,
    record: list[int],
) -> tuple[int, SweepResult, str]:
    """The task of chunk ``c``: samples start, …, start + len(x0) − 1 of a sweep of
    ``total`` (their initial states, drawn parameters, the global indices ``record`` whose
    signals are kept); (c, the chunk's SweepResult, its rows of sweep.csv). The batch is
    the in-process chunk's: the same rows, one sample of a larger sweep run twice."""
    if _KILL:
        _KILL["started"] += 1
        if _KILL["started"] > _KILL["after"]:
            with open(_KILL["marker"], "w") as fh:
                fh.write(str(os.getpid()))
            os._exit(1)
    from .monte_carlo import Study, study_table_pieces

    ctx = _context(key, payload)
    B = len(x0)
    sel = np.array([0, 0]) if B == 1 and total > 1 else np.arange(B)
    bind = None
    if ctx.spec is not None:
        rows, glob = drawn[sel], start + sel
        spec, part = ctx.spec, ctx.parametric

        def bind(idx: np.ndarray):
            return part.bind(rows[idx], spec.input_delay, _noise(spec, ctx.seed, glob[idx].tolist(), ctx.steps))

    result = sweep(
        ctx.model,
        ctx.plant,
        ctx.controller,
        x0[sel],
        y0[sel],
        reset_every=ctx.problem.simulation.reset_every,
        record=[i - start for i in record],
        chunk_size=len(sel),
        bind=bind,
        parameters=None if drawn is None else drawn[sel],
    )
    if len(sel) != B:
        result = _first_row(result)
    study = Study(ctx.problem, result, {}, {}, None, [], {}, ctx.spec, ctx.seed)
    text = "".join(study_table_pieces(study, start=start, header=False))
    return c, result, text


def _noise(spec, seed: int, indices: list[int], steps: int):
    from ..config.uncertainty import draw_noise

    return draw_noise(spec, seed, indices, steps)


_PER_SAMPLE_DICTS = ("errors", "signals")


def _first_row(two: SweepResult) -> SweepResult:
    """Sample 0 of a sweep run on one sample twice (its two rows are the same loop)."""
    values = {}
    for f in dataclasses.fields(two):
        v = getattr(two, f.name)
        if f.name in _PER_SAMPLE_DICTS:
            v = {i: e for i, e in v.items() if i == 0}
        elif isinstance(v, (np.ndarray, list)) and len(v) == 2:
            v = v[:1]
        values[f.name] = v
    return SweepResult(**values)


def _joined(parts: list[tuple[int, SweepResult]]) -> SweepResult:
    """Chunks (start, result) in sample order as one result: per-sample arrays and lists
    concatenated, the errors and signals keyed by the global index."""
    first = parts[0][1]
    values = {}
    for f in dataclasses.fields(first):
        vs = [getattr(r, f.name) for _, r in parts]
        if f.name in _PER_SAMPLE_DICTS:
            values[f.name] = {start + i: e for start, r in parts for i, e in getattr(r, f.name).items()}
        elif isinstance(vs[0], np.ndarray):
            values[f.name] = np.concatenate(vs)
        elif isinstance(vs[0], list):
            values[f.name] = [x for v in vs for x in v]
        else:
            values[f.name] = vs[0]
    return SweepResult(**values)


def runner(scheduler: Any) -> Callable[[Any], SweepResult]:
    """The ``simulate`` of :func:`.monte_carlo.run_study` that runs the chunks on the Dask
    cluster ``scheduler`` (see :func:`connect`)."""
    check_scheduler(scheduler)

    def simulate(job) -> SweepResult:
        with connect(scheduler) as client:
            return run_on(client, job)

    return simulate


def run_on(client: Any, job) -> SweepResult:
    """Run the chunks of ``job`` (a :class:`.monte_carlo.SweepJob`) as tasks on ``client``;
    stream their rows of sweep.csv in sample order into ``job.table_file``; the joined
    per-sample result."""
    from distributed import as_completed

    opts = {"allow_unstable": job.allow_unstable, "integrator": job.integrator, "substeps": job.substeps}
    payload = pickle.dumps((job.problem, job.spec, job.seed, opts), protocol=pickle.HIGHEST_PROTOCOL)
    key = hashlib.sha256(payload).hexdigest()
    x0 = np.asarray(job.x0, dtype=float)
    N, C = len(x0), int(job.chunk_size)
    y0 = np.broadcast_to(np.asarray(job.y0, dtype=float), (N, np.shape(job.y0)[-1]))
    chunks = chunk_count(N, C)
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    window = max(2, IN_FLIGHT_PER_WORKER * workers)
    tag = uuid.uuid4().hex[:12]
    table = tempfile.TemporaryFile("w+", encoding="utf-8", newline="")
    ac = as_completed()

    def submit(c: int) -> None:
        a, b = c * C, min((c + 1) * C, N)
        drawn = None if job.drawn is None else np.ascontiguousarray(job.drawn[a:b])
        record = [i for i in job.checked if a <= i < b]
        fut = client.submit(
            run_chunk,
            key,
            payload,
            c,
            a,
            N,
            np.ascontiguousarray(x0[a:b]),
            np.ascontiguousarray(y0[a:b]),
            drawn,
            record,
            key=f"flatdisc-sweep-{tag}-{c}",
            pure=True,
        )
        ac.add(fut)

    pending: dict[int, tuple[SweepResult, str]] = {}
    parts: list[tuple[int, SweepResult]] = []
    written = submitted = 0
    try:
        while submitted < min(chunks, window):
            submit(submitted)
            submitted += 1
        for fut in ac:
            try:
                c, result, text = fut.result()
            except FlatdiscError:
                raise
            except Exception as exc:  # the cluster's failure (a KilledWorker, a lost connection)
                raise InputError(f"the sweep on the Dask cluster failed: {type(exc).__name__}: {exc}") from None
            finally:
                fut.release()
            if c < written or c in pending:  # a chunk that arrived twice: kept once
                continue
            pending[c] = (result, text)
            while written in pending:
                result, text = pending.pop(written)
                table.write(text)
                parts.append((written * C, result))
                written += 1
                if job.progress is not None:
                    job.progress(written * job.steps)
            while submitted < chunks and submitted - written < window:
                submit(submitted)
                submitted += 1
            if written == chunks:
                break
    except BaseException:
        table.close()
        raise
    table.flush()
    job.table_file = table
    return _joined(parts)
