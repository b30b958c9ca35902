"""The linearizing coordinates of a verified certificate, compiled: z = Φ(ξ), DΦ(ξ),
ξ = Φ⁻¹(z), and the continuous flat outputs L·Φ(ξ).

Φ maps the extended state ξ = (x, y) to the Brunovsky coordinates z of z' = Az + Bv; its
inverse is closed form on the branch through the operating point where one exists,
else damped Newton from a guess (:mod:`flatdisc.scheme.inverse`). The fused step
kernels Φ → A_hΦ + B_hv → Φ⁻¹ of every lifted scheme built on these coordinates are
compiled once per (A_h, B_h) and kept here (:meth:`Coordinates.kernel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from ..lazy_import import sympy as sp
from ..model.manifold import StateSpace
from .codegen import VectorFunction
from .inverse import PhiInverse, given_closed_form, solve_closed_form
from .kernel import StepKernel

if TYPE_CHECKING:
    from ..certificate.verify import VerifiedCertificate

INVERSE_METHODS = ("auto", "closed-form", "newton")


def full_operating_point(vc: VerifiedCertificate, point: Sequence[float] | None) -> tuple[float, ...] | None:
    """An operating point of ξ = (x, y); a point of x alone is completed with y = 0."""
    if point is None:
        point = vc.system.operating_point
    if point is None:
        return None
    point = tuple(float(p) for p in point)
    n, r = vc.system.n, len(vc.certificate.compensator_states)
    if len(point) == n:
        point = point + (0.0,) * r
    if len(point) != n + r:
        raise ConfigError(f"operating point has {len(point)} entries; expected {n} (x) or {n + r} (x, y)")
    return point


class Coordinates:
    """Φ, DΦ, Φ⁻¹ and L·Φ of a verified certificate (parameters substituted), compiled;
    build it with :meth:`compile`."""

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    def __init__(
        self,
        xi: Sequence[sp.Symbol],
        z_syms: Sequence[sp.Symbol],
        phi_fn: VectorFunction,
        jac_fn: VectorFunction,
        flat_fn: VectorFunction,
        inverse: PhiInverse,
        operating_point: tuple[float, ...] | None,
        space: StateSpace | None = None,
    ) -> None:
        self.xi, self.z_syms = tuple(xi), tuple(z_syms)
        self.n = len(self.xi)  # ambient entries of ξ
        self.nz = len(self.z_syms)  # coordinates z (the dimension of the state manifold)
        self.space = space if space is not None else StateSpace(self.xi, ())
        self.phi_fn, self.jac_fn, self.flat_fn = phi_fn, jac_fn, flat_fn
        self.inverse, self.operating_point = inverse, operating_point
        self._kernels: dict[tuple[bytes, bytes], StepKernel] = {}

    @classmethod
    def compile(
        cls, vc: VerifiedCertificate, *, operating_point: Sequence[float] | None = None, inverse: str = "auto"
    ) -> Coordinates:
        """The coordinates of ``vc``. ``inverse`` is ``"auto"`` (closed form where it exists,
        else Newton), ``"closed-form"`` (a :class:`ConfigError` if there is none on the
        operating point's branch) or ``"newton"``."""
        if inverse not in INVERSE_METHODS:
            raise ConfigError(f"inverse must be 'auto', 'closed-form' or 'newton', not {inverse!r}")
        values = vc.system.parameter_values()
        xi = tuple(vc.xi)
        cert = vc.certificate
        space = StateSpace(xi, vc.system.manifolds)
        z_syms = cert.inverse_symbols or sp.symbols(f"z1:{len(vc.phi) + 1}", real=True)
        phi = [p.subs(values) for p in vc.phi]
        phi_fn = VectorFunction([xi], phi, name="phi")
        jac_fn = VectorFunction([xi], list(sp.Matrix(phi).jacobian(xi)), name="dphi")
        flat_fn = VectorFunction([xi], [e.subs(values) for e in vc.flat_outputs], name="flat_outputs")
        point = full_operating_point(vc, operating_point)
        closed = None
        if inverse != "newton":
            if cert.inverse:
                closed = given_closed_form([e.subs(values) for e in cert.inverse], phi, xi, z_syms, point)
            elif space.is_euclidean:  # the solver needs as many equations as unknowns
                closed = solve_closed_form(phi, xi, z_syms, point)
            if closed is None and inverse == "closed-form":
                raise ConfigError("no closed-form inverse of Φ on the branch through the operating point")
        inv = PhiInverse(phi_fn, jac_fn, z_syms, closed, space=space)
        return cls(xi, z_syms, phi_fn, jac_fn, flat_fn, inv, point, space)

    def with_inverse(self, inverse: PhiInverse) -> Coordinates:
        """The same Φ, DΦ, L·Φ with another Φ⁻¹ (and kernels of their own)."""
        return Coordinates(
            self.xi, self.z_syms, self.phi_fn, self.jac_fn, self.flat_fn, inverse, self.operating_point, self.space
        )

    def phi(self, xi: np.ndarray) -> np.ndarray:
        """z = Φ(ξ)."""
        return self.phi_fn(xi)

    def jacobian(self, xi: np.ndarray) -> np.ndarray:
        """DΦ(ξ), shape (…, n_z, n) (ambient: on a manifold, DΦ·T(ξ) is the square one)."""
        xi = np.asarray(xi, dtype=float)
        return self.jac_fn(xi).reshape(xi.shape[:-1] + (self.nz, self.n))

    def flat_outputs(self, xi: np.ndarray) -> np.ndarray:
        """The continuous flat outputs L·Φ(ξ)."""
        return self.flat_fn(xi)

    def kernel(self, A_h: np.ndarray, B_h: np.ndarray, v: Sequence[sp.Symbol]) -> StepKernel:
        """The fused step Φ → A_hΦ + B_hv → Φ⁻¹ for this pair, compiled on first use."""
        key = (np.asarray(A_h, dtype=float).tobytes(), np.asarray(B_h, dtype=float).tobytes())
        if key not in self._kernels:
            self._kernels[key] = StepKernel(self, A_h, B_h, v)
        return self._kernels[key]
