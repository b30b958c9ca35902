"""`flatdisc analyze` as a library call: load, discretize, test, find a flat output, and
return one plain dictionary (the JSON report).

A continuous config is discretized with the scheme first (default ``flat``; ``euler`` and
``rk4`` of the ``extended`` system by default, or of the ``original`` one); a
``[discrete_system]`` file is analysed as is. Where h is symbolic and the first step of
the test fails, a symbolic certificate valid for every h > 0 is added
(:mod:`flatdisc.analysis.step_certificate`). Where the system is flat, a flat output is
constructed by straightening (static feedback linearizable case) or, for the flat scheme,
taken from its construction (L_h·Φ), and in both cases checked by the rank test.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import sympy as sp

from ..certificate.verify import verify
from ..config import Problem, from_dict
from ..errors import ConfigError
from ..io.limits import MAX_ANALYZE_STATES, require_analyze_states
from ..model.display import shown_text
from ..model.expressions import parse_expression
from .construction import construct_flat_output
from .discrete import DiscreteSystem
from .flat_output import check_continuous_flat_output, check_discrete_flat_output
from .forward_flatness import forward_flatness
from .generic import numerical
from .loader import OriginalProblem, discrete_from_dict, is_discrete, original_from_dict, read_toml
from .manifold_report import analyze_manifold_problem, manifold_sizes, refusal_text
from .schemes import SCHEMES, SYSTEMS, discretize_problem, printable_map
from .step_certificate import step_certificate

Say = Callable[[str], None]


def _quiet(message: str) -> None:
    """No progress output."""


def analyze_file(
    path: str | Path,
    *,
    scheme: str | None = None,
    system: str | None = None,
    seed: int = 0,
    candidate: Sequence[str] | None = None,
    precision: int | None = None,
    progress: Say | None = None,
) -> dict[str, Any]:
    """The report of ``flatdisc analyze`` for a config file; ``seconds`` is the whole
    call's wall time (reading, verifying, discretizing, testing, checking)."""
    t0 = time.perf_counter()
    data, source = read_toml(path)
    declared = data.get("system", {}).get("states") if isinstance(data.get("system"), dict) else None
    sizes = manifold_sizes(data)
    if sizes is not None:  # states on a manifold: the chart (or the ambient space) of ξ = (x, y)
        if min(sizes) > MAX_ANALYZE_STATES:
            raise ConfigError(refusal_text(f"{source}: [system] states and manifolds", *sizes))
    elif isinstance(declared, list):  # n ≤ n + r: refused before the certificate is derived or verified
        require_analyze_states(len(declared), f"{source}: [system] states")
    if is_discrete(data):
        if scheme is not None or system is not None:
            raise ConfigError(
                f"{source}: --scheme/--system apply to continuous configs; a [discrete_system] is analysed as is"
            )
        dp = discrete_from_dict(data, source=source)
        cand = _parse_candidate(candidate, dp.system, source) if candidate else dp.candidate
        report = analyze_discrete(dp.system, seed=seed, candidate=cand, precision=precision, progress=progress)
    elif system == "original" and scheme in ("euler", "rk4") and sizes is None:
        # the map of x' = f(x, u) needs neither a certificate nor flat outputs
        report = analyze_original(
            original_from_dict(data, source=source),
            scheme=scheme,
            seed=seed,
            candidate=candidate,
            precision=precision,
            progress=progress,
        )
    else:
        problem = from_dict(data, source=source)
        report = analyze_problem(
            problem,
            scheme=scheme if sizes is not None else scheme or "flat",
            system=system,
            seed=seed,
            candidate=candidate,
            precision=precision,
            progress=progress,
        )
    report["seconds"] = round(time.perf_counter() - t0, 4)
    return report


def _parse_candidate(texts: Sequence[str], system: DiscreteSystem, source: str) -> tuple[sp.Expr, ...]:
    syms = {s.name: s for s in (*system.states, *system.inputs, *system.parameters)}
    return tuple(parse_expression(t, syms, where=f"{source}: --candidate[{i}]") for i, t in enumerate(texts))


def analyze_original(
    problem: OriginalProblem,
    *,
    scheme: str = "euler",
    seed: int = 0,
    candidate: Sequence[str] | None = None,
    precision: int | None = None,
    progress: Say | None = None,
) -> dict[str, Any]:
    """The Euler or RK4 map of the original system x' = f(x, u), analysed without a certificate."""
    if scheme not in ("euler", "rk4"):
        raise ConfigError(f"--system original needs --scheme euler or rk4, got {scheme!r}")
    require_analyze_states(problem.system.n, f"{problem.source}: [system] states")
    t0 = time.perf_counter()
    ds = discretize_problem(problem, scheme, system="original")  # type: ignore[arg-type]
    build = time.perf_counter() - t0
    cand = _parse_candidate(candidate, ds, problem.source) if candidate else None
    report = analyze_discrete(ds, seed=seed, candidate=cand, precision=precision, step=problem.h, progress=progress)
    report["system"] = "original"
    report["seconds_discretize"] = round(build, 4)
    report["seconds"] = round(time.perf_counter() - t0, 4)
    return report


def analyze_problem(
    problem: Problem,
    *,
    scheme: str | None = "flat",
    system: str | None = None,
    seed: int = 0,
    candidate: Sequence[str] | None = None,
    precision: int | None = None,
    progress: Say | None = None,
) -> dict[str, Any]:
    """Discretize a continuous problem with ``scheme`` and analyse the result. A model with
    manifold states goes to :func:`~flatdisc.analysis.manifold_report.analyze_manifold_problem`
    (in a local chart, or in ambient coordinates for a scheme that leaves the manifold; all
    schemes when ``scheme`` is None)."""
    if problem.system.manifolds:
        return analyze_manifold_problem(
            problem,
            scheme=scheme,
            system=system,
            seed=seed,
            candidate=candidate,
            precision=precision,
            progress=progress,
        )
    scheme = scheme or "flat"
    say = progress or _quiet
    if scheme == "lie-euler":
        raise ConfigError(
            f"{problem.source}: the lie-euler scheme needs states on a manifold ([system] manifolds); "
            "on Rⁿ it is explicit Euler (--scheme euler)"
        )
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r} (use {', '.join(SCHEMES)})")
    if system is not None and system not in SYSTEMS:
        raise ConfigError(f"unknown system {system!r} (use {', '.join(SYSTEMS)})")
    if scheme == "flat" and system == "original":
        raise ConfigError(
            "the flat scheme discretizes the extended system through Φ; --system original needs euler or rk4"
        )
    n_tested = problem.system.n + len(problem.certificate.compensator_states)  # the map of ξ = (x, y)
    require_analyze_states(n_tested, f"{problem.source}: [system] states and [linearization] compensator_states")
    t0 = time.perf_counter()
    say("verifying the certificate")
    vc = verify(problem.system, problem.certificate)
    say(f"discretizing ({scheme})")
    ds = discretize_problem(problem, scheme, system=system, vc=vc)
    build = time.perf_counter() - t0
    cand = _parse_candidate(candidate, ds, problem.source) if candidate else None
    report = analyze_discrete(ds, seed=seed, candidate=cand, precision=precision, step=problem.h, progress=progress)
    report["system"] = None if scheme == "flat" else (system or "extended")
    report["seconds_discretize"] = round(build, 4)
    # the continuous counterpart: the certificate's flat outputs on the original model
    outs = [e for e in vc.flat_outputs]
    if all(e.free_symbols <= set(problem.system.states) | set(problem.system.parameters) for e in outs):
        say("rank test of the flat outputs on the continuous model")
        check = numerical(
            lambda: check_continuous_flat_output(problem.system, outs, seed=seed, precision=precision),
            "continuous flat-output rank test",
        )
        # the outputs as printed: numeric parameters by their values
        shown_outs = [shown_text(e, problem.system.parameters) for e in outs]
        report["continuous_flat_output_check"] = {**check.as_dict(), "output": shown_outs}
    report["seconds"] = round(time.perf_counter() - t0, 4)
    return report


def analyze_discrete(
    ds: DiscreteSystem,
    *,
    seed: int = 0,
    candidate: Sequence[sp.Expr] | None = None,
    precision: int | None = None,
    step: float | sp.Symbol | None = None,
    progress: Say | None = None,
) -> dict[str, Any]:
    """Analyse x⁺ = f(x, u): the test, the all-h certificate, a flat output."""
    say = progress or _quiet
    require_analyze_states(ds.n, ds.name)
    t0 = time.perf_counter()
    say(f"forward-flatness test ({ds.n} states, {ds.m} inputs)")
    test = numerical(
        lambda: forward_flatness(ds, seed=seed, precision=precision, progress=progress), "forward-flatness test"
    )
    report: dict[str, Any] = {
        "name": ds.name,
        "scheme": ds.scheme,
        "flat": test.flat,
        "static_feedback_linearizable": test.static_feedback_linearizable,
        "dimensions": list(test.dimensions),
        "flat_output": None,
        "flat_output_source": None,
        "states": [str(s) for s in ds.states],
        "inputs": [str(s) for s in ds.inputs],
        "map": printable_map(ds),
        "test": test.as_dict(),
    }
    h = step if isinstance(step, sp.Symbol) else next((p for p in ds.symbolic_parameters() if p.name == "h"), None)
    if h is not None and test.projectable_dimensions[0] < test.delta_dimensions[0]:
        cert = step_certificate(ds, h, seed=seed)
        report["all_h_certificate"] = None if cert is None else cert.as_dict()
    output, source = None, None
    if ds.known_flat_output is not None:
        # guaranteed by the construction of the scheme: no straightening needed
        output, source = ds.known_flat_output, "the scheme's construction: L_h·Φ (flat outputs of z⁺ = A_h z + B_h v)"
    elif test.static_feedback_linearizable:
        values = {p: sp.Rational(repr(float(v))) for p, v in ds.parameters.items() if v is not None}
        built = construct_flat_output(ds, test.dimensions, values)
        if built is not None:
            output, source = built.output, "constructed by straightening the distributions D_k (Frobenius)"
            report["construction"] = built.as_dict()
    if output is not None:
        say("rank test of the flat output")
        check = numerical(
            lambda: check_discrete_flat_output(ds, output, seed=seed, precision=precision), "flat-output rank test"
        )
        if not test.flat and not check.is_flat_output:
            output = None  # the scheme's flat output failed along with the test: nothing to show
    if output is not None:
        report["flat_output"] = [shown_text(e, ds.parameters) for e in output]
        report["flat_output_source"] = source
        report["flat_output_check"] = {**check.as_dict(), "output": report["flat_output"]}
    if candidate is not None:
        say("rank test of the candidate")
        report["candidate_check"] = numerical(
            lambda: check_discrete_flat_output(ds, candidate, seed=seed, precision=precision), "candidate rank test"
        ).as_dict()
    report.update(_verdict(report, test))
    report["seconds"] = round(time.perf_counter() - t0, 4)
    return report


def _verdict(report: dict[str, Any], test) -> dict[str, Any]:
    """The one verdict of the report: "flat", "not flat" or "undecided".

    A flat output that passes the rank test proves (generic) forward flatness, and the
    constructed or scheme-given flat output of a flat verdict must pass it; where the test
    and a check disagree after the precision escalation, or a decision stayed not
    clear-cut, the report says "undecided" and gives the margins instead of a result."""
    conflicts: list[str] = []
    chk = report.get("flat_output_check")
    if chk is not None and test.flat and not chk["is_flat_output"]:
        conflicts.append(f"the flat output {tuple(chk['output'])} fails the rank test ({chk['reason']})")
    if chk is not None and not test.flat and chk["is_flat_output"]:
        conflicts.append(f"the flat output {tuple(chk['output'])} passes the rank test, so the system is flat")
    cand = report.get("candidate_check")
    if cand is not None and not test.flat and cand["is_flat_output"]:
        conflicts.append(f"the candidate {tuple(cand['output'])} passes the rank test, so the system is flat")
    unclear = []
    if not test.clear_cut:
        unclear.append(f"forward-flatness test: {_margin_text(test.ranks)}")
    for key in ("flat_output_check", "candidate_check"):
        c = report.get(key)
        if c is not None and not c["decided"]:
            unclear.append(f"{key.replace('_', ' ')}: {_margin_text(c['rank_margins'])}")
    reasons = [*(f"contradiction: {c}" for c in conflicts), *(f"not clear-cut: {u}" for u in unclear)]
    decided = "flat" if test.flat else "not flat"
    if not test.clear_cut:
        # the test itself is not trustworthy here: a clear-cut passing rank test of a flat
        # output decides (it proves flatness), anything else is undecided
        proofs = [c for c in (chk, cand) if c is not None and c["decided"] and c["is_flat_output"]]
        if proofs:
            return {"verdict": "flat", "flat": True, "undecided_reasons": reasons}
        return {"verdict": "undecided", "flat": None, "undecided_reasons": reasons}
    if conflicts:
        return {"verdict": "undecided", "flat": None, "undecided_reasons": reasons}
    # a check that was not clear-cut but agrees with a clear-cut test: the test decides
    return {"verdict": decided, "undecided_reasons": reasons}


def _margin_text(m: dict[str, Any]) -> str:
    return (
        f"{m.get('arithmetic', '')}: smallest kept singular value {m['smallest_kept_singular_value']:.1e}, "
        f"largest dropped {m['largest_dropped_singular_value']:.1e}"
    )


def format_report(rep: dict[str, Any]) -> str:
    """Human-readable text of an analyze report (of every scheme, with a summary, where the
    report of a manifold model lists several in ``schemes``)."""
    if "schemes" not in rep:
        return _format_one(rep, tail=True)
    parts = [_format_one(r, tail=False) for r in rep["schemes"]]
    lines = [f"{rep['name']}: verdict per scheme (states on a manifold)"]
    for r in rep["schemes"]:
        verdict = r.get("verdict", "flat" if r.get("flat") else "not flat")
        where = r.get("manifold", {})
        coords = (
            "refused"
            if verdict == "refused"
            else "local chart"
            if where.get("coordinates") == "chart"
            else f"ambient R^{where.get('ambient_states')} (leaves the manifold)"
        )
        dims = f", dim D_k {r['dimensions']} (n = {r['test']['n']})" if "test" in r else ""
        lines.append(f"  {r['scheme_name']:<10} {verdict:<10} {coords}{dims}")
    chart = next((r["manifold"]["chart"] for r in rep["schemes"] if r.get("manifold", {}).get("chart")), None)
    if chart:
        lines.append(f"  chart: {chart}")
    tail = _tail(rep)
    return "\n\n".join([*parts, "\n".join([*lines, *tail])])


def _tail(rep: dict[str, Any]) -> list[str]:
    lines = []
    if "continuous_flat_output_check" in rep:
        c = rep["continuous_flat_output_check"]
        where = " (in the chart of the states)" if c.get("chart") else ""
        lines.append(
            f"  continuous model{where}, flat outputs ({', '.join(c['output'])}): "
            f"{'pass' if c['is_flat_output'] else 'FAIL'} the rank test ({c['reason']})"
        )
    lines.append(f"  time: {rep['seconds']:.2f} s (the whole analysis)")
    return lines


def _format_one(rep: dict[str, Any], *, tail: bool) -> str:
    """The text of one scheme's report."""
    if rep.get("verdict") == "refused":
        return f"{rep['name']}: {rep['scheme']}\n  refused: {rep['refused']}"
    t = rep["test"]
    verdict = {
        "flat": "difference flat (forward flat)",
        "not flat": "NOT difference flat (forward flat)",
        "undecided": "UNDECIDED (the rank decisions disagree or are not clear-cut; see below)",
    }[rep.get("verdict", "flat" if rep["flat"] else "not flat")]
    sfl = "static feedback linearizable" if rep["static_feedback_linearizable"] else "not static feedback linearizable"
    lines = [
        f"{rep['name']}: {rep['scheme'] or 'discrete system as given'}",
        f"  x⁺ = f(x, u) with x = ({', '.join(rep['states'])}), u = ({', '.join(rep['inputs'])})",
    ]
    where = rep.get("manifold")
    if where:
        if where["coordinates"] == "chart":
            lines.append(f"  coordinates: local chart; {where['chart']}")
        lines.append(f"  manifold: {where['note']}")
    lines += [
        f"  verdict: {verdict}; {sfl}",
        f"  dim D_k, k = 1…: {rep['dimensions']} (n = {t['n']}); dim Δ_k: {t['delta_dimensions']}; "
        f"dim E_k: {t['projectable_dimensions']}",
        f"  decided by {t['method']}; seed {t['seed']}, arithmetic {t['rank_margins']['arithmetic']}",
        f"  point (x, u): ({', '.join(t['point'])})",
    ]
    if t["parameters"]:
        lines.append("  parameters: " + ", ".join(f"{k} = {_decimal(v)}" for k, v in t["parameters"].items()))
    for note in t["notes"]:
        lines.append(f"  note: {note}")
    for reason in rep.get("undecided_reasons", []):
        lines.append(f"  {'undecided' if rep.get('verdict') == 'undecided' else 'note'}: {reason}")
    cert = rep.get("all_h_certificate")
    if cert:
        lines.append(f"  for all h: {cert['statement']}")
        lines.append(f"    obstruction: {cert['obstruction']}")
    if rep["flat_output"] is not None:
        lines.append(f"  flat output: ({', '.join(rep['flat_output'])})  [{rep['flat_output_source']}]")
        chk = rep["flat_output_check"]
        lines.append(f"    rank test: {'passes' if chk['is_flat_output'] else 'FAILS'}: {chk['reason']}")
        cons = rep.get("construction")
        if cons and cons.get("gamma"):
            lines.append(
                f"    x = γ({', '.join(s for row in cons['shift_symbols'] for s in row[:-1])}) = ({', '.join(cons['gamma'])})"
            )
        if cons and cons.get("input_map"):
            lines.append(f"    u = ({', '.join(cons['input_map'])})")
    if "candidate_check" in rep:
        c = rep["candidate_check"]
        source = f" [{rep['candidate_source']}]" if rep.get("candidate_source") else ""
        lines.append(
            f"  candidate ({', '.join(c['output'])}){source}: "
            f"{'a flat output' if c['is_flat_output'] else 'not a flat output'}: {c['reason']}"
        )
    if tail:
        lines += _tail(rep)
    return "\n".join(lines)


def _decimal(value: str) -> str:
    """A parameter's exact value as the decimal it came from (``1/2`` → ``0.5``; the exact
    rational is kept in --json)."""
    try:
        return f"{float(sp.Rational(value)):.15g}"
    except (TypeError, ValueError):
        return value
