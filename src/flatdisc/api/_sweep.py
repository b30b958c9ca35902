"""``flatdisc.sweep``: many closed loops at once (the Python side of `flatdisc sweep`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError
from ..io.files import finite_json
from ..io.limits import MAX_SAMPLES
from ..simulation.sweep import DEFAULT_CHUNK
from ..studies.monte_carlo import (
    DEFAULT_CHECK,
    DEFAULT_RADIUS,
    DEFAULT_SUBSTEPS,
    Study,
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

    def to_dict(self) -> dict[str, Any]:
        """The JSON-safe ``sweep.json`` (`flatdisc sweep --json`; ``timings_seconds`` gains
        ``write`` once :meth:`write` has run): statistics of every sample, per-sample
        records of the first 1,000 (the arrays of this object have them all)."""
        return finite_json(study_summary(self.study))

    def table(self) -> str:
        """The text of ``sweep.csv`` (one row per sample; :meth:`write` streams it instead)."""
        return study_table(self.study)

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write sweep.csv, sweep.png and sweep.json into ``out_dir`` (each atomically); their paths."""
        out = Path(out_dir)
        write_study(self.study, out)
        return [out / "sweep.csv", out / "sweep.png", out / "sweep.json"]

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
        )


def sweep(
    config: Config | None = None,
    *,
    samples: int | None = None,
    initial_states: str | os.PathLike[str] | np.ndarray | None = None,
    seed: int = 0,
    radius: float = DEFAULT_RADIUS,
    integrator: str = "rk4",
    substeps: int = DEFAULT_SUBSTEPS,
    check: int = DEFAULT_CHECK,
    allow_unstable: bool = False,
    progress: bool = True,
    chunk_size: int = DEFAULT_CHUNK,
) -> SweepResult:
    """Run the closed loop of ``config`` (a path, a :class:`Problem`, None: the bundled
    seed example) from many initial states: ``samples`` points drawn uniformly from the box
    initial_state ± ``radius`` (NumPy ``default_rng(seed)``), or ``initial_states``: a CSV
    file (one state per row, n or n + r values, optional header) or an (N, n) / (N, n + r)
    array. The plant is a batched fixed-step RK4 with ``substeps`` per interval whose first
    ``check`` samples are rerun with solve_ivp (``integrator="solve_ivp"``: every sample).
    The samples run in chunks of ``chunk_size`` (memory and cache use; the per-sample
    results are the same for every chunk size)."""
    if (samples is None) == (initial_states is None):
        raise ConfigError("give exactly one of samples or initial_states")
    if samples is not None and not (isinstance(samples, (int, np.integer)) and 1 <= samples <= MAX_SAMPLES):
        raise ConfigError(f"samples must be an integer from 1 to {MAX_SAMPLES}, got {samples!r}")
    if integrator not in ("rk4", "solve_ivp"):
        raise ConfigError(f"integrator must be 'rk4' or 'solve_ivp', got {integrator!r}")
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ConfigError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    problem = as_problem(config, default_seed=True)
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
    )
    return SweepResult(study)
