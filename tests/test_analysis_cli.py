"""`flatdisc analyze`: JSON keys, verdicts, exit codes (through the CLI, in-process)."""

from __future__ import annotations

import json

import pytest

from flatdisc.cli import bundled_example

from .helpers import same_expressions


def symbolic_h(tmp_path, name):
    text = bundled_example(name).read_text().replace("h = 0.05\n", "")
    text = text.replace("[system]", '[parameters]\nh = "symbolic"\n\n[system]', 1)
    path = tmp_path / f"{name}_h.toml"
    path.write_text(text)
    return path


def test_diwold_symbolic_h(tmp_path, cli):
    path = symbolic_h(tmp_path, "diwold")
    code, out, err = cli("analyze", str(path), "--scheme", "euler", "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["flat"] is False and rep["static_feedback_linearizable"] is False and rep["dimensions"] == [0]
    assert rep["flat_output"] is None and rep["scheme"] == "euler of the extended system"
    assert rep["all_h_certificate"]["exceptional_values"] == []
    code, out, _ = cli("analyze", str(path), "--scheme", "flat", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["flat"] is True and rep["static_feedback_linearizable"] is True
    assert rep["dimensions"] == [1, 2] and same_expressions(rep["flat_output"], ["x1/(1 + x2)"])
    assert rep["flat_output_check"]["is_flat_output"] is True
    assert rep["test"]["parameters"]["h"] and rep["test"]["seed"] == 0 and rep["test"]["point"]


def test_seed_default_scheme_is_flat(cli):
    code, out, _ = cli("analyze", str(bundled_example("seed")), "--json")
    rep = json.loads(out)
    assert code == 0 and rep["flat"] is True and rep["dimensions"] == [2, 4, 5]
    assert same_expressions(rep["flat_output"], ["x1 - x2**2", "x4"]) and rep["scheme"].startswith("flat")
    assert rep["continuous_flat_output_check"]["is_flat_output"] is True


def test_discrete_system_file(cli):
    code, out, _ = cli("analyze", str(bundled_example("discrete_nonflat")), "--json")
    rep = json.loads(out)
    assert code == 0 and rep["flat"] is False and rep["dimensions"] == [0] and rep["scheme"] is None
    code, out, _ = cli("analyze", str(bundled_example("discrete_nonflat")))
    assert code == 0 and "NOT difference flat" in out


def test_text_output_names_the_point_and_seed(cli):
    code, out, _ = cli("analyze", str(bundled_example("diwold")), "--scheme", "euler", "--seed", "3")
    assert code == 0 and "seed 3" in out and "point (x, u)" in out


@pytest.mark.parametrize(
    "text, args, fragment",
    [
        ('[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["x + w"]\n', [], "unknown name 'w'"),
        ('[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["x", "u"]\n', [], "has 2 entries, expected 1"),
        ('[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["u"]\nmaps = 1\n', [], "unknown key"),
        ('[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["u"]\n', ["--scheme", "euler"], "as is"),
        ('[discrete_system]\nstates = ["x"]\ninputs = ["u"]\nmap = ["__import__(1)"]\n', [], "not allowed"),
    ],
)
def test_bad_input_exits_2(tmp_path, text, args, fragment, cli):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, _, err = cli("analyze", str(path), *args)
    assert code == 2 and "ConfigError" in err and fragment in err


def test_flat_scheme_of_the_original_system_exits_2(cli):
    code, _, err = cli("analyze", str(bundled_example("diwold")), "--scheme", "flat", "--system", "original")
    assert code == 2 and "extended" in err


def test_refusal_exits_3(tmp_path, cli):
    path = tmp_path / "dep.toml"
    path.write_text(
        '[discrete_system]\nstates = ["x1", "x2"]\ninputs = ["u1", "u2"]\nmap = ["x1 + u1 + u2", "x2 + u1 + u2"]\n'
    )
    code, _, err = cli("analyze", str(path))
    assert code == 3 and "RefusalError" in err and "not independent" in err


def test_candidate_option(tmp_path, cli):
    path = tmp_path / "lin.toml"
    path.write_text('[discrete_system]\nstates = ["x1", "x2"]\ninputs = ["u"]\nmap = ["x2", "u"]\n')
    code, out, _ = cli("analyze", str(path), "--candidate", "x1", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["flat"] and rep["candidate_check"]["is_flat_output"] is True
    code, out, _ = cli("analyze", str(path), "--candidate", "x2", "--json")
    assert json.loads(out)["candidate_check"]["is_flat_output"] is False
