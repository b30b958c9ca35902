"""``flatdisc.derive``: a certificate from the flat outputs alone (the Python side of
`flatdisc derive`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sympy as sp

from ..certificate.chart_boundary import shown_boundary
from ..certificate.derive import Derivation
from ..certificate.derive import derive as derive_certificate
from ..certificate.verify import VerifiedCertificate, verify
from ..config import Problem, read_toml
from ..errors import ConfigError
from ..io.progress import StderrProgress
from ..model.display import shown_text
from ..model.expressions import parse_expression
from ._common import Config, as_problem, head


@dataclass(repr=False)
class DeriveResult:
    """A certificate derived by the dynamic extension algorithm from the flat outputs φ(x)
    and verified: compensator y' = g, feedback u = ψ, coordinates z = Φ (see
    :mod:`flatdisc.certificate.derive`). ``linearization`` is the derived [linearization]
    table (plain SymPy text, what ``--write`` puts into a config); ``to_dict()`` is
    `flatdisc derive --json` (numeric parameters substituted in the printed expressions)."""

    problem: Problem
    derivation: Derivation
    flat_outputs: tuple[sp.Expr, ...]

    @property
    def name(self) -> str:
        return self.problem.name

    @property
    def certificate(self) -> VerifiedCertificate:
        return self.derivation.certificate

    @property
    def chains(self) -> tuple[int, ...]:
        return self.derivation.chains

    @property
    def linearization(self) -> dict[str, list[str]]:
        c = self.certificate.certificate
        return {
            "compensator_states": [str(s) for s in c.compensator_states],
            "new_inputs": [str(s) for s in c.new_inputs],
            "compensator_dynamics": [sp.sstr(e) for e in c.compensator_dynamics],
            "feedback": [sp.sstr(e) for e in c.feedback],
            "coordinates": [sp.sstr(e) for e in c.coordinates],
        }

    def to_dict(self) -> dict[str, Any]:
        d, vc = self.derivation, self.certificate
        c = vc.certificate
        params = self.problem.system.parameters  # printed with the numeric parameter values substituted
        boundary, boundary_notes = shown_boundary(vc.chart_boundary, params)
        return {
            "name": self.problem.name,
            "verified": True,
            "flat_outputs": [shown_text(e, params) for e in self.flat_outputs],
            **self.linearization,
            "compensator_dynamics": [shown_text(e, params) for e in c.compensator_dynamics],
            "feedback": [shown_text(e, params) for e in c.feedback],
            "coordinates": [shown_text(e, params) for e in c.coordinates],
            "chains": list(d.chains),
            "prolongations": d.prolongations,
            "chart_boundary": list(boundary),
            "chart_boundary_notes": list(boundary_notes),
            "steps": list(d.steps),
        }

    def _repr_latex_(self) -> str:
        return self.certificate._repr_latex_()

    def __repr__(self) -> str:
        r = self.to_dict()
        return head(
            "DeriveResult",
            r["name"],
            f"certificate derived from flat outputs ({', '.join(r['flat_outputs'])}) and verified",
            f"chains {tuple(r['chains'])}, compensator states: {', '.join(r['compensator_states']) or 'none'}",
        )


def derive(config: Config, *, progress: Callable[[str], None] | bool = True) -> DeriveResult:
    """Derive compensator, feedback and coordinates from the flat outputs of ``config`` (a
    path or a :class:`Problem`): its ``flat_outputs = [...]``, or, for a config with a full
    certificate, the flat outputs that certificate verifies (a cross-check; they must be
    functions of x). Raises :class:`~flatdisc.errors.FlatnessError` when the algorithm
    refuses (singular decoupling matrix after n prolongations, chains not adding up to
    n + r), :class:`~flatdisc.errors.ConfigError` for flat outputs that depend on u."""
    problem = as_problem(config)
    system = problem.system
    if problem.derived:
        path = Path(problem.source) if not isinstance(config, (str, Path)) else Path(config)
        raw, _ = read_toml(path)
        phi_source = list(raw["linearization"]["flat_outputs"])
    else:
        # a full certificate: derive again from its flat outputs, as a cross-check
        flat = verify(system, problem.certificate).flat_outputs
        if any(e.free_symbols & set(problem.certificate.compensator_states) for e in flat):
            raise ConfigError(
                f"{problem.source}: its flat outputs depend on compensator states; give flat outputs of x"
            )
        phi_source = [sp.sstr(e) for e in flat]
    syms = {s.name: s for s in (*system.states, *system.inputs, *system.parameters)}
    phi = tuple(parse_expression(t, syms, where=f"{problem.source}: flat_outputs") for t in phi_source)
    if callable(progress):
        say = progress
    else:
        say = StderrProgress() if progress else StderrProgress(delay=float("inf"))
    d = derive_certificate(system, phi, progress=say)  # cached: the load above derived it already
    return DeriveResult(problem, d, phi)
