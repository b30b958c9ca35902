"""The expression parser's corpus (issue 14): non-real and degenerate constants, parameter
values that make a denominator vanish, expression blow-ups bounded up front, long sums,
printouts that parse back, and names that would alias (fullwidth letters, SymPy constants,
Python keywords). Every refusal is one ConfigError line (exit 2) naming the key and the text
or the limit."""

from __future__ import annotations

import pytest

from flatdisc.cli import bundled_example

from .corpus import SEED, Case, check, run_case

assert '"x3 + x4*u2"' in SEED  # where _dyn puts the hostile text

FLAT_OUTPUTS = bundled_example("seed_flat_outputs").read_text()
DISCRETE = bundled_example("discrete_nonflat").read_text()
KINCAR = bundled_example("kincar").read_text()

DYN = '"x3 + x4*u2"'  # the seed's second dynamics, where the hostile text goes


def _dyn(extra: str) -> list[tuple[str, str]]:
    return [(DYN, f'"x3 + x4*u2 + {extra}"')]


#: the seed with a parameter k that divides the feedback (x3' = k·u1, u1 = (…)/(k·(…))):
#: verified for every k symbolically, not finite for k = 0 numerically
K_FEEDBACK = [
    ('name = "seed-example"', 'name = "seed-example"\n[parameters]\nk = 0\n'),
    ('"x3 + x4*u2", "u1"', '"x3 + x4*u2", "k*u1"'),
    (
        'feedback = ["((1 + x3)*v1 - x4*v2 - (1 + x3)**2*y**2)/(1 + x3 - x4*y)"',
        'feedback = ["((1 + x3)*v1 - x4*v2 - (1 + x3)**2*y**2)/(k*(1 + x3 - x4*y))"',
    ),
]
REF0 = '"0.3 + 0.05*sin(0.4*pi*t)"'

#: a double integrator a'' = u whose first state, or a parameter, is renamed
SMALL = """name = "small"
[parameters]
c = 2.0
[system]
states = ["a", "b"]
inputs = ["u"]
dynamics = ["b", "c*u"]
[linearization]
new_inputs = ["v"]
feedback = ["v/c"]
coordinates = ["a", "b"]
[discretization]
map = "exact"
h = 0.1
"""


def _small(state: str | None = None, parameter: str | None = None) -> str:
    text = SMALL
    if state is not None:
        text = text.replace('"a"', f'"{state}"')
    if parameter is not None:
        text = text.replace("c = 2.0", f'"{parameter}" = 2.0').replace("c*u", f"{parameter}*u")
        text = text.replace("v/c", f"v/{parameter}")
    return text


#: names that are SymPy constants, printed values or Python keywords: refused clearly
REFUSED_NAMES = {
    "E": "function or constant",
    "I": "function or constant",
    "pi": "function or constant",
    "oo": "function or constant",
    "zoo": "function or constant",
    "nan": "function or constant",
    "exp": "function or constant",
    "Abs": "function or constant",
    "lambda": "Python keyword",
    "if": "Python keyword",
    "None": "Python keyword",
    "True": "Python keyword",
}
#: names SymPy uses for something else: plain symbols in the parser and the verifier alike
PLAIN_NAMES = ["S", "N", "beta", "gamma", "Q", "O", "zeta", "e", "t", "Symbol", "x"]

CASES = [
    # -- non-real constants anywhere -----------------------------------------------------
    Case("parse-complex-exponent", ["check", "{config}"], 2, r"dynamics\[1\]: the constant 'sqrt\(-1\)' = I is not a real",
         replace=_dyn("x1**sqrt(-1)")),
    Case("parse-complex-log", ["check", "{config}"], 2, r"dynamics\[1\].*'log\(-1\)' = I\*pi is not a real",
         replace=_dyn("x2**log(-1)")),
    Case("parse-complex-cube-root", ["check", "{config}"], 2, r"\(-1\)\*\*\(1/3\) is not a real",
         replace=_dyn("(-1)**(1/3)*x1")),
    Case("parse-complex-asin", ["check", "{config}"], 2, r"asin\(2\).* is not a real", replace=_dyn("asin(2)*x1")),
    Case("parse-complex-certificate", ["check", "{config}"], 2, r"coordinates\[3\]: .*sqrt\(-2\).* is not a real",
         replace=[('"x4", "(1 + x3)*y"]', '"x4 + 0*sqrt(-2)", "(1 + x3)*y"]')]),
    Case("parse-complex-reference", ["run", "{config}", "--out", "{out}"], 2,
         r"\[reference\] flat_outputs\[0\]: the constant 'sqrt\(-1\)' = I is not a real",
         replace=[(REF0, '"0.3 + sqrt(-1)*sin(0.4*pi*t)"')]),
    Case("parse-complex-candidate", ["analyze", "{config}", "--candidate", "x1**sqrt(-1)", "--candidate", "x4"], 2,
         r"--candidate\[0\]: the constant 'sqrt\(-1\)' = I is not a real"),
    Case("parse-complex-discrete-map", ["analyze", "{config}"], 2, r"map\[2\]: the constant 'log\(-2\)'.* is not a real",
         config=DISCRETE, replace=[('"x3 + x1*u2 + x2*u1"', '"x3 + x1*u2 + x2*u1 + log(-2)"')]),
    Case("parse-complex-discrete-flat-output", ["analyze", "{config}"], 2, r"flat_output.*'sqrt\(-1\)' = I is not a real",
         config=DISCRETE, replace=[('map = ["u1"', 'flat_output = ["x1*sqrt(-1)", "x2"]\nmap = ["u1"')]),
    Case("parse-complex-custom-map", ["check", "{config}"], 2, r"\[discretization\] d2\[0\]: .*acos\(3\).* is not a real",
         replace=[("map = \"alpha\"      # D'(z, rho) = (z, z + rho): explicit Euler on the linear side\nalpha = 0.0",
                   'map = "custom"\nd1 = ["q"]\nd2 = ["q + w*acos(3)"]')]),
    Case("parse-complex-derive-flat-output", ["derive", "{config}"], 2, r"flat_outputs.*'sqrt\(-1\)' = I is not a real",
         config=FLAT_OUTPUTS, replace=[('"x1 - x2**2"', '"x1 - x2**2 + sqrt(-1)"')]),
    # -- degenerate folds --------------------------------------------------------------------
    Case("parse-log-base-zero", ["check", "{config}"], 2, r"dynamics\[1\]: log to the base 0", replace=_dyn("log(x1, 0)")),
    Case("parse-log-base-one", ["check", "{config}"], 2, r"log to the base 1", replace=_dyn("log(x1, 1)")),
    Case("parse-atan2-nan", ["check", "{config}"], 2, r"'atan2\(0, 0\)' is not finite", replace=_dyn("atan2(0, 0)*x1")),
    Case("parse-tan-pole", ["check", "{config}"], 2, r"is not finite \(it evaluates to zoo\)", replace=_dyn("tan(pi/2)")),
    Case("parse-zero-negative-power", ["check", "{config}"], 2, r"division by zero", replace=_dyn("x1*0**-1")),
    Case("parse-division-by-folded-zero", ["check", "{config}"], 2, r"division by zero \('x1 - x1' is 0\)",
         replace=_dyn("1/(x1 - x1)")),
    Case("parse-param-zero-feedback", ["check", "{config}"], 2,
         r"\[linearization\] feedback\[0\] = .*/\(k\*.* is not finite and real for the parameter value\(s\) k = 0",
         replace=K_FEEDBACK),
    Case("parse-param-zero-feedback-run", ["run", "{config}", "--out", "{out}"], 2, r"feedback\[0\].*k = 0",
         replace=K_FEEDBACK),
    Case("parse-param-zero-dynamics", ["run", "{config}", "--out", "{out}"], 2,
         r"\[system\] dynamics\[2\] = v\*tan\(delta\)/b is not finite .* b = 0", config=KINCAR,
         replace=[("b = 3.0", "b = 0")], timeout=60),
    Case("parse-param-zero-discrete-map", ["analyze", "{config}"], 2,
         r"\[discrete_system\] map\[0\] = u1/k is not finite .* k = 0", config=DISCRETE,
         replace=[('name = "discrete-nonflat"', 'name = "discrete-nonflat"\n[parameters]\nk = 0\n'),
                  ('map = ["u1"', 'map = ["u1/k"')]),
    Case("parse-param-negative-root", ["check", "{config}"], 2, r"dynamics\[2\].*k = -1 \(it contains",
         replace=[('name = "seed-example"', 'name = "seed-example"\n[parameters]\nk = -1\n'),
                  ('"x3 + x4*u2", "u1"', '"x3 + x4*u2", "u1 + x1*sqrt(k)"')]),
    # -- blow-ups bounded up front (each answers in seconds) --------------------------------------
    Case("parse-power-tower", ["check", "{config}"], 2, r"1234 digits exceeds the limit of 100 digits",
         replace=_dyn("((2**64)**64)**64"), timeout=60),
    Case("parse-folded-exponent", ["check", "{config}"], 2, r"exponent 4096 .*exceeds the limit of 64",
         replace=_dyn("(x1**64)**64"), timeout=60),
    Case("parse-product-exponent", ["check", "{config}"], 2, r"exponent 128 .*exceeds the limit of 64",
         replace=_dyn("x1**64*x1**64"), timeout=60),
    Case("parse-expansion-terms", ["check", "{config}"], 2, r"dynamics\[1\]: its expansion has more than 1000 terms",
         replace=_dyn("(x1 + x2 + x3 + x4 + u1 + u2 + 1)**16"), timeout=60),
    # under the limit (924 terms): the failing certificate's message is not factored, so it answers
    Case("parse-expansion-under-the-limit", ["check", "{config}"], 3, r"FlatnessError: certificate fails",
         replace=_dyn("(x1 + x2 + x3 + x4 + u1 + u2 + 1)**6"), timeout=60),
    Case("parse-high-trig-degree-answers", ["check", "{config}"], 3, r"FlatnessError: certificate fails",
         replace=_dyn("sin(x1)**64*cos(x2)**64"), timeout=60),
    Case("parse-4000-digit-coefficient", ["check", "{config}"], 2, r"4000 digits .*exceeds the limit of 100 digits",
         replace=_dyn("7" * 4000 + "*x1"), timeout=60),
    Case("parse-folded-coefficient", ["check", "{config}"], 2, r"digits exceeds the limit of 100 digits",
         replace=_dyn("(10**60*x1)**64"), timeout=60),
    Case("parse-exp-tower", ["check", "{config}"], 2, r"beyond the range of a double", replace=_dyn("exp(exp(exp(100)))"),
         timeout=60),
    Case("parse-deep-unary", ["check", "{config}"], 2, r"nested deeper than the limit of 100 levels",
         replace=_dyn("- " * 300 + "x1"), timeout=60),
    # -- long sums parse -----------------------------------------------------------------------
    Case("parse-sum-1000-terms", ["check", "{config}"], 0, replace=_dyn(" + ".join(["x1 - x1"] * 500))),
    Case("parse-sum-4000-terms", ["check", "{config}"], 0, replace=_dyn(" + ".join(["0"] * 4000))),
    # -- printouts parse back: e in a flat output, derive --write, check of the written file ----------
    Case("parse-derive-write-e", ["derive", "{config}", "--write", "{tmp}/derived.toml"], 0,
         config=FLAT_OUTPUTS, replace=[('"x1 - x2**2"', '"x1 - x2**2 + exp(1)"')]),
    # -- [reference] with parameters --------------------------------------------------------------
    Case("parse-reference-numeric-parameter", ["run", "{config}", "--out", "{out}"], 0, outputs=True,
         replace=[('name = "seed-example"', 'name = "seed-example"\n[parameters]\nk = 1.0\n'),
                  (REF0, '"0.3 + 0.05*k*sin(0.4*pi*t)"')]),
    Case("parse-reference-symbolic-parameter", ["check", "{config}"], 2,
         r"\[reference\] flat_outputs\[0\]: parameter\(s\) k are symbolic",
         replace=[('name = "seed-example"', 'name = "seed-example"\n[parameters]\nk = "symbolic"\n'),
                  (REF0, '"0.3 + 0.05*k*sin(0.4*pi*t)"')]),
    # -- aliases: ASCII names only ------------------------------------------------------------------
    Case("parse-alias-fullwidth-parameter", ["check", "{config}"], 2,
         r"\[parameters\] .*'ｘ1' is not a valid symbol name: names are ASCII .*U\+FF58.*'x1'",
         replace=[('name = "seed-example"', 'name = "seed-example"\n[parameters]\n"ｘ1" = 2.0\n')]),
    Case("parse-alias-fullwidth-state", ["check", "{config}"], 2, r"states\[0\]: 'ｘ1' is not a valid symbol name",
         replace=[('states = ["x1"', 'states = ["ｘ1"')]),
    Case("parse-alias-fullwidth-expression", ["check", "{config}"], 2, r"non-ASCII character 'ｘ' \(U\+FF58\)",
         replace=_dyn("0*ｘ1")),
    Case("parse-alias-unicode-minus", ["check", "{config}"], 2, r"non-ASCII character '−' \(U\+2212\)",
         replace=_dyn("x1 − x1")),
    *[Case(f"parse-name-refused-{name}", ["check", "{config}"], 2, rf"states\[0\]: '{name}' is .*{why}",
           config=_small(state=name)) for name, why in REFUSED_NAMES.items()],
    *[Case(f"parse-name-plain-{name}", ["check", "{config}"], 0, config=_small(state=name)) for name in PLAIN_NAMES],
    *[Case(f"parse-name-plain-parameter-{name}", ["check", "{config}"], 0, config=_small(parameter=name))
      for name in ("S", "N", "beta", "gamma")],
    Case("parse-name-refused-parameter-E", ["check", "{config}"], 2, r"\[parameters\] E.*function or constant",
         config=_small(parameter="E")),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_case(case, tmp_path):
    check(case, tmp_path)


def test_derive_write_with_e_reads_back(tmp_path):
    """derive --write of a flat output containing e writes text (E) that check accepts, and
    the written certificate's flat output is the one given (e read back as exp(1))."""
    import sympy as sp

    from flatdisc.config.loader import load

    case = next(c for c in CASES if c.id == "parse-derive-write-e")
    code, _, err = run_case(case, tmp_path)
    assert code == 0, err
    problem = load(tmp_path / "derived.toml")
    x1, x2 = (next(s for s in problem.system.states if s.name == n) for n in ("x1", "x2"))
    assert sp.simplify(problem.certificate.coordinates[0] - (x1 - x2**2 + sp.E)) == 0


def test_plain_names_are_plain_symbols_in_the_verifier(tmp_path):
    """A state named like a SymPy function (gamma) is the same plain symbol in the parsed
    model and the verified certificate (A, B of the double integrator, c = 2 substituted)."""
    import numpy as np

    from flatdisc.certificate.verify import verify
    from flatdisc.config.loader import load

    path = tmp_path / "g.toml"
    path.write_text(_small(state="gamma", parameter="beta"))
    problem = load(path)
    assert [s.name for s in problem.system.states] == ["gamma", "b"]
    vc = verify(problem.system, problem.certificate)
    A, B = vc.numeric_AB()
    assert np.allclose(A, [[0, 1], [0, 0]]) and np.allclose(B, [[0], [1]])
