"""The lifted, flatness-preserving scheme (the Theorem's part (ii)) and the discrete model.

With z = Φ(ξ) and Λ_h: z⁺ = A_h z + B_h v from a map D',

    F_h(ξ, v) = Φ⁻¹(A_h Φ(ξ) + B_h v),

so Φ(F_h(ξ, v)) = A_h Φ(ξ) + B_h v holds to rounding and the discrete system is
difference flat with flat outputs L_h Φ. The lifted map on the extended state space is

    D(ξ, ν) = (Φ⁻¹ × Φ⁻¹)(D'(Φ(ξ), DΦ(ξ) ν)).

A :class:`DiscreteModel` is three parts, each built once: the :class:`Coordinates`
(Φ, DΦ, Φ⁻¹), the :class:`Feedback` ψ, and a :class:`~flatdisc.scheme.base.Scheme` that
advances ξ — the :class:`LiftedScheme` F_h, or explicit Euler/RK4 of ξ' = F(ξ, v) — with
the linear pair (A_h, B_h) the controller plans with.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..chart_exit import ChartExit, codes
from ..errors import ChartError, ConfigError
from ..lazy_import import sympy as sp
from ..maps.base import DiscretizationMap
from .base import Scheme
from .baselines import EulerScheme, RK4Scheme
from .codegen import VectorFunction
from .coordinates import Coordinates, full_operating_point
from .feedback import Feedback
from .inverse import PhiInverse
from .kernel import StepKernel
from .linear_scheme import LinearScheme, discretize_linear

if TYPE_CHECKING:
    from ..certificate.verify import VerifiedCertificate

__all__ = [
    "DiscreteModel",
    "LiftedScheme",
    "discretize",
    "full_operating_point",
]


class LiftedScheme:
    """F_h(ξ, v) = Φ⁻¹(A_h Φ(ξ) + B_h v) for the coordinates and a linear scheme (A_h, B_h).

    Its order is that of the map on the linear system (Φ conjugates the two), its
    ``inverse`` the coordinates' Φ⁻¹. The fused kernel comes from
    :meth:`Coordinates.kernel` (compiled once per pair).
    """

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)

    name = "flat"

    def __init__(self, coords: Coordinates, linear: LinearScheme, v: Sequence[sp.Symbol]) -> None:
        self.coords, self.linear, self.h = coords, linear, linear.h
        self._v = tuple(v)
        self.n_xi, self.n_v = coords.n, len(self._v)
        self._kernel: StepKernel | None = None

    @property
    def order(self) -> float:
        return self.linear.order

    @property
    def inverse(self) -> PhiInverse:
        return self.coords.inverse

    def kernel(self) -> StepKernel:
        """The fused generated step Φ → A_hΦ + B_hv → Φ⁻¹ for this (A_h, B_h)."""
        if self._kernel is None:
            self._kernel = self.coords.kernel(self.linear.A_h, self.linear.B_h, self._v)
        return self._kernel

    def _closed_subset(self, xi: np.ndarray, v: np.ndarray, bad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ξ, A_hΦ(ξ) + B_hv) of the samples ``bad`` through the reference path, where
        the fused kernel (closed form or Newton) rejected them."""
        xb = np.broadcast_to(xi, bad.shape + (self.n_xi,))[bad]
        vb = np.broadcast_to(v, bad.shape + (self.n_v,))[bad]
        return xb, self.linear.step(self.coords.phi(xb), vb)

    def _linear(self, kern: StepKernel, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        w = kern.linear_point(xi, v)
        return kern.linear(xi, v) if w is None else w

    def step_masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F_h(ξ, v), ok, code) per sample; failed samples hold NaN and the
        :class:`~flatdisc.chart_exit.ChartExit` code of Φ⁻¹ (``int8``, ``OK`` elsewhere)."""
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        kern = self.kernel()
        if not kern.closed:
            return self._newton_masked(kern, xi, v)
        out, ok = kern.batch(xi, v)
        code = codes(ok.shape)
        if not ok.all():
            # the failed samples again through the reference path, for their codes
            bad = ~ok
            xb, z_next = self._closed_subset(xi, v, bad)
            out[bad], ok[bad], code[bad] = self.inverse.solve(z_next, xb)
        return out, ok, code

    def _newton_masked(self, kern: StepKernel, xi: np.ndarray, v: np.ndarray):
        """(F_h(ξ, v), ok, code) with a Newton Φ⁻¹: the fused Newton kernel, and
        :class:`PhiInverse` (guess ξ) for the samples the kernel leaves undecided."""
        fused = kern.newton
        if fused is None:
            return self.inverse.solve(self._linear(kern, xi, v), xi)
        if xi.ndim == 1 and v.ndim == 1:
            fast = fused.point(xi, v)
            if fast is not None:
                return fast, np.array(True), codes(())
            return self.inverse.solve(self._linear(kern, xi, v), xi)
        out, ok = fused.batch(xi, v)
        code = codes(ok.shape)
        if not ok.all():
            bad = ~ok
            xb, z_next = self._closed_subset(xi, v, bad)
            out[bad], ok[bad], code[bad] = self.inverse.solve(z_next, xb)
        return out, ok, code

    def reasons(self, code: np.ndarray, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The messages of the codes :meth:`step_masked` gave for (ξ, v) (Φ⁻¹'s
        :meth:`~PhiInverse.reasons` at the same points): an object array, ``""`` where ``OK``."""
        code = np.asarray(code)
        xi = np.asarray(xi, dtype=float)
        v = np.asarray(v, dtype=float)
        kern = self.kernel()
        if not kern.closed:
            return self.inverse.reasons(code, self._linear(kern, xi, v), xi)
        out = np.full(code.shape, "", dtype=object)
        bad = code != ChartExit.OK
        if bad.any():
            xb, z_next = self._closed_subset(xi, v, bad)
            out[bad] = self.inverse.reasons(code[bad], z_next, xb)
        return out

    def step(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """ξ⁺ = F_h(ξ, v); :class:`ChartError` (with its code) if a sample leaves the chart."""
        kern = self.kernel()
        fast = kern.point(xi, v) if kern.closed else None if kern.newton is None else kern.newton.point(xi, v)
        if fast is not None:
            return fast
        out, ok, code = self.step_masked(xi, v)
        if not ok.all():
            reason = self.reasons(code, xi, v)
            i = int(np.flatnonzero(~ok.reshape(-1))[0])
            state = np.asarray(xi, dtype=float).reshape(-1, self.n_xi)[i]
            raise ChartError(str(reason.reshape(-1)[i]), state=state, code=ChartExit(int(code.reshape(-1)[i])))
        return out

    def lifted_map(self, xi: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """D(ξ, ν) = (Φ⁻¹(D'₁(Φ(ξ), DΦ(ξ)ν)), Φ⁻¹(D'₂(Φ(ξ), DΦ(ξ)ν)))."""
        xi = np.asarray(xi, dtype=float)
        z = self.coords.phi(xi)
        rho = np.einsum("...ij,...j->...i", self.coords.jacobian(xi), np.asarray(nu, dtype=float))
        M1, M2 = self.linear.M1, self.linear.M2
        return self.inverse(z + rho @ M1.T, xi), self.inverse(z + rho @ M2.T, xi)


def _part(part: str, name: str, doc: str) -> property:
    """A read-only attribute of the model that is ``<part>.<name>`` of one of its parts."""
    return property(lambda self: getattr(getattr(self, part), name), doc=doc)


class DiscreteModel:
    """ξ⁺ = S_h(ξ, v) for a verified certificate, with compiled numerics: the coordinates
    (Φ, DΦ, Φ⁻¹), the feedback ψ, the linear pair (A_h, B_h) of a map and step h, and the
    scheme that advances ξ (by default the lifted F_h of that pair).

    Arrays have the components on the last axis and any leading axes as a batch. Build
    it with :func:`discretize`; :meth:`with_scheme` and :meth:`with_baseline` give models
    that share the compiled coordinates and feedback.
    """

    _cacheable = True  # its numerics are stored in the on-disk cache (flatdisc.io.cache)
    _cache_drop = ("certificate",)  # the symbolic certificate: rebuilt from the config when asked for

    def __init__(
        self,
        vc: VerifiedCertificate,
        coords: Coordinates,
        feedback: Feedback,
        F: VectorFunction,
        linear: LinearScheme,
        scheme: Scheme | None = None,
    ) -> None:
        self.certificate = vc
        self.coords, self.psi, self.F_fn, self.linear = coords, feedback, F, linear
        self.scheme: Scheme = LiftedScheme(coords, linear, vc.v) if scheme is None else scheme
        self.h, self.map = linear.h, linear.map
        self.n_xi, self.n_v, self.n_u = coords.n, len(vc.v), vc.system.m
        self.n_z = coords.nz  # = n_xi unless states lie on a manifold (ξ holds ambient coordinates)

    @classmethod
    def build(
        cls,
        vc: VerifiedCertificate,
        dmap: DiscretizationMap,
        h: float,
        *,
        operating_point: Sequence[float] | None = None,
        inverse: str = "auto",
    ) -> DiscreteModel:
        """Compile Φ, DΦ, Φ⁻¹, ψ and F of ``vc`` and discretize its linear system with ``dmap``."""
        A, B = vc.numeric_AB()
        linear = discretize_linear(A, B, h, dmap, reference_rows=vc.structure.L)
        coords = Coordinates.compile(vc, operating_point=operating_point, inverse=inverse)
        values = vc.system.parameter_values()
        F = VectorFunction([vc.xi, vc.v], [e.subs(values) for e in vc.F], name="F")
        return cls(vc, coords, Feedback(vc), F, linear)

    def with_scheme(self, dmap: DiscretizationMap | None = None, h: float | None = None) -> DiscreteModel:
        """The lifted scheme of another map and/or step, on the same compiled coordinates."""
        dmap = self.map if dmap is None else dmap
        linear = discretize_linear(
            self.linear.A, self.linear.B, self.h if h is None else h, dmap, reference_rows=self.certificate.structure.L
        )
        return DiscreteModel(self.certificate, self.coords, self.psi, self.F_fn, linear)

    def with_baseline(self, name: str) -> DiscreteModel:
        """The same model (Φ, ψ, and (A_h, B_h) for planning) advanced by explicit Euler
        (``"euler"``) or RK4 (``"rk4"``) of ξ' = F(ξ, v) with step h instead of F_h."""
        schemes = {"euler": self.euler, "rk4": self.rk4}
        if name not in schemes:
            raise ConfigError(f"baseline must be 'euler' or 'rk4', not {name!r}")
        return DiscreteModel(self.certificate, self.coords, self.psi, self.F_fn, self.linear, schemes[name]())

    def with_inverse(self, inverse: PhiInverse) -> DiscreteModel:
        """The same model with another Φ⁻¹ (e.g. a Newton iteration with other limits)."""
        coords = self.coords.with_inverse(inverse)
        scheme = None if isinstance(self.scheme, LiftedScheme) else self.scheme  # None: the lifted one on coords
        return DiscreteModel(self.certificate, coords, self.psi, self.F_fn, self.linear, scheme)

    # -- the parts ---------------------------------------------------------------------
    order = _part("scheme", "order", "The order of the scheme (``math.inf``: exact for constant v).")
    inverse = _part(
        "coords", "inverse", "Φ⁻¹ of the coordinates, whatever the scheme (:meth:`with_inverse` for another)."
    )
    operating_point = _part(
        "coords", "operating_point", "The operating point the coordinates were compiled at, or None."
    )
    z_syms = _part("coords", "z_syms", "The symbols z of the linearizing coordinates z = Φ(ξ).")
    phi_fn = _part("coords", "phi_fn", "Φ, generated.")
    jac_fn = _part("coords", "jac_fn", "DΦ, generated.")
    flat_fn = _part("coords", "flat_fn", "The flat outputs L·Φ, generated.")
    psi_fn = _part("psi", "psi_fn", "ψ, generated.")

    # -- coordinates -------------------------------------------------------------------
    phi = _part("coords", "phi", "z = Φ(ξ) (a method: ``model.phi(xi)``).")
    jacobian = _part("coords", "jacobian", "DΦ(ξ), shape (…, n, n) (a method).")
    flat_outputs = _part("coords", "flat_outputs", "The continuous flat outputs L·Φ(ξ) (a method).")

    def discrete_flat_outputs(self, xi: np.ndarray) -> np.ndarray:
        """The flat outputs L_h·Φ(ξ) of the discrete system."""
        return self.phi(xi) @ self.linear.structure.L.T

    # -- python-control ----------------------------------------------------------------
    def to_control(self, *, name: str | None = None) -> Any:
        """This model as a discrete-time ``control.NonlinearIOSystem`` (``dt = h``):
        ξ[k+1] = S_h(ξ[k], v[k]) (F_h for the lifted scheme), outputs ``eta1 …`` the
        discrete flat outputs L_h·Φ(ξ[k]); states named as ξ, inputs as v. See
        :mod:`flatdisc.scheme.interop` (python-control is imported on call)."""
        from .interop import nonlinear_system

        return nonlinear_system(self, name=name)

    def linear_system(self, *, name: str | None = None) -> Any:
        """``control.ss(A_h, B_h, L_h, 0, dt=h)``: the linear pair in z = Φ(ξ), states
        ``z1 …``, inputs named as v, outputs ``eta1 …`` = L_h z (python-control on call)."""
        return self.linear.to_control(inputs=[str(s) for s in self.certificate.v], name=name)

    # -- dynamics ----------------------------------------------------------------------
    def F(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The extended vector field F(ξ, v)."""
        return self.F_fn(xi, v)

    def step(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """ξ⁺ = S_h(ξ, v); :class:`ChartError` if a sample leaves the chart."""
        return self.scheme.step(xi, v)

    def step_masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(S_h(ξ, v), ok, code) per sample; failed samples hold NaN and their
        :class:`~flatdisc.chart_exit.ChartExit` code (``int8``, ``OK`` elsewhere)."""
        return self.scheme.step_masked(xi, v)

    def step_reasons(self, code: np.ndarray, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The messages of :meth:`step_masked`'s codes for the same (ξ, v) (``""`` where ``OK``)."""
        return self.scheme.reasons(code, xi, v)

    def step_kernel(self) -> StepKernel:
        """The fused generated step of the lifted scheme with this model's (A_h, B_h)."""
        return self.coords.kernel(self.linear.A_h, self.linear.B_h, self.certificate.v)

    def lifted_map(self, xi: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """D(ξ, ν) = (Φ⁻¹(D'₁(Φ(ξ), DΦ(ξ)ν)), Φ⁻¹(D'₂(Φ(ξ), DΦ(ξ)ν)))."""
        return LiftedScheme(self.coords, self.linear, self.certificate.v).lifted_map(xi, nu)

    def feedback(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """u = ψ(x, y, v); :class:`ChartError` where a denominator of ψ vanishes."""
        return self.psi(xi, v)

    def feedback_masked(self, xi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, ok, code) per sample: u = ψ(x, y, v) where defined; failed samples hold
        NaN and their ChartExit code (a vanishing denominator of ψ, or a non-finite value)."""
        return self.psi.masked(xi, v)

    def feedback_reasons(self, code: np.ndarray, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The messages of :meth:`feedback_masked`'s codes for the same (ξ, v)."""
        return self.psi.reasons(code, xi, v)

    # -- baselines ---------------------------------------------------------------------
    def euler(self) -> EulerScheme:
        """Explicit Euler of ξ' = F(ξ, v) with the same step."""
        return EulerScheme(self.F_fn, self.h)

    def rk4(self) -> RK4Scheme:
        """Classical RK4 of ξ' = F(ξ, v) with the same step."""
        return RK4Scheme(self.F_fn, self.h)


def discretize(
    vc: VerifiedCertificate,
    dmap: DiscretizationMap,
    h: float,
    *,
    operating_point: Sequence[float] | None = None,
    inverse: str = "auto",
) -> DiscreteModel:
    """The flatness-preserving discrete model ξ⁺ = Φ⁻¹(A_h Φ(ξ) + B_h v)."""
    return DiscreteModel.build(vc, dmap, h, operating_point=operating_point, inverse=inverse)
