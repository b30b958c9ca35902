"""Outputs of `flatdisc compare`: compare.json, compare.csv, convergence.png, tracking.png
(and defect.png for a model with manifold states) and a Markdown table (with the
manifold-defect columns and the defect-growth tables for such a model)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..figures.comparison import convergence_png, defect_png, tracking_png
from ..figures.labels import compare_scheme_name
from ..figures.render import discard_stale, png_or_warning
from ..figures.text import shorten
from ..io.files import csv_text, json_text, write_files
from .compare import DEFECT_ROUNDING, FLOOR_FACTOR, SchemeResult, exact_to_tolerance


def comparison_json(name: str, results: dict[str, SchemeResult], meta: dict[str, Any]) -> dict[str, Any]:
    return {"name": name, **meta, "schemes": [r.as_dict() for r in results.values()]}


def scheme_label(scheme: str) -> str:
    """The readable name of a compared scheme (Lie–Euler's here: it is compared only on
    models with manifold states)."""
    if scheme == "lie-euler":
        return "Lie–Euler of ξ' = F(ξ, v), R⁺ = R·exp(hω̂)"
    return compare_scheme_name(scheme)


def _fmt(x: float | None, spec: str) -> str:
    return "–" if x is None else format(x, spec)


def _order_text(order: float | None, errors: list[tuple[float, float | None]]) -> str:
    if exact_to_tolerance(errors, order):
        return f"exact (≤ {max(e for _, e in errors if e is not None):.0e})"
    return _fmt(order, ".2f")


def _flat_text(r: SchemeResult) -> str:
    if r.flat is not None:
        return "yes" if r.flat else "no"
    return "not decided" if r.flat_detail.get("decision") == "not decided" else "–"


def _defects(results: dict[str, SchemeResult]) -> list[SchemeResult]:
    return [r for r in results.values() if r.defect is not None]


def markdown_table(results: dict[str, SchemeResult]) -> str:
    """One row per scheme: verdict, order, errors, tracking, cost; for a model with
    manifold states also the manifold defect of the model's own steps (open loop, and in
    the closed loop), followed by :func:`defect_growth_markdown`."""
    manifold = _defects(results)
    extra_head = extra_rule = ""
    if manifold:
        d = manifold[0].defect
        name = d.name.replace("|", "\\|")  # a pipe inside a Markdown table cell is escaped
        extra_head = f" | max {name} (open loop) |" + (" max \\|det R − 1\\| (open loop) |" if d.so3 else "")
        extra_head += f" max growth of {name} between resets (closed loop) |"
        extra_rule = "---|" * (3 if d.so3 else 2)
    head = (
        "| scheme | difference flat | order (fitted) | max global error at smallest h | order at T "
        "| final tracking error | RMS tracking error | max relative model error | µs per step |"
        + (extra_head[2:] if extra_head else "")
        + "\n|---|---|---|---|---|---|---|---|---|"
        + extra_rule
        + "\n"
    )
    rows = []
    for r in results.values():
        flat = _flat_text(r)
        errs = [e for _, e in r.errors if e is not None]
        expected = "exact" if r.expected_order == 0 else str(r.expected_order)
        rows.append(
            f"| {r.scheme} | {flat} | {_order_text(r.order, r.errors)} (theory {expected}) "
            f"| {_fmt(errs[-1] if errs else None, '.2e')} | {_order_text(r.order_at_T, r.errors_at_T)} "
            f"| {', '.join(f'{e:.2e}' for e in r.tracking_error_final)} "
            f"| {', '.join(f'{e:.2e}' for e in r.tracking_error_rms)} | {_fmt(r.relative_error_max, '.2e')} "
            f"| {_fmt(None if r.step_seconds is None else r.step_seconds * 1e6, '.1f')} |" + _defect_cells(r)
        )
    table = head + "\n".join(rows) + "\n"
    undecided = [r for r in results.values() if r.flat is None and r.flat_detail.get("decision") == "not decided"]
    if undecided:
        why: dict[str, list[str]] = {}  # reason → schemes (one line per distinct reason)
        for r in undecided:
            why.setdefault(shorten(str(r.flat_detail.get("reason", "")), 300), []).append(r.scheme)
        table += "\nDifference flatness not decided:\n\n" + "".join(
            f"- {', '.join(names)}: {reason}\n" for reason, names in why.items()
        )
    return table + defect_growth_markdown(results) if manifold else table


def _defect_cells(r: SchemeResult) -> str:
    d = r.defect
    if d is None:
        return ""
    cells = [_fmt(d.max, ".1e")] + ([_fmt(d.det_max, ".1e")] if d.so3 else []) + [_fmt(d.tracking_growth, ".1e")]
    return " " + " | ".join(cells) + " |"


def defect_growth_markdown(results: dict[str, SchemeResult]) -> str:
    """The growth of the manifold defect of the schemes that leave the manifold (max
    defect above rounding, :data:`~flatdisc.studies.compare.DEFECT_ROUNDING`): max over
    [0, T] against h with the fitted slope, and at the config's h the running max over
    [0, t] against t with its slope; a sentence names the schemes that stay at rounding."""
    rs = _defects(results)
    if not rs:
        return ""
    d0 = rs[0].defect
    drift = [r for r in rs if r.defect.max is not None and r.defect.max > DEFECT_ROUNDING]
    kept = [r.scheme for r in rs if r.defect.max is not None and r.defect.max <= DEFECT_ROUNDING]
    out = [
        "",
        f"Manifold defect {d0.name} of the model's own steps (open-loop runs from Φ⁻¹(z*(0)) "
        f"under the nominal v): {', '.join(kept) or 'no scheme'} stay at rounding "
        f"(≤ {DEFECT_ROUNDING:.0e}) at every h.",
    ]
    if not drift:
        return "\n".join(out) + "\n"
    hs = [h for h, _, _ in drift[0].defect.by_h]
    out += [
        "",
        f"Defect growth with h (max {d0.name} over [0, T]):",
        "",
        "| scheme | " + " | ".join(f"h = {h:g}" for h in hs) + " | fitted slope in h |",
        "|---|" + "---|" * (len(hs) + 1),
    ]
    for r in drift:
        cells = [_fmt(d, ".2e") for _, d, _ in r.defect.by_h]
        out.append(f"| {r.scheme} | " + " | ".join(cells) + f" | {_fmt(r.defect.slope_h, '.2f')} |")
    ts = [t for t, _ in drift[0].defect.by_t]
    out += [
        "",
        f"Defect growth with the horizon at h = {hs[0]:g} (max {d0.name} over [0, t]):",
        "",
        "| scheme | " + " | ".join(f"t = {t:g}" for t in ts) + " | fitted slope in t |",
        "|---|" + "---|" * (len(ts) + 1),
    ]
    for r in drift:
        cells = [_fmt(d, ".2e") for _, d in r.defect.by_t]
        out.append(f"| {r.scheme} | " + " | ".join(cells) + f" | {_fmt(r.defect.slope_t, '.2f')} |")
    return "\n".join(out) + "\n"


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
    manifold = bool(_defects(results))
    if manifold:
        header += [
            "defect_max",
            "det_defect_max",
            "defect_slope_h",
            "defect_slope_t",
            "tracking_defect",
            "tracking_defect_growth",
            "tracking_plant_defect",
        ]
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
            + (_defect_csv(r) if manifold else [])
        )
    return csv_text(header, rows)


def _defect_csv(r: SchemeResult) -> list[Any]:
    d = r.defect
    if d is None:  # pragma: no cover - every scheme of a manifold model has one
        return [None] * 7
    return [d.max, d.det_max if d.so3 else None, d.slope_h, d.slope_t, d.tracking, d.tracking_growth, d.tracking_plant]


def convergence_args(name: str, results: dict[str, SchemeResult]) -> dict[str, Any]:
    """The arguments (curves, title, floors, floor_factor) of the convergence figure: one curve of
    (h, max global error) per scheme, labelled with its fitted and theoretical order."""
    curves = [
        (f"{scheme_label(r.scheme)} ({_order_text(r.order, r.errors)}, {r.expected_order or 'exact'})", r.errors)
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
        "runs": [(scheme_label(r.scheme), r.tracking) for r in results.values()],
        "flat_names": flat_names,
        "title": shorten(name),
    }


def defect_args(name: str, results: dict[str, SchemeResult]) -> dict[str, Any] | None:
    """The arguments (curves, measure, title) of the defect figure: the defect along the
    open-loop run at the config's h, one curve per scheme; None without manifold states."""
    rs = [r for r in _defects(results) if r.defect.curve is not None]
    if not rs:
        return None
    return {
        "curves": [(scheme_label(r.scheme), r.defect.curve) for r in rs],
        "measure": rs[0].defect.name,
        "title": f"{shorten(name)}: manifold defect of the model's steps (open loop, h = {rs[0].defect.by_h[0][0]:g} s)",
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
    defect = defect_args(name, results)
    if defect is not None:
        figures["defect.png"] = png_or_warning(lambda: defect_png(**defect), "defect.png")
    drawn = {file: png for file, png in figures.items() if png is not None}
    write_files(out_dir, {"compare.csv": table, **drawn, "compare.json": text})
    for file in figures.keys() - drawn.keys():
        discard_stale(out_dir, file)
    return data
