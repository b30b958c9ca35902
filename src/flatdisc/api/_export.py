"""``flatdisc.export_code``: C99 code of the discrete model (the Python side of `flatdisc export`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..certificate.verify import verify
from ..config import Problem
from ..control.gain import closed_loop_eigenvalues, require_schur, tracking_gain
from ..errors import ConfigError
from ..export.c import C_FILES, c_sources
from ..io.files import write_files
from ..io.progress import StderrProgress
from ..maps.names import scheme_name
from ..scheme.lifted import DiscreteModel, discretize
from ._common import Config, as_problem, head

LANGUAGES = ("c",)
INVERSES = ("auto", "closed-form", "newton")


@dataclass(repr=False)
class ExportResult:
    """The generated sources of the discrete model (``files``: file name → text):
    ``flatdisc_model.h`` and ``flatdisc_model.c`` with F_h, Φ, DΦ, Φ⁻¹, ψ, the flat outputs
    and (with a [controller]) the tracking law v = v* + K(z − z*). On a manifold ξ has
    n_xi ambient entries and z = Φ(ξ) n_z < n_xi (FLATDISC_NXI, FLATDISC_NZ).
    ``write(out_dir)`` writes them; ``to_dict()`` names what was generated."""

    problem: Problem
    model: DiscreteModel
    K: np.ndarray | None
    files: dict[str, str]
    lang: str = "c"

    def to_dict(self) -> dict[str, Any]:
        m = self.model
        return {
            "name": self.problem.name,
            "lang": self.lang,
            "scheme": scheme_name(m.map),
            "h": m.h,
            "inverse": m.inverse.method,
            "controller": self.K is not None,
            "n_xi": m.n_xi,
            "n_z": m.n_z,
            "n_v": m.n_v,
            "n_u": m.n_u,
            "files": list(self.files),
        }

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write the sources into ``out_dir`` (each atomically); their paths."""
        return write_files(Path(out_dir), {name: self.files[name] for name in C_FILES})

    def text(self, out_dir: str | Path) -> str:
        """The lines `flatdisc export` prints after writing into ``out_dir``."""
        m = self.model
        paths = [Path(out_dir) / name for name in C_FILES]
        control = "with the tracking gain K" if self.K is not None else "without a controller ([controller] absent)"
        return (
            f"{self.problem.name}: C99 model, {scheme_name(m.map)} on the linear side, h = {m.h} s, inverse {m.inverse.method}, {control}\n"
            f"  FLATDISC_NXI = {m.n_xi}, FLATDISC_NZ = {m.n_z}, FLATDISC_NV = {m.n_v}, FLATDISC_NU = {m.n_u}\n"
            f"  wrote {', '.join(str(p) for p in paths)}  (compile: cc -std=c99 -O2 -c flatdisc_model.c; link -lm)"
        )

    def __repr__(self) -> str:
        d = self.to_dict()
        return head(
            "ExportResult",
            d["name"],
            f"C99 model: {d['scheme']}, h = {d['h']} s, inverse {d['inverse']}"
            + (", with the tracking gain K" if d["controller"] else ""),
            "files: " + ", ".join(f"{n} ({self.files[n].count(chr(10)) + 1} lines)" for n in self.files),
        )


def build(
    problem: Problem, *, inverse: str = "auto", allow_unstable: bool = False, progress=None
) -> tuple[DiscreteModel, np.ndarray | None]:
    """(model, K or None) for a problem: verify, discretize on the branch through the
    operating point (or the initial state), and the gain when a [controller] is given
    (refused with an UnstableGainError when A_h + B_h K is not Schur stable)."""
    vc = verify(problem.system, problem.certificate, progress=progress)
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


def export_code(
    config: Config | None = None,
    *,
    lang: str = "c",
    inverse: str = "auto",
    allow_unstable: bool = False,
    progress: bool = True,
) -> ExportResult:
    """Generate C99 code of the discrete model of ``config`` (a path, a :class:`Problem`,
    None: the bundled seed example). ``inverse``: "auto" (closed-form Φ⁻¹ where SymPy
    finds one, else Newton), "closed-form" or "newton". ``progress``: stage lines on stderr
    once it has taken 2 s (a large model takes seconds to verify and to generate)."""
    if lang not in LANGUAGES:
        raise ConfigError(f"lang must be one of {', '.join(LANGUAGES)}, got {lang!r}")
    if inverse not in INVERSES:
        raise ConfigError(f"inverse must be one of {', '.join(INVERSES)}, got {inverse!r}")
    problem = as_problem(config, default_seed=True)
    with StderrProgress("export", delay=2.0 if progress else float("inf")) as say:
        model, K = build(problem, inverse=inverse, allow_unstable=allow_unstable, progress=say)
        say("generating the C99 sources")
        files = c_sources(model, K=K, title=problem.name)
    return ExportResult(problem, model, K, {name: files[name] for name in C_FILES}, lang)
