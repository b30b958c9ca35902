"""``flatdisc.run`` through the on-disk cache (:mod:`flatdisc.io.cache`).

A config given as a path is looked up by the hash of its bytes (with flatdisc's and its
dependencies' versions). On a hit the stored :class:`~flatdisc.studies.experiment.RunSetup`
runs as it is: no config is parsed, nothing is verified or generated, and SymPy is not
imported. On a miss the setup is built (:func:`~flatdisc.studies.experiment.build_setup`),
stored before its loop runs (so that what is stored is what a hit starts from), then run.
A hit whose loop needs the symbolic side (the explanation of a chart exit) runs again as a
miss: the outputs are the same bytes either way.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from .. import __version__
from ..examples_path import bundled_example
from ..io.cache import cache_key, entry_path, load_entry, store_entry
from ..io.codec import CacheIncomplete, NotCacheable
from ..studies.experiment import RunSetup, run_experiment, run_setup
from ._common import Config, as_problem
from ._run import RunResult

KIND = "run"
NO_CACHE_ENV = "FLATDISC_NO_CACHE"  # set (not "0"): as --no-cache for every run
MAX_CONFIG_BYTES = 4 * 1024 * 1024  # larger files are not hashed for the cache (the loader decides on them)


def _config_bytes(path: Path) -> bytes | None:
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            return None
        return path.read_bytes()
    except OSError:
        return None  # the loader reports it


def cached_run(config: Config | None, *, allow_unstable: bool, progress: bool, cache: bool) -> RunResult:
    """:func:`flatdisc.run` (see there); ``cache`` False: neither read nor write the cache."""
    t0 = time.perf_counter()
    if config is None:
        config = bundled_example("seed")
    key = None
    if cache and os.environ.get(NO_CACHE_ENV, "").strip() in ("", "0") and isinstance(config, (str, os.PathLike)):
        path = Path(config)
        content = _config_bytes(path)
        if content is not None:
            key = cache_key(KIND, content, path.name, __version__)
            setup = load_entry(KIND, key)
            if isinstance(setup, RunSetup):
                setup.source = str(path)  # messages name the config as given now
                setup.problem = None  # not stored: loaded again if asked for
                read = time.perf_counter() - t0
                try:
                    exp = run_setup(setup, allow_unstable=allow_unstable, progress=progress, cached=True)
                except CacheIncomplete:
                    pass  # the loop needed the symbolic side: run it as a miss
                else:
                    exp.timings = {"load": 0.0, "cache_read": read, **exp.timings}
                    return RunResult(exp, cache=f"hit ({entry_path(KIND, key)})")
    t0 = time.perf_counter()
    problem = as_problem(config, default_seed=True)
    load_seconds = time.perf_counter() - t0
    status = ["off"]

    def store(setup: RunSetup) -> None:
        try:
            status[0] = f"miss, stored ({store_entry(KIND, key, setup)})"
        except (NotCacheable, OSError, ValueError, RecursionError) as exc:
            status[0] = f"miss, not stored: {exc}"
            if isinstance(exc, OSError):  # the cache directory cannot be written: say so, once per run
                print(f"flatdisc: warning: the cache was not written ({exc})", file=sys.stderr)

    exp = run_experiment(
        problem, allow_unstable=allow_unstable, progress=progress, built=None if key is None else store
    )
    exp.timings = {"load": load_seconds, **exp.timings}
    return RunResult(exp, cache=status[0])
