"""`flatdisc derive --write` keeps the input file's comments and layout: the text is spliced
(io/toml_splice.py), only the [linearization] body is replaced (its lines kept as comments)
and a missing [simulation] initial_compensator is added."""

from __future__ import annotations

import json
import tomllib

import pytest
import sympy as sp

from flatdisc.certificate.derive import derive
from flatdisc.config import load
from flatdisc.io.toml_splice import SpliceError, splice, statements

SYSTEM = """\
[system]
states = ["x1", "x2", "x3", "x4"]
inputs = ["u1", "u2"]
dynamics = [
    "x2 + 2*x2*x3 + 2*x2*x4*u2",   # x1' (an inline comment in an array spanning lines)
    # a comment line inside the array
    "x3 + x4*u2",
    "u1", "(1 + x3)*u2",
]
operating_point = [0.5, 0.2, 0.1, 0.2, 0.0]   # (x, y)
"""

REST = """\
[discretization]   # an inline comment on a header
map = "alpha"
alpha = 0.0
h = 0.05

[reference]
flat_outputs = ["0.3 + 0.05*sin(0.4*pi*t)", "0.1 + 0.05*sin(0.2*pi*t)"]

[controller]
gain = [[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]]
"""

SIMULATION = """\
[simulation]
horizon = 0.5            # short: the run only has to be accepted
initial_state = [0.5, 0.2, 0.1, 0.2]
reset_every = 20
plant.method = "RK45"    # dotted keys
plant.rtol = 1e-10
plant.atol = 1e-12
# a comment at the end of the file
"""

LINEARIZATION = """\
[linearization]   # given by its flat outputs
# flat outputs only: flatdisc derives the rest
flat_outputs = [
    "x1 - x2**2",   # first
    "x4",
]
# a comment after the body's last key
"""

LAYOUTS = {
    # [linearization] in the middle, [simulation] with dotted keys and no initial_compensator
    "middle": f'# a header comment\nname = "seed-splice"   # inline\n\n{SYSTEM}\n{LINEARIZATION}\n{REST}\n{SIMULATION}',
    # [linearization] last, [simulation] an inline table at the top
    "last": '# header\nname = "seed-splice"\nsimulation = { horizon = 0.5, initial_state = [0.5, 0.2, 0.1, 0.2], '
    f"reset_every = 20 }}   # inline table\n\n{SYSTEM}\n{REST}\n{LINEARIZATION}",
    # linearization as a dotted key at the top level, no [simulation]
    "dotted": f'name = "seed-splice"\nlinearization.flat_outputs = ["x1 - x2**2", "x4"]   # dotted\n\n{SYSTEM}\n{REST}',
}


def _comment_lines(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip().startswith("#")]


@pytest.fixture(scope="module")
def certificate() -> dict[str, list[str]]:
    """Today's derived certificate, from derive() itself (as the pre-splice --write wrote it)."""
    problem = load_text(LAYOUTS["middle"])
    s = problem.system
    x1, x2, _, x4 = s.states
    c = derive(s, [x1 - x2**2, x4]).certificate.certificate
    return {
        "compensator_states": [str(v) for v in c.compensator_states],
        "new_inputs": [str(v) for v in c.new_inputs],
        "compensator_dynamics": [sp.sstr(e) for e in c.compensator_dynamics],
        "feedback": [sp.sstr(e) for e in c.feedback],
        "coordinates": [sp.sstr(e) for e in c.coordinates],
    }


def load_text(text: str):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "case.toml"
        path.write_text(text)
        return load(path)


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_write_keeps_every_comment_and_the_rest_of_the_data(layout, tmp_path, cli, certificate):
    src = tmp_path / "in.toml"
    src.write_text(LAYOUTS[layout])
    out = tmp_path / "out.toml"
    code, stdout, err = cli("derive", str(src), "--json", "--write", str(out))
    assert code == 0, err
    assert "warning" not in err
    text = out.read_text()
    kept = _comment_lines(text)
    assert all(c in kept for c in _comment_lines(LAYOUTS[layout]))
    written, given = tomllib.loads(text), tomllib.loads(LAYOUTS[layout])
    assert written["linearization"] == certificate
    if "simulation" in given:
        # the loader's y0, fitted to the reference as before
        y0 = written["simulation"].pop("initial_compensator")
        assert y0 == list(load(src).simulation.initial_compensator)
    assert {k: v for k, v in written.items() if k != "linearization"} == {
        k: v for k, v in given.items() if k != "linearization"
    }
    # every input line outside the replaced statements (and the completed inline table) is there verbatim
    changed = set(LINEARIZATION.splitlines()[1:]) | {line for line in LAYOUTS[layout].splitlines() if "= {" in line}
    changed.add('linearization.flat_outputs = ["x1 - x2**2", "x4"]   # dotted')
    lines = set(text.splitlines())
    assert all(line in lines for line in LAYOUTS[layout].splitlines() if line not in changed or line.startswith("#"))
    code, stdout, err = cli("check", str(out), "--json")
    assert code == 0 and json.loads(stdout)["controllability_indices"] == [3, 2], err
    if "simulation" in given:
        code, stdout, err = cli("run", str(out), "--out", str(tmp_path / "run"), "--json")
        assert code == 0 and json.loads(stdout)["complete"], err


def test_splice_edge_cases():
    body = {"a": [1, 2], "b": "x"}
    # CRLF line endings kept, a file without a final newline
    text = '[t]\r\nk = 1 # c\r\n[u]\r\nv = """\r\n[t]\r\n"""\r\n[s]\r\nq = 1'
    out = splice(text, "t", body, note=["derived"], add={"s": {"r": 2}})
    assert "\n" not in out.replace("\r\n", "")
    assert tomllib.loads(out) == {"t": body, "u": {"v": "[t]\n"}, "s": {"q": 1, "r": 2}}
    assert "# k = 1 # c" in out and "# derived" in out
    # a sub-table of the replaced table is commented out too
    out = splice("[t]\nk = 1\n[t.sub]\nm = 2\n[s]\nq = 1\n", "t", body)
    assert tomllib.loads(out) == {"t": body, "s": {"q": 1}}
    # quoted keys with dots and '=' in them, strings with '#' and brackets
    text = '"a.b" = "x # [y]"\n[t]\n"k=1" = \'[\'\n[s]\n"q.r" = 1\n'
    assert tomllib.loads(splice(text, "t", body, add={"s": {"z": 0}})) == {
        "a.b": "x # [y]",
        "t": body,
        "s": {"q.r": 1, "z": 0},
    }
    # no such table: a new one at the end; a table to complete that is not there: nothing added
    assert tomllib.loads(splice("x = 1\n", "t", body, add={"s": {"z": 0}})) == {"x": 1, "t": body}
    # the statements cover the text
    st = statements(text)
    assert st[0].start == 0 and st[-1].end == len(text)
    assert all(a.end == b.start for a, b in zip(st, st[1:], strict=False))
    with pytest.raises(SpliceError):
        splice("x = [1,\n", "t", body)
