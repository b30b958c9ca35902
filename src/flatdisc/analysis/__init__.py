"""Deciding difference flatness of discrete-time systems (`flatdisc analyze`).

- :class:`DiscreteSystem`: x⁺ = f(x, u), given directly (Python or a ``[discrete_system]``
  TOML file, :func:`load_discrete`) or from a continuous model by a named scheme
  (:func:`discretize_problem`: euler / rk4 of the original or extended system, flat).
- :func:`forward_flatness`: the Kolar–Diwold–Schöberl test; the certificate is the
  sequence dim D_k, plus the static feedback linearizability decision.
- :func:`step_certificate`: a symbolic statement, for every h > 0, that the first step fails.
- :func:`check_discrete_flat_output`, :func:`check_continuous_flat_output`: rank tests of a
  candidate flat output (forward shifts / time derivatives).
- :func:`construct_flat_output`: a flat output by straightening the distributions
  (static feedback linearizable case), with γ and the input map where SymPy solves for them.
- :func:`analyze_file`, :func:`analyze_problem`, :func:`analyze_discrete`: the report of
  ``flatdisc analyze``.
- States on a manifold (:mod:`.chart`, :mod:`.manifold_schemes`, :mod:`.manifold_report`):
  the flat scheme and Lie–Euler in a rational local chart centred at the operating point
  (Cayley R = R₀·cay(η) on SO(3), stereographic on the spheres), η⁺ = C⁻¹(S(C(η), v));
  explicit Euler and RK4, which leave the manifold, in ambient coordinates.
"""

from .construction import ConstructedFlatOutput, construct_flat_output
from .discrete import DiscreteSystem
from .flat_output import FlatOutputCheck, check_continuous_flat_output, check_discrete_flat_output
from .forward_flatness import ForwardFlatness, forward_flatness
from .loader import DiscreteProblem, discrete_from_dict, load_discrete
from .report import analyze_discrete, analyze_file, analyze_problem, format_report
from .schemes import discretize_problem, euler_system, flat_system, rk4_system
from .step_certificate import StepCertificate, step_certificate
from .symbolic_linear import symbolic_linear_scheme

__all__ = [
    "ConstructedFlatOutput",
    "DiscreteProblem",
    "DiscreteSystem",
    "FlatOutputCheck",
    "ForwardFlatness",
    "StepCertificate",
    "analyze_discrete",
    "analyze_file",
    "analyze_problem",
    "check_continuous_flat_output",
    "check_discrete_flat_output",
    "construct_flat_output",
    "discrete_from_dict",
    "discretize_problem",
    "euler_system",
    "flat_system",
    "format_report",
    "forward_flatness",
    "load_discrete",
    "rk4_system",
    "step_certificate",
    "symbolic_linear_scheme",
]
