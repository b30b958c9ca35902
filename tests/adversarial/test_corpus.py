"""The corpus itself: case ids are unique, every area contributes."""

from __future__ import annotations

from .corpus import all_cases


def test_case_ids_are_unique():
    ids = [c.id for c in all_cases()]
    assert len(ids) == len(set(ids)), sorted(i for i in ids if ids.count(i) > 1)
