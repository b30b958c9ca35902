"""Tracking gains v = v* + K(z − z*) for z⁺ = A_h z + B_h v.

K is given, or from desired discrete poles (python-control ``place``) or a discrete LQR
(``dlqr``); python-control's convention is u = −K x, so flatdisc's K is minus theirs. A gain
given in python-control's convention (``ControllerSpec.convention = "python-control"``,
``ControllerSpec.from_control``) is negated here, so K_c from ``place``/``dlqr`` passed as is
gives the same closed loop A_h + B_h K = A_h − B_h K_c.
The error e = z − z* obeys e⁺ = (A_h + B_h K) e, which must be Schur stable.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import ConfigError, UnstableGainError
from .spec import ControllerSpec


def tracking_gain(spec: ControllerSpec, A_h: np.ndarray, B_h: np.ndarray) -> np.ndarray:
    """K (m × n) from the controller spec; a ConfigError when A_h, B_h or K is not finite."""
    n, m = B_h.shape
    if not (np.isfinite(A_h).all() and np.isfinite(B_h).all()):
        raise ConfigError(
            "A_h or B_h is not finite: the step h is far outside double precision (entries grow like h^κ)"
        )
    K = spec.flatdisc_gain()
    if K is not None:
        if K.shape != (m, n):
            raise ConfigError(f"[controller] gain has shape {K.shape}, expected ({m}, {n})")
        return K
    return _finite_gain(_computed_gain(spec, A_h, B_h))


def _finite_gain(K: np.ndarray) -> np.ndarray:
    """K itself if every entry is finite, else a ConfigError (placement or the Riccati
    equation overflowed: the weights, poles or h are out of double precision's range)."""
    if not np.isfinite(K).all():
        raise ConfigError(
            "[controller] the computed gain K is not finite (the poles, the LQR weights or the step h "
            "are beyond double precision)"
        )
    return K


def _computed_gain(spec: ControllerSpec, A_h: np.ndarray, B_h: np.ndarray) -> np.ndarray:
    """K from ``spec.poles`` (place) or ``spec.lqr`` (dlqr)."""
    import control

    if spec.poles is not None:
        poles = np.array(spec.poles)
        if not np.isfinite(poles).all():
            raise ConfigError("[controller] poles must be finite numbers (a NaN or inf pole is no point of the plane)")
        if np.any(np.abs(poles) >= 1):
            raise ConfigError("[controller] poles must lie inside the unit circle (discrete time)")
        if not np.allclose(np.sort_complex(poles), np.sort_complex(poles.conj())):
            raise ConfigError("[controller] complex poles must come in conjugate pairs")
        try:
            with warnings.catch_warnings():
                # place() may warn that its pole-robustness iteration did not converge; the
                # placed eigenvalues are recomputed and checked by the caller anyway
                warnings.simplefilter("ignore", UserWarning)
                return -np.asarray(control.place(A_h, B_h, poles), dtype=float)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise ConfigError(f"[controller] poles cannot be placed: {exc}") from None
    Q, R = (np.array(M, dtype=float) for M in spec.lqr)  # type: ignore[union-attr]
    try:
        with np.errstate(all="ignore"):
            K, _, _ = control.dlqr(A_h, B_h, Q, R)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as exc:
        raise ConfigError(f"[controller] lqr: {exc}") from None
    return -np.asarray(K, dtype=float)


def closed_loop_eigenvalues(A_h: np.ndarray, B_h: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Eigenvalues of A_h + B_h K, sorted by modulus (largest first)."""
    with np.errstate(all="ignore"):
        closed = A_h + B_h @ K
    if not np.isfinite(closed).all():
        raise ConfigError("A_h + B_h K overflows: the step h or the gain K is far too large")
    eig = np.linalg.eigvals(closed)
    return eig[np.argsort(-np.abs(eig), kind="stable")]


def require_schur(eigs: np.ndarray, *, allow_unstable: bool = False) -> None:
    """Refuse a gain whose closed loop has an eigenvalue on or outside the unit circle."""
    rho = float(np.abs(eigs).max())
    if rho >= 1 and not allow_unstable:
        worst = eigs[np.argmax(np.abs(eigs))]
        raise UnstableGainError(
            f"A_h + B_h K is not Schur stable: spectral radius {rho:.6g} ≥ 1 (eigenvalue {worst:.6g}); "
            "choose another gain or pass --allow-unstable"
        )
