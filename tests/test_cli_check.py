"""`flatdisc check`: JSON report, exit codes, one-line errors."""

from __future__ import annotations

import json
import re

import pytest

from flatdisc.cli import bundled_example

from .helpers import same_expressions

SEED = bundled_example("seed").read_text()


def test_check_seed_json(cli):
    code, out, err = cli("check", str(bundled_example("seed")), "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["verified"] is True
    assert rep["controllability_indices"] == [3, 2]
    assert rep["A"] == [[0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 1], [0, 0, 0, 0, 0]]
    assert rep["B"] == [[0, 0], [0, 0], [1, 0], [0, 0], [0, 1]]
    assert same_expressions(rep["flat_outputs"], ["x1 - x2**2", "x4"])
    assert same_expressions(rep["chart_boundary"], ["1 + x3 - x4*y"])
    assert same_expressions(rep["discrete_flat_outputs"], ["z1", "z4"])


def test_check_diwold_json(cli):
    code, out, _ = cli("check", str(bundled_example("diwold")), "--json")
    rep = json.loads(out)
    assert code == 0 and rep["controllability_indices"] == [2] and same_expressions(rep["chart_boundary"], ["1 + x2"])


def test_check_reports_the_discrete_flat_output_of_implicit_euler(cli, write):
    text = bundled_example("diwold").read_text().replace("alpha = 0.0", "alpha = 1.0")
    code, out, _ = cli("check", str(write(text)), "--json")
    assert code == 0 and same_expressions(json.loads(out)["discrete_flat_outputs"], ["z1 - z2/20"])


def test_text_output(cli):
    code, out, _ = cli("check", str(bundled_example("seed")))
    assert code == 0 and "chain lengths (controllability indices): [3, 2]" in out


@pytest.mark.parametrize(
    "old, new, fragment",
    [
        ('"x1 - x2**2", "x2"', '"x1 - 2*x2**2", "x2"', ("z1", "x1 - 2*x2**2")),
        (
            '"(v2 - y*v1 + (1 + x3)*y**3)/(1 + x3 - x4*y)"',
            '"(v2 + y*v1 - (1 + x3)*y**3)/(1 + x3 - x4*y)"',
            ("z3", "x3 + x4*y"),
        ),
    ],
)
def test_failing_certificates_exit_3(old, new, fragment, cli, write):
    assert old in SEED
    code, _, err = cli("check", str(write(SEED.replace(old, new))))
    assert code == 3
    assert "FlatnessError" in err and "Traceback" not in err
    # the failing component is named with its coordinate, compared as an expression
    component, coordinate = fragment
    printed = re.search(rf"\b{component} = ([^:;]+):", err)
    assert printed is not None, err
    assert same_expressions([printed.group(1)], [coordinate])


@pytest.mark.parametrize(
    "old, new, fragment",
    [
        ('"x2 + 2*x2*x3 + 2*x2*x4*u2"', "\"__import__('os').system('true')\"", "not allowed"),
        ('"x3 + x4*u2", "u1", ', "", "has 2 entries, expected 4"),
        ('"x3 + x4*u2"', '"x3 + x5*u2"', "unknown name 'x5'"),
        ("h = 0.05", 'h = "fast"', "expected a finite number"),
        ("h = 0.05", "h = 0", "must be positive"),
        ("h = 0.05", "h = -0.1", "must be positive"),
        ("alpha = 0.0", "alpha = 2.0", "[0, 1]"),
        ('map = "alpha"', 'map = "magic"', "unknown map"),
        ("[linearization]", "[linearisation]", "linearisation: unknown section"),
    ],
)
def test_bad_files_exit_2_with_one_line(old, new, fragment, cli, write):
    assert old in SEED
    code, out, err = cli("check", str(write(SEED.replace(old, new, 1))))
    assert code == 2, err
    assert "ConfigError" in err and fragment in err
    assert len(err.strip().splitlines()) == 1 and out == ""


def test_custom_map_violating_axioms_exits_2(cli, write):
    text = SEED.replace('map = "alpha"', 'map = "custom"\nd1 = "q"\nd2 = "q + 2*w"')
    code, _, err = cli("check", str(write(text)))
    assert code == 2 and "axiom (ii)" in err


def test_custom_map_accepted(cli, write):
    text = SEED.replace('map = "alpha"', 'map = "custom"\nd1 = "q - w/2"\nd2 = "q + w/2"')
    code, out, err = cli("check", str(write(text)), "--json")
    assert code == 0, err
    assert json.loads(out)["scheme"]["map"] == "custom"


def test_missing_file_and_bad_toml_exit_2(tmp_path, cli, write):
    assert cli("check", str(tmp_path / "nope.toml"))[0] == 2
    assert cli("check", str(write("name = ")))[0] == 2


def test_bad_usage_exits_2(cli):
    assert cli("frobnicate")[0] == 2
    assert cli("check")[0] == 2
