"""Figures (issue 14): user text that reaches a figure (config name, units, names, flat
outputs) is drawn as the user wrote it, never parsed as matplotlib mathtext; and a figure
is never what stops a command: a figure that cannot be drawn is one warning line on
stderr, the other outputs are written, no partial or stale PNG is left, the exit code is
the one the command would have had. The API's ``plot()`` raises a FigureError instead."""

from __future__ import annotations

import re

import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.cli import bundled_example, main
from flatdisc.errors import FigureError, OutputError
from flatdisc.figures import render
from flatdisc.figures.text import MAX_NAME, literal, shorten, tex

from .corpus import SEED, Case, check

SHORT = ("horizon = 10.0", "horizon = 1.0")  # the closed loop of a case: 20 steps
NAME = 'name = "seed-example"'
UNITS_AT = 'inputs = ["u1", "u2"]'


def named(name: str) -> list[tuple[str, str]]:
    """The seed example named ``name`` (a TOML literal string: no escapes)."""
    return [(NAME, f"name = '{name}'"), SHORT]


def with_units(states: list[str], inputs: list[str]) -> list[tuple[str, str]]:
    def toml(xs: list[str]) -> str:
        return "[" + ", ".join(f"'{x}'" for x in xs) + "]"

    return [(UNITS_AT, f"{UNITS_AT}\nstate_units = {toml(states)}\ninput_units = {toml(inputs)}"), SHORT]


RUN = ["run", "{config}", "--out", "{out}"]
PLAN = ["plan", "{config}", "--out", "{out}"]
SWEEP = ["sweep", "{config}", "--samples", "4", "--out", "{out}"]
COMPARE = ["compare", "{config}", "--levels", "2", "--out", "{out}"]
HOSTILE_UNITS = (["$\\frac{$", "\\", "{", "%"], ["_^", "$$"])

CASES = [
    Case("fig-name-frac", RUN, 0, replace=named("$\\frac{$"), outputs=True),
    Case("fig-name-undefined-macro", PLAN, 0, replace=named("$\\undefinedmacro$"), outputs=True),
    Case("fig-name-dollars-sweep", SWEEP, 0, replace=named("$$"), outputs=True),
    Case("fig-name-backslash-compare", COMPARE, 0, replace=named("$x^$ ends in \\"), outputs=True),
    Case("fig-name-500-chars", RUN, 0, replace=named("$a" * 250), outputs=True),
    Case(
        "fig-name-control-characters",
        RUN,
        0,
        replace=[(NAME, 'name = "two\\nlines\\tand a NUL \\u0000 $\\\\alpha$"'), SHORT],
        outputs=True,
    ),
    Case("fig-units-run", RUN, 0, replace=with_units(*HOSTILE_UNITS), outputs=True),
    Case("fig-units-plan", PLAN, 0, replace=with_units(*HOSTILE_UNITS), outputs=True),
    Case("fig-units-500-chars", RUN, 0, replace=with_units(["$u" * 250] * 4, ["\\" * 500, "{" * 500]), outputs=True),
]

PNGS = {
    "run": ["figure.png"],
    "plan": ["plan.png"],
    "sweep": ["sweep.png"],
    "compare": ["convergence.png", "tracking.png"],
}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_case(case, tmp_path):
    """Exit 0 without a traceback, and every figure of the command was drawn."""
    check(case, tmp_path)
    for png in PNGS[case.argv[0]]:
        assert (tmp_path / "out" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{case.id}: {png} not drawn"


# -- the text itself --------------------------------------------------------------------

HOSTILE = [
    "$\\frac{$",
    "$\\undefinedmacro$",
    "$$",
    "$",
    "\\",
    "a\\\\",
    "{",
    "}",
    "%",
    "_",
    "^",
    "x\\$y$",
    "$x$ \\",
    "a$" * 5,
    "#&~",
    "m/s^2",
]


def drawn_text(label: str) -> str:
    """The characters matplotlib draws for ``label``: the label itself when it is not
    mathtext (cbook.is_math_text), else the glyphs of mathtext's layout."""
    from matplotlib import cbook
    from matplotlib.mathtext import MathTextParser

    if not cbook.is_math_text(label):
        return label
    return "".join(chr(g[2]) for g in MathTextParser("path").parse(label).glyphs)


@pytest.mark.parametrize("text", HOSTILE)
def test_literal_is_drawn_as_written(text):
    """literal(s) parses, alone and inside a label with formulas, and draws exactly s."""
    assert drawn_text(literal(text)) == text
    around = drawn_text("$\\varphi_1$ = Q $x$")  # the glyphs of the formulas and the plain text around Q
    assert drawn_text("$\\varphi_1$ = " + literal(text) + " $x$") == around.replace("Q", text)
    assert drawn_text("states [" + literal(text) + "]") == f"states [{text}]"


def test_ordinary_text_is_unchanged():
    """Text without $ or a trailing backslash is returned as it is (the shipped figures do
    not change); long or multi-line text is cut to one line."""
    for text in ("seed-example", "m/s^2", "rad/s", "50 % of {x}_1"):
        assert literal(text) == text
    assert shorten("n" * 500) == "n" * (MAX_NAME - 1) + "…" and len(shorten("n" * 500)) == MAX_NAME
    assert shorten("a\nb\tc\x00") == "a b c "


@pytest.mark.parametrize("name", ["x1", "theta_dot", "lambda", "x_1_2", "Dp", "omega_r"])
def test_sympy_names_stay_formulas(name):
    latex = sp.latex(sp.Symbol(name))
    assert tex(latex) == f"${latex}$"


@pytest.mark.parametrize("latex", ["\\frac{", "\\undefinedmacro", "", "x$y", "\\left(x", "x^{" * 50, "a" * 500])
def test_bad_latex_becomes_literal_text(latex):
    """A formula mathtext cannot parse is shown as literal text, never raised."""
    out = tex(latex)
    assert not (out.startswith("$") and out.endswith("$") and out.count("$") == 2 and out[1:-1] == latex)
    drawn_text(out)  # parses
    assert drawn_text(out) == shorten(latex, 150)


def test_shipped_examples_keep_their_labels():
    """Every shipped example's name and units are drawn unchanged, its names as formulas."""
    import tomllib

    for path in sorted(bundled_example("seed").parent.glob("*.toml")):
        data = tomllib.loads(path.read_text())
        assert literal(data["name"]) == data["name"]
        system = data.get("system") or data.get("discrete_system") or {}
        for unit in (*system.get("state_units", ()), *system.get("input_units", ())):
            assert literal(unit) == unit
        for name in (*system.get("states", ()), *system.get("inputs", ())):
            latex = sp.latex(sp.Symbol(name))
            assert tex(latex) == f"${latex}$"


# -- a figure that fails ------------------------------------------------------------------

SEED_SHORT = SEED.replace(*SHORT)
COMMANDS = {
    "run": (RUN, ["summary.json", "trajectory.csv"]),
    "plan": (PLAN, ["summary.json", "plan.csv"]),
    "sweep": (SWEEP, ["sweep.json", "sweep.csv"]),
    "compare": (COMPARE, ["compare.json", "compare.csv"]),
}


def _broken(*args, **kw):
    raise RuntimeError("the renderer is broken\nsecond line")


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_failing_figure_warns_and_the_rest_is_written(command, tmp_path, monkeypatch, capsys):
    """The renderer raises: exit 0, one warning line per figure, the other files written,
    no PNG (a stale one of an earlier run removed), no temporary file left."""
    argv, others = COMMANDS[command]
    cfg = tmp_path / "case.toml"
    cfg.write_text(SEED_SHORT)
    out = tmp_path / "out"
    out.mkdir()
    for png in PNGS[command]:
        (out / png).write_bytes(b"an earlier run's figure")
    monkeypatch.setattr(render, "_filled", _broken)
    code = main([a.replace("{config}", str(cfg)).replace("{out}", str(out)) for a in argv])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "Traceback" not in err
    warned = [line for line in err.splitlines() if "figure not drawn" in line]
    assert warned == [
        f"flatdisc: warning: figure not drawn: {png}: RuntimeError: the renderer is broken" for png in PNGS[command]
    ]
    assert sorted(f.name for f in out.iterdir()) == sorted(others)
    for name in others:
        assert (out / name).stat().st_size > 0


def test_interrupt_while_drawing_stops_the_command(tmp_path, monkeypatch, capsys):
    """Ctrl-C while drawing is not swallowed as a figure failure: exit 130, nothing written."""

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    cfg = tmp_path / "case.toml"
    cfg.write_text(SEED_SHORT)
    monkeypatch.setattr(render, "_filled", interrupted)
    assert main(["run", str(cfg), "--out", str(tmp_path / "out")]) == 130
    assert "figure not drawn" not in capsys.readouterr().err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_api_plot_draws_hostile_names_and_raises_a_typed_error(tmp_path, monkeypatch):
    """.plot() draws a run named '$\\frac{$ \\' (its title drawn as written) and raises a
    FigureError (an OutputError, exit 2) when the renderer fails; .write() then still writes
    the other files."""
    cfg = tmp_path / "case.toml"
    cfg.write_text(SEED_SHORT.replace(NAME, "name = '$\\frac{$ \\'"))
    result = fd.run(cfg, progress=False)
    fig = result.plot()
    title = fig._suptitle.get_text()
    assert drawn_text(title).startswith("$\\frac{$ \\:")
    monkeypatch.setattr(render, "_filled", _broken)
    with pytest.raises(FigureError, match=re.escape("figure not drawn: RuntimeError: the renderer is broken")):
        result.plot()
    assert issubclass(FigureError, OutputError) and FigureError.exit_code == 2
    result.write(tmp_path / "out")
    assert sorted(f.name for f in (tmp_path / "out").iterdir()) == ["summary.json", "trajectory.csv"]


def test_a_long_title_is_shrunk_to_the_figure_width(tmp_path):
    """A 500-character name is cut to MAX_NAME characters and the title's font shrunk
    until it fits the figure's width."""
    cfg = tmp_path / "case.toml"
    cfg.write_text(SEED_SHORT.replace(NAME, f"name = '{'$n' * 250}'"))
    fig = fd.run(cfg, progress=False).plot()
    title = fig._suptitle
    assert drawn_text(title.get_text()).startswith(shorten("$n" * 250) + ":")
    assert title.get_window_extent(fig.canvas.get_renderer()).width <= fig.bbox.width


def test_every_figure_function_raises_a_figure_error(monkeypatch):
    """convergence/tracking as PNG and as Figure: a draw that fails (here: one flat-output
    name for two outputs) or a renderer that fails is a FigureError, never the raw error."""
    from types import SimpleNamespace

    import numpy as np

    from flatdisc.figures import comparison

    h = [0.1, 0.05]
    curves = [("$\\frac{$", list(zip(h, h, strict=True)))]
    t = np.linspace(0.0, 1.0, 5)
    run = SimpleNamespace(t=t, flat_plant=np.c_[t, t], flat_ref=np.zeros((5, 2)))
    assert comparison.tracking_png([("$$", run)], ["\\frac{", "x"], "$")[:4] == b"\x89PNG"
    with pytest.raises(FigureError, match="IndexError"):
        comparison.tracking_png([("a", SimpleNamespace(t=t, flat_plant=np.c_[t], flat_ref=np.c_[t]))], ["x", "y"], "t")
    monkeypatch.setattr(render, "_filled", _broken)
    for call in (
        lambda: comparison.convergence_png(curves, "t"),
        lambda: comparison.convergence_figure(curves, "t"),
        lambda: comparison.tracking_png([("a", run)], ["x", "y"], "t"),
        lambda: comparison.tracking_figure([("a", run)], ["x", "y"], "t"),
    ):
        with pytest.raises(FigureError, match="RuntimeError: the renderer is broken"):
            call()


def test_characters_without_a_glyph_are_one_warning_line(tmp_path, monkeypatch, capsys):
    """A name and a unit in CJK script (not in DejaVu Sans): the figure is drawn, and
    matplotlib's many two-line glyph warnings become one line naming the characters."""
    import warnings

    cfg = tmp_path / "case.toml"
    cfg.write_text(
        SEED_SHORT.replace(NAME, "name = '名前'").replace(UNITS_AT, f"{UNITS_AT}\nstate_units = ['米', 'm', 'm', 'm']")
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # a glyph warning passed on would fail the command
        code = main(["run", str(cfg), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 0, err
    glyphs = [line for line in err.splitlines() if "drawn as boxes" in line]
    assert glyphs == ["flatdisc: warning: figure.png: characters its font does not have are drawn as boxes: 名 前 米"]
    assert "UserWarning" not in err
    assert (tmp_path / "out" / "figure.png").read_bytes()[:4] == b"\x89PNG"
