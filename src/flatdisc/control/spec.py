"""What a config's ``[controller]`` asks for: the tracking gain K of v = v* + K(z − z*) given
directly, by the discrete poles of A_h + B_h K, or by a discrete LQR (Q, R).

A gain may be given in python-control's convention u = u_d − K_c (x − x_d) (``place``,
``dlqr``, ``create_statefbk_iosystem``); flatdisc's gain is then K = −K_c, so that the
closed loop e⁺ = (A_h + B_h K) e = (A_h − B_h K_c) e is the same. Poles and LQR weights
define the closed loop themselves and mean the same in either convention.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError

#: the accepted values of ``convention``: flatdisc's v = v* + K(z − z*), python-control's u = u_d − K(x − x_d)
CONVENTIONS = ("flatdisc", "python-control")


def check_convention(convention: object, where: str = "[controller] convention") -> str:
    """``convention`` itself when it is one of :data:`CONVENTIONS`, else a ConfigError naming them."""
    if not isinstance(convention, str) or convention not in CONVENTIONS:
        allowed = ", ".join(f"{c!r}" for c in CONVENTIONS)
        raise ConfigError(
            f"{where}: unknown gain convention {convention!r}; use one of {allowed} "
            "(flatdisc: v = v* + K (z - z*); python-control: u = u_d - K (x - x_d), so K_flatdisc = -K)"
        )
    return convention


def control_gain_matrix(result: Any) -> np.ndarray:
    """The gain K_c of a python-control result: ``control.place``'s matrix, or the first entry
    of ``control.dlqr``/``control.lqr``'s (K, S, E) tuple, as an (m, n) float array.

    A tuple of exactly three NumPy arrays whose first is 2-D is read as (K, S, E); anything
    else (a matrix as nested lists or tuples of numbers, an array) is the gain itself."""
    if (
        isinstance(result, tuple)
        and len(result) == 3
        and all(isinstance(a, np.ndarray) for a in result)
        and result[0].ndim == 2
    ):
        result = result[0]
    try:
        K = np.array(result, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"a python-control gain must be a matrix of numbers: {exc}") from None
    if K.ndim != 2 or not np.isfinite(K).all():
        raise ConfigError(f"a python-control gain must be a finite (m, n) matrix, got shape {K.shape}")
    return K


@dataclass(frozen=True)
class ControllerSpec:
    """One of: a gain matrix, desired discrete poles, or a discrete LQR (Q, R).

    ``convention`` says how ``gain`` is meant: ``"flatdisc"`` (default), v = v* + K(z − z*),
    or ``"python-control"``, u = u_d − K_c(x − x_d), i.e. K = −K_c. It does not change
    ``poles`` or ``lqr``, which fix the closed loop A_h + B_h K in either convention.
    """

    gain: tuple[tuple[float, ...], ...] | None = None
    poles: tuple[complex, ...] | None = None
    lqr: tuple[tuple[tuple[float, ...], ...], tuple[tuple[float, ...], ...]] | None = None
    convention: str = "flatdisc"

    def __post_init__(self) -> None:
        check_convention(self.convention, "ControllerSpec convention")
        given = [k for k in ("gain", "poles", "lqr") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ConfigError(
                f"a controller needs exactly one control law: gain, poles or lqr (got {', '.join(given) or 'none'})"
            )
        if self.poles is not None:
            for i, p in enumerate(self.poles):
                c = complex(p)
                if not (np.isfinite(c.real) and np.isfinite(c.imag)):
                    raise ConfigError(
                        f"poles[{i}] = {p} is not a finite number (a discrete pole lies inside the unit circle)"
                    )
        if self.gain is not None and not np.isfinite(np.array(self.gain, dtype=float)).all():
            raise ConfigError("the gain K must be a matrix of finite numbers")
        if self.lqr is not None:
            check_lqr_weights(*self.lqr)

    @classmethod
    def from_control(cls, result: Any) -> ControllerSpec:
        """A gain computed with python-control, as is: ``control.place(A_h, B_h, poles)`` or the
        tuple ``control.dlqr(A_h, B_h, Q, R)`` returns (its K is used); flatdisc's K = −K_c."""
        return cls(gain=as_rows(control_gain_matrix(result)), convention="python-control")

    def flatdisc_gain(self) -> np.ndarray | None:
        """``gain`` in flatdisc's convention (K of v = v* + K(z − z*)), or None without one."""
        if self.gain is None:
            return None
        K = np.array(self.gain, dtype=float)
        return -K if self.convention == "python-control" else K


def _symmetric(M: np.ndarray, name: str) -> np.ndarray:
    """M itself after checking that it is a finite square matrix with M = Mᵀ to rounding
    (|M_ij − M_ji| ≤ 1e-12 max(1, max|M|)), else a ConfigError naming the worst pair."""
    if M.ndim != 2 or M.shape[0] != M.shape[1] or not np.isfinite(M).all():
        raise ConfigError(f"{name} must be a finite square matrix, got shape {M.shape}")
    gap = np.abs(M - M.T)
    i, j = np.unravel_index(int(np.argmax(gap)), gap.shape)
    if gap[i, j] > 1e-12 * max(1.0, float(np.abs(M).max())):
        raise ConfigError(
            f"{name} must be symmetric: {name}[{i}][{j}] = {M[i, j]:g} but {name}[{j}][{i}] = {M[j, i]:g}"
        )
    return M


def check_lqr_weights(Q: Sequence[Sequence[float]], R: Sequence[Sequence[float]]) -> None:
    """The weights of the discrete LQR cost Σ zᵀQz + vᵀRv: Q symmetric positive
    semidefinite (λ_min(Q) ≥ −ε, ε = size·eps·max|λ(Q)|: the cost is bounded below) and R
    symmetric positive definite (λ_min(R) > size·eps·max|λ(R)|: the minimizing v is unique,
    R is inverted in the Riccati equation). Else a ConfigError naming the matrix and its
    offending eigenvalue."""
    eps = np.finfo(float).eps
    for name, M, definite in (("Q", Q, False), ("R", R, True)):
        A = _symmetric(np.array(M, dtype=float), name)
        lam = np.linalg.eigvalsh(A)
        floor = A.shape[0] * eps * max(float(np.abs(lam).max()), np.finfo(float).tiny)
        lo = float(lam.min())
        if definite and not lo > floor:
            raise ConfigError(
                f"R must be symmetric positive definite: its smallest eigenvalue is {lo:.6g} "
                "(R weights the new inputs v and is inverted by the Riccati equation)"
            )
        if not definite and lo < -floor:
            raise ConfigError(
                f"Q must be symmetric positive semidefinite: it has the eigenvalue {lo:.6g} < 0 "
                "(the cost zᵀQz would be unbounded below)"
            )


def as_rows(K: Sequence[Sequence[float]]) -> tuple[tuple[float, ...], ...]:
    """A matrix as a tuple of row tuples (the hashable form the spec stores)."""
    return tuple(tuple(float(c) for c in row) for row in K)
