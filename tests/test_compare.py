"""The scheme comparison: the order fit on known answers, the study's orders, the schema."""

from __future__ import annotations

import json

import numpy as np
import pytest

import flatdisc as fd
from flatdisc.cli import bundled_example
from flatdisc.studies.compare import SCHEMES, compare, fit_order
from flatdisc.studies.comparison import comparison_json, markdown_table, write_comparison
from flatdisc.studies.experiment import prepare


@pytest.mark.parametrize("p", [1.0, 2.0, 4.0, 0.5])
def test_order_fit_recovers_a_power_law(p):
    hs = 0.1 / 2.0 ** np.arange(6)
    assert fit_order(hs, 3.7 * hs**p) == pytest.approx(p, abs=1e-12)


def test_order_fit_of_explicit_euler_on_a_scalar_ode():
    # x' = −x, x(0) = 1 on [0, 1]: Euler's global error is first order
    hs = 0.1 / 2.0 ** np.arange(5)
    errs = [abs((1 - h) ** round(1 / h) - np.exp(-1)) for h in hs]
    assert fit_order(hs, errs) == pytest.approx(1.0, abs=0.05)


def test_order_fit_rejects_bad_data():
    with pytest.raises(fd.InputError):
        fit_order([0.1], [1e-3])
    with pytest.raises(fd.InputError):
        fit_order([0.1, 0.05], [1e-3, 0.0])


@pytest.fixture(scope="module")
def seed_study():
    problem = fd.load(bundled_example("seed"))
    vc, model, _, _ = prepare(problem)
    return problem, compare(problem, vc, model, levels=4)


def test_orders_match_the_theory(seed_study):
    _, res = seed_study
    assert res["flat-alpha-0"].order == pytest.approx(1, abs=0.15)
    assert res["flat-alpha-1"].order == pytest.approx(1, abs=0.15)
    assert res["flat-alpha-0.5"].order == pytest.approx(2, abs=0.15)
    assert res["euler"].order == pytest.approx(1, abs=0.2)
    assert res["rk4"].order == pytest.approx(4, abs=0.3)
    # the lifted exact scheme is the flow for piecewise-constant v: exact to the ODE tolerance
    assert max(e for _, e in res["flat-exact"].errors) < 1e-10


def test_tracking_for_every_scheme(seed_study):
    _, res = seed_study
    for r in res.values():
        assert r.tracking_complete and max(r.tracking_error_final) < 1e-2, r.scheme
        assert r.step_seconds is not None and r.step_seconds > 0


def test_json_schema(seed_study, tmp_path):
    problem, res = seed_study
    data = write_comparison(tmp_path, problem.name, res, {"h": problem.h}, ["a", "b"])
    on_disk = json.loads((tmp_path / "compare.json").read_text())
    assert on_disk == json.loads(json.dumps(data))
    names = [s["scheme"] for s in on_disk["schemes"]]
    assert names == [n for n, _, _ in SCHEMES]
    for s in on_disk["schemes"]:
        assert set(s) >= {
            "scheme",
            "flat",
            "order",
            "errors",
            "tracking_error_final",
            "tracking_error_rms",
            "relative_error_max",
            "step_seconds",
        }
        assert len(s["errors"]) == 4 and all(len(pair) == 2 for pair in s["errors"])
        assert [h for h, _ in s["errors"]] == [0.05, 0.025, 0.0125, 0.00625]
        assert isinstance(s["order"], float) and isinstance(s["step_seconds"], float)
    for f in ("compare.csv", "convergence.png", "tracking.png"):
        assert (tmp_path / f).stat().st_size > 0
    assert markdown_table(res).count("\n") == 2 + len(SCHEMES)
    assert comparison_json(problem.name, res, {})["schemes"][0]["scheme"] == "flat-alpha-0"


@pytest.mark.slow
def test_cli_compare_verdicts_agree_with_analyze(capsys, tmp_path):
    from flatdisc.analysis import analyze_problem
    from flatdisc.cli import main

    code = main(["compare", "--out", str(tmp_path), "--levels", "2", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    data = json.loads(out)
    verdict = {s["scheme"]: s["flat"] for s in data["schemes"]}
    assert all(verdict[n] for n in ("flat-alpha-0", "flat-alpha-0.5", "flat-alpha-1", "flat-exact"))
    problem = fd.load(bundled_example("seed"))
    for scheme in ("euler", "rk4"):
        assert verdict[scheme] == analyze_problem(problem, scheme=scheme, system="extended")["flat"] is False
    assert json.loads((tmp_path / "compare.json").read_text()) == data


def test_order_fit_leaves_out_errors_at_the_reference_accuracy():
    """RK4 errors C·h⁴ until they reach the reference solution's accuracy (the exact
    scheme's error at the same h): only the points above it enter the fit."""
    from flatdisc.studies.compare import _order

    hs = 0.01 / 2.0 ** np.arange(5)
    floor = 1e-11 * (1 + np.arange(5))  # accumulated tolerance grows with the step count
    errs = np.maximum(1.6e-9 * (hs / hs[0]) ** 4, floor)
    errors = list(zip(hs.tolist(), errs.tolist(), strict=True))
    floors = list(zip(hs.tolist(), floor.tolist(), strict=True))
    assert _order(errors, floors) == pytest.approx(4.0, abs=1e-9)
    assert _order(errors) < 3  # without the floor the plateau drags the slope down
