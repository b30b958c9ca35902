"""Outputs of `flatdisc compare`: compare.json, compare.csv, convergence.png, tracking.png
and a Markdown table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..figures.comparison import convergence_png, tracking_png
from ..figures.labels import compare_scheme_name
from ..figures.render import discard_stale, png_or_warning
from ..figures.text import shorten
from ..io.files import csv_text, json_text, write_files
from .compare import FLOOR_FACTOR, SchemeResult, exact_to_tolerance


def comparison_json(name: str, results: dict[str, SchemeResult], meta: dict[str, Any]) -> dict[str, Any]:
    return {"name": name, **meta, "schemes": [r.as_dict() for r in results.values()]}


def _fmt(x: float | None, spec: str) -> str:
    return "–" if x is None else format(x, spec)


def _order_text(order: float | None, errors: list[tuple[float, float | None]]) -> str:
    if exact_to_tolerance(errors, order):
        return f"exact (≤ {max(e for _, e in errors if e is not None):.0e})"
    return _fmt(order, ".2f")


def markdown_table(results: dict[str, SchemeResult]) -> str:
    """One row per scheme: verdict, order, errors, tracking, cost."""
    head = (
        "| scheme | difference flat | order (fitted) | max global error at smallest h | order at T "
        "| final tracking error | RMS tracking error | max relative model error | µs per step |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for r in results.values():
        flat = "–" if r.flat is None else ("yes" if r.flat else "no")
        errs = [e for _, e in r.errors if e is not None]
        expected = "exact" if r.expected_order == 0 else str(r.expected_order)
        rows.append(
            f"| {r.scheme} | {flat} | {_order_text(r.order, r.errors)} (theory {expected}) "
            f"| {_fmt(errs[-1] if errs else None, '.2e')} | {_order_text(r.order_at_T, r.errors_at_T)} "
            f"| {', '.join(f'{e:.2e}' for e in r.tracking_error_final)} "
            f"| {', '.join(f'{e:.2e}' for e in r.tracking_error_rms)} | {_fmt(r.relative_error_max, '.2e')} "
            f"| {_fmt(None if r.step_seconds is None else r.step_seconds * 1e6, '.1f')} |"
        )
    return head + "\n".join(rows) + "\n"


def comparison_csv(results: dict[str, SchemeResult]) -> str:
    hs = [h for h, _ in next(iter(results.values())).errors]
    m = len(next(iter(results.values())).tracking_error_final)
    header = (
        ["scheme", "flat", "order", "expected_order", "order_at_T"]
        + [f"error_max_h={h:g}" for h in hs]
        + [f"error_at_T_h={h:g}" for h in hs]
        + [f"tracking_error_final_{i + 1}" for i in range(m)]
        + [f"tracking_error_rms_{i + 1}" for i in range(m)]
        + ["relative_error_max", "spectral_radius", "step_seconds"]
    )
    rows = []
    for r in results.values():
        rows.append(
            [
                r.scheme,
                "" if r.flat is None else str(r.flat).lower(),
                r.order,
                r.expected_order or "exact",
                r.order_at_T,
            ]
            + [e for _, e in r.errors]
            + [e for _, e in r.errors_at_T]
            + r.tracking_error_final
            + r.tracking_error_rms
            + [r.relative_error_max, r.spectral_radius, r.step_seconds]
        )
    return csv_text(header, rows)


def convergence_args(name: str, results: dict[str, SchemeResult]) -> dict[str, Any]:
    """The arguments (curves, title, floors, floor_factor) of the convergence figure: one curve of
    (h, max global error) per scheme, labelled with its fitted and theoretical order."""
    curves = [
        (f"{compare_scheme_name(r.scheme)} ({_order_text(r.order, r.errors)}, {r.expected_order or 'exact'})", r.errors)
        for r in results.values()
    ]
    exact = results.get("flat-exact")
    return {
        "curves": curves,
        "title": f"{shorten(name)}: global error on [0, T]",
        "floors": None if exact is None else exact.errors,
        "floor_factor": FLOOR_FACTOR,
    }


def tracking_args(name: str, results: dict[str, SchemeResult], flat_names: list[str]) -> dict[str, Any]:
    """The arguments (runs, flat_names, title) of the tracking figure: one closed loop per scheme."""
    return {
        "runs": [(compare_scheme_name(r.scheme), r.tracking) for r in results.values()],
        "flat_names": flat_names,
        "title": shorten(name),
    }


def write_comparison(
    out_dir: Path, name: str, results: dict[str, SchemeResult], meta: dict[str, Any], flat_names: list[str]
) -> dict[str, Any]:
    """Render everything, then write the four files atomically; returns the JSON object.
    A figure that cannot be drawn is one warning line on stderr: the other files are
    written and that figure of an earlier run is removed."""
    data = comparison_json(name, results, meta)
    text = json_text(data)
    table = comparison_csv(results)
    figures = {
        "convergence.png": png_or_warning(
            lambda: convergence_png(**convergence_args(name, results)), "convergence.png"
        ),
        "tracking.png": png_or_warning(
            lambda: tracking_png(**tracking_args(name, results, flat_names)), "tracking.png"
        ),
    }
    drawn = {file: png for file, png in figures.items() if png is not None}
    write_files(out_dir, {"compare.csv": table, **drawn, "compare.json": text})
    for file in figures.keys() - drawn.keys():
        discard_stale(out_dir, file)
    return data
