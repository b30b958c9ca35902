"""Every scheme of every shipped catalog system gets the verdict the theory predicts:
the lifted scheme is flat and static feedback linearizable, RK4 of a nonlinear flat
system is not, Euler only where the catalog says so."""

from __future__ import annotations

import pytest

import flatdisc as fd
from flatdisc.analysis import discretize_problem, forward_flatness
from flatdisc.cli import bundled_example

# (example, scheme, system) → (flat, static feedback linearizable)
EXPECTED = {
    ("seed", "flat", None): (True, True),
    ("seed", "euler", "extended"): (False, False),
    ("seed", "euler", "original"): (False, False),
    ("seed", "rk4", "extended"): (False, False),
    ("seed", "rk4", "original"): (False, False),
    ("diwold", "flat", None): (True, True),
    ("diwold", "euler", "original"): (False, False),
    ("diwold", "rk4", "original"): (False, False),
    ("unicycle", "flat", None): (True, True),
    ("unicycle", "euler", "original"): (True, False),  # CATALOG §3
    ("unicycle", "euler", "extended"): (True, True),
    ("unicycle", "rk4", "original"): (False, False),
    ("unicycle", "rk4", "extended"): (False, False),
    ("pvtol", "flat", None): (True, True),
    ("pvtol", "euler", "extended"): (False, False),
    ("pvtol", "euler", "original"): (False, False),
    ("pvtol", "rk4", "original"): (False, False),
}

_problems: dict[str, fd.Problem] = {}


def problem(name: str) -> fd.Problem:
    if name not in _problems:
        _problems[name] = fd.load(bundled_example(name))
    return _problems[name]


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(EXPECTED, key=str), ids=lambda c: "-".join(str(p) for p in c if p))
def test_catalog_verdicts(case):
    name, scheme, system = case
    p = problem(name)
    test = forward_flatness(discretize_problem(p, scheme, system=system))
    assert (test.flat, test.static_feedback_linearizable) == EXPECTED[case]
    n = len(p.system.states) + (
        len(p.certificate.compensator_states) if scheme == "flat" or system == "extended" else 0
    )
    if test.flat:
        assert test.dimensions[-1] == n
    else:
        assert test.dimensions[-1] < n
