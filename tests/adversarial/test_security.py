"""Security (issue 14): nothing user-supplied becomes code.

- C injection: a name, a unit, a symbol name, a map's name or an expression's text that
  reaches the exported C is printed inside a one-line comment by
  :func:`flatdisc.export.c_printer.comment` (printable ASCII, no backslash, trigraph,
  ``*/`` or ``/*``), and the only identifiers the printer writes are the generated code's
  own array elements. Checked by compiling the export with ``-std=c99 -Wall -Wextra
  -Werror -pedantic`` (trigraphs on under -std=c99) and looking the injected function up
  in the shared library: it must not exist, the exported functions must.
- Python API: a ``str`` where an expression is taken is an ExpressionTypeError (a
  TypeError), never evaluated: the ``__import__('os').system(...)`` payloads would create
  a marker file, which must not exist afterwards.
- The writer replaces only regular files: a FIFO, a symlink, a folder in place of an
  output is an OutputError (exit 2), left as it was.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.certificate.derive import derive as derive_certificate
from flatdisc.examples_path import bundled_example
from flatdisc.export import c_sources
from flatdisc.export.c_printer import Body, comment
from flatdisc.io.files import atomic_write_text, write_files

from .corpus import Case, check

CC = shutil.which("cc") or shutil.which("gcc")
FLAGS = ["-std=c99", "-O0", "-Wall", "-Wextra", "-pedantic", "-Werror"]

#: the file the payloads would create if they ran (per test process)
MARKER = Path(tempfile.gettempdir()) / f"flatdisc-pwned-{os.getpid()}"
PAYLOAD = f"__import__('os').system('touch {MARKER}')"

INJECTED = "flatdisc_injected"
#: names that splice or end the comment: backslash-newline, the trigraph ??/ + newline,
#: a plain */ with #include, a NUL, a bidi override, CR, form feed and vertical tab
INJECTIONS = [
    f"x *\\\n/ int {INJECTED}(void) {{ return 42; }} /*",
    f"x *??/\n/ int {INJECTED}(void) {{ return 42; }} /*",
    f"x */\n#include <stdio.h>\nint {INJECTED}(void) {{ return 42; }} /*",
    f"x */ int {INJECTED}(void) {{ return 42; }} /*",
    f"a\\\n*/ int {INJECTED}(void) {{ return 42; }} /*",
    f"??= define X */ int {INJECTED}(void) {{ return 42; }} /* ??/",
    f"\x00\u202e\r\x0c\x0b*\\\r\n/ int {INJECTED}(void) {{ return 42; }} /*",
    f"/*/ int {INJECTED}(void) {{ return 42; }} //",
]


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string (every non-printable character escaped)."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            out.append(f"\\u{ord(ch):04X}")
    return '"' + "".join(out) + '"'


def _named(name: str) -> list[tuple[str, str]]:
    return [('name = "seed-example"', f"name = {_toml_string(name)}")]


_STATES = 'states = ["x1", "x2", "x3", "x4"]'
_UNITS = _STATES + "\nstate_units = [{0}, {0}, {0}, {0}]\ninput_units = [{0}, {0}]"

CASES = [
    # C injection through the config: the export succeeds, the C compiles, nothing injected
    # (test_export_of_injected_config_compiles_without_the_symbol compiles these)
    Case("sec-c-name-backslash-newline", ["export", "{config}", "--lang", "c", "--out", "{out}"], 0,
         replace=_named(INJECTIONS[0]), outputs=True),
    Case("sec-c-name-trigraph", ["export", "{config}", "--lang", "c", "--out", "{out}"], 0,
         replace=_named(INJECTIONS[1]), outputs=True),
    Case("sec-c-name-include", ["export", "{config}", "--lang", "c", "--out", "{out}"], 0,
         replace=_named(INJECTIONS[2]), outputs=True),
    Case("sec-c-name-controls-bidi", ["export", "{config}", "--lang", "c", "--out", "{out}"], 0,
         replace=_named(INJECTIONS[6]), outputs=True),
    Case("sec-c-units", ["export", "{config}", "--lang", "c", "--out", "{out}"], 0,
         replace=[(_STATES, _UNITS.format(_toml_string(INJECTIONS[0])))], outputs=True),
    # a symbol name that is not an identifier never reaches C: refused by the loader
    Case("sec-c-state-name", ["export", "{config}", "--lang", "c", "--out", "{out}"], 2, "not a valid symbol name",
         replace=[(_STATES, 'states = ["x1", "x2", "x3", ' + _toml_string(INJECTIONS[3]) + "]")]),
    # text payloads in the config go through the restricted parser, never eval
    Case("sec-eval-dynamics", ["check", "{config}"], 2, "__import__",
         replace=[('"x3 + x4*u2"', _toml_string(f"x3 + x4*u2 + 0*{PAYLOAD}"))]),
    Case("sec-eval-custom-map", ["check", "{config}"], 2, "__import__",
         replace=[('map = "alpha"      # D\'(z, rho) = (z, z + rho): explicit Euler on the linear side\nalpha = 0.0',
                   'map = "custom"\nd1 = ["q"]\nd2 = [' + _toml_string(f"q + w + 0*{PAYLOAD}") + "]")]),
    Case("sec-eval-reference", ["run", "{config}", "--out", "{out}"], 2, "__import__",
         replace=[('"0.1 + 0.05*sin(0.2*pi*t)"', _toml_string(f"0.1 + 0*{PAYLOAD}"))]),
    Case("sec-eval-candidate", ["analyze", "{config}", "--candidate", f"x1 + 0*{PAYLOAD}", "--candidate", "x4"], 2,
         "__import__"),
    Case("sec-eval-derive-flat-output", ["derive", "{config}"], 2, "__import__",
         config=bundled_example("seed_flat_outputs").read_text().replace(
             '"x1 - x2**2"', _toml_string(f"x1 - x2**2 + 0*{PAYLOAD}"))),
    # the writer refuses non-regular targets (prepared by SETUP below)
    Case("sec-write-fifo", ["derive", "{config}", "--write", "{tmp}/target"], 2, "FIFO",
         config=bundled_example("seed_flat_outputs").read_text()),
    Case("sec-write-symlink", ["derive", "{config}", "--write", "{tmp}/target"], 2, "symbolic link",
         config=bundled_example("seed_flat_outputs").read_text()),
    Case("sec-write-symlink-dangling", ["derive", "{config}", "--write", "{tmp}/target"], 2, "symbolic link",
         config=bundled_example("seed_flat_outputs").read_text()),
    Case("sec-export-output-is-fifo", ["export", "{config}", "--lang", "c", "--out", "{out}"], 2,
         "OutputError: .*flatdisc_model.h: it is a FIFO", outputs=True),
    Case("sec-export-output-is-symlink", ["export", "{config}", "--lang", "c", "--out", "{out}"], 2,
         "OutputError: .*flatdisc_model.c: it is a symbolic link", outputs=True),
    Case("sec-export-output-is-folder", ["export", "{config}", "--lang", "c", "--out", "{out}"], 2,
         "OutputError: .*flatdisc_model.h: it is a folder", outputs=True),
]  # fmt: skip


def _setup(case_id: str, tmp: Path) -> None:
    """Non-regular targets in the case's folder (never a real device node)."""
    out = tmp / "out"
    if case_id == "sec-write-fifo":
        os.mkfifo(tmp / "target")
    elif case_id == "sec-write-symlink":
        (tmp / "real.toml").write_text("kept")
        os.symlink(tmp / "real.toml", tmp / "target")
    elif case_id == "sec-write-symlink-dangling":
        os.symlink(tmp / "nowhere" / "x.toml", tmp / "target")
    elif case_id == "sec-export-output-is-fifo":
        out.mkdir()
        os.mkfifo(out / "flatdisc_model.h")
    elif case_id == "sec-export-output-is-symlink":
        out.mkdir()
        (tmp / "elsewhere.c").write_text("kept")
        os.symlink(tmp / "elsewhere.c", out / "flatdisc_model.c")
    elif case_id == "sec-export-output-is-folder":
        (out / "flatdisc_model.h").mkdir(parents=True)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_case(case, tmp_path):
    _setup(case.id, tmp_path)
    check(case, tmp_path)
    assert not MARKER.exists(), f"{case.id}: the payload ran"
    if case.id == "sec-write-symlink":
        assert (tmp_path / "target").is_symlink() and (tmp_path / "real.toml").read_text() == "kept"
    if case.id == "sec-write-fifo":
        assert (tmp_path / "target").is_fifo()
    if case.id.startswith("sec-export-output-is"):
        # refused before anything was replaced: no C file written beside the odd entry
        names = sorted(p.name for p in (tmp_path / "out").iterdir())
        assert len(names) == 1 and names[0].startswith("flatdisc_model."), names
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "staging left behind"


# --- the exported C -------------------------------------------------------------------


def _compile(folder: Path) -> ctypes.CDLL:
    lib = folder / "libinjected.so"
    proc = subprocess.run(
        [CC, *FLAGS, "-shared", "-fPIC", "-o", str(lib), str(folder / "flatdisc_model.c"), "-lm"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    return ctypes.CDLL(str(lib))


def _no_injection(folder: Path) -> None:
    """Compiles cleanly, defines the model's functions, not the injected one; no
    preprocessor line but the generated ones."""
    lib = _compile(folder)
    assert hasattr(lib, "flatdisc_step") and hasattr(lib, "flatdisc_phi")
    assert not hasattr(lib, INJECTED)
    allowed = re.compile(
        r"#(ifndef FLATDISC_MODEL_H|ifdef __cplusplus|endif( /\* FLATDISC_MODEL_H \*/)?|define FLATDISC_[A-Z0-9_]+( .*)?"
        r'|include "flatdisc_model.h"|include <math.h>|include <stddef.h>)'
    )
    for name in ("flatdisc_model.h", "flatdisc_model.c"):
        text = (folder / name).read_text()
        assert text.isascii()
        directives = [line.strip() for line in text.splitlines() if line.strip().startswith("#")]
        assert all(allowed.fullmatch(d) for d in directives), [d for d in directives if not allowed.fullmatch(d)]


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("case_id", [c.id for c in CASES if c.id.startswith("sec-c-") and c.code == 0])
def test_export_of_injected_config_compiles_without_the_symbol(case_id, tmp_path):
    (case,) = [c for c in CASES if c.id == case_id]
    check(case, tmp_path)
    _no_injection(tmp_path / "out")


@pytest.fixture(scope="module")
def small_model():
    """x1' = x2, x2' = u with states whose *symbol names* are injections (the Python API
    takes any SymPy symbol): the header prints them in Φ, the states and the flat outputs."""
    x1, x2 = sp.Symbol(INJECTIONS[0], real=True), sp.Symbol(INJECTIONS[2], real=True)
    u, v = sp.Symbol(INJECTIONS[1], real=True), sp.Symbol(INJECTIONS[6], real=True)
    system = fd.ContinuousSystem((x1, x2), (u,), (x2, u), name=INJECTIONS[4])
    cert = fd.Certificate((), (v,), (), (v,), (x1, x2))
    return fd.discretize(fd.verify(system, cert), fd.Alpha(0.5), 0.1)


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("title", INJECTIONS, ids=[f"title{i}" for i in range(len(INJECTIONS))])
def test_symbol_names_and_titles_cannot_leave_the_comment(small_model, title, tmp_path):
    files = c_sources(small_model, title=title)
    write_files(tmp_path, files)
    _no_injection(tmp_path)


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_comment_of_any_text_stays_one_comment(tmp_path):
    """Every injection (and every character 0..0x3000 in groups) inside /* … */: the
    translation unit defines exactly one function, compiled with trigraphs and -Werror."""
    texts = [*INJECTIONS, *("".join(map(chr, range(i, i + 64))) for i in range(0, 0x3000, 64))]
    for t in texts:
        c = comment(t)
        assert c.isascii() and c.isprintable() and "\\" not in c
        assert "*/" not in c and "/*" not in c and "??" not in c
    src = "\n".join(f"/* {comment(t)} */" for t in texts) + "\nint flatdisc_ok(void) { return 1; }\n"
    (tmp_path / "c.c").write_text(src)
    lib = tmp_path / "c.so"
    proc = subprocess.run([CC, *FLAGS, "-trigraphs", "-shared", "-fPIC", "-o", str(lib), str(tmp_path / "c.c")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    dll = ctypes.CDLL(str(lib))
    assert dll.flatdisc_ok() == 1 and not hasattr(dll, INJECTED)


def test_a_stray_symbol_is_not_printed_as_python_code():
    """The Python code generator (exec'ed) refuses a symbol it has not renamed."""
    from flatdisc.scheme.codegen import Program

    x = sp.Symbol("x", real=True)
    prog = Program("f", [x])
    with pytest.raises(fd.InputError, match="not one of the declared symbols"):
        prog.assign([sp.Symbol("out")], [x + sp.Symbol(PAYLOAD)])
    assert not MARKER.exists()


def test_a_stray_symbol_is_not_printed_as_a_c_identifier():
    """A symbol that is not one of the generated arrays (a symbolic parameter, a name from
    a hand-built model) would become a C identifier taken from a user's name: refused."""
    k = sp.Symbol(f"k; }} int {INJECTED}(void) {{ return 42; ", real=True)
    with pytest.raises(fd.ConfigError, match="cannot be written in C99"):
        Body().block(["z[0]"], [2 * k])


# --- the Python API takes no text -----------------------------------------------------


def _must_refuse(call) -> None:
    with pytest.raises(fd.ExpressionTypeError) as info:
        call()
    assert isinstance(info.value, TypeError) and isinstance(info.value, fd.InputError)
    assert not MARKER.exists(), "the payload ran"


def test_custom_map_refuses_text():
    q, w = sp.symbols("q w", real=True)
    _must_refuse(lambda: fd.Custom([f"q - w/4 + 0*{PAYLOAD}"], [q + w], [q], [w]))
    _must_refuse(lambda: fd.Custom([q], [f"q + w + 0*{PAYLOAD}"], [q], [w]))
    _must_refuse(lambda: fd.Custom(f"q + 0*{PAYLOAD}", [q + w], [q], [w]))
    _must_refuse(lambda: fd.Custom([q], [q + w], ["q"], [w]))
    _must_refuse(lambda: fd.Custom.componentwise(f"q + 0*{PAYLOAD}", q + w, q, w, 2))
    _must_refuse(lambda: fd.Custom.componentwise(q, q + w, "q", w, 2))
    # SymPy objects still work: explicit Euler, M1 = 0, M2 = I
    m = fd.Custom.componentwise(q, q + w, q, w, 2)
    assert m.matrices(sp.zeros(2, 2), 0.1)[1].tolist() == [[1.0, 0.0], [0.0, 1.0]]


def test_systems_and_certificates_refuse_text():
    x1, x2 = fd.symbols(["x1", "x2"])
    (u,), (v,) = fd.symbols(["u"]), fd.symbols(["v"])
    _must_refuse(lambda: fd.ContinuousSystem((x1, x2), (u,), (x2, f"u + 0*{PAYLOAD}")))
    _must_refuse(lambda: fd.ContinuousSystem(("x1", x2), (u,), (x2, u)))
    _must_refuse(lambda: fd.ContinuousSystem((x1, x2), (u,), f"x2 + 0*{PAYLOAD}"))
    _must_refuse(lambda: fd.Certificate((), (v,), (), (f"v + 0*{PAYLOAD}",), (x1, x2)))
    _must_refuse(lambda: fd.Certificate((), (v,), (), (v,), (x1, f"x2 + 0*{PAYLOAD}")))
    _must_refuse(lambda: fd.Certificate((), ("v",), (), (v,), (x1, x2)))
    _must_refuse(lambda: fd.symbols("x1 x2"))
    _must_refuse(lambda: fd.symbols([f"x1 + 0*{PAYLOAD}"]))
    system = fd.ContinuousSystem((x1, x2), (u,), (x2, u))
    _must_refuse(lambda: derive_certificate(system, [f"x1 + 0*{PAYLOAD}"]))
    # the SymPy forms: the double integrator's certificate verifies, derive finds x1 flat
    vc = fd.verify(system, fd.Certificate((), (v,), (), (v,), (x1, x2)))
    assert vc.A.tolist() == [[0, 1], [0, 0]]
    assert derive_certificate(system, [x1]).certificate.flat_outputs == (x1,)


def test_no_sympify_or_eval_of_text_in_the_sources():
    """The sources call neither eval/exec nor SymPy's text parsers (sympify, parse_expr,
    S("…")); the one exec is flatdisc/generated.py's, of code printed from SymPy expressions
    whose symbols are all renamed to safe local names first (Program.assign refuses any
    other symbol, whose name would be user text), or of such code read back from the run
    cache (whose decoder builds only flatdisc's own classes)."""
    root = Path(fd.__file__).parent
    bad = re.compile(r"\b(sympify|parse_expr|eval|exec)\s*\(|\bsp\.S\(|\bsympy\.S\(|\bS\(\s*['\"]")
    hits = [
        f"{p.relative_to(root)}:{i}: {line.strip()}"
        for p in root.rglob("*.py")
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if bad.search(line) and not line.lstrip().startswith("#")
    ]
    hits = [h for h in hits if not h.startswith("generated.py") or "exec(compile(src" not in h]
    assert not hits, "\n".join(hits)


def test_library_writer_refuses_non_regular_targets(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    os.symlink(tmp_path / "fifo", tmp_path / "link")
    (tmp_path / "dir").mkdir()
    for name, kind in (("fifo", "FIFO"), ("link", "symbolic link"), ("dir", "folder")):
        with pytest.raises(fd.OutputError, match=kind):
            atomic_write_text(tmp_path / name, "x")
        with pytest.raises(fd.OutputError, match=kind):
            write_files(tmp_path, {"ok.txt": "x", name: "x"})
    assert (tmp_path / "fifo").is_fifo() and (tmp_path / "link").is_symlink() and (tmp_path / "dir").is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "fifo", "link"]
    assert sorted(p.name for p in tmp_path.parent.iterdir() if p.name.startswith(f".{tmp_path.name}.")) == []
