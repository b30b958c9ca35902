"""`flatdisc run [CONFIG] [--out DIR] [--json] [--allow-unstable] [--strict]`.

A complete run whose tracking did not converge (summary ``"verdict": "diverged"``) prints a
warning line on stderr and exits 0, or with ``--strict`` ends in a :class:`TrackingError`
(exit 3) after writing its outputs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import api
from ..errors import TrackingError
from ..examples_path import bundled_example
from ..io.files import json_text
from ..io.progress import StderrProgress
from .options import output_folder, written


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the flat tracking experiment and write summary, trajectory and figure")
    p.add_argument("config", type=Path, nargs="?", default=None, help="config file (default: the bundled seed example)")
    p.add_argument("--out", type=output_folder, default="flatdisc-out", help="output folder (default: ./flatdisc-out)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--allow-unstable", action="store_true", help="run even if A_h + B_h K is not Schur stable")
    p.add_argument("--no-figure", action="store_true", help="do not draw figure.png (matplotlib is not loaded)")
    p.add_argument("--strict", action="store_true", help="exit 3 (TrackingError) when the tracking does not converge")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="neither read nor write the on-disk cache of the verified model ($FLATDISC_CACHE_DIR; results are the same)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = args.config if args.config is not None else bundled_example("seed")
    result = api.run(config, allow_unstable=args.allow_unstable, cache=not getattr(args, "no_cache", False))
    figure = not getattr(args, "no_figure", False)
    with StderrProgress("run") as say:  # a long result takes seconds to write (its figure, its CSV)
        say("writing summary.json, trajectory.csv" + (" and figure.png" if figure else ""))
        result.write(args.out, figure=figure)
    summ, error = result.to_dict(), result.error
    if args.json:
        sys.stdout.write(json_text(summ))
    else:
        print(format_run(summ, args.out, figure=figure, cache=result.cache))
    if error is not None:
        raise error
    if summ["verdict"] != "converged":
        message = f"tracking failed (verdict {summ['verdict']}): {summ['verdict_reason']}"
        if getattr(args, "strict", False):
            raise TrackingError(message)
        sys.stdout.flush()
        print(f"flatdisc: warning: {message} (--strict makes this exit 3)", file=sys.stderr)
    return 0


def format_run(summ: dict, out: Path, *, figure: bool = True, cache: str | None = None) -> str:
    from ..studies.experiment import accuracy_line, manifold_line  # the RK4 plant's check against solve_ivp

    state = "complete" if summ["complete"] else f"INCOMPLETE after {summ['steps_completed']} of {summ['steps']} steps"
    state += f", tracking {summ['verdict']}"
    eig = ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in summ["closed_loop_eigenvalues"])
    track = ", ".join(f"{e:.3e}" for e in summ["tracking_error_final"])
    return "\n".join(
        [
            f"{summ['name']}: {summ['steps_completed']} steps of h = {summ['h']} s ({state})",
            f"  scheme: {summ['scheme']}",
            f"  eigenvalues of A_h + B_h K: {eig} (spectral radius {summ['spectral_radius']:.4g})",
            f"  flatness residual max: {summ['flatness_residual_max']:.3e}",
            f"  model error max: {summ['model_error_max_abs']:.3e} (relative {summ['relative_error_max']:.3e})",
            *filter(None, [manifold_line(summ)]),
            f"  final tracking error |φ(x(T), y[N]) − φ*(T)|: {track}",
            f"  verdict: {summ['verdict']}: {summ['verdict_reason']}",
            *filter(None, [accuracy_line(summ)]),
            *([f"  cache: {cache}"] if cache and cache != "off" else []),
            "  wrote " + written(out, "summary.json", "trajectory.csv", *(["figure.png"] if figure else [])),
        ]
    )
