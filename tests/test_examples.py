"""Every shipped example verifies, stays in its chart and tracks its reference."""

from __future__ import annotations

import pytest

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.studies.experiment import run_experiment, summary

EXPECTED = {
    "seed": (3, 2),
    "seed_flat_outputs": (3, 2),
    "diwold": (2,),
    "unicycle": (2, 2),
    "pvtol": (4, 4),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_tracks(name):
    problem = fd.load(bundled_example(name))
    exp = run_experiment(problem, progress=False)
    assert exp.certificate.kappa == EXPECTED[name]
    s = summary(exp)
    assert s["complete"], s.get("error")
    assert s["flatness_residual_max"] <= 1e-10
    assert s["spectral_radius"] < 1
    # converged: the final tracking error is a small fraction of the reference's own size
    assert max(s["tracking_error_final"]) < 1e-2
