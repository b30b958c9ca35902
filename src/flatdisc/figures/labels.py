"""Readable labels for figure titles and printouts: the model-reset schedule of a closed-loop
run, unit groups, the comparison's scheme ids (map names: :mod:`flatdisc.maps.names`), and
manifold states as a reader reads them (a rotation matrix as its roll, pitch and yaw angles,
(cos θ, sin θ) as θ)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def reset_text(reset_every: int, h: float) -> str:
    """The reset schedule: 0 is never, 1 every step, N every N steps (N·h seconds)."""
    if reset_every <= 0:
        return "no model reset"
    if reset_every == 1:
        return "model reset every step"
    return f"model reset every {reset_every} steps ({reset_every * h:g} s)"


def unit_groups(units: Sequence[str] | None, count: int) -> list[tuple[str, list[int]]]:
    """Indices 0…count−1 grouped by unit, in order of first appearance; without units one
    group with the empty unit."""
    if not units:
        return [("", list(range(count)))]
    groups: dict[str, list[int]] = {}
    for i in range(count):
        groups.setdefault(units[i] if i < len(units) else "", []).append(i)
    return list(groups.items())


COMPARE_SCHEMES = {
    "flat-alpha-0": "flat, explicit Euler (α = 0)",
    "flat-alpha-0.5": "flat, midpoint (α = ½)",
    "flat-alpha-1": "flat, implicit Euler (α = 1)",
    "flat-exact": "flat, exact zero-order hold",
    "euler": "explicit Euler of ξ' = F(ξ, v)",
    "rk4": "RK4 of ξ' = F(ξ, v)",
}
"""`flatdisc compare`'s scheme ids as a reader names them: the lifted flatness-preserving
schemes ("flat, …") and the classical integrators of the extended system."""


def compare_scheme_name(scheme: str) -> str:
    """The readable name of a `flatdisc compare` scheme id (the id itself if unknown)."""
    return COMPARE_SCHEMES.get(scheme, scheme)


ATTITUDE_CONVENTION = "Z-X-Y"
"""The Euler angles a rotation matrix is shown by: R = R_z(ψ)·R_x(φ)·R_y(θ) (yaw ψ about z,
then roll φ about the new x, then pitch θ about the newest y; intrinsic, as in Mellinger &
Kumar 2011), whose yaw ψ = atan2(−R12, R22) is the quadrotor example's flat output. SciPy
names it ``Rotation.from_matrix(R).as_euler("ZXY")`` = (ψ, φ, θ)."""

ATTITUDE_NAMES = ("roll", "pitch", "yaw")
"""The angles of :func:`zxy_angles`, in its order."""

ATTITUDE_FORMULAS = ("φ = asin R₃₂", "θ = atan2(−R₃₁, R₃₃)", "ψ = atan2(−R₁₂, R₂₂)")

ATTITUDE_SHORT = (r"roll $\phi$", r"pitch $\theta$", r"yaw $\psi$")
"""The angles' legend entries (mathtext)."""


def zxy_angles(R: np.ndarray) -> np.ndarray:
    """(roll φ, pitch θ, yaw ψ) [rad] of rotation matrices R = R_z(ψ)·R_x(φ)·R_y(θ) given as
    their 9 entries row-major (shape (…, 9) → (…, 3)):

        φ = asin R32 ∈ [−π/2, π/2],  θ = atan2(−R31, R33),  ψ = atan2(−R12, R22) ∈ (−π, π]

    (R32 = sin φ, R31 = −cos φ sin θ, R33 = cos φ cos θ, R12 = −cos φ sin ψ, R22 = cos φ cos ψ).
    Singular at φ = ±π/2 (gimbal lock: θ and ψ are then not determined); R32 is clipped
    to [−1, 1] against rounding."""
    R = np.asarray(R, dtype=float)
    roll = np.arcsin(np.clip(R[..., 7], -1.0, 1.0))
    pitch = np.arctan2(-R[..., 6], R[..., 8])
    yaw = np.arctan2(-R[..., 1], R[..., 4])
    return np.stack([roll, pitch, yaw], axis=-1)


def circle_angle(q: np.ndarray) -> np.ndarray:
    """θ = atan2(s, c) ∈ (−π, π] of points (c, s) = (cos θ, sin θ) of S¹ (shape (…, 2) → (…))."""
    q = np.asarray(q, dtype=float)
    return np.arctan2(q[..., 1], q[..., 0])


def block_label(kind: str, states: Sequence[str], index: int, count: int) -> str:
    """A short plain-text name of a manifold block for CSV headers: "attitude" (SO3),
    "angle" (S1), the kind otherwise, numbered when there are several of the kind."""
    base = {"SO3": "attitude", "S1": "angle"}.get(kind, kind)
    return base if count == 1 else f"{base}{index + 1}"
