"""The README's Python example is a doctest that passes, and its commands match CI."""

from __future__ import annotations

import doctest
import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_python_example_is_a_passing_doctest(monkeypatch):
    match = re.search(r"```python\n(.*?)```", README, re.S)
    block, line = match.group(1), README.count("\n", 0, match.start()) + 1
    test = doctest.DocTestParser().get_doctest(block, {}, "README.md[python]", str(ROOT / "README.md"), line)
    assert len(test.examples) >= 10  # every line of the block is an example (none skipped)
    monkeypatch.chdir(ROOT)
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert runner.failures == 0 and runner.tries == len(test.examples)


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = re.search(r"pip install '\.\[test\]' && (python -m pytest[^`\n]*)", README).group(1)
    assert test_cmd in ci and "pip install '.[test]'" in ci
    assert os.access(ROOT / ".ci" / "run", os.X_OK)
