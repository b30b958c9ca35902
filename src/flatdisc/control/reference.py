"""Discrete reference trajectories from flat-output references φ*(t).

The continuous flat flag of the references gives z_c*(t) = T_c⁻¹ (φ*_i, φ*_i', …,
φ*_i^{(κ_i−1)})_i exactly (symbolic derivatives). The discrete flat output of (A_h, B_h)
is sampled on it, y_d*[k] = L_h z_c*(kh), and the discrete flat parametrization gives

    z*[k] = T_h⁻¹ (y_d*_i[k], y_d*_i[k+1], …, y_d*_i[k+κ_i−1])_i,
    v*[k] = M_h⁻¹ (y_d*[k+κ] − N_h z*[k]),

so z*[k+1] = A_h z*[k] + B_h v*[k] holds to rounding for every map. For α = 0 on a
Brunovsky chain these are the paper's forward differences of the sampled references.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..certificate.linear import FlatStructure
from ..errors import ConfigError
from ..lazy_import import sympy as sp
from ..scheme.linear_scheme import LinearScheme


@dataclass(frozen=True)
class DiscreteReference:
    """Samples k = 0..N: times t, references φ*(kh) (N+1, m), z* (N+1, n), v* (N, m)."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    t: np.ndarray
    flat: np.ndarray
    z: np.ndarray
    v: np.ndarray


def _derivatives(refs: Sequence[sp.Expr], t: sp.Symbol, orders: Sequence[int], times: np.ndarray) -> np.ndarray:
    """(φ*_i, φ*_i', …, φ*_i^{(orders_i − 1)})_i at the given times, exact derivatives."""
    exprs = []
    for ref, k in zip(refs, orders, strict=True):
        bad = ref.free_symbols - {t}
        if bad:
            raise ConfigError(f"reference {ref} depends on {', '.join(map(str, bad))}; only t is allowed")
        exprs.extend(sp.diff(ref, t, j) for j in range(k))
    for ref, e in zip([r for r, k in zip(refs, orders, strict=True) for _ in range(k)], exprs, strict=True):
        if e.has(sp.DiracDelta, sp.Heaviside, sp.sign, sp.Abs, sp.Piecewise, sp.Derivative, sp.Subs):
            raise ConfigError(
                f"reference {ref} is not smooth enough: the flat parametrization needs its derivatives up to "
                f"order {max(orders) - 1}, and one of them is {e}"
            )
    fn = sp.lambdify([t], exprs, modules="numpy", cse=True)
    with np.errstate(all="ignore"):
        try:
            cols = [np.broadcast_to(np.asarray(c, dtype=float), times.shape) for c in fn(times)]
        except (TypeError, ValueError, NameError, ZeroDivisionError) as exc:
            raise ConfigError(f"the reference cannot be evaluated on the horizon: {exc}") from None
    flag = np.column_stack(cols)
    if not np.isfinite(flag).all():
        raise ConfigError("the reference or its derivatives are not finite on the horizon")
    return flag


def continuous_flag(
    refs: Sequence[sp.Expr], t: sp.Symbol, kappa: Sequence[int], structure: FlatStructure, times: np.ndarray
) -> np.ndarray:
    """z_c*(t) at the given times, (len(times), n), from exact derivatives of φ*."""
    return structure.state_from_flag(_derivatives(refs, t, kappa, times))


def continuous_nominal(
    refs: Sequence[sp.Expr], t: sp.Symbol, structure: FlatStructure, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(z_c*(t), v_c*(t)) of z' = Az + Bv along the references: v = M⁻¹(φ*^{(κ)} − N z)."""
    kappa = structure.kappa
    full = _derivatives(refs, t, [k + 1 for k in kappa], times)
    ends = np.cumsum([k + 1 for k in kappa])
    top = full[:, ends - 1]
    flag = np.delete(full, ends - 1, axis=1)
    z = structure.state_from_flag(flag)
    return z, structure.input_from_top(z, top)


def discrete_reference(
    lin: LinearScheme,
    continuous: FlatStructure,
    refs: Sequence[sp.Expr],
    t: sp.Symbol,
    steps: int,
) -> DiscreteReference:
    """z*[k], v*[k] for k = 0..steps from the discrete flat parametrization of (A_h, B_h)."""
    if len(refs) != len(continuous.kappa):
        raise ConfigError(f"{len(refs)} references for {len(continuous.kappa)} flat outputs")
    d = lin.structure
    extra = max(d.kappa)
    times = lin.h * np.arange(steps + 1 + extra)
    _require_resolved(refs, t, d.kappa, lin.h, times)
    zc = continuous_flag(refs, t, continuous.kappa, continuous, times)
    yd = zc @ d.L.T  # (N+1+extra, m)
    count = steps + 1
    flag = np.concatenate(
        [np.stack([yd[j : j + count, i] for j in range(k)], axis=-1) for i, k in enumerate(d.kappa)], axis=-1
    )
    z = d.state_from_flag(flag)
    top = np.column_stack([yd[k : k + steps, i] for i, k in enumerate(d.kappa)])
    v = d.input_from_top(z[:steps], top)
    flat_ref = zc[:count] @ continuous.L.T
    return DiscreteReference(times[:count], flat_ref, z, v)


def _require_resolved(refs: Sequence[sp.Expr], t: sp.Symbol, kappa: Sequence[int], h: float, times: np.ndarray) -> None:
    """Refuse a step h too small for the discrete reference to mean anything.

    z*[k] and v*[k] are κ_i-th differences of samples of φ*_i divided by h^κ_i (the
    forward differences Δ^κ φ*/h^κ for α = 0); in double precision such a quotient carries
    the rounding error 2^κ eps max|φ*| / h^κ, while its value is of the size of φ*^(κ). A
    ConfigError when the rounding error reaches S = max|φ*^(κ)| + (1 + max|φ*|)/(1 s)^κ (the
    κ-th derivative, with the floor of a manoeuvre of the reference's size within a second,
    for references whose κ-th derivative vanishes): every digit of v* is then lost.
    Checked on at most ~2000 of the sample times."""
    eps = float(np.finfo(float).eps)
    sub = times[:: max(1, len(times) // 2000)]
    flag = _derivatives(refs, t, [k + 1 for k in kappa], sub)
    ends = np.cumsum([k + 1 for k in kappa])
    for i, k in enumerate(kappa):
        size = float(np.abs(flag[:, ends[i] - k - 1]).max())
        top = float(np.abs(flag[:, ends[i] - 1]).max())
        scale = top + (1.0 + size)
        noise = 2.0**k * eps * (1.0 + size) / h**k
        if noise >= scale:
            bound = (2.0**k * eps * (1.0 + size) / scale) ** (1.0 / k)
            raise ConfigError(
                f"h = {h:g} is too small for the discrete reference: it divides differences of samples of "
                f"flat output {i + 1} by h^{k}, whose rounding error 2^{k}·eps·(1 + max|φ*|)/h^{k} = {noise:.3g} "
                f"reaches the size {scale:.3g} of φ*^({k}) (max|φ*^({k})| + (1 + max|φ*|)/(1 s)^{k}); "
                f"every digit is lost below h ≈ {bound:.3g}"
            )
