"""The discrete tracking controller of the sampled-data loop.

With the model's linearizing coordinates z = Φ(ξ), the references z*[k], v*[k] of
:mod:`.reference` and a gain K (:mod:`.gain`), the controller's output at sample k is

    v[k] = v*[k] + K (z[k] − z*[k]),

so that the error e = z − z* of z⁺ = A_h z + B_h v obeys e⁺ = (A_h + B_h K) e. This is
python-control's state feedback with desired state x_d = z*, desired input u_d = v*
(``create_statefbk_iosystem``), except for the sign: python-control's u = u_d − K(x − x_d).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .reference import DiscreteReference
from .spec import control_gain_matrix


@dataclass(frozen=True)
class TrackingController:
    """v = v* + K (z − z*) along a discrete reference; ``K`` is (m, n)."""

    K: np.ndarray
    reference: DiscreteReference

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, dtype=float))

    @classmethod
    def from_control(cls, gain: Any, reference: DiscreteReference) -> TrackingController:
        """The controller of python-control's gain K_c (u = u_d − K_c(x − x_d)), passed as is:
        ``control.place(A_h, B_h, poles)`` or the (K, S, E) tuple of ``control.dlqr``; K = −K_c."""
        return cls(-control_gain_matrix(gain), reference)

    @property
    def K_control(self) -> np.ndarray:
        """The gain in python-control's convention, K_c = −K (for ``create_statefbk_iosystem``)."""
        return -self.K

    @property
    def steps(self) -> int:
        """The number of samples N the reference defines an input for (k = 0..N−1)."""
        return len(self.reference.v)

    @property
    def zd(self) -> np.ndarray:
        """The desired states z*[k], k = 0..N (python-control's x_d)."""
        return self.reference.z

    @property
    def vd(self) -> np.ndarray:
        """The desired inputs v*[k], k = 0..N−1 (python-control's u_d)."""
        return self.reference.v

    def output(self, k: int, z: np.ndarray) -> np.ndarray:
        """v[k] = v*[k] + K (z − z*[k]) for a batch z of shape (B, n) (or (n,))."""
        return self.reference.v[k] + (np.asarray(z, dtype=float) - self.reference.z[k]) @ self.K.T
