"""Loading a problem from a TOML file (schema v1 and the experiment sections).

Every string is parsed by :func:`flatdisc.model.expressions.parse_expression` over the
symbols the file declares; every error is a :class:`ConfigError` naming the file, the
key and the offending text.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import sympy as sp

from ..certificate.derive import derive
from ..control.spec import ControllerSpec
from ..errors import ConfigError, MapError
from ..io.limits import MAX_RUN_SUBSTEPS, MAX_SUBSTEPS, require_states, require_steps
from ..io.progress import StderrProgress
from ..maps import Alpha, Custom, DiscretizationMap, Exact
from ..model.expressions import parse_expression
from ..model.manifold import KINDS, ON_MANIFOLD_TOL, Manifold, manifold_dimension
from ..model.system import (
    Certificate,
    ContinuousSystem,
    check_parameter_values,
    model_expressions,
    with_parameter_values,
)
from .definitions import Definitions
from .plan_table import plan_table
from .problem import Problem, SimulationSpec
from .reader import Reader, check_numbers, declare, declare_states_inputs, read_header, read_toml
from .uncertainty import parse_uncertainty


def load(path: str | Path) -> Problem:
    """Load and parse a config file; see README for the schema."""
    data, source = read_toml(path)
    return from_dict(data, source=source)


def from_dict(data: Mapping[str, Any], *, source: str = "config") -> Problem:
    """Build a :class:`Problem` from parsed TOML data."""
    check_numbers(data, source, [])  # (read_toml has; a dict from Python may not have)
    root = Reader(source, data)
    if "discrete_system" in data:
        raise ConfigError(
            f"{source}: [discrete_system] is a discrete-time map for `flatdisc analyze`; "
            + ("it and [system] exclude each other: remove one" if "system" in data else "this command needs [system]")
        )
    root.only(
        "name",
        "parameters",
        "definitions",
        "system",
        "linearization",
        "discretization",
        "reference",
        "controller",
        "simulation",
        "plan",
        "uncertainty",
    )
    taken: dict[str, sp.Symbol] = {}
    name, params, h_symbol = read_header(root, taken)

    sys_t = root.table("system")
    sys_t.only("states", "inputs", "dynamics", "operating_point", "state_units", "input_units", "manifolds")
    x, u = declare_states_inputs(sys_t, taken)
    require_states(len(x), sys_t.where("states"), what="n")  # before any expression is parsed
    manifolds = _manifolds(sys_t, x)

    lin = root.table("linearization")
    lin.only(
        "compensator_states", "new_inputs", "compensator_dynamics", "feedback", "coordinates", "flat_outputs", "inverse"
    )
    op = sys_t.numbers("operating_point", default=None)
    if "coordinates" not in lin.data:
        if manifolds:
            raise ConfigError(
                f"{sys_t.where('manifolds')}: a certificate cannot be derived from flat outputs for states on a "
                "manifold yet; give [linearization] compensator_states, feedback, coordinates (and inverse)"
            )
        defs = Definitions(root.table("definitions", required=False), taken)
        f = defs.exprs(sys_t, "dynamics", {s.name: s for s in (*x, *u, *params)}, length=len(x))
        return _from_flat_outputs(root, lin, x, u, f, params, op, h_symbol, taken, name, source, defs)
    if "flat_outputs" in lin.data:
        raise ConfigError(
            f"{lin.where('flat_outputs')}: give either a full certificate (coordinates, feedback, ...) or "
            "flat_outputs alone (the certificate is then derived)"
        )
    y = declare(lin, "compensator_states", lin.str_list("compensator_states", required=False), taken)
    v = declare(lin, "new_inputs", lin.str_list("new_inputs", length=len(u)), taken)
    z: tuple[sp.Symbol, ...] = ()
    if "inverse" in lin.data:
        coords = lin.data.get("coordinates")
        count = len(coords) if isinstance(coords, list) else 0
        z = declare(lin, "inverse", [f"z{i + 1}" for i in range(count)], dict(taken))
        clash = [s.name for s in z if s.name in taken]
        if clash:
            raise ConfigError(
                f"{lin.where('inverse')}: the inverse is written in z1…z{count}; rename the symbol {clash[0]}"
            )
        taken.update({s.name: s for s in z})
    defs = Definitions(root.table("definitions", required=False), taken)
    f = defs.exprs(sys_t, "dynamics", {s.name: s for s in (*x, *u, *params)}, length=len(x))
    nz = manifold_dimension(len(x), manifolds) + len(y)
    xi_syms = {s.name: s for s in (*x, *y, *params)}
    fb_syms = {**xi_syms, **{s.name: s for s in v}}
    g = defs.exprs(lin, "compensator_dynamics", fb_syms, length=len(y), required=bool(y)) or ()
    psi = defs.exprs(lin, "feedback", fb_syms, length=len(u))
    coords_raw = lin.data.get("coordinates")
    if manifolds and isinstance(coords_raw, list) and len(coords_raw) != nz:
        raise ConfigError(
            f"{lin.where('coordinates')}: has {len(coords_raw)} entries, expected d + r = "
            f"{nz - len(y)} + {len(y)} = {nz}: the dimension of the state manifold ({len(x)} ambient states less "
            f"{len(x) - (nz - len(y))} constraints) plus the compensator states"
        )
    phi = defs.exprs(lin, "coordinates", xi_syms, length=nz)
    inverse: tuple[sp.Expr, ...] = ()
    if z:
        zp = {**{s.name: s for s in z}, **{p.name: p for p in params}}
        inverse = defs.exprs(lin, "inverse", zp, length=len(x) + len(y))
    system = ContinuousSystem(x, u, f, params, op, name=name, manifolds=manifolds)
    cert = Certificate(y, v, g, psi, phi, inverse, z)
    return _finish(root, system, cert, h_symbol, taken, name, source)


def _from_flat_outputs(root, lin, x, u, f, params, op, h_symbol, taken, name, source, defs) -> Problem:
    """A config with ``[linearization] flat_outputs`` only: derive the certificate."""
    if "flat_outputs" not in lin.data:
        raise ConfigError(f"{lin.where('coordinates')}: missing key (give a full certificate or flat_outputs)")
    for key in ("compensator_states", "compensator_dynamics", "feedback"):
        if key in lin.data:
            raise ConfigError(f"{lin.where(key)}: not used with flat_outputs alone (the certificate is derived)")
    syms = {s.name: s for s in (*x, *u, *params)}
    phi = defs.exprs(lin, "flat_outputs", syms, length=len(u))
    system = ContinuousSystem(x, u, f, params, None, name=name)
    derivation = derive(system, phi, progress=StderrProgress(f"{source}: derive"))
    cert = derivation.certificate.certificate
    names = lin.str_list("new_inputs", required=False, length=len(u))
    if names:
        new_v = declare(lin, "new_inputs", names, dict(taken))
        rename = dict(zip(cert.new_inputs, new_v, strict=True))
        cert = Certificate(
            cert.compensator_states,
            tuple(new_v),
            tuple(e.subs(rename) for e in cert.compensator_dynamics),
            tuple(e.subs(rename) for e in cert.feedback),
            cert.coordinates,
        )
    for s in (*cert.compensator_states, *cert.new_inputs):
        taken[s.name] = s
    note = (
        f" (the derived certificate has {len(cert.compensator_states)} compensator state(s), "
        f"chains {derivation.chains}: n + r = {sum(derivation.chains)})"
    )
    _check_sizes(root, len(x), len(u), len(cert.compensator_states), note)
    root, op = _fill_derived(root, cert, derivation.chains, x, params, op)
    system = ContinuousSystem(x, u, f, params, op, name=name)
    problem = _finish(root, system, cert, h_symbol, taken, name, source)
    return dataclasses.replace(problem, derived=True)


def _manifolds(sys_t: Reader, x: tuple[sp.Symbol, ...]) -> tuple[Manifold, ...]:
    """``[system] manifolds = [{ kind = "SO3", states = [...] }, …]``: blocks of states on a
    manifold (SO3: the entries of R row-major; S1: (cos θ, sin θ); S2; S3: a unit quaternion)."""
    raw = sys_t.get("manifolds", [])
    if not isinstance(raw, list):
        raise ConfigError(f"{sys_t.where('manifolds')}: expected a list of tables {{ kind = ..., states = [...] }}")
    names = {s.name: s for s in x}
    out: list[Manifold] = []
    used: set[str] = set()
    for i, item in enumerate(raw):
        where = sys_t.where("manifolds", i)
        if not isinstance(item, Mapping):
            raise ConfigError(f"{where}: expected a table {{ kind = ..., states = [...] }}")
        tab = Reader(sys_t.source, item, f"{sys_t.section}.manifolds[{i}]")
        tab.only("kind", "states")
        kind = tab.get("kind")
        if kind not in KINDS:
            raise ConfigError(f"{where}: kind {kind!r} is not one of {', '.join(KINDS)}")
        states = tab.str_list("states", length=KINDS[kind][0])
        for j, q in enumerate(states):
            if q not in names:
                raise ConfigError(f"{tab.where('states', j)}: '{q}' is not a state of [system] states")
            if q in used:
                raise ConfigError(f"{tab.where('states', j)}: '{q}' is already in a manifold block")
            used.add(q)
        out.append(Manifold(kind, tuple(names[q] for q in states)))
    return tuple(out)


def _on_manifold(where: str, values: tuple[float, ...], x: tuple[sp.Symbol, ...], manifolds) -> tuple[float, ...]:
    """``values`` (x or (x, y)) with each manifold block projected onto its manifold to
    rounding; a block off it by more than ON_MANIFOLD_TOL is a ConfigError."""
    import numpy as np

    if not manifolds or values is None:
        return values
    out = np.array(values, dtype=float)
    index = {s: i for i, s in enumerate(x)}
    for b in manifolds:
        idx = [index[q] for q in b.states]
        q = out[idx]
        defect = float(b.defect(q))
        det = b.det_defect(q)
        if not defect <= ON_MANIFOLD_TOL or (det is not None and not float(det) <= ON_MANIFOLD_TOL):
            what = "‖RᵀR − I‖ = " if b.kind == "SO3" else "|‖q‖ − 1| = "
            extra = f", det R = {float(np.linalg.det(q.reshape(3, 3))):.6g}" if b.kind == "SO3" else ""
            raise ConfigError(
                f"{where}: the {b.kind} block ({', '.join(map(str, b.states))}) is not on the manifold: "
                f"{what}{defect:.3g}{extra} (tolerance {ON_MANIFOLD_TOL:g})"
            )
        out[idx] = b.project(q)
    return tuple(float(c) for c in out)


def _check_sizes(root: Reader, n: int, m: int, r: int, note: str = "") -> None:
    """Every size that depends on n, m and the compensator dimension r, checked at once: one
    ConfigError listing all mismatches (operating point, gain, poles, LQR weights, initial values)."""
    data = root.data
    bad: list[str] = []

    def sec(name: str) -> Mapping[str, Any]:
        value = data.get(name)
        return value if isinstance(value, Mapping) else {}

    def count(section: str, key: str, value: Any, expected: tuple[int, ...], what: str) -> None:
        if isinstance(value, list) and len(value) not in expected:
            bad.append(f"[{section}] {key} has {len(value)} entries, expected {' or '.join(map(str, expected))} {what}")

    def shape(section: str, key: str, value: Any, rows: int, cols: int) -> None:
        if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
            got = (len(value), len(value[0]) if all(len(row) == len(value[0]) for row in value) else None)
            if got != (rows, cols):
                bad.append(f"[{section}] {key} has shape {got[0]}×{got[1] or '?'}, expected {rows}×{cols}")

    count("system", "operating_point", sec("system").get("operating_point"), (n, n + r), "(x or (x, y))")
    ctl = sec("controller")
    shape("controller", "gain", ctl.get("gain"), m, n + r)
    count("controller", "poles", ctl.get("poles"), (n + r,), "(n + r)")
    lqr = ctl.get("lqr") if isinstance(ctl.get("lqr"), Mapping) else {}
    shape("controller.lqr", "Q", lqr.get("Q"), n + r, n + r)
    shape("controller.lqr", "R", lqr.get("R"), m, m)
    sim = sec("simulation")
    count("simulation", "initial_state", sim.get("initial_state"), (n,), "(n)")
    count("simulation", "initial_compensator", sim.get("initial_compensator"), (r,), "(r)")
    if bad:
        raise ConfigError(f"{root.source}: {len(bad)} size mismatch(es){note}: " + "; ".join(bad))


def _fill_derived(root: Reader, cert: Certificate, chains, x, params, op):
    """For a derived certificate: the missing [simulation] initial_compensator (y₀ with Φ(x₀, y₀)
    closest to the reference's flag at t = 0, least squares) and the missing operating point
    (x₀, y₀). Returns the reader over the completed data and the operating point."""
    sim = root.data.get("simulation")
    r = len(cert.compensator_states)
    if not isinstance(sim, Mapping) or not isinstance(sim.get("initial_state"), list):
        return root, op
    if "initial_compensator" in sim and op is not None:
        return root, op
    y0 = sim.get("initial_compensator")
    if y0 is None:
        y0 = _fit_compensator(root, cert, chains, sim["initial_state"], x, params) if r else []
    data = dict(root.data)
    data["simulation"] = {**sim, "initial_compensator": list(y0)}
    if op is None:
        op = tuple(float(v) for v in (*sim["initial_state"], *y0))
    return Reader(root.source, data, root.section), op


def _fit_compensator(root: Reader, cert: Certificate, chains, x0, x, params) -> list[float]:
    """y₀ minimising ‖Φ(x₀, y₀) − (reference flag at t = 0)‖ (zeros without a usable reference)."""
    import numpy as np
    from scipy.optimize import least_squares

    r = len(cert.compensator_states)
    ref = root.data.get("reference")
    if not isinstance(ref, Mapping) or any(v is None for v in params.values()):
        return [0.0] * r
    try:
        if len(x0) != len(x) or not all(isinstance(v, (int, float)) for v in x0):
            return [0.0] * r
        t = sp.Symbol("t", real=True)
        exprs = Reader(root.source, ref, "reference").exprs("flat_outputs", {"t": t, **{p.name: p for p in params}})
        if exprs is None or len(exprs) != len(chains):
            return [0.0] * r
        values = {**params, **dict(zip(x, (float(v) for v in x0), strict=True))}
        target = [
            float(sp.diff(e, t, k).subs(params).subs(t, 0))
            for e, c in zip(exprs, chains, strict=True)
            for k in range(c)
        ]
        phi = [e.subs(values) for e in cert.coordinates]
        fn = sp.lambdify([cert.compensator_states], phi, modules="numpy")

        def residual(y):
            with np.errstate(all="ignore"):
                out = np.asarray(fn(y), dtype=float) - target
            return np.where(np.isfinite(out), out, 1e6)

        best, best_cost = np.zeros(r), np.inf
        for start in (np.ones(r), -np.ones(r), np.full(r, 10.0), np.full(r, -10.0)):
            sol = least_squares(residual, start)
            if np.isfinite(sol.cost) and sol.cost < best_cost:
                best, best_cost = sol.x, sol.cost
        return [float(v) for v in best]
    except (ConfigError, TypeError, ValueError, ZeroDivisionError, ArithmeticError):
        return [0.0] * r


def _finish(root, system: ContinuousSystem, cert: Certificate, h_symbol, taken, name: str, source: str) -> Problem:
    """The sections after [linearization]: discretization, reference, controller, simulation."""
    x, u, params, op = system.states, system.inputs, system.parameters, system.operating_point
    y = cert.compensator_states
    nz = system.dim + len(y)  # the dimension of z (counted on the manifold)
    require_states(len(x) + len(y), f"{source}: [linearization] compensator_states")  # before any verification
    check_parameter_values(model_expressions(system, cert, source), params)  # k = 0 in v/k: named here
    sys_t = root.table("system")
    if op is not None and len(op) not in (len(x), len(x) + len(y)):
        raise ConfigError(
            f"{sys_t.where('operating_point')}: has {len(op)} entries, expected {len(x)} (x) or {len(x) + len(y)} (x, y)"
        )
    disc = root.table("discretization")
    disc.only("map", "alpha", "h", "d1", "d2")
    if h_symbol is not None:
        if "h" in disc.data and disc.data["h"] != "h":
            raise ConfigError(f"{disc.where('h')}: h is declared symbolic in [parameters]; remove it here")
        h: float | sp.Symbol = h_symbol
    else:
        h = disc.number("h", positive=True)
        _check_step_range(disc, h, nz, len(u))
    dmap = _map(disc, nz)
    if system.manifolds and op is not None:
        op = _on_manifold(sys_t.where("operating_point"), op, x, system.manifolds)
        system = dataclasses.replace(system, operating_point=op)
    _check_operating_point(sys_t, system, cert)

    reference, reference_plan = None, False
    t = sp.Symbol("t", real=True)
    ref = root.table("reference", required=False)
    if ref is not None:
        if "t" in taken:
            raise ConfigError(f"{source}: 't' is the time of [reference]; rename the symbol 't'")
        ref.only("flat_outputs", "plan")
        reference_plan = ref.get("plan", False)
        if not isinstance(reference_plan, bool):
            raise ConfigError(f"{ref.where('plan')}: expected true or false, got {reference_plan!r}")
        if reference_plan == ("flat_outputs" in ref.data):
            raise ConfigError(
                f"{source}: [reference] needs either flat_outputs or plan = true (track the [plan] table's plan)"
            )
        if reference_plan and "plan" not in root.data:
            raise ConfigError(f"{ref.where('plan')}: the reference is the plan, but there is no [plan] table")
        if not reference_plan:
            reference = ref.exprs("flat_outputs", {"t": t, **{p.name: p for p in params}}, length=len(u))
            where = [ref.where("flat_outputs", i) for i in range(len(reference))]
            reference = with_parameter_values(zip(where, reference), params, what="a reference evaluated in t")

    controller = _controller(root.table("controller", required=False), len(u), nz)
    simulation = _simulation(root.table("simulation", required=False), len(x), len(y))
    if simulation is not None and system.manifolds:
        sim_t = root.table("simulation")
        x0 = _on_manifold(sim_t.where("initial_state"), simulation.initial_state, x, system.manifolds)
        simulation = dataclasses.replace(simulation, initial_state=x0)
    if simulation is not None and not isinstance(h, sp.Symbol):
        steps = simulation.horizon / h
        require_steps(steps, f"{source}: [simulation] horizon {simulation.horizon:g} s with h = {h:g}")
        if round(steps) < 1 or abs(round(steps) * h - simulation.horizon) > 1e-9 * max(1.0, simulation.horizon):
            raise ConfigError(
                f"{source}: [simulation] horizon {simulation.horizon:g} is not a positive multiple of h = {h:g}"
            )
        if simulation.integrator == "rk4":  # one sample's scalar RK4: steps × substeps
            require_steps(
                round(steps) * simulation.substeps,
                f"{source}: [simulation] {round(steps)} steps × {simulation.substeps} RK4 substeps",
                limit=MAX_RUN_SUBSTEPS,
                what="RK4 substeps (MAX_RUN_SUBSTEPS)",
                hint="use fewer substeps, a shorter horizon or a larger h",
            )
    state_units = tuple(sys_t.str_list("state_units", required=False, length=len(x))) or None
    input_units = tuple(sys_t.str_list("input_units", required=False, length=len(u))) or None
    plan = None
    if "plan" in root.data and system.manifolds:
        raise ConfigError(f"{source}: [plan] is not supported for states on a manifold yet; remove the table")
    if "plan" in root.data:
        if isinstance(h, sp.Symbol):
            raise ConfigError(f"{source}: [plan] needs a numeric step h")
        plan = plan_table(
            root.table("plan"),
            h,
            len(x),
            len(y),
            len(u),
            compensator_guess=simulation.initial_compensator if simulation is not None and y else None,
        )
    return Problem(
        name,
        source,
        system,
        cert,
        dmap,
        h,
        reference,
        t,
        controller,
        simulation,
        state_units,
        input_units,
        plan=plan,
        reference_plan=reference_plan,
        uncertainty=parse_uncertainty(
            root.table("uncertainty", required=False),
            {p.name: v for p, v in params.items()},
            [s.name for s in x],
            [s.name for s in y],
            [s.name for s in u],
        ),
    )


def _map(disc: Reader, n: int) -> DiscretizationMap:
    kind = disc.get("map", "alpha")
    if kind == "alpha":
        alpha = disc.number("alpha", 0.0)
        if not 0.0 <= alpha <= 1.0:
            raise ConfigError(f"{disc.where('alpha')}: must lie in [0, 1], got {alpha}")
        return Alpha(alpha)
    if kind == "exact":
        return Exact()
    if kind == "custom":
        d1, d2 = disc.get("d1"), disc.get("d2")
        if isinstance(d1, str):
            d1 = [d1]
        if isinstance(d2, str):
            d2 = [d2]
        if not isinstance(d1, list) or not isinstance(d2, list):
            raise ConfigError(f"{disc.where('d1')}: expected a string or a list of strings")
        try:
            if len(d1) == 1 and len(d2) == 1 and n != 1:
                q, w = sp.Symbol("q", real=True), sp.Symbol("w", real=True)
                e1 = parse_expression(d1[0], {"q": q, "w": w}, where=disc.where("d1", 0))
                e2 = parse_expression(d2[0], {"q": q, "w": w}, where=disc.where("d2", 0))
                return Custom.componentwise(e1, e2, q, w, n, source=disc.where("map"))
            qs = sp.symbols(f"q1:{n + 1}", real=True)
            ws = sp.symbols(f"w1:{n + 1}", real=True)
            syms = {s.name: s for s in (*qs, *ws)}
            if len(d1) != n or len(d2) != n:
                raise ConfigError(
                    f"{disc.where('d1')}: give one expression in q, w (applied componentwise) or {n} "
                    f"expressions in q1..q{n}, w1..w{n}"
                )
            e1 = [parse_expression(e, syms, where=disc.where("d1", i)) for i, e in enumerate(d1)]
            e2 = [parse_expression(e, syms, where=disc.where("d2", i)) for i, e in enumerate(d2)]
            return Custom(e1, e2, qs, ws, source=disc.where("map"))
        except MapError as exc:
            raise MapError(str(exc)) from None
    raise ConfigError(f"{disc.where('map')}: unknown map {kind!r} (use 'alpha', 'exact' or 'custom')")


def _controller(tab: Reader | None, m: int, n: int) -> ControllerSpec | None:
    if tab is None:
        return None
    tab.only("gain", "poles", "lqr", "convention")
    given = [k for k in ("gain", "poles", "lqr") if k in tab.data]
    if len(given) != 1:
        raise ConfigError(f"{tab.source}: [controller] needs exactly one of gain, poles, lqr (got {given or 'none'})")
    from ..control.spec import check_convention

    # how gain is meant: flatdisc's v = v* + K(z − z*) or python-control's u = u_d − K(x − x_d)
    convention = check_convention(tab.get("convention", "flatdisc"), tab.where("convention"))
    if "gain" in tab.data:
        return ControllerSpec(gain=tab.matrix("gain", shape=(m, n)), convention=convention)
    if "poles" in tab.data:
        raw = tab.get("poles")
        poles = []
        if not isinstance(raw, list) or len(raw) != n:
            raise ConfigError(f"{tab.where('poles')}: expected {n} poles (numbers, or [re, im] pairs)")
        for i, p in enumerate(raw):
            if isinstance(p, (int, float)) and not isinstance(p, bool):
                pole = complex(p)
            elif (
                isinstance(p, list)
                and len(p) == 2
                and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)
            ):
                pole = complex(p[0], p[1])
            else:
                raise ConfigError(f"{tab.where('poles', i)}: expected a number or [re, im], got {p!r}")
            if not (math.isfinite(pole.real) and math.isfinite(pole.imag)):
                raise ConfigError(
                    f"{tab.where('poles', i)}: {p!r} is not a finite number (a discrete pole lies inside the unit circle)"
                )
            poles.append(pole)
        return ControllerSpec(poles=tuple(poles))
    lqr = tab.table("lqr")
    lqr.only("Q", "R")
    weights = (lqr.matrix("Q", shape=(n, n)), lqr.matrix("R", shape=(m, m)))
    try:
        return ControllerSpec(lqr=weights)
    except ConfigError as exc:
        raise ConfigError(f"{tab.source}: [controller.lqr] {exc}") from None


def _simulation(tab: Reader | None, n: int, r: int) -> SimulationSpec | None:
    if tab is None:
        return None
    tab.only("horizon", "initial_state", "initial_compensator", "reset_every", "plant")
    reset = tab.get("reset_every", 0)
    if isinstance(reset, bool) or not isinstance(reset, int) or reset < 0:
        raise ConfigError(f"{tab.where('reset_every')}: expected a non-negative integer, got {reset!r}")
    plant = tab.table("plant", required=False)
    method, rtol, atol, integrator, substeps = "RK45", 1e-10, 1e-12, "solve_ivp", 16
    if plant is not None and plant.get("method", method) == "rk4":  # fixed-step RK4, `substeps` per interval
        plant.only("method", "substeps")
        integrator, substeps = "rk4", plant.get("substeps", substeps)
        if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= MAX_SUBSTEPS:
            raise ConfigError(
                f"{plant.where('substeps')}: expected a positive integer of at most {MAX_SUBSTEPS:,} "
                f"(MAX_SUBSTEPS), got {substeps!r}"
            )
    elif plant is not None:
        plant.only("method", "rtol", "atol")
        method = plant.get("method", method)
        if method not in ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"):
            raise ConfigError(
                f"{plant.where('method')}: unknown plant method {method!r} (a solve_ivp method "
                'RK45, RK23, DOP853, Radau, BDF, LSODA, or "rk4" with substeps)'
            )
        rtol = plant.number("rtol", rtol, positive=True)
        atol = plant.number("atol", atol, positive=True)
        if rtol < 100 * 2.220446049250313e-16:
            raise ConfigError(f"{plant.where('rtol')}: {rtol} is below what solve_ivp can honour (100·eps ≈ 2.2e-14)")
        if rtol >= 1:
            raise ConfigError(
                f"{plant.where('rtol')}: {rtol:g} is a relative tolerance of 100 % or more (use rtol < 1)"
            )
        if atol > MAX_STATE:
            raise ConfigError(
                f"{plant.where('atol')}: {atol:g} exceeds {MAX_STATE:g}, where the plant counts as blown up"
            )
    spec = SimulationSpec(
        horizon=tab.number("horizon", positive=True),
        initial_state=tab.numbers("initial_state", length=n),
        initial_compensator=tab.numbers("initial_compensator", length=r, default=[0.0] * r),
        reset_every=reset,
        method=method,
        rtol=rtol,
        atol=atol,
        integrator=integrator,
        substeps=substeps,
    )
    for key, values in (("initial_state", spec.initial_state), ("initial_compensator", spec.initial_compensator)):
        big = [v for v in values if abs(v) > MAX_STATE]
        if big:
            raise ConfigError(f"{tab.where(key)}: {big[0]:g} exceeds {MAX_STATE:g}, where the plant counts as blown up")
    return spec


MAX_STATE = 1e8  # as simulation.plant.BLOW_UP


#: h^κ for the longest chain κ (at most n + r − m + 1) must lie in [1/STEP_POWER_MAX, STEP_POWER_MAX]
STEP_POWER_MAX = 1e150


def _check_step_range(disc: Reader, h: float, n: int, m: int) -> None:
    """Refuse a step whose powers leave double precision. The entries of A_h, B_h are
    polynomials in h of degree up to κ (h^k/k! for the exact map), those of the discrete
    flat parametrization T_h⁻¹, M_h⁻¹ carry h^−κ, where κ ≤ n − m + 1 is the longest
    Brunovsky chain of n coordinates and m inputs. With h^κ ∈ [10⁻¹⁵⁰, 10¹⁵⁰] every entry
    and every product of two entries (K·z, A_h + B_h K, the exported C) stays within
    10^±300, inside the double range 1.8e308."""
    kappa = max(1, n - m + 1)
    power = kappa * math.log10(h)
    limit = math.log10(STEP_POWER_MAX)
    if abs(power) <= limit:
        return
    bound = 10 ** (limit / kappa)
    if power > 0:
        raise ConfigError(
            f"{disc.where('h')}: h = {h:g} is too large: A_h, B_h, the gain and the exported C have entries up to "
            f"h^κ (κ ≤ n + r − m + 1 = {kappa}), here 1e{power:.0f}, and their products would overflow a double; "
            f"h ≤ {bound:.3g} keeps h^κ ≤ {STEP_POWER_MAX:g}"
        )
    raise ConfigError(
        f"{disc.where('h')}: h = {h:g} is too small: the discrete flat parametrization divides by h^κ "
        f"(κ ≤ n + r − m + 1 = {kappa}), here 1e{power:.0f}, and its products would overflow a double; "
        f"h ≥ {1 / bound:.3g} keeps h^−κ ≤ {STEP_POWER_MAX:g}"
    )


ON_BOUNDARY = 1e-10  # as simulation.chart_diagnosis.ON_BOUNDARY_INITIAL


def _check_operating_point(sys_t: Reader, system: ContinuousSystem, cert: Certificate) -> None:
    """[system] operating_point (x, y) inside the chart: every entry at most MAX_STATE in
    magnitude, Φ(x, y) finite and real, and no denominator of Φ, ψ, g or f that is free of
    the new inputs v vanishing there (|d| ≤ 1e-10 max(1, Σ|terms of d|), the test of the
    initial state); DΦ(x, y) not singular (σ_min ≤ 1e-13 σ_max). Else a ConfigError: the
    branch of Φ⁻¹ is chosen at this point, which must not lie on the chart boundary."""
    import numpy as np

    op = system.operating_point
    if op is None:
        return
    big = [c for c in op if abs(c) > MAX_STATE]
    if big:
        raise ConfigError(
            f"{sys_t.where('operating_point')}: {big[0]:g} exceeds {MAX_STATE:g}, where the plant counts as blown up"
        )
    xi = (*system.states, *cert.compensator_states)
    values = system.parameters
    if len(op) != len(xi) or any(val is None for val in values.values()):
        return  # no point of ξ, or symbolic parameters: nothing numeric to test
    subs: dict[sp.Symbol, sp.Expr] = {s: sp.Float(c, 30) for s, c in zip(xi, op, strict=True)}
    subs.update({p: sp.Float(val, 30) for p, val in values.items()})
    where = f"{sys_t.where('operating_point')}: (x, y) = [{', '.join(f'{c:g}' for c in op)}]"

    def number(e: sp.Expr) -> complex:
        try:
            c = complex(e.xreplace(subs).evalf(30))
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            return complex(math.nan)
        return c if abs(c.imag) <= 1e-12 * (1 + abs(c.real)) else complex(math.nan)

    for i, phi in enumerate(cert.coordinates):
        c = number(phi)
        if not (math.isfinite(c.real) and math.isfinite(c.imag)):
            raise ConfigError(
                f"{where} is outside the chart: the coordinate Φ{i + 1} = {sp.sstr(phi)} is not finite and real there"
            )
    sources = [("feedback", e) for e in cert.feedback] + [
        ("compensator_dynamics", e) for e in cert.compensator_dynamics
    ]
    sources += [("coordinates", e) for e in cert.coordinates] + [("dynamics", e) for e in system.dynamics]
    for key, e in sources:
        for d in _factors(sp.denom(sp.together(e))):
            if not d.free_symbols & set(xi) or not d.free_symbols <= set(subs):
                continue  # a condition on the parameters only, or a factor in u or v
            terms = [number(t) for t in sp.Add.make_args(sp.expand(d))]
            value = number(d)
            scale = max(1.0, sum(abs(t) for t in terms))
            if not math.isfinite(value.real) or abs(value) <= ON_BOUNDARY * scale:
                raise ConfigError(
                    f"{where} is on the chart boundary: the factor {sp.sstr(d)} of a denominator of {key} is "
                    f"{value.real:.3g} there (move it off {sp.sstr(d)} = 0)"
                )
    J = np.empty((len(cert.coordinates), len(xi)))
    for i, phi in enumerate(cert.coordinates):
        for j, s in enumerate(xi):
            J[i, j] = number(sp.diff(phi, s)).real
    if system.manifolds:  # DΦ on the tangent space: DΦ·T(ξ)
        from ..model.manifold import StateSpace

        J = J @ StateSpace(xi, system.manifolds).tangent(np.array(op, dtype=float))
    sigma = np.linalg.svd(J, compute_uv=False) if np.isfinite(J).all() else np.array([math.nan])
    if not np.isfinite(sigma).all() or sigma.min() <= 1e-13 * sigma.max():
        raise ConfigError(
            f"{where} is on the chart boundary: DΦ is singular there (det DΦ = 0; singular values "
            f"{', '.join(f'{c:.3g}' for c in sigma)})"
        )


def _factors(d: sp.Expr) -> list[sp.Expr]:
    """The irreducible factors of a denominator (its multiplicative terms where it is not
    a polynomial), without multiplicities."""
    if d.is_number:
        return []
    try:
        return [f for f, _ in sp.factor_list(d)[1]]
    except (sp.PolynomialError, sp.GeneratorsNeeded, NotImplementedError, TypeError, ValueError):
        return [t.as_base_exp()[0] for t in sp.Mul.make_args(d)]
