"""Difference-flatness verdicts of the compared schemes, from the same test as
``flatdisc analyze`` (:func:`flatdisc.analysis.forward_flatness` on the discretized system)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from ..analysis import discretize_problem, forward_flatness
from ..analysis.generic import numerical
from ..certificate.verify import VerifiedCertificate
from ..config import Problem
from .compare import SCHEMES


def scheme_verdicts(
    problem: Problem, vc: VerifiedCertificate, *, seed: int = 0, progress: Callable[[str], None] | None = None
) -> Callable[[str], tuple[bool | None, dict[str, Any]]]:
    """A function scheme name → (forward flat?, the test's certificate); None where the
    rank decisions stayed not clear-cut after the precision escalation (undecided)."""
    maps = {name: dmap for name, dmap, _ in SCHEMES}

    def verdict(name: str) -> tuple[bool | None, dict[str, Any]]:
        if maps[name] is not None:
            ds = discretize_problem(dataclasses.replace(problem, map=maps[name]), "flat", vc=vc)
        else:
            ds = discretize_problem(problem, name, system="extended", vc=vc)
        if progress is not None:
            progress(f"difference-flatness test of {name}")
        test = numerical(lambda: forward_flatness(ds, seed=seed, progress=progress), f"flatness test of {name}")
        return flatness_verdict(test)

    return verdict


def flatness_verdict(test: Any) -> tuple[bool | None, dict[str, Any]]:
    """(forward flat?, the test's certificate) of a forward-flatness test result; None
    where its rank decisions stayed not clear-cut (undecided)."""
    return (test.flat if test.clear_cut else None), {
        "static_feedback_linearizable": test.static_feedback_linearizable,
        "dimensions": list(test.dimensions),
        "seed": test.seed,
        "decision": "generic rank at a random rational point",
        "arithmetic": test.ranks["arithmetic"],
        "clear_cut": test.clear_cut,
        "notes": list(test.notes),
    }
