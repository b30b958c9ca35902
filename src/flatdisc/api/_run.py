"""``flatdisc.run``: the tracking experiment (the Python side of `flatdisc run`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import TrackingError
from ..studies.experiment import Experiment, figure_labels, summary, trajectory_table, write_outputs
from ._common import Config, head, held_inputs, short, time_response

if TYPE_CHECKING:
    from control import TimeResponseData
    from matplotlib.figure import Figure


@dataclass(repr=False)
class RunResult:
    """One closed-loop run: the discrete flat controller on the model F_h driving the
    continuous plant through a zero-order hold (see :mod:`flatdisc.simulation.closed_loop`).

    Signals in python-control's shape convention (signals × time), at the samples
    t_k = kh, k = 0..K (K = steps completed):

    - ``time``: (K+1,);
    - ``states``: (n + r, K+1), the plant state x(kh) and the compensator y[k] (ξ = (x, y));
    - ``inputs``: (m, K+1), the zero-order-hold input u[k] = ψ(x[k], y[k], v[k]); NaN at k = K
      (no input is applied after the last sample);
    - ``outputs``: (p, K+1), the flat outputs φ(x(kh), y[k]) of the plant;
    - ``model_states``: (n, K+1), the model's prediction x[k]; ``references``: (p, K+1), φ*(kh).

    ``to_dict()`` is ``summary.json``; ``write(out_dir)`` writes summary.json,
    trajectory.csv and figure.png; ``plot()`` is the figure; ``to_control()`` the
    python-control :class:`~control.TimeResponseData`. A run that left the chart is
    returned, not raised: ``complete`` is False and ``error`` holds the
    :class:`~flatdisc.errors.ChartError` (or PlantError); :meth:`raise_for_verdict` raises it.
    """

    experiment: Experiment
    #: how the on-disk cache served this run: "hit (ENTRY)", "miss, stored (ENTRY)", "miss, not stored: …", or "off"
    cache: str = "off"

    # -- the pieces -------------------------------------------------------------------
    @property
    def problem(self):
        """The loaded config (for a run from the cache: loaded now)."""
        return self.experiment.problem

    @property
    def certificate(self):
        """The verified certificate (for a run from the cache: verified now)."""
        return self.experiment.certificate

    @property
    def model(self):
        """The discrete model, with its symbolic certificate (for a run from the cache: built
        again from the config; its numerics are those the run used)."""
        return self.experiment.full_setup().model

    @property
    def K(self) -> np.ndarray:
        """The gain of v = v* + K(z − z*) (minus python-control's)."""
        return self.experiment.K

    @property
    def closed_loop(self):
        """The recorded :class:`~flatdisc.simulation.closed_loop.ClosedLoopResult` (rows = samples)."""
        return self.experiment.result

    @property
    def complete(self) -> bool:
        return self.experiment.result.complete

    @property
    def error(self):
        return self.experiment.result.error

    @property
    def verdict(self) -> str:
        return self.to_dict()["verdict"]

    # -- python-control-like signals ----------------------------------------------------
    @property
    def time(self) -> np.ndarray:
        return self.closed_loop.t

    @property
    def states(self) -> np.ndarray:
        r = self.closed_loop
        return np.hstack([r.x_plant, r.y]).T

    @property
    def inputs(self) -> np.ndarray:
        r = self.closed_loop
        return held_inputs(r.u, len(r.t), r.u.shape[1] if r.u.ndim == 2 else len(self.experiment.setup.input_names))

    @property
    def outputs(self) -> np.ndarray:
        return self.closed_loop.flat_plant.T

    @property
    def model_states(self) -> np.ndarray:
        return self.closed_loop.x_model.T

    @property
    def references(self) -> np.ndarray:
        return self.closed_loop.flat_ref.T

    @property
    def state_labels(self) -> list[str]:
        setup = self.experiment.setup
        return [*setup.state_names, *setup.compensator_names]

    @property
    def input_labels(self) -> list[str]:
        return list(self.experiment.setup.input_names)

    @property
    def output_labels(self) -> list[str]:
        return [f"phi{i + 1}" for i in range(self.outputs.shape[0])]

    def to_control(self) -> TimeResponseData:
        """The run as a python-control ``TimeResponseData`` (same arrays, named signals:
        the states and inputs by their config names, the flat outputs ``phi1 … phip``);
        python-control is imported here."""
        return time_response(
            self,
            output_labels=self.output_labels,
            state_labels=self.state_labels,
            input_labels=self.input_labels,
            title=f"{self.experiment.setup.name}: flatdisc run",
            sysname=self.experiment.setup.name,
            success=self.complete,
            message=None if self.error is None else str(self.error),
        )

    # -- summary, files, figure ---------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON-safe summary (exactly ``summary.json`` / `flatdisc run --json`;
        ``timings_seconds`` gains ``plot`` once :meth:`write` has run)."""
        from ..io.files import finite_json

        summ = summary(self.experiment)
        summ["timings_seconds"] = dict(self.experiment.timings)
        return finite_json(summ)

    def trajectory_csv(self) -> str:
        """The text of ``trajectory.csv`` (one row per sample)."""
        return trajectory_table(self.experiment)

    def write(self, out_dir: str | Path, *, figure: bool = True) -> list[Path]:
        """Write summary.json, trajectory.csv and (``figure``) figure.png into ``out_dir``
        (each atomically, rendered first); their paths."""
        out = Path(out_dir)
        write_outputs(self.experiment, out, figure=figure)
        return [out / "summary.json", out / "trajectory.csv"] + ([out / "figure.png"] if figure else [])

    def plot(self) -> Figure:
        """The run figure (``figure.png``) as a matplotlib Figure (no pyplot): four panels, or
        for a model with manifold states its attitude (Z-X-Y angles of R, the angle of an S¹
        block), inputs by unit, model error, manifold defect and tracking error
        (:mod:`flatdisc.figures.run`)."""
        from ..figures.run import run_figure

        return run_figure(self.closed_loop, **figure_labels(self.experiment))

    def raise_for_verdict(self) -> None:
        """Raise the error that stopped the run (ChartError, PlantError), or a
        :class:`~flatdisc.errors.TrackingError` when the tracking did not converge (the
        CLI's ``--strict``); return None for a converged run."""
        if self.error is not None:
            raise self.error
        d = self.to_dict()
        if d["verdict"] != "converged":
            raise TrackingError(f"tracking failed (verdict {d['verdict']}): {d['verdict_reason']}")

    def __repr__(self) -> str:
        d = self.to_dict()
        scheme = f"{self.experiment.setup.scheme_title}, inverse {d['scheme']['inverse']}"
        state = "complete" if d["complete"] else f"INCOMPLETE after {d['steps_completed']} of {d['steps']} steps"
        return head(
            "RunResult",
            d["name"],
            f"{d['steps_completed']} steps of h = {d['h']} s ({state}); {scheme}",
            f"verdict: {d['verdict']}; final tracking error {short(d['tracking_error_final'])}",
            f"flatness residual max {d['flatness_residual_max']:.3e}; "
            f"model error max {d['model_error_max_abs']:.3e} (relative {d['relative_error_max']:.3e})",
            _manifold_repr(d),
            "" if self.error is None else f"stopped: {type(self.error).__name__}: {str(self.error).splitlines()[0]}",
        )


def _manifold_repr(d: dict[str, Any]) -> str:
    """The repr's line of a manifold model: the largest defect of the F_h steps and of the
    plant (nothing for the others)."""
    m = d.get("manifold")
    if not m:
        return ""
    steps, plant = m["model_steps"]["defect_max"], m["plant"]["defect_max"]

    def num(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.2e}"

    return f"manifold defect max: F_h steps {num(steps)}, plant {num(plant)}"


def run(
    config: Config | None = None, *, allow_unstable: bool = False, progress: bool = True, cache: bool = True
) -> RunResult:
    """Run the tracking experiment of ``config`` (a path, a :class:`Problem`, or None for
    the bundled seed example): verify, discretize, gain, discrete references, the sampled
    loop. Raises :class:`~flatdisc.errors.UnstableGainError` when A_h + B_h K is not Schur
    stable (unless ``allow_unstable``), :class:`~flatdisc.errors.ConfigError` for a config
    without [reference], [controller] or [simulation] or an initial state off the chart.
    ``progress``: a progress bar on stderr for long loops.

    ``cache`` (a config given as a path): what the run derives before its loop is read from
    the on-disk cache when this config, flatdisc and its dependencies are unchanged, and
    stored there otherwise (:mod:`flatdisc.io.cache`; ``$FLATDISC_CACHE_DIR``); the results
    are the same bytes either way. ``RunResult.cache`` says what happened."""
    from ._run_cache import cached_run

    return cached_run(config, allow_unstable=allow_unstable, progress=progress, cache=cache)
