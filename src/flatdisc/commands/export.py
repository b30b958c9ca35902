"""`flatdisc export [CONFIG] --lang c [--out DIR] [--inverse auto|closed-form|newton] [--allow-unstable]`."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..certificate.verify import verify
from ..config import load
from ..control.gain import closed_loop_eigenvalues, require_schur, tracking_gain
from ..errors import ConfigError
from ..examples_path import bundled_example
from ..export.c import write_c
from ..maps.names import scheme_name
from ..scheme.lifted import discretize
from .options import output_folder


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write the discrete model (step, phi, feedback, controller) as C99 code",
        description=(
            "Write flatdisc_model.h and flatdisc_model.c (C99, only <math.h>): flatdisc_step, flatdisc_phi, "
            "flatdisc_phi_inverse, flatdisc_feedback, flatdisc_flat_outputs, flatdisc_control (when the config "
            "has a [controller]), flatdisc_strerror, and the dimensions as macros. Functions that can leave the "
            "chart return a nonzero FLATDISC_ERR_* code and leave their output untouched."
        ),
    )
    p.add_argument("config", type=Path, nargs="?", default=None, help="config file (default: the bundled seed example)")
    p.add_argument("--lang", choices=("c",), required=True, help="target language (c: C99)")
    p.add_argument(
        "--out", type=output_folder, default="flatdisc-export", help="output folder (default: ./flatdisc-export)"
    )
    p.add_argument(
        "--inverse",
        choices=("auto", "closed-form", "newton"),
        default="auto",
        help="inverse of phi in the generated step (default auto: closed form where SymPy finds one)",
    )
    p.add_argument(
        "--allow-unstable", action="store_true", help="export a gain even if A_h + B_h K is not Schur stable"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = args.config if args.config is not None else bundled_example("seed")
    problem = load(config)
    model, K = build(problem, inverse=args.inverse, allow_unstable=args.allow_unstable)
    paths = write_c(model, args.out, K=K, title=problem.name)
    control = "with the tracking gain K" if K is not None else "without a controller ([controller] absent)"
    print(
        f"{problem.name}: C99 model, {scheme_name(model.map)} on the linear side, h = {model.h} s, inverse {model.inverse.method}, {control}\n"
        f"  FLATDISC_NXI = {model.n_xi}, FLATDISC_NV = {model.n_v}, FLATDISC_NU = {model.n_u}\n"
        f"  wrote {', '.join(str(p) for p in paths)}  (compile: cc -std=c99 -O2 -c flatdisc_model.c; link -lm)"
    )
    return 0


def build(problem, *, inverse: str = "auto", allow_unstable: bool = False):
    """(model, K or None) for a problem: verify, discretize on the branch through the
    operating point (or the initial state), and the gain when a [controller] is given."""

    vc = verify(problem.system, problem.certificate)
    point = problem.system.operating_point
    if point is None and problem.simulation is not None:
        point = tuple(problem.simulation.initial_state) + tuple(problem.simulation.initial_compensator)
    try:
        model = discretize(vc, problem.map, problem.h, operating_point=point, inverse=inverse)
    except ValueError as exc:
        raise ConfigError(f"{problem.source}: {exc}") from None
    K = None
    if problem.controller is not None:
        K = tracking_gain(problem.controller, model.linear.A_h, model.linear.B_h)
        require_schur(closed_loop_eigenvalues(model.linear.A_h, model.linear.B_h, K), allow_unstable=allow_unstable)
    return model, K
