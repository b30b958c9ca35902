"""Minimal dynamic extension for systems not affine in u, the trig algebra, and configs
that give flat outputs only (sizes checked after the derivation, missing values filled)."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import flatdisc as fd
from flatdisc.certificate.derive import _Algebra, derive
from flatdisc.config import from_dict, load, read_toml
from flatdisc.io.progress import StderrProgress

DATA = Path(__file__).parent / "data"


def _flag(problem, chains):
    """The reference's flag (φ_i, φ_i', …) at t = 0, numerically."""
    t = problem.time
    vals = {p: v for p, v in problem.system.parameters.items()}
    return [float(sp.diff(e, t, k).subs(vals).subs(t, 0)) for e, c in zip(problem.reference, chains) for k in range(c)]


def test_algebra_reduces_modulo_the_circle():
    th, x = sp.symbols("th x", real=True)
    alg = _Algebra({"th", "x"})
    alg.register([sp.sin(th)], [th])
    S, C = alg.pairs[th]
    e = alg.to_alg(x * sp.sin(th) ** 2 + x * sp.cos(th) ** 2 - x)
    assert alg.reduce(e) == 0
    # sin(2θ) and tan θ are written in (S, C); the derivative follows S' = C θ', C' = −S θ'
    e = alg.to_alg(sp.sin(2 * th) * sp.tan(th))
    assert alg.reduce(e - 2 * S**2) == 0
    d = alg.lie(alg.to_alg(sp.sin(th) ** 2), {th: x})
    assert alg.reduce(d - 2 * S * C * x) == 0
    # a common factor S² = 1 − C² is cancelled: (1 − C²)/(S x) = S/x
    assert alg.reduce((1 - C**2) / (S * x) - S / x) == 0
    assert sp.count_ops(alg.reduce((1 - C**2) / (S * x))) <= 2


def test_rank_uses_consistent_points():
    th = sp.Symbol("th", real=True)
    alg = _Algebra({"th"})
    alg.register([sp.sin(th)], [th])
    S, C = alg.pairs[th]
    # [[S², S], [S C, C]]: rank 1 only because S²: S = S C : C — and 1 − C² is S²
    assert alg.rank(sp.Matrix([[1 - C**2, S], [S * C, C]]), random.Random(0)) == 1


def test_kinematic_car_prolongs_only_the_speed():
    """θ' = (v/b) tan δ: one compensator state (the speed), δ = atan(b(…)/v²)."""
    problem_raw, _ = read_toml(DATA / "kincar_flat_outputs.toml")
    problem = from_dict(problem_raw)
    sys_ = problem.system
    x, y, th = sys_.states
    d = derive(sys_, [x, y])
    assert d.prolongations == 1 and d.chains == (2, 2) and sum(d.chains) == sys_.n + d.prolongations
    c = d.certificate.certificate
    (s,) = c.compensator_states
    v, delta = sys_.inputs
    assert c.feedback[0] == s and c.feedback[1].has(sp.atan)
    # the closed loop is linear: x'' = v1, y'' = v2 (checked independently of verify)
    b = sp.Symbol("b", real=True)
    v1, v2 = c.new_inputs
    F = {x: s * sp.cos(th), y: s * sp.sin(th), th: s / b * sp.tan(c.feedback[1]), s: c.compensator_dynamics[0]}
    xdd = sum(sp.diff(s * sp.cos(th), k) * f for k, f in F.items())
    ydd = sum(sp.diff(s * sp.sin(th), k) * f for k, f in F.items())
    assert sp.simplify(xdd - v1) == 0 and sp.simplify(ydd - v2) == 0


def test_not_flat_outputs_of_a_non_affine_system_are_refused():
    problem = from_dict(read_toml(DATA / "kincar_flat_outputs.toml")[0])
    x, y, th = problem.system.states
    with pytest.raises(fd.FlatnessError):
        derive(problem.system, [x, th])


def test_progress_lines(capsys):
    import io

    out = io.StringIO()
    problem = from_dict(read_toml(DATA / "kincar_flat_outputs.toml")[0])
    x, y, _ = problem.system.states
    derive(problem.system, [x + 0 * y, y], seed=7, progress=StderrProgress(delay=0.0, stream=out))
    lines = out.getvalue().splitlines()
    assert lines and all(line.startswith("derive [") for line in lines)
    assert any("decoupling matrix" in line for line in lines) and any("verif" in line for line in lines)


def test_flat_outputs_config_fills_initial_compensator_and_operating_point():
    problem = load(DATA / "kincar_flat_outputs.toml")
    assert problem.derived
    y0 = problem.simulation.initial_compensator
    x0 = problem.simulation.initial_state
    assert len(y0) == 1
    xi = dict(zip((*problem.system.states, *problem.certificate.compensator_states), (*x0, *y0)))
    vals = dict(problem.system.parameters)
    z = [float(e.subs(vals).subs(xi)) for e in problem.certificate.coordinates]
    # Φ(x0, y0) matches the reference's flag at t = 0 where the state allows: the speed is 2 m/s
    assert np.allclose(z, _flag(problem, (2, 2)), atol=0.06)
    assert problem.system.operating_point == (*x0, *y0)


def test_all_size_mismatches_in_one_error():
    raw, _ = read_toml(DATA / "kincar_flat_outputs.toml")
    raw["controller"] = {"poles": [0.9, 0.9, 0.9, 0.9, 0.9]}
    raw["simulation"] = {**raw["simulation"], "initial_compensator": [0.0, 0.0]}
    raw["system"] = {**raw["system"], "operating_point": [0.0, 0.0]}
    with pytest.raises(fd.ConfigError) as info:
        from_dict(raw)
    msg = str(info.value)
    assert "3 size mismatch" in msg and "1 compensator state" in msg
    for key in ("poles", "initial_compensator", "operating_point"):
        assert key in msg
    raw["controller"] = {"gain": [[1.0, 2.0, 3.0]]}
    with pytest.raises(fd.ConfigError, match="gain has shape 1×3, expected 2×4"):
        from_dict(raw)


@pytest.mark.slow
@pytest.mark.parametrize("name, chains", [("crane", (4, 4)), ("trailer", (3, 3))])
def test_crane_and_trailer_from_flat_outputs(name, chains):
    raw, _ = read_toml(DATA / f"{name}_flat_outputs.toml")
    problem = from_dict(raw)
    assert problem.derived
    cert = problem.certificate
    r = len(cert.compensator_states)
    assert r == 2 and sum(chains) == problem.system.n + r
    vc = fd.verify(problem.system, cert)
    assert vc.kappa == chains
    if name == "trailer":
        # the first compensator state is the car's speed; the steering angle is solved for
        assert cert.feedback[0] == cert.compensator_states[0] and cert.feedback[1].has(sp.atan)


def test_output_components_variant_gives_the_trailer_speed():
    """The fallback that prolongs μ = Cᵀ φ^{(ρ)} (the trailer's own speed v cos(θ₀ − θ₁))
    instead of the acting input v gives another valid certificate of the same dimension."""
    from flatdisc.certificate.derive import _angle_bases, _extend, _quiet

    problem = from_dict(read_toml(DATA / "trailer_flat_outputs.toml")[0])
    sys_ = problem.system
    x, y, th0, th1 = sys_.states
    d1 = sp.Symbol("d1", real=True)
    phi = [x - d1 * sp.cos(th1), y - d1 * sp.sin(th1)]
    draft = _extend(sys_, phi, None, 0, "y", "v", _quiet, _angle_bases(sys_, phi)[-1], True)
    assert draft.chains == (3, 3) and len(draft.certificate.compensator_states) == 2
    s = draft.certificate.compensator_states[0]
    assert sp.simplify(draft.certificate.feedback[0] - s / sp.cos(th0 - th1)) == 0
    assert fd.verify(sys_, draft.certificate).kappa == (3, 3)
