"""python-control views of a discrete model (python-control is imported lazily, here only).

For a :class:`~flatdisc.scheme.lifted.DiscreteModel` with step h:

* :func:`nonlinear_system` — the discrete-time ``control.NonlinearIOSystem`` (``dt = h``)

      ξ[k+1] = S_h(ξ[k], v[k]),   η[k] = L_h Φ(ξ[k]),

  with S_h the model's scheme (the lifted F_h(ξ, v) = Φ⁻¹(A_h Φ(ξ) + B_h v) by default),
  states named as ξ = (x, y), inputs as the new inputs v, and outputs ``eta1 … etap``: the
  *discrete* flat outputs L_h·Φ(ξ) (:meth:`DiscreteModel.discrete_flat_outputs`), the
  outputs of the linear pair the controller plans with (for α = 0 the chain heads, i.e. the
  continuous flat outputs L·Φ; in general L_h ≠ L).
* :func:`linear_system` — ``control.ss(A_h, B_h, L_h, 0, dt=h)``: z[k+1] = A_h z[k] + B_h v[k],
  η[k] = L_h z[k], states ``z1 … zn``, the same input and output names. Since
  Φ(F_h(ξ, v)) = A_h Φ(ξ) + B_h v, the two systems have the same input–output map from
  ξ[0] and z[0] = Φ(ξ[0]) (to rounding, where the trajectory stays in the chart).

A step that leaves the chart raises :class:`~flatdisc.errors.ChartError` from the update
function, as :meth:`DiscreteModel.step` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .lifted import DiscreteModel
    from .linear_scheme import LinearScheme

__all__ = ["flat_output_names", "linear_system", "nonlinear_system"]


def flat_output_names(p: int) -> list[str]:
    """``eta1 … etap``: the names of the p discrete flat outputs L_h·Φ(ξ)."""
    return [f"eta{i + 1}" for i in range(p)]


def linear_system(
    linear: LinearScheme,
    *,
    inputs: Sequence[str] | None = None,
    name: str | None = None,
) -> Any:
    """``control.ss(A_h, B_h, L_h, 0, dt=h)`` of Λ_h, with states ``z1 … zn``, the given input
    names (default ``v1 … vm``) and outputs ``eta1 … etap`` (the discrete flat outputs L_h z)."""
    import control

    A_h, B_h, L_h = linear.A_h, linear.B_h, np.asarray(linear.structure.L, dtype=float)
    n, m = B_h.shape
    inputs = [f"v{i + 1}" for i in range(m)] if inputs is None else [str(s) for s in inputs]
    kwargs: dict[str, Any] = {
        "states": [f"z{i + 1}" for i in range(n)],
        "inputs": inputs,
        "outputs": flat_output_names(L_h.shape[0]),
    }
    if name is not None:
        kwargs["name"] = name
    return control.ss(A_h, B_h, L_h, np.zeros((L_h.shape[0], m)), dt=linear.h, **kwargs)


def nonlinear_system(model: DiscreteModel, *, name: str | None = None) -> Any:
    """The discrete-time ``control.NonlinearIOSystem`` ξ[k+1] = S_h(ξ[k], v[k]),
    η[k] = L_h Φ(ξ[k]), ``dt = h``, with the model's state, input and flat-output names."""
    import control

    def update(t: float, x: np.ndarray, u: np.ndarray, params: dict | None = None) -> np.ndarray:
        return model.step(np.asarray(x, dtype=float), np.asarray(u, dtype=float))

    def output(t: float, x: np.ndarray, u: np.ndarray, params: dict | None = None) -> np.ndarray:
        return model.discrete_flat_outputs(np.asarray(x, dtype=float))

    vc = model.certificate
    kwargs: dict[str, Any] = {
        "states": [str(s) for s in vc.xi],
        "inputs": [str(s) for s in vc.v],
        "outputs": flat_output_names(model.linear.structure.L.shape[0]),
        "dt": model.h,
    }
    if name is not None:
        kwargs["name"] = name
    return control.NonlinearIOSystem(update, output, **kwargs)
