"""``flatdisc.sweep``: many closed loops at once (the Python side of `flatdisc sweep`)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config.reader import Reader, check_numbers
from ..config.uncertainty import UncertaintySpec, parse_uncertainty
from ..errors import ConfigError
from ..io.files import finite_json
from ..io.limits import MAX_DISTRIBUTED_SAMPLES, MAX_SAMPLES
from ..simulation.sweep import DEFAULT_CHUNK
from ..studies.monte_carlo import (
    DEFAULT_CHECK,
    DEFAULT_RADIUS,
    DEFAULT_SUBSTEPS,
    FAILURES_PNG,
    Study,
    influential,
    read_initial_states,
    run_study,
    study_summary,
    study_table,
    write_study,
)
from ._common import Config, as_problem, head

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(repr=False)
class SweepResult:
    """The closed loop of :func:`flatdisc.run` from N initial states, batched (see
    :mod:`flatdisc.studies.monte_carlo`). Per sample i: ``status`` ("complete",
    "chart_exit", "plant_failure", …), ``x0`` (N, n), ``y0`` (N, r),
    ``tracking_error_final`` (N, p) = |φ(x(T), y[N]) − φ*(T)|, ``relative_error_max`` (N,),
    ``flatness_residual_max`` (N,). ``to_dict()`` is ``sweep.json``; ``write(out_dir)``
    writes sweep.csv, sweep.png and sweep.json; ``plot()`` the histograms."""

    study: Study

    @property
    def batch(self):
        """The batched :class:`~flatdisc.simulation.sweep.SweepResult`."""
        return self.study.result

    @property
    def status(self) -> list[str]:
        return list(self.batch.status)

    @property
    def x0(self) -> np.ndarray:
        return self.batch.x0

    @property
    def y0(self) -> np.ndarray:
        return self.batch.y0

    @property
    def tracking_error_final(self) -> np.ndarray:
        return self.batch.tracking_error_final

    @property
    def relative_error_max(self) -> np.ndarray:
        return self.batch.relative_error_max

    @property
    def flatness_residual_max(self) -> np.ndarray:
        return self.batch.flatness_residual_max

    @property
    def counts(self) -> dict[str, int]:
        return self.batch.counts()

    @property
    def verdict(self) -> list[str]:
        """Per sample "converged", "diverged" or "chart_exit" (the criterion of :func:`flatdisc.run`)."""
        return list(self.batch.verdict)

    @property
    def tracking_error_max(self) -> np.ndarray:
        """(N, p): max over k of |φ(x(kh), y[k]) − φ*(kh)| per flat output."""
        return self.batch.tracking_error_max

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        """The plant parameters drawn per sample, by name (empty without [uncertainty] parameters)."""
        spec = self.study.uncertainty
        names = spec.parameter_names if spec is not None else ()
        return {name: self.batch.parameters[:, j] for j, name in enumerate(names)}

    def plot_failures(self) -> Figure:
        """The verdicts over the two drawn quantities that predict failure best (``failures.png``)."""
        from ..figures.sweep import failures_figure

        return failures_figure(self.batch, self.study.problem.name, influential(self.study))

    def to_dict(self) -> dict[str, Any]:
        """The JSON-safe ``sweep.json`` (`flatdisc sweep --json`; ``timings_seconds`` gains
        ``write`` once :meth:`write` has run): statistics of every sample, per-sample
        records of the first 1,000 (the arrays of this object have them all)."""
        return finite_json(study_summary(self.study))

    def table(self) -> str:
        """The text of ``sweep.csv`` (one row per sample; :meth:`write` streams it instead)."""
        return study_table(self.study)

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write sweep.csv, sweep.png (with [uncertainty] also failures.png) and sweep.json
        into ``out_dir`` (as one set); their paths."""
        out = Path(out_dir)
        write_study(self.study, out)
        extra = [out / FAILURES_PNG] if self.study.uncertainty is not None else []
        return [out / "sweep.csv", out / "sweep.png", *extra, out / "sweep.json"]

    def plot(self) -> Figure:
        """The histograms of ``sweep.png`` (final tracking error, max relative model error)."""
        from ..figures.sweep import histogram_figure

        return histogram_figure(self.batch, self.study.problem.name)

    def __repr__(self) -> str:
        c = self.counts
        d = self.to_dict()
        st = d["statistics_complete_samples"]["tracking_error_final_max"]
        return head(
            "SweepResult",
            d["name"],
            f"{d['samples']} closed loops of {d['steps']} steps of h = {d['h']} s: {c['complete']} complete, "
            f"{c['chart_exit']} left the chart, {c['plant_failure']} plant failures",
            "" if st is None else f"final tracking error: median {st['median']:.3e}, max {st['max']:.3e}",
            "success rate {:.4g} (95% Wilson interval [{:.4g}, {:.4g}])".format(
                d["success"]["rate"], *d["success"]["confidence_interval_95"]
            ),
        )


def sweep(
    config: Config | None = None,
    *,
    samples: int | None = None,
    initial_states: str | os.PathLike[str] | np.ndarray | None = None,
    seed: int | None = None,
    radius: float = DEFAULT_RADIUS,
    integrator: str = "rk4",
    substeps: int = DEFAULT_SUBSTEPS,
    check: int = DEFAULT_CHECK,
    allow_unstable: bool = False,
    progress: bool = True,
    chunk_size: int = DEFAULT_CHUNK,
    uncertainty: Mapping[str, Any] | UncertaintySpec | bool | None = True,
    scheduler: Any = None,
    loop: str = "auto",
) -> SweepResult:
    """Run the closed loop of ``config`` (a path, a :class:`Problem`, None: the bundled
    seed example) from many initial states: ``samples`` points drawn uniformly from the box
    initial_state ± ``radius`` (NumPy ``default_rng(seed)``), or ``initial_states``: a CSV
    file (one state per row, n or n + r values, optional header) or an (N, n) / (N, n + r)
    array. The plant is a batched fixed-step RK4 with ``substeps`` per interval whose first
    ``check`` samples are rerun with solve_ivp (``integrator="solve_ivp"``: every sample).
    The samples run in chunks of ``chunk_size`` (memory and cache use; the per-sample
    results are the same for every chunk size).

    ``uncertainty``: True (default) the config's ``[uncertainty]`` table if it has one;
    False or None the nominal plant; or a table given here (a dict with the keys of
    ``[uncertainty]``, or a parsed :class:`~flatdisc.config.uncertainty.UncertaintySpec`):
    the plant of sample i gets parameters, initial state, compensator, input delay and input
    noise drawn as a function of (seed, i) alone, the controller keeps the nominal model.
    ``seed`` None: the table's ``seed``, else 0.

    ``scheduler`` (None: in this process) runs the chunks of samples as tasks on a Dask
    cluster (:mod:`flatdisc.studies.distributed`; ``pip install 'flatdisc[dask]'``): a
    scheduler address such as ``"tcp://10.0.0.5:8786"``, ``"local:N"`` (a LocalCluster of
    N worker processes on 127.0.0.1, closed afterwards) or a ``distributed.Client``. Each
    sample's results, and so sweep.csv and the statistics, are those of the in-process
    sweep with the same seed, whatever the number of workers; sweep.csv is streamed to a
    temporary file in sample order as the chunks come back.

    ``loop``: ``"auto"`` (default) runs the closed loops compiled by Numba where it is
    installed (``pip install 'flatdisc[numba]'``; ``FLATDISC_NO_NUMBA=1`` disables it), the
    case is supported (closed-form Φ⁻¹, Euclidean states, the RK4 plant, in this process)
    and the sweep has at least
    :data:`~flatdisc.simulation.compiled_loop.AUTO_MIN_SAMPLE_STEPS` sample-steps, else the
    NumPy loop; ``"numpy"`` or ``"compiled"`` force one (``"compiled"``: a
    :class:`ConfigError` saying why where it cannot run). The two agree to rounding;
    ``to_dict()["loop"]`` says which ran."""
    if (samples is None) == (initial_states is None):
        raise ConfigError("give exactly one of samples or initial_states")
    limit = MAX_SAMPLES if scheduler is None else MAX_DISTRIBUTED_SAMPLES
    if samples is not None and not (isinstance(samples, (int, np.integer)) and 1 <= samples <= limit):
        big = isinstance(samples, (int, np.integer)) and samples > limit
        if big and scheduler is None and samples <= MAX_DISTRIBUTED_SAMPLES:
            raise ConfigError(
                f"{samples:,} samples exceed the limit of {MAX_SAMPLES:,} per sweep in one process; run it on a "
                f"Dask cluster (scheduler / --scheduler local:N or an address: up to {MAX_DISTRIBUTED_SAMPLES:,}) "
                "or split it"
            )
        where = "" if scheduler is None else " on a cluster"
        raise ConfigError(f"samples must be an integer from 1 to {limit:,}{where}, got {samples!r}")
    if integrator not in ("rk4", "solve_ivp"):
        raise ConfigError(f"integrator must be 'rk4' or 'solve_ivp', got {integrator!r}")
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ConfigError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if loop not in ("auto", "numpy", "compiled"):
        raise ConfigError(f"loop must be 'auto', 'numpy' or 'compiled', got {loop!r}")
    simulate = None
    if scheduler is not None:
        from ..studies.distributed import runner

        simulate = runner(scheduler)  # refused here (no Dask, a bad argument) before any work
    problem = as_problem(config, default_seed=True)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(uncertainty, Mapping):
        check_numbers(uncertainty, "uncertainty argument", [])
        uncertainty = parse_uncertainty(
            Reader("uncertainty argument", uncertainty, "uncertainty"),
            {p.name: v for p, v in problem.system.parameters.items()},
            [str(s) for s in problem.system.states],
            [str(s) for s in problem.certificate.compensator_states],
            [str(s) for s in problem.system.inputs],
        )
    elif not (isinstance(uncertainty, (bool, UncertaintySpec)) or uncertainty is None):
        raise ConfigError(
            f"uncertainty must be a table (dict), an UncertaintySpec, True or False, got {uncertainty!r:.80}"
        )
    initial, source = None, None
    if isinstance(initial_states, (str, os.PathLike)):
        n = problem.system.n
        names = [str(s) for s in problem.system.states]
        comp = [str(s) for s in problem.certificate.compensator_states]
        initial = read_initial_states(Path(initial_states), n, len(comp), names, comp)
        source = {"kind": "file", "path": str(initial_states), "samples": len(initial)}
    elif initial_states is not None:
        initial = np.atleast_2d(np.asarray(initial_states, dtype=float))
        r = len(problem.certificate.compensator_states)
        if initial.ndim != 2 or initial.shape[1] not in (problem.system.n, problem.system.n + r):
            raise ConfigError(
                f"initial_states must have shape (N, {problem.system.n}) or (N, {problem.system.n + r}), "
                f"got {initial.shape}"
            )
        if not np.all(np.isfinite(initial)):
            raise ConfigError("initial_states must be finite")
    study = run_study(
        problem,
        initial,
        source=source,
        samples=samples,
        seed=seed,
        radius=radius,
        integrator=integrator,
        substeps=substeps,
        check=check,
        allow_unstable=allow_unstable,
        progress=progress,
        chunk_size=int(chunk_size),
        uncertainty=uncertainty,
        simulate=simulate,
        loop=loop,
    )
    return SweepResult(study)
