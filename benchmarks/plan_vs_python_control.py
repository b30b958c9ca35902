"""The kinematic car's lane change planned by flatdisc (discrete) and by python-control (continuous).

python-control's ``examples/kincar-flatsys.py`` (wheelbase b = 3 m) plans the lane change
x0 = (0, −2, 0), u0 = (10, 0) → xf = (100, 2, 0), uf = (10, 0) in Tf = 10 s with
``control.flatsys.point_to_point(vehicle_flat, Tf, x0, u0, xf, uf, basis=PolyFamily(6))``:
in each flat output (the rear axle's x, y) the unique quintic meeting position, velocity
and acceleration at both ends (its forward map assumes constant speed and δ = 0 there,
so the accelerations are zero).

flatdisc plans the same boundary problem on the discrete model ξ⁺ = F_h(ξ, v) of
``examples/kincar.toml`` (ξ = (x, y, θ, speed), v = the flat outputs' second derivatives):
start ξ = (0, −2, 0, 10), goal (100, 2, 0, 10), v[0] = v[N] = 0, Chebyshev polynomials
in k with 6 coefficients per flat output, N = Tf/h, for the exact map and α = 0.

Per h it prints:

- the distance between the discrete plan and the continuous one sampled at t = kh:
  max_k ‖(x, y)[k] − (x, y)(kh)‖₂ (position), max_k ‖(x, y, θ)[k] − (x, y, θ)(kh)‖∞
  (state) and max_{k<N} |u_j[k] − u_j(kh)| for the speed and the steering angle, with
  the observed order log2(e(2h)/e(h)); and the position error against the continuous
  plan with its lateral motion delayed by d, (x(kh), y(kh − d)), d = h/2 for the exact
  map and h for α = 0 (v[0] = v[N] = 0 fix η[0..2] and η[N..N+2], centred one sample
  after each end; η = x − (h/2)ẋ for the exact map, η = x for α = 0);
- the end-point error ‖(x, y, θ)(Tf) − xf‖₂ and the largest deviation from the planner's
  own states, max_k ‖(x, y, θ)(kh) − planned‖∞, when each plan's inputs are applied to
  the plant x' = f(x, u) by zero-order hold (flatdisc: u[k]; python-control: u(kh) held
  over [kh, (k+1)h)), with solve_ivp (RK45, rtol 1e-10, atol 1e-12; flatdisc's ``Plant``);
  once, python-control's continuous u(t) applied exactly (the continuous reference);
- median wall times: flatdisc's ``discretize`` (the model build) and ``plan``,
  python-control's ``point_to_point`` (and its ``eval`` at the N + 1 sample times), and the
  ratio flatdisc plan / python-control point_to_point, all measured in this run.

    python benchmarks/plan_vs_python_control.py            # the Markdown table on stdout
    python benchmarks/plan_vs_python_control.py --repeats 21

Progress lines go to stderr.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import control
import control.flatsys as fs
import numpy as np
import scipy
from scipy.integrate import solve_ivp

import flatdisc
from flatdisc.examples_path import bundled_example
from flatdisc.planning.plan import plan
from flatdisc.simulation.plant import Plant

STEPS = (0.1, 0.05, 0.025, 0.0125)
X0, U0 = [0.0, -2.0, 0.0], [10.0, 0.0]
XF, UF = [100.0, 2.0, 0.0], [10.0, 0.0]
TF = 10.0
RTOL, ATOL = 1e-10, 1e-12

_T0 = time.perf_counter()


def progress(message: str) -> None:
    print(f"[plan_vs_python_control {time.perf_counter() - _T0:5.1f} s] {message}", file=sys.stderr, flush=True)


# --- python-control's examples/kincar-flatsys.py, as published -----------------------------


def vehicle_flat_forward(x, u, params={}):  # noqa: B006 - python-control's signature
    """The flat flag [(x, ẋ, ẍ), (y, ẏ, ÿ)] of state x = (x, y, θ), input u = (v, δ) (v̇ = 0)."""
    b = params.get("wheelbase", 3.0)
    zflag = [np.zeros(3), np.zeros(3)]
    zflag[0][0] = x[0]
    zflag[1][0] = x[1]
    zflag[0][1] = u[0] * np.cos(x[2])  # dx/dt
    zflag[1][1] = u[0] * np.sin(x[2])  # dy/dt
    thdot = (u[0] / b) * np.tan(u[1])
    zflag[0][2] = -u[0] * thdot * np.sin(x[2])  # second derivatives with dv/dt = 0
    zflag[1][2] = u[0] * thdot * np.cos(x[2])
    return zflag


def vehicle_flat_reverse(zflag, params={}):  # noqa: B006 - python-control's signature
    """State (x, y, θ) and input (v, δ) from the flat flag."""
    b = params.get("wheelbase", 3.0)
    x = np.zeros(3)
    u = np.zeros(2)
    x[0] = zflag[0][0]
    x[1] = zflag[1][0]
    x[2] = np.arctan2(zflag[1][1], zflag[0][1])  # tan(theta) = ydot/xdot
    u[0] = zflag[0][1] * np.cos(x[2]) + zflag[1][1] * np.sin(x[2])
    thdot_v = zflag[1][2] * np.cos(x[2]) - zflag[0][2] * np.sin(x[2])
    u[1] = np.arctan2(thdot_v, u[0] ** 2 / b)
    return x, u


def vehicle_update(t, x, u, params):
    """x' = (v cos θ, v sin θ, (v/b) tan δ)."""
    b = params.get("wheelbase", 3.0)
    return np.array([np.cos(x[2]) * u[0], np.sin(x[2]) * u[0], (u[0] / b) * np.tan(u[1])])


def vehicle_flat() -> fs.FlatSystem:
    return fs.FlatSystem(
        vehicle_flat_forward,
        vehicle_flat_reverse,
        vehicle_update,
        inputs=("v", "delta"),
        outputs=("x", "y"),
        states=("x", "y", "theta"),
    )


# --- measurements ----------------------------------------------------------------------------


def median_seconds(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    """Median wall time of ``repeats`` calls of fn (after one untimed warm-up call) and its last result."""
    out = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def zoh(plant: Plant, x0: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """x(kh), k = 0..N, of x' = f(x, u[k]) on [kh, (k+1)h], k = 0..N−1: (N+1, n)."""
    x = [np.asarray(x0, dtype=float)]
    for k in range(len(u)):
        x.append(plant.advance(x[-1], u[k], k * h, (k + 1) * h))
    return np.array(x)


def continuous_end(traj) -> np.ndarray:
    """x(Tf) of x' = f(x, u(t)) with python-control's continuous u(t) (traj.eval), solve_ivp."""

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        _, u = traj.eval([t])
        return vehicle_update(t, x, u[:, 0], {})

    sol = solve_ivp(rhs, (0.0, TF), X0, method="RK45", rtol=RTOL, atol=ATOL)
    if sol.status != 0:
        raise RuntimeError(f"continuous reference: {sol.message}")
    return sol.y[:, -1]


@dataclass
class Row:
    """One (map, h): distances to the continuous plan, open loops on the plant, times (s)."""

    scheme: str
    h: float
    steps: int
    delay: float
    pos: float
    pos_delayed: float
    state: float
    speed: float
    steer: float
    end_fd: float
    dev_fd: float
    end_pc: float
    dev_pc: float
    build: float
    plan: float
    pc_eval: float
    residual: float


def order(prev: float | None, cur: float) -> str:
    """log2 of the ratio of successive errors (h halves)."""
    if prev is None or not (prev > 0 and cur > 0):
        return "—"
    return f"{math.log2(prev / cur):.2f}"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (
        f"{cpu}, {cores} cores; Python {platform.python_version()}, NumPy {np.__version__}, "
        f"SciPy {scipy.__version__}, python-control {control.__version__}, flatdisc {flatdisc.__version__}"
    )


def measure(reps: int) -> tuple[list[Row], dict[str, float]]:
    """Every row of the tables, and the h-independent numbers (python-control's time, the
    continuous reference's end-point error, flatdisc's load + verify)."""
    progress("python-control: point_to_point(PolyFamily(6))")
    sys_pc = vehicle_flat()
    basis = fs.PolyFamily(6)
    t_p2p, traj = median_seconds(lambda: fs.point_to_point(sys_pc, TF, X0, U0, XF, UF, basis=basis), 5 * reps)
    progress("python-control: continuous u(t) applied exactly (solve_ivp)")
    end_cont = float(np.linalg.norm(continuous_end(traj) - np.asarray(XF)))

    progress("flatdisc: load and verify examples/kincar.toml")
    t0 = time.perf_counter()
    problem = flatdisc.load(bundled_example("kincar"))
    vc = flatdisc.verify(problem.system, problem.certificate)
    t_verify = time.perf_counter() - t0
    plant = Plant(problem.system, method="RK45", rtol=RTOL, atol=ATOL)
    start, goal = [*X0, U0[0]], [*XF, UF[0]]  # ξ = (x, y, θ, speed)
    xf = np.asarray(XF)

    rows: list[Row] = []
    # d: the delay of the discrete lateral motion behind the continuous one. v[0] = 0 and
    # v[N] = 0 fix η[0..2] and η[N..N+2]: boundary values centred on k = 1 and k = N + 1; the
    # flat output is η = x for α = 0 (d = h) and η = x − (h/2)ẋ for the exact map (d = h/2)
    for scheme, dmap, delay in (("exact", flatdisc.Exact(), 0.5), ("α = 0", flatdisc.Alpha(0.0), 1.0)):
        for h in STEPS:
            N = round(TF / h)
            progress(f"flatdisc {scheme}, h = {h:g}: discretize, plan ({N} steps), open loops")
            t_build, model = median_seconds(
                lambda dmap=dmap, h=h: flatdisc.discretize(vc, dmap, h, operating_point=start), max(3, reps // 3)
            )
            t_plan, p = median_seconds(
                lambda model=model, N=N: plan(
                    model,
                    start,
                    goal,
                    N,
                    start_input=[0.0, 0.0],
                    goal_input=[0.0, 0.0],
                    basis="polynomial",
                    coefficients=6,
                ),
                reps,
            )
            t_eval, (xd, ud) = median_seconds(lambda p=p: traj.eval(p.t), reps)
            # the lateral motion delayed by d: y(kh − d) (the polynomial continued before t = 0: O(h³))
            ys = traj.eval(p.t - delay * h)[0][1]
            dx = p.x - xd.T  # (N+1, 3): x, y, θ at t = kh
            du = np.abs(p.u - ud[:, :N].T)  # (N, 2): speed, steering
            ol_fd = zoh(plant, p.x[0], p.u, h)
            ol_pc = zoh(plant, xd[:, 0], ud[:, :N].T, h)
            rows.append(
                Row(
                    scheme=scheme,
                    h=h,
                    steps=N,
                    delay=delay,
                    pos=float(np.linalg.norm(dx[:, :2], axis=1).max()),
                    pos_delayed=float(np.hypot(dx[:, 0], p.x[:, 1] - ys).max()),
                    state=float(np.abs(dx).max()),
                    speed=float(du[:, 0].max()),
                    steer=float(du[:, 1].max()),
                    end_fd=float(np.linalg.norm(ol_fd[-1] - xf)),
                    dev_fd=float(np.abs(ol_fd - p.x).max()),
                    end_pc=float(np.linalg.norm(ol_pc[-1] - xf)),
                    dev_pc=float(np.abs(ol_pc - xd.T).max()),
                    build=t_build,
                    plan=t_plan,
                    pc_eval=t_eval,
                    residual=p.residual_max,
                )
            )
    return rows, {"p2p": t_p2p, "continuous_end": end_cont, "verify": t_verify}


def table(header: list[str], lines: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cells) + " |" for cells in lines]
    return "\n".join(out)


def report(rows: list[Row], once: dict[str, float], reps: int) -> str:
    """The Markdown tables and their notes."""
    prev: dict[str, Row] = {}
    acc, ol = [], []
    cells: dict[tuple[str, float], dict[str, str]] = {}
    for r in rows:
        q = prev.get(r.scheme)

        def cell(attr: str, r: Row = r, q: Row | None = q) -> str:
            return f"{getattr(r, attr):.2e} ({order(None if q is None else getattr(q, attr), getattr(r, attr))})"

        delay = "h/2" if r.delay == 0.5 else "h"
        acc.append(
            [r.scheme, f"{r.h:g}", str(r.steps), cell("pos"), cell("state"), cell("speed"), cell("steer")]
            + [f"{cell('pos_delayed')}, {delay}"]
        )
        cells[(r.scheme, r.h)] = {a: cell(a) for a in ("end_fd", "dev_fd", "end_pc", "dev_pc")}
        prev[r.scheme] = r
    by_h: dict[float, dict[str, Row]] = {}
    for r in rows:
        by_h.setdefault(r.h, {})[r.scheme] = r
    for h in by_h:
        e, a = cells[("exact", h)], cells[("α = 0", h)]
        ol.append([f"{h:g}", e["end_fd"], a["end_fd"], e["dev_fd"], a["dev_fd"], e["end_pc"], e["dev_pc"]])
    p2p = once["p2p"]
    timing = []
    for h, d in by_h.items():
        e, a = d["exact"], d["α = 0"]
        timing.append(
            [f"{h:g}", str(e.steps)]
            + [f"{x * 1e3:.1f}" for x in (e.build, e.plan, a.build, a.plan, p2p, e.pc_eval)]
            + [f"{e.plan / p2p:.1f}", f"{e.plan / (p2p + e.pc_eval):.2f}"]
        )
    parts = [
        f"Kinematic car lane change (0, −2) → (100, 2) in {TF:g} s at 10 m/s, polynomial basis with 6 "
        f"coefficients; `python benchmarks/plan_vs_python_control.py` on {machine()}.",
        "",
        "Distance between flatdisc's discrete plan and python-control's continuous plan at t = kh "
        "(max over k; in parentheses the observed order log2 e(2h)/e(h)); last column: the position error "
        "against the continuous plan with its lateral motion delayed by d, (x(kh), y(kh − d)):",
        "",
        table(
            [
                "flatdisc map",
                "h [s]",
                "N",
                "position [m]",
                "state (x, y, θ) [m, rad]",
                "speed [m/s]",
                "steering [rad]",
                "position vs (x(kh), y(kh − d)) [m], d",
            ],
            acc,
        ),
        "",
        "Open loop on the plant x' = f(x, u) (solve_ivp RK45, rtol 1e-10): each plan's inputs by zero-order "
        "hold from its start, the end-point error ‖(x, y, θ)(Tf) − xf‖₂ and the largest deviation "
        "max_k ‖(x, y, θ)(kh) − planned‖∞ from the planner's own states:",
        "",
        table(
            [
                "h [s]",
                "flatdisc u[k], exact: end-point error",
                "flatdisc u[k], α = 0: end-point error",
                "flatdisc u[k], exact: max deviation",
                "flatdisc u[k], α = 0: max deviation",
                "python-control u(kh): end-point error",
                "python-control u(kh): max deviation",
            ],
            ol,
        ),
        "",
        f"python-control's continuous u(t) applied exactly (the continuous reference): end-point error "
        f"{once['continuous_end']:.1e}.",
        "",
        f"Wall time [ms], medians of {reps} runs (flatdisc's build, `discretize`: of {max(3, reps // 3)}; "
        f"python-control's `point_to_point`: of {5 * reps}); the continuous plan does not depend on h, its "
        "`eval` at the N + 1 sample times does:",
        "",
        table(
            [
                "h [s]",
                "N",
                "flatdisc build, exact",
                "flatdisc plan, exact",
                "flatdisc build, α = 0",
                "flatdisc plan, α = 0",
                "python-control point_to_point",
                "python-control eval at kh",
                "plan / point_to_point",
                "plan / (point_to_point + eval)",
            ],
            timing,
        ),
        "",
        f"flatdisc's load + verify of examples/kincar.toml (once, before any h): {once['verify']:.2f} s. "
        f"Largest F_h residual max_k ‖F_h(ξ[k], v[k]) − ξ[k+1]‖/(1 + ‖ξ[k+1]‖) of the plans: "
        f"{max(r.residual for r in rows):.1e}.",
    ]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=11, help="timed repetitions per measurement (median)")
    args = ap.parse_args(argv)
    reps = max(1, args.repeats)
    rows, once = measure(reps)
    print(report(rows, once, reps))
    progress("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
