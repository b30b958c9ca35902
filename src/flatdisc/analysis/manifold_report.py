"""`flatdisc analyze` for models with manifold states (SO(3), S¹, S², S³).

Every scheme is analysed where it lives (see :mod:`flatdisc.analysis.manifold_schemes`):

* ``flat`` (F_h = Φ⁻¹(A_hΦ + B_hv), on M by construction) and ``lie-euler``
  (R⁺ = R·exp(hω̂), the great circle on a sphere, explicit Euler elsewhere) **in the local
  chart** η ↦ ξ = C(η) centred at the operating point (Cayley R = R₀·cay(η) for SO(3),
  stereographic for the spheres; rational, and equal to half-angle exponential
  coordinates up to third order, :mod:`flatdisc.analysis.chart`), as
  η⁺ = C⁻¹(S(C(η), v)), a map of R^dim M;
* ``euler`` and ``rk4`` in ambient coordinates (they leave M: the one-step defect is
  measured and reported), as the map of R^N they are.

Whether a scheme keeps M is measured (the one-step defect at random chart points), and
the coordinates follow from it. Without ``--scheme`` all four are analysed and the report
lists them (``schemes``), the flat scheme's report being the top level. The limit
MAX_ANALYZE_STATES applies to the map tested: dim M (+ compensator states) in the chart,
N in ambient coordinates; a scheme beyond it is refused with a typed error, the others
still run.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import sympy as sp

from ..certificate.verify import VerifiedCertificate, verify
from ..config import Problem
from ..errors import ConfigError, FlatdiscError
from ..io.limits import MAX_ANALYZE_STATES, require_analyze_states
from ..maps.names import scheme_name
from ..model.display import shown_text
from ..model.expressions import parse_expression
from ..model.manifold import KINDS, StateSpace, manifold_dimension
from ..model.system import ContinuousSystem
from ..scheme.linear_scheme import discretize_linear
from .chart import Chart
from .discrete import DiscreteSystem
from .flat_output import check_continuous_flat_output
from .generic import numerical, rational_point, sample_parameters
from .manifold_schemes import (
    DEFECT_POINTS,
    KEEPING,
    LEAVES_TOL,
    ManifoldInfo,
    chart_of,
    flat_chart_system,
    lie_euler_system,
    one_step_defect,
    pull_back,
)
from .schemes import discretize_problem

MANIFOLD_SCHEMES = ("flat", "lie-euler", "euler", "rk4")

Say = Callable[[str], None]


def _quiet(message: str) -> None:
    """No progress output."""


def manifold_sizes(data: dict[str, Any]) -> tuple[int, int] | None:
    """(ambient N, chart dimension d) of the extended state ξ = (x, y) of raw config data
    with ``[system] manifolds``, or None for a Euclidean config (read before any
    symbolic work, for the limit)."""
    sys_t = data.get("system")
    if not isinstance(sys_t, dict) or not sys_t.get("manifolds"):
        return None
    states = sys_t.get("states")
    blocks = sys_t.get("manifolds")
    if not isinstance(states, list) or not isinstance(blocks, list):
        return None
    lin = data.get("linearization")
    comp = lin.get("compensator_states", []) if isinstance(lin, dict) else []
    r = len(comp) if isinstance(comp, list) else 0
    drop = 0
    for b in blocks:
        kind = b.get("kind") if isinstance(b, dict) else None
        if kind in KINDS:
            k, d = KINDS[kind]
            drop += k - d
    return len(states) + r, len(states) - drop + r


def refusal_text(where: str, ambient: int, chart: int) -> str:
    """The refusal of a manifold model beyond MAX_ANALYZE_STATES: both sizes, the limit,
    and what to do."""
    return (
        f"{where}: the difference-flatness test is limited to {MAX_ANALYZE_STATES} states (MAX_ANALYZE_STATES in "
        "flatdisc/io/limits.py: the test's map evaluations double with each step k of D_1, D_2, …, and a system "
        f"of n states may need n + 1 steps); this model's maps have {chart} states in a local chart of the "
        f"state manifold (flat scheme, Lie–Euler) and {ambient} ambient states (explicit Euler, RK4, which leave "
        "the manifold), so none is tested. What to do: analyse a reduced model with at most "
        f"{MAX_ANALYZE_STATES} states on the manifold (e.g. the attitude kinematics R' = Rω̂ with ω as input), "
        "or write the map as a [discrete_system]; or, from Python, run the test without the limit "
        "(flatdisc.analysis.manifold_report.discretize_manifold(problem, scheme, limit=False), then "
        "flatdisc.analysis.forward_flatness: no time bound). `flatdisc check` verifies the certificate on the "
        "manifold, which makes F_h flat by construction (conjugate to z⁺ = A_h z + B_h v)"
    )


def require_manifold_limit(problem: Problem) -> None:
    """Refuse before any work when no scheme of the model fits the limit."""
    cs = problem.system
    r = len(problem.certificate.compensator_states)
    N = cs.n + r
    d = manifold_dimension(cs.n, cs.manifolds) + r
    if min(N, d) > MAX_ANALYZE_STATES:
        raise ConfigError(refusal_text(f"{problem.source}: [system] states and manifolds", N, d))


def continuous_in_chart(system: ContinuousSystem, chart: Chart) -> ContinuousSystem:
    """x' = f(x, u) in the chart: η' = DC⁻¹(C(η))·f(C(η), u)."""
    sub = chart.substitution
    Dinv = sp.Matrix(chart.inverse).jacobian(chart.ambient).subs(sub, simultaneous=True)
    f = sp.Matrix([e.subs(sub, simultaneous=True) for e in system.dynamics])
    dyn = [sp.cancel(sp.together(e)) for e in Dinv * f]
    op = None
    if system.operating_point is not None:
        op = chart.to_chart(system.operating_point[: chart.N]) + tuple(system.operating_point[chart.N :])
    return ContinuousSystem(chart.coords, system.inputs, dyn, dict(system.parameters), op, name=system.name)


def discretize_manifold(
    problem: Problem,
    scheme: str,
    *,
    system: str | None = None,
    vc: VerifiedCertificate | None = None,
    seed: int = 0,
    limit: bool = True,
) -> tuple[DiscreteSystem, ManifoldInfo]:
    """The map the test takes for ``scheme`` of a manifold model, and how it was obtained:
    in the local chart for flat and lie-euler, in ambient coordinates for euler and rk4.
    ``limit``: refuse a map with more than MAX_ANALYZE_STATES states (before it is built)."""
    if scheme not in MANIFOLD_SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r} (use {', '.join(MANIFOLD_SCHEMES)})")
    cs = problem.system
    which = system or "extended"
    if scheme == "flat" and which == "original":
        raise ConfigError(
            "the flat scheme discretizes the extended system through Φ; --system original needs euler, rk4 or lie-euler"
        )
    vc = vc or verify(cs, problem.certificate)
    h = problem.h
    hs = h if isinstance(h, sp.Symbol) else sp.Rational(repr(float(h)))
    params: dict[sp.Symbol, float | None] = dict(cs.parameters)
    if isinstance(h, sp.Symbol):
        params[h] = None
    if which == "original":
        states, inputs, field = cs.states, cs.inputs, cs.dynamics
        point = tuple(cs.operating_point[: cs.n]) if cs.operating_point is not None else None
    else:
        states, inputs, field = tuple(vc.xi), tuple(vc.v), tuple(vc.F)
        point = None
        if cs.operating_point is not None:
            point = tuple(cs.operating_point) + (0.0,) * (len(states) - len(cs.operating_point))
    chart = chart_of(states, cs.manifolds, point)
    N, d = chart.N, chart.dim
    if limit:
        if scheme in KEEPING:
            require_analyze_states(d, f"{problem.source}: {scheme} in the local chart ({d} states)")
        else:
            require_analyze_states(
                N, f"{problem.source}: {scheme} leaves the manifold and is analysed in ambient coordinates ({N} states)"
            )
    label_sys = f" of the {which} system" if scheme != "flat" else ""
    if scheme == "flat":
        ambient = None
        ds = flat_chart_system(vc, problem.map, hs, chart, name=problem.name, operating_point=point)
        label = f"flat, {scheme_name(problem.map)}"
    elif scheme == "lie-euler":
        ambient = lie_euler_system(
            states,
            inputs,
            field,
            cs.manifolds,
            hs,
            params,
            name=problem.name,
            label=f"lie-euler{label_sys}",
            operating_point=point,
        )
        label = f"lie-euler{label_sys}"
    else:
        ambient = discretize_problem(problem, scheme, system=which, vc=vc)
        label = ambient.scheme or scheme
    how = "at random chart points"
    if ambient is not None:
        defect = numerical(lambda: one_step_defect(ambient, chart, cs.manifolds, seed=seed), "one-step defect")
    else:  # F_h = Φ⁻¹(…) lands on M as Φ⁻¹ does: measured with the given Φ⁻¹, in ambient coordinates
        measured, how = numerical(lambda: _flat_defect(problem, vc, chart, seed), "one-step defect")
        defect = measured
        how = f"at random chart points, {how}"
    leaves = defect is not None and defect > LEAVES_TOL
    shown = "not measured" if defect is None else f"{defect:.1e}"
    if scheme in KEEPING:
        if ambient is not None:
            ds = pull_back(ambient, chart, label=f"{label}, in the local chart")
        else:
            ds = DiscreteSystem(
                ds.states,
                ds.inputs,
                ds.map,
                ds.parameters,
                name=ds.name,
                scheme=f"{label}, in the local chart",
                operating_point=ds.operating_point,
                factory=ds.factory,
                inverse=ds.inverse,
                inverse_inputs=ds.inverse_inputs,
                known_flat_output=ds.known_flat_output,
            )
        note = (
            f"keeps the manifold (one-step defect {shown} {how}); analysed in the local "
            f"chart: {d} coordinates for {N} ambient entries"
        )
        if leaves:  # not expected: Φ⁻¹ lands on M (verified), the exponential step is a rotation
            note += f" (the defect {shown} is above rounding: the chart map is C⁻¹ of points off M)"
        info = ManifoldInfo("chart", chart.name, chart.short_name, defect, leaves, N, d, note)
    else:
        ds = ambient
        left = (
            f"leaves the manifold (one-step defect up to {defect:.1e} at random chart points, inputs |v| ≤ 0.3)"
            if leaves
            else f"stays on the manifold to rounding at the sampled points (defect {defect:.1e}) but "
            "is an ambient scheme, which leaves it in general"
        )
        note = (
            f"{left}: no chart of M carries it; analysed in ambient coordinates R^{N} as the map it is (the "
            f"verdict is about that map of R^{N}, where M is not invariant)"
        )
        info = ManifoldInfo("ambient", None, None, defect, leaves, N, d, note)
    return ds, info


def _flat_defect(problem: Problem, vc: VerifiedCertificate, chart: Chart, seed: int) -> tuple[float | None, str]:
    """The one-step defect of F_h in ambient coordinates, ξ⁺ = Φ⁻¹(A_hΦ(ξ) + B_hv) with the
    certificate's closed-form Φ⁻¹, at ξ = C(η) for random chart points η and inputs v; None
    without a closed-form Φ⁻¹ (F_h in the chart then inverts Φ∘C by Newton's method, and
    lands on M because C(η) does, exactly)."""
    cert = vc.certificate
    if not cert.inverse:
        return None, "Φ⁻¹ by Newton's method on Φ∘C: on the manifold as C(η) is, exactly"
    rng = random.Random(seed)
    params: dict[sp.Symbol, float | None] = dict(vc.system.parameters)
    h = problem.h
    if isinstance(h, sp.Symbol):
        params[h] = None
    values = sample_parameters(params, rng)
    hv = float(h.subs(values)) if isinstance(h, sp.Symbol) else float(h)
    A = np.array(vc.A.subs(values), dtype=float)
    B = np.array(vc.B.subs(values), dtype=float)
    lin = discretize_linear(A, B, hv, problem.map)
    phi = sp.lambdify(chart.ambient, [p.subs(values) for p in vc.phi], modules="numpy")
    inv = sp.lambdify(cert.inverse_symbols, [e.subs(values) for e in cert.inverse], modules="numpy")
    Cf = sp.lambdify(chart.coords, list(chart.forward), modules="numpy")
    space = StateSpace(chart.ambient, vc.system.manifolds)
    centre = None
    if vc.system.operating_point is not None:
        full = tuple(vc.system.operating_point) + (0.0,) * (chart.N - len(vc.system.operating_point))
        centre = list(chart.to_chart(full[: chart.N]))
    worst = 0.0
    for _ in range(DEFECT_POINTS):
        eta = [float(c) for c in rational_point(rng, centre, chart.dim, 0.1)]
        v = np.array([float(c) for c in rational_point(rng, None, len(vc.v), 0.3)])
        with np.errstate(all="ignore"):
            z = lin.A_h @ np.array(phi(*Cf(*eta)), dtype=float) + lin.B_h @ v
            d = float(space.defect(np.array(inv(*z), dtype=float)))
        if np.isfinite(d):
            worst = max(worst, d)
    return worst, "the certificate's closed-form Φ⁻¹, in ambient coordinates"


def _candidate(
    texts: Sequence[str], problem: Problem, vc: VerifiedCertificate, ds: DiscreteSystem, chart: Chart | None
) -> tuple[sp.Expr, ...]:
    """A candidate flat output written in the ambient symbols (states, compensator states,
    inputs), in the scheme's coordinates."""
    syms = {s.name: s for s in (*vc.xi, *ds.inputs, *ds.parameters, *problem.system.inputs)}
    out = []
    for i, t in enumerate(texts):
        e = parse_expression(t, syms, where=f"{problem.source}: --candidate[{i}]")
        out.append(e.subs(chart.substitution, simultaneous=True) if chart is not None else e)
    return tuple(out)


def analyze_manifold_problem(
    problem: Problem,
    *,
    scheme: str | None = None,
    system: str | None = None,
    seed: int = 0,
    candidate: Sequence[str] | None = None,
    precision: int | None = None,
    progress: Say | None = None,
) -> dict[str, Any]:
    """The report of ``flatdisc analyze`` for a model with manifold states: one scheme
    (``scheme``), or all of :data:`MANIFOLD_SCHEMES` with the flat scheme's report on top
    and every scheme's in ``schemes``."""
    from .report import analyze_discrete

    say = progress or _quiet
    if scheme is not None and scheme not in MANIFOLD_SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r} (use {', '.join(MANIFOLD_SCHEMES)})")
    if system not in (None, "original", "extended"):
        raise ConfigError(f"unknown system {system!r} (use original or extended)")
    require_manifold_limit(problem)
    t0 = time.perf_counter()
    say("verifying the certificate (on the manifold)")
    vc = verify(problem.system, problem.certificate)
    cs = problem.system
    if system == "original":
        names = [s for s in (scheme,) if s is not None] or ["lie-euler", "euler", "rk4"]
    else:
        names = [scheme] if scheme is not None else list(MANIFOLD_SCHEMES)
    reports: list[dict[str, Any]] = []
    for name in names:
        say(f"discretizing ({name}) and choosing the coordinates")
        t1 = time.perf_counter()
        try:
            ds, info = discretize_manifold(problem, name, system=system, vc=vc, seed=seed)
        except FlatdiscError as exc:
            if scheme is not None:
                raise
            reports.append(_refused(problem, name, system, str(exc)))
            continue
        build = time.perf_counter() - t1
        chart = None
        if info.coordinates == "chart":
            basis = vc.xi if (system or "extended") == "extended" else cs.states
            point = None
            if cs.operating_point is not None:
                point = tuple(cs.operating_point) + (0.0,) * (len(basis) - len(cs.operating_point))
            chart = chart_of(basis, cs.manifolds, point)
        cand = None
        if candidate:
            cand = _candidate(candidate, problem, vc, ds, chart)
        elif name != "flat" and (system or "extended") == "extended":
            # the certificate's flat outputs, tried on the scheme: a flat output that passes
            # the rank test proves flatness; one that fails proves nothing
            cand = tuple(
                e.subs(chart.substitution, simultaneous=True) if chart is not None else e for e in vc.flat_outputs
            )
        say(f"forward-flatness test of {name} ({ds.n} states)")
        try:
            rep = analyze_discrete(
                ds, seed=seed, candidate=cand, precision=precision, step=problem.h, progress=progress
            )
        except FlatdiscError as exc:
            if scheme is not None:
                raise
            reports.append(_refused(problem, name, system, str(exc)))
            continue
        rep["system"] = None if name == "flat" else (system or "extended")
        rep["scheme_name"] = name
        rep["manifold"] = info.as_dict()
        if cand is not None and not candidate:
            rep["candidate_source"] = "the certificate's flat outputs (L·Φ), in the scheme's coordinates"
        rep["seconds_discretize"] = round(build, 4)
        reports.append(rep)
    decided = [r for r in reports if r.get("verdict") != "refused"]
    if not decided:
        raise ConfigError(f"{problem.source}: every scheme was refused: " + "; ".join(r["refused"] for r in reports))
    top = dict(decided[0])
    if len(reports) > 1:
        top["schemes"] = reports
    # the continuous counterpart, in the chart of the original states
    outs = list(vc.flat_outputs)
    if all(e.free_symbols <= set(cs.states) | set(cs.parameters) for e in outs):
        point = tuple(cs.operating_point[: cs.n]) if cs.operating_point is not None else None
        ochart = chart_of(cs.states, cs.manifolds, point)
        say("rank test of the flat outputs on the continuous model (in the chart)")
        csys = continuous_in_chart(cs, ochart)
        couts = [e.subs(ochart.substitution, simultaneous=True) for e in outs]
        check = numerical(
            lambda: check_continuous_flat_output(csys, couts, seed=seed, precision=precision),
            "continuous flat-output rank test",
        )
        shown = [shown_text(e, cs.parameters) for e in outs]
        top["continuous_flat_output_check"] = {**check.as_dict(), "output": shown, "chart": ochart.name}
    top["seconds"] = round(time.perf_counter() - t0, 4)
    return top


def _refused(problem: Problem, name: str, system: str | None, reason: str) -> dict[str, Any]:
    """A scheme the limits (or its assumptions) refused, as a report entry."""
    return {
        "name": problem.name,
        "scheme": name,
        "scheme_name": name,
        "system": None if name == "flat" else (system or "extended"),
        "verdict": "refused",
        "flat": None,
        "refused": reason,
    }
