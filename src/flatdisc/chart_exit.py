"""Why a state left the chart: one enumeration for the scheme, the sweep, the reports and
the exported C.

A chart exit is a point where the lifted step F_h = Φ⁻¹(A_hΦ + B_h v) or the feedback ψ
cannot be evaluated: the closed-form Φ⁻¹ meets a negative discriminant or a vanishing
denominator, Newton's method for Φ⁻¹ fails or meets a singular DΦ, or ψ has a vanishing
denominator. Batched code records one :class:`ChartExit` code per sample (an ``int8``
array, ``OK`` where the sample is fine); :class:`flatdisc.errors.ChartError` carries the
code of the event it reports; the exported C returns ``FLATDISC_ERR_<NAME>`` with the
same value, and ``flatdisc_strerror`` the same text.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class ChartExit(IntEnum):
    """The kinds of chart exit. Values are stable: they are the exported C error codes."""

    OK = 0
    DISCRIMINANT = 1
    SINGULAR_INVERSE = 2
    NOT_FINITE = 3
    BRANCH = 4
    NEWTON = 5
    NEWTON_SINGULAR = 6
    FEEDBACK_SINGULAR = 7
    FEEDBACK_NOT_FINITE = 8
    NO_GUESS = 9
    BOUNDARY = 10

    @property
    def message(self) -> str:
        """One line saying what happened, shared by Python's errors and C's strerror."""
        return _MESSAGES[self]

    @property
    def c_name(self) -> str:
        """The macro of the exported C: ``FLATDISC_OK`` or ``FLATDISC_ERR_<NAME>``."""
        return "FLATDISC_OK" if self is ChartExit.OK else f"FLATDISC_ERR_{self.name}"

    @property
    def label(self) -> str:
        """A lower-case identifier for files (CSV, JSON): ``negative_discriminant`` …"""
        return self.name.lower()


_MESSAGES = {
    ChartExit.OK: "ok",
    ChartExit.DISCRIMINANT: "negative discriminant of the closed-form inverse (left the chart)",
    ChartExit.SINGULAR_INVERSE: "vanishing denominator of the closed-form inverse (on the chart boundary)",
    ChartExit.NOT_FINITE: "the inverse is not finite here",
    ChartExit.BRANCH: "the inverse does not satisfy phi(xi) = z (another branch of the inverse)",
    ChartExit.NEWTON: "Newton's method for the inverse did not converge",
    ChartExit.NEWTON_SINGULAR: "singular Jacobian of phi during Newton's method (on the chart boundary)",
    ChartExit.FEEDBACK_SINGULAR: "vanishing denominator of the feedback psi (on the chart boundary)",
    ChartExit.FEEDBACK_NOT_FINITE: "the feedback psi is not finite",
    ChartExit.NO_GUESS: "Newton's method for the inverse needs a guess (the current state)",
    ChartExit.BOUNDARY: "the state reached a factor of the chart boundary",
}


def codes(shape: tuple[int, ...] | int) -> np.ndarray:
    """An array of ``ChartExit.OK`` codes (``int8``) of the given batch shape."""
    return np.zeros(shape, dtype=np.int8)
