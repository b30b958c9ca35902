"""``flatdisc.check``: verify a config's certificate (the Python side of `flatdisc check`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..certificate.verify import VerifiedCertificate, verify
from ..config import Problem
from ..studies.report import check_report, format_check
from ._common import Config, StatusLines, as_problem, head


@dataclass(repr=False)
class CheckResult:
    """A verified certificate, DΦ·F ≡ AΦ + Bv with (A, B) controllable, and the report of
    `flatdisc check` (``to_dict()``: the object ``flatdisc check --json`` prints).

    ``A_h``, ``B_h`` and ``L_h`` (the discrete flat output rows, η = L_h z) are those of the
    configured map and step, None where h or a parameter is symbolic."""

    problem: Problem
    certificate: VerifiedCertificate
    report: dict[str, Any]

    @property
    def name(self) -> str:
        return self.problem.name

    @property
    def kappa(self) -> tuple[int, ...]:
        """The Brunovsky chain lengths (controllability indices of (A, B))."""
        return self.certificate.kappa

    @property
    def flat_outputs(self):
        return self.certificate.flat_outputs

    @property
    def A_h(self) -> np.ndarray | None:
        return np.array(self.report["A_h"], dtype=float) if "A_h" in self.report else None

    @property
    def B_h(self) -> np.ndarray | None:
        return np.array(self.report["B_h"], dtype=float) if "B_h" in self.report else None

    def to_dict(self) -> dict[str, Any]:
        """The JSON-safe report (exactly `flatdisc check --json`)."""
        return self.report

    def text(self) -> str:
        """The text `flatdisc check` prints."""
        return format_check(self.report)

    def _repr_latex_(self) -> str:
        return self.certificate._repr_latex_()

    def __repr__(self) -> str:
        r = self.report
        return head(
            "CheckResult",
            r["name"],
            f"certificate verified ({r['verification']}); chains {tuple(r['controllability_indices'])}",
            "flat outputs: " + ", ".join(r["flat_outputs"]),
            "chart boundary: " + (", ".join(f"{b} = 0" for b in r["chart_boundary"]) or "none"),
            _manifold_head(r),
        )


def _manifold_head(report: dict[str, Any]) -> str:
    """The repr's line for a manifold model (nothing for the others)."""
    m = report.get("state_manifold")
    if m is None:
        return ""
    r = len(m["compensator_states"])
    return f"state manifold {m['product']}, dimension {m['dim']} (+ {r} compensator state{'' if r == 1 else 's'})"


def check(config: Config, *, progress: Callable[[str], None] | bool = True) -> CheckResult:
    """Load ``config`` (a path or a :class:`Problem`) and verify its certificate; raises
    :class:`~flatdisc.errors.FlatnessError` when DΦ·F − (AΦ + Bv) does not vanish or (A, B)
    is not controllable, :class:`~flatdisc.errors.ConfigError` for a bad file.

    ``progress``: True prints progress lines on stderr when it takes over 2 s, a callable
    receives them, False is silent."""
    say = _say(config, progress)
    problem = as_problem(config)
    say("loaded")
    vc = verify(problem.system, problem.certificate, progress=say)
    say(f"verified ({vc.method}); building the report")
    return CheckResult(problem, vc, check_report(problem, vc))


def _quiet(line: str) -> None:
    """No progress output."""


def _say(config: Config, progress: Callable[[str], None] | bool) -> Callable[[str], None]:
    if callable(progress):
        return progress
    if not progress:
        return _quiet
    label = config.name if isinstance(config, Problem) else Path(config).name
    return StatusLines(f"flatdisc check {label}")
