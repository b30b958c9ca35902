"""``flatdisc.analyze``: difference (forward) flatness of a discrete system (the Python
side of `flatdisc analyze`)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..analysis.report import analyze_file, analyze_original, analyze_problem, format_report
from ..config import Problem
from ..errors import ConfigError
from ..io.progress import StderrProgress
from ._common import Config, head


@dataclass(repr=False)
class AnalyzeResult:
    """The decision of the forward-flatness test (the dimensions of D_k reach n, or not)
    on x⁺ = f(x, u): a ``[discrete_system]`` as given, or a discretization (flat, euler,
    rk4) of a continuous config. ``to_dict()`` is `flatdisc analyze --json` (``seconds``:
    this call's wall time; the CLI records the whole process's)."""

    report: dict[str, Any]

    @property
    def name(self) -> str:
        return self.report["name"]

    @property
    def flat(self) -> bool:
        return bool(self.report["flat"])

    @property
    def verdict(self) -> str:
        """ "flat", "not flat" or "undecided"."""
        return self.report.get("verdict", "flat" if self.report["flat"] else "not flat")

    @property
    def verdicts(self) -> dict[str, str]:
        """Scheme → "flat", "not flat", "undecided" or "refused": every scheme of a model with
        manifold states analysed without ``scheme`` (``to_dict()["schemes"]``), else the one."""
        reps = self.report.get("schemes") or [self.report]
        return {
            r.get("scheme_name") or r["scheme"] or "as given": r.get("verdict", "flat" if r["flat"] else "not flat")
            for r in reps
        }

    @property
    def dimensions(self) -> list[int]:
        """dim D_k for k = 1, 2, … (flat iff they reach n)."""
        return list(self.report["dimensions"])

    def to_dict(self) -> dict[str, Any]:
        return self.report

    def text(self) -> str:
        """The text `flatdisc analyze` prints."""
        return format_report(self.report)

    def __repr__(self) -> str:
        r = self.report
        others = ""
        if r.get("schemes"):
            others = "; " + ", ".join(f"{k}: {v}" for k, v in self.verdicts.items())
        return head(
            "AnalyzeResult",
            r["name"],
            f"verdict: {self.verdict} ({r['scheme'] or 'the discrete system as given'}){others}",
            f"dim D_k: {r['dimensions']} (n = {r['test']['n']}); "
            + (
                "static feedback linearizable"
                if r["static_feedback_linearizable"]
                else "not static feedback linearizable"
            ),
        )


def analyze(
    config: Config,
    *,
    scheme: str | None = None,
    system: str | None = None,
    seed: int = 0,
    candidate: Sequence[str] | None = None,
    precision: int | None = None,
    progress: Callable[[str], None] | bool = True,
) -> AnalyzeResult:
    """Decide difference flatness of ``config``: a config file (continuous, or a
    ``[discrete_system]``) or a loaded :class:`Problem`. ``scheme``: "flat" (default),
    "euler" or "rk4" for a continuous config; for a model with manifold states also
    "lie-euler", and without ``scheme`` all four, each in a local chart of the manifold
    (Cayley / stereographic, centred at the operating point) where the scheme keeps it and
    in ambient coordinates where it leaves it (``to_dict()["schemes"]``); ``system``: "extended" (default for
    euler/rk4: ξ' = F(ξ, v)) or "original" (x' = f(x, u)); ``seed`` of the random points of
    the generic-rank decisions; ``candidate``: the components of a flat output to check;
    ``precision``: decimal digits (default adaptive). ``progress``: True prints stage
    lines on stderr after 2 s, a callable receives them, False is silent."""
    if isinstance(precision, int) and not 16 <= precision <= 200:
        raise ConfigError(f"precision must be from 16 to 200 digits, got {precision}")
    say = StderrProgress("analyze", delay=2.0 if progress is True else float("inf"))
    lines = progress if callable(progress) else say
    try:
        opts = {"seed": seed, "candidate": candidate, "precision": precision, "progress": lines}
        if isinstance(config, Problem):
            if config.system.manifolds:  # in a local chart (all schemes without ``scheme``)
                report = analyze_problem(config, scheme=scheme, system=system, **opts)
            elif system == "original" and scheme in ("euler", "rk4"):
                report = analyze_original(config, scheme=scheme, **opts)  # type: ignore[arg-type]
            else:
                report = analyze_problem(config, scheme=scheme or "flat", system=system, **opts)
        elif isinstance(config, (str, os.PathLike)):
            report = analyze_file(Path(config), scheme=scheme, system=system, **opts)
        else:
            raise ConfigError(f"expected a config path or a Problem, got {type(config).__name__}")
    finally:
        say.close()
    return AnalyzeResult(report)
