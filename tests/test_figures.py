"""The figures are drawn without pyplot and without switching the caller's backend."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = r"""
import sys
from types import SimpleNamespace

import matplotlib
import numpy as np

matplotlib.use("svg")  # the caller's choice, which the library must leave alone
from flatdisc.figures.comparison import convergence_png, tracking_png

h = np.array([0.1, 0.05, 0.025])
png = convergence_png([("first order", list(zip(h, h))), ("second order", list(zip(h, h**2)))], "t")
t = np.linspace(0.0, 1.0, 11)
run = SimpleNamespace(t=t, flat_plant=np.c_[np.exp(-t)], flat_ref=np.zeros((11, 1)))
png2 = tracking_png([("a", run), ("missing", None)], ["y"], "t")
assert png[:8] == png2[:8] == b"\x89PNG\r\n\x1a\n"
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
print("ok")
"""


def test_figures_leave_backend_and_pyplot_alone():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
