"""Cases that already pass: the corpus's first entries (from tests/test_robustness.py's kinds)."""

from __future__ import annotations

import pytest

from .corpus import Case, check

CASES = [
    Case("version-subprocess", ["--version"], 0, timeout=60),
    Case("cli-integer-as-float", ["sweep", "{config}", "--samples", "1e1", "--out", "{out}"], 0, outputs=True),
    Case(
        "cli-integer-not-integral",
        ["sweep", "{config}", "--samples", "1.5", "--out", "{out}"],
        2,
        "expected an integer",
    ),
    Case(
        "typo-section",
        ["run", "{config}", "--out", "{out}"],
        2,
        "controler: unknown section",
        replace=[("[controller]", "[controler]")],
    ),
    Case("log0-dynamics", ["check", "{config}"], 2, "not finite", replace=[('"x3 + x4*u2"', '"log(0)*x3 + x4*u2"')]),
    Case(
        "dunder-name",
        ["check", "{config}"],
        2,
        "not a valid symbol name",
        replace=[('states = ["x1", "x2", "x3", "x4"]', 'states = ["x1", "x2", "x3", "__class__"]')],
    ),
    Case(
        "plan-missing-table",
        ["plan", "{config}", "--out", "{out}"],
        2,
        "needs exactly one of steps and horizon",
        replace=[("horizon = 5.0\ncost", "cost")],
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_case(case, tmp_path):
    check(case, tmp_path)
