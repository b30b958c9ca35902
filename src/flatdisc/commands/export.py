"""`flatdisc export [CONFIG] --lang c [--out DIR] [--inverse auto|closed-form|newton] [--allow-unstable]`."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import api
from ..examples_path import bundled_example
from .options import output_folder

__all__ = ["register", "run"]  # and ``build`` (the exporter's, on first use)


def __getattr__(name: str):
    if name == "build":  # the exporter's build step, imported when used (not at start-up)
        from ..api._export import build

        return build
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write the discrete model (step, phi, feedback, controller) as C99 code",
        description=(
            "Write flatdisc_model.h and flatdisc_model.c (C99, only <math.h>): flatdisc_step, flatdisc_phi, "
            "flatdisc_phi_inverse, flatdisc_feedback, flatdisc_flat_outputs, flatdisc_control (when the config "
            "has a [controller]), flatdisc_strerror, and the dimensions as macros. Functions that can leave the "
            "chart return a nonzero FLATDISC_ERR_* code and leave their output untouched. For states on a manifold "
            "(SO(3), spheres) xi holds FLATDISC_NXI ambient coordinates and z = phi(xi) the FLATDISC_NZ coordinates "
            "of the manifold; the step stays on it to rounding."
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
    result = api.export_code(config, lang=args.lang, inverse=args.inverse, allow_unstable=args.allow_unstable)
    result.write(args.out)
    print(result.text(args.out))
    return 0
