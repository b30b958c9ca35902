"""``flatdisc.compare``: the scheme comparison (the Python side of `flatdisc compare`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..certificate.verify import VerifiedCertificate
from ..config import Problem
from ..errors import InputError
from ..io.files import finite_json
from ..io.limits import (
    MAX_ANALYZE_STATES,
    MAX_COMPARE_LEVELS,
    MAX_COMPARE_STEPS,
    require_analyze_states,
    require_steps,
)
from ..io.progress import Progress, StderrProgress
from ..model.display import shown_latex
from ..model.manifold import manifold_dimension
from ..studies.compare import LIE_EULER, SCHEMES, SchemeResult, scheme_table, total_ticks
from ..studies.compare import compare as compare_schemes
from ..studies.comparison import _order_text as order_text
from ..studies.comparison import (
    comparison_json,
    convergence_args,
    defect_args,
    markdown_table,
    tracking_args,
    write_comparison,
)
from ..studies.experiment import prepare
from ..studies.verdicts import flatness_verdict, scheme_verdicts
from ._common import Config, as_problem, head

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FILES = ("compare.csv", "convergence.png", "tracking.png", "compare.json")


@dataclass(repr=False)
class CompareResult:
    """The comparison of the lifted flat schemes (α = 0, ½, 1, exact) with explicit Euler
    and RK4 of ξ' = F(ξ, v) — and Lie–Euler for a model with manifold states — (see
    :mod:`flatdisc.studies.compare`): per scheme the global errors for h halving and the
    fitted order, the difference-flatness verdict, a closed loop with it as the
    controller's model, the cost of a step, and for manifold states the manifold defect
    of the model's own steps (``defects``) and its growth with h and t.

    ``schemes``: scheme id → :class:`~flatdisc.studies.compare.SchemeResult`;
    ``errors(scheme)``: the (h, max global error) pairs as an (L, 2) array (NaN where the
    scheme left the chart). ``to_dict()`` is ``compare.json``; ``seconds`` is the wall time
    of the call (the CLI records the whole process's)."""

    problem: Problem
    certificate: VerifiedCertificate
    schemes: dict[str, SchemeResult]
    levels: int
    seconds: float
    flat_names: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.problem.name

    @property
    def meta(self) -> dict[str, Any]:
        out = {
            "h": self.problem.h,
            "levels": self.levels,
            "horizon": self.problem.simulation.horizon,
            "seconds": self.seconds,
        }
        if self.defects:
            out["manifold_defect_measured_on"] = (
                "open loop: every state of each scheme's global-error run (from Φ⁻¹(z*(0)), nominal v) at every h; "
                "closed loop: the model's predictions x_model[k], k ≥ 1, each one model step from the previous "
                "model state or, at a reset (every reset_every steps), from the plant's state "
                "(tracking_model_steps: their max; tracking_growth_between_resets: the max of d(x_model[k]) − d(the "
                "state at the last reset), what the model's own steps added; tracking_plant: the plant's own "
                "defect, its ODE solver's drift)"
            )
        return out

    def errors(self, scheme: str) -> np.ndarray:
        """(h, max_k ‖ξ_k − ξ(kh)‖∞) for each step size, shape (levels, 2)."""
        if scheme not in self.schemes:
            raise InputError(f"unknown scheme {scheme!r} (one of {', '.join(self.schemes)})")
        return np.array([[h, np.nan if e is None else e] for h, e in self.schemes[scheme].errors], dtype=float)

    @property
    def defects(self) -> dict[str, float | None]:
        """Per scheme the max manifold defect (‖RᵀR − I‖_F, |‖q‖ − 1|) over its open-loop
        trajectories at every h; empty for a model without manifold states."""
        return {k: r.defect.max for k, r in self.schemes.items() if r.defect is not None}

    @property
    def orders(self) -> dict[str, float | None]:
        """Fitted order of each scheme (None where it could not be fitted)."""
        return {k: r.order for k, r in self.schemes.items()}

    def to_dict(self) -> dict[str, Any]:
        """The JSON-safe ``compare.json`` (`flatdisc compare --json`)."""
        return finite_json(comparison_json(self.problem.name, self.schemes, self.meta))

    def markdown(self) -> str:
        """The Markdown table `flatdisc compare --markdown` prints."""
        return markdown_table(self.schemes)

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write compare.json, compare.csv, convergence.png and tracking.png (and defect.png
        for a model with manifold states) into ``out_dir`` (rendered first, each file
        atomically); their paths."""
        out = Path(out_dir)
        write_comparison(out, self.problem.name, self.schemes, self.meta, self.flat_names)
        return [out / f for f in FILES] + ([out / "defect.png"] if self.defects else [])

    def plot(self, kind: str = "convergence") -> Figure:
        """``"convergence"``: global error against h (log-log, reference slopes 1, 2, 4);
        ``"tracking"``: |φᵢ − φᵢ*| over time, one panel per flat output; ``"defect"`` (manifold
        states only): the manifold defect along each scheme's open-loop run at the config's h.
        A matplotlib Figure."""
        from ..figures.comparison import convergence_figure, defect_figure, tracking_figure

        if kind == "convergence":
            return convergence_figure(**convergence_args(self.problem.name, self.schemes))
        if kind == "tracking":
            return tracking_figure(**tracking_args(self.problem.name, self.schemes, self.flat_names))
        if kind == "defect":
            args = defect_args(self.problem.name, self.schemes)
            if args is None:
                raise InputError(f"{self.problem.name} has no manifold states: there is no defect plot")
            return defect_figure(**args)
        raise InputError(f"plot kind must be 'convergence', 'tracking' or 'defect', got {kind!r}")

    def __repr__(self) -> str:
        def order(r: SchemeResult) -> str:
            theory = "exact" if r.expected_order == 0 else str(r.expected_order)
            return f"{r.scheme} {order_text(r.order, r.errors)} ({theory})"

        flat = [r.scheme for r in self.schemes.values() if r.flat]
        lines = [
            f"{len(self.schemes)} schemes, h = {self.problem.h:g} halved {self.levels - 1} times",
            "fitted order (theory): " + ", ".join(order(r) for r in self.schemes.values()),
            "difference flat: " + (", ".join(flat) or "none"),
        ]
        if self.defects:
            lines.append(
                "max manifold defect (open loop): "
                + ", ".join(f"{k} {'–' if d is None else format(d, '.1e')}" for k, d in self.defects.items())
            )
        return head("CompareResult", self.problem.name, *lines)


def _require_limits(problem: Problem, levels: int) -> None:
    """The comparison's size, refused before any work: the difference-flatness verdicts test
    the map of ξ = (x, y), and the finest level runs horizon/(h/2^(levels−1)) steps. For a
    model with manifold states each scheme's map has its own size (the chart's dimension or
    the ambient one, see :func:`manifold_verdicts`): a scheme beyond the limit is reported
    "not decided" with the limit's message, and the rest of the comparison runs."""
    r = len(problem.certificate.compensator_states)
    if not problem.system.manifolds:  # manifold models: a scheme beyond the limit is "not decided", see below
        require_analyze_states(problem.system.n + r, f"{problem.source}: compare's difference-flatness verdicts")
    if problem.simulation is not None and isinstance(problem.h, (int, float)):
        require_steps(
            problem.simulation.horizon / problem.h * 2.0 ** (levels - 1),
            f"{problem.source}: compare --levels {levels} (h/2^{levels - 1} over the horizon "
            f"{problem.simulation.horizon:g} s)",
            limit=MAX_COMPARE_STEPS,
            hint="use fewer levels, a shorter horizon or a larger h",
        )


NOT_DECIDED = "not decided"


def _undecided(reason: str) -> tuple[None, dict[str, Any]]:
    return None, {"decision": NOT_DECIDED, "reason": reason}


def manifold_verdicts(
    problem: Problem, vc: VerifiedCertificate, *, seed: int = 0, progress: Callable[[str], None] | None = None
) -> Callable[[str], tuple[bool | None, dict[str, Any]]]:
    """The difference-flatness verdicts of a model with manifold states: each scheme's map
    as ``flatdisc analyze`` takes it (:func:`flatdisc.analysis.manifold_report.discretize_manifold`:
    the flat schemes and Lie–Euler in a local chart of the manifold, Euler and RK4, which
    leave it, in ambient coordinates), then the same forward-flatness test as
    :func:`~flatdisc.studies.verdicts.scheme_verdicts`. Where the analysis cannot decide a
    scheme — beyond the state limit of the test, a map it cannot build (yet) — the verdict
    is None with ``{"decision": "not decided", "reason": …}``: never a guess."""
    from ..analysis import forward_flatness
    from ..analysis.generic import numerical

    maps = {name: dmap for name, dmap, _ in (*SCHEMES, LIE_EULER)}
    cs = problem.system
    r = len(problem.certificate.compensator_states)
    ambient, chart = cs.n + r, manifold_dimension(cs.n, cs.manifolds) + r
    if min(ambient, chart) > MAX_ANALYZE_STATES:  # no scheme's map fits the test: say so without building any
        reason = (
            f"the difference-flatness test is limited to {MAX_ANALYZE_STATES} states (io/limits.py "
            f"MAX_ANALYZE_STATES); this model's maps have {chart} states in a local chart of the manifold (flat "
            f"schemes, Lie–Euler) and {ambient} ambient states (Euler, RK4, which leave it): `flatdisc analyze` "
            "refuses every scheme of it too"
        )
        return lambda name: _undecided(reason)

    def decide(name: str) -> tuple[bool | None, dict[str, Any]]:
        from ..analysis.manifold_report import discretize_manifold

        dmap = maps[name]
        try:
            scoped = dataclasses.replace(problem, map=dmap) if dmap is not None else problem
            ds, info = discretize_manifold(scoped, "flat" if dmap is not None else name, system="extended", vc=vc)
            if progress is not None:
                progress(f"difference-flatness test of {name} ({ds.n} states, {info.coordinates} coordinates)")
            test = numerical(lambda: forward_flatness(ds, seed=seed, progress=progress), f"flatness test of {name}")
        except Exception as exc:  # the analysis of manifold states cannot decide it: say why, never guess
            return _undecided(f"{type(exc).__name__}: {exc}")
        flat, detail = flatness_verdict(test)
        return flat, {**detail, "coordinates": info.as_dict()}

    return decide


def compare(config: Config | None = None, *, levels: int = 5, progress: bool = True) -> CompareResult:
    """Compare the schemes on ``config`` (a path, a :class:`Problem`, or None for the
    bundled seed example) with ``levels`` step sizes h, h/2, …, h/2^(levels−1).
    ``progress``: progress lines (or a bar on a terminal) on stderr."""
    t0 = time.perf_counter()
    if not isinstance(levels, (int, np.integer)) or not 2 <= levels <= MAX_COMPARE_LEVELS:
        raise InputError(f"levels must be an integer from 2 to {MAX_COMPARE_LEVELS}, got {levels!r}")
    problem = as_problem(config, default_seed=True)
    _require_limits(problem, int(levels))
    with StderrProgress("compare", delay=2.0 if progress else float("inf")) as lines:
        lines("verifying the certificate and building the models")
        vc, model, _, _ = prepare(problem, allow_unstable=True)
        manifold = not model.coords.space.is_euclidean

        def verdicts_with(say: Callable[[str], None]) -> Callable[[str], tuple[bool | None, dict[str, Any]]]:
            return (manifold_verdicts if manifold else scheme_verdicts)(problem, vc, progress=say)

        verdicts = verdicts_with(lines)
        bar = Progress(total_ticks(levels, True, len(scheme_table(model))), "compare") if progress else None
        enabled = bar is not None and bar.enabled
        say = StderrProgress("compare", delay=float("inf")) if enabled else lines  # the bar instead of lines
        if enabled:
            verdicts = verdicts_with(say)
        try:
            results = compare_schemes(problem, vc, model, levels=levels, verdicts=verdicts, progress=bar, say=say)
        finally:
            if bar is not None:
                bar.close()
    flat_names = [shown_latex(e, problem.system.parameters) for e in vc.flat_outputs]
    return CompareResult(problem, vc, results, int(levels), time.perf_counter() - t0, flat_names)
