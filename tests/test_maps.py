"""Discretization maps and the linear scheme Λ_h: closed forms and discrete flat outputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

import flatdisc as fd
from flatdisc.errors import MapError
from flatdisc.maps import Alpha, Custom, Exact
from flatdisc.maps.base import pair_from_matrices
from flatdisc.scheme.linear_scheme import discretize_linear

from .helpers import brunovsky

DOUBLE = (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]))
_Q, _W = sp.symbols("q w", real=True)
MIDPOINT = (_Q - _W / 2, _Q + _W / 2, _Q, _W)  # D'(q, w) = (q − w/2, q + w/2): α = ½ as a user map


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, 1.0])
def test_alpha_scheme_solves_the_implicit_relation(alpha):
    A, B = brunovsky((3, 2))
    h = 0.07
    s = discretize_linear(A, B, h, Alpha(alpha))
    eye = np.eye(5)
    # (I − hαA) A_h = I + h(1 − α)A and (I − hαA) B_h = hB
    assert np.allclose((eye - h * alpha * A) @ s.A_h, eye + h * (1 - alpha) * A, atol=1e-14)
    assert np.allclose((eye - h * alpha * A) @ s.B_h, h * B, atol=1e-14)


def test_alpha_zero_is_explicit_euler():
    A, B = brunovsky((3, 2))
    s = discretize_linear(A, B, 0.05, Alpha(0.0))
    assert np.array_equal(s.A_h, np.eye(5) + 0.05 * A)
    assert np.array_equal(s.B_h, 0.05 * B)
    assert np.allclose(s.structure.L, np.eye(5)[[0, 3]])


def test_exact_pair_is_the_matrix_exponential():
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    h = 0.3
    s = discretize_linear(A, B, h, Exact())
    block = np.zeros((6, 6))
    block[:4, :4], block[:4, 4:] = A, B
    E = expm(block * h)
    assert np.allclose(s.A_h, E[:4, :4], rtol=1e-12, atol=1e-13)
    assert np.allclose(s.B_h, E[:4, 4:], rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize(
    "dmap, coeff",
    [(Alpha(0.0), 0.0), (Alpha(1.0), -1.0), (Exact(), -0.5), (Alpha(0.5), -0.5)],
)
def test_discrete_flat_output_of_the_double_integrator(dmap, coeff):
    h = 0.1
    s = discretize_linear(*DOUBLE, h, dmap, reference_rows=np.array([[1.0, 0.0]]))
    # implicit Euler: z1 − h z2; exact ZOH and midpoint: z1 − (h/2) z2
    assert np.allclose(s.structure.L, [[1.0, coeff * h]], atol=1e-13)


def test_custom_map_equal_to_alpha_gives_the_same_scheme():
    q, w = sp.symbols("q w", real=True)
    custom = Custom.componentwise(q - w / 4, q + 3 * w / 4, q, w, 5)
    A, B = brunovsky((3, 2))
    a = discretize_linear(A, B, 0.05, custom)
    b = discretize_linear(A, B, 0.05, Alpha(0.25))
    assert np.allclose(a.A_h, b.A_h) and np.allclose(a.B_h, b.B_h)


@pytest.mark.parametrize(
    "d1, d2, fragment",
    [
        ("q + 1", "q + w", "axiom (i)"),
        ("q", "q + 2*w", "axiom (ii)"),
        ("q - w**2", "q + w - w**2", "not affine"),
    ],
)
def test_custom_maps_that_violate_the_axioms_are_rejected(d1, d2, fragment):
    from flatdisc.model.expressions import parse_expression

    q, w = sp.symbols("q w", real=True)
    syms = {"q": q, "w": w}
    with pytest.raises(MapError) as info:
        Custom.componentwise(parse_expression(d1, syms), parse_expression(d2, syms), q, w, 3)
    assert fragment in str(info.value)


def test_map_errors_are_input_errors_with_exit_code_2():
    assert MapError.exit_code == 2 and fd.FlatnessError.exit_code == 3


def test_alpha_out_of_range():
    with pytest.raises(fd.MapError):
        Alpha(1.5)


@pytest.mark.parametrize("kappa", [(8,), (6, 6, 2), (16,)])
@pytest.mark.parametrize("dmap", [Alpha(0.0), Alpha(1.0), Exact()], ids=repr)
def test_long_chains_at_small_steps_keep_their_structure(kappa, dmap):
    # A_h^j B_h has columns of size h^j; the structure must still be found
    A, B = brunovsky(kappa)
    s = discretize_linear(A, B, 0.001, dmap, reference_rows=np.eye(sum(kappa))[np.cumsum((0, *kappa[:-1]))])
    assert s.structure.kappa == kappa
    # the flat parametrization is consistent: T is invertible and M = L A_h^{κ−1} B_h is too
    assert np.linalg.cond(s.structure.M) < 1e12


@pytest.mark.parametrize("dmap", [Alpha(0.0), Alpha(0.3), Alpha(0.5), Alpha(1.0), Exact()], ids=repr)
def test_scipy_pair_equals_the_formula_of_the_map(dmap):
    # oracle: cont2discrete's gbt / zoh pair against A_h = (I + hM₂A)(I + hM₁A)⁻¹, B_h = hM₂B − A_h·hM₁B
    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(5, 5)), rng.normal(size=(5, 2))
    for h in (0.01, 0.1, 0.3):
        M1, M2 = dmap.matrices(A, h)
        cond = np.linalg.cond(np.eye(5) + h * M1 @ A)
        for got, want in zip(dmap.pair(A, B, h), pair_from_matrices(M1, M2, A, B, h), strict=True):
            assert np.abs(got - want).max() <= 1e-14 * cond * (1 + np.abs(want).max())


@pytest.mark.parametrize(
    "dmap", [Alpha(0.0), Alpha(0.25), Alpha(0.5), Alpha(1.0), Exact(), Custom.componentwise(*MIDPOINT, 3)], ids=repr
)
def test_the_order_of_a_map_is_that_of_its_pair(dmap):
    # ‖A_h − e^{Ah}‖ + ‖B_h − ∫₀ʰe^{As}ds B‖ = O(h^{p+1}) for a map of order p; the exact map is exact
    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 1))
    hs = 0.05 / 2.0 ** np.arange(4)
    errs = []
    for h in hs:
        block = np.zeros((4, 4))
        block[:3, :3], block[:3, 3:] = A, B
        E = expm(block * h)
        A_h, B_h = dmap.pair(A, B, h)
        errs.append(np.abs(A_h - E[:3, :3]).max() + np.abs(B_h - E[:3, 3:]).max())
    if dmap.order == math.inf:
        assert max(errs) < 1e-14
    else:
        assert abs(np.polyfit(np.log(hs), np.log(errs), 1)[0] - (dmap.order + 1)) < 0.1
