"""The sweep's closed loop compiled with Numba (optional: ``pip install 'flatdisc[numba]'``).

One generated function runs the loop of :mod:`.loop` sample by sample, with scalar floats:
per sample and step k, with ξ = (x, y),

    z = Φ(ξ),  v = v*[k] + K (z − z*[k]),  u = ψ(ξ, v)   (|denominators of ψ| > 1e-12, u finite),
    x ← ``substeps`` RK4 steps of x' = f(x, u) over [kh, (k+1)h)   (x finite, |x| ≤ 1e8),
    ξ⁺ = F_h(ξ, v) = Φ⁻¹(A_hΦ(ξ) + B_h v)   (the fused closed-form step's guards and round trip),
    |ξ⁺| ≤ 1e12,  ξ ← ξ⁺ (x replaced by the plant's every ``reset_every`` steps),

with the sweep's figures of merit per sample: the flatness residual ‖Φ(ξ[k+1]) − (A_hz[k] +
B_hv[k])‖∞ and the relative model error ‖x[k+1] − x((k+1)h)‖/‖x((k+1)h)‖ (maxima over k),
the tracking errors e[k] = |φ(x(kh), y[k]) − φ*(kh)| (final, e[0], max, and the maxima over
the verdict's two last windows). The source is assembled from the model's own generated
``math`` sources (Φ, the flat outputs, ψ and its denominators, the plant's vector field,
the fused step kernel: :attr:`VectorFunction._scalar.source <flatdisc.scheme.codegen.Program.compile>`)
and fixed control flow, never from user text, and compiled once per source (serial code:
one core, like the NumPy loop; two samples side by side, :data:`LANES`).

A sample the compiled loop stops (a chart exit, a plant failure, a model blow-up) is run
again by the NumPy loop, as are the recorded samples (their signals: the sweep's solve_ivp
check), which gives them their status, step, reason and chart-exit code, so those are
exactly the NumPy loop's; complete samples equal the NumPy loop's figures of merit to
rounding (libm and LLVM's transcendental functions, the order of the sums of the matrix
products and fused multiply-adds differ in the last bits). Not covered: a sample within
rounding of a chart guard (a discriminant or denominator at its threshold) may stop in one
loop and not in the other.

Supported: the lifted scheme with a closed-form Φ⁻¹ on Euclidean states, the batched RK4
plant, nominal or with ``[uncertainty]`` (drawn plant parameters, the input delay, the
input noise: :class:`CompiledPlant`), every generated function with a scalar source.
:func:`unsupported` says why a case is not (``solve_ivp``, a Newton Φ⁻¹, manifolds, …).
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..control.controller import TrackingController
from ..errors import ConfigError
from ..scheme import jit
from ..scheme.kernel import linear_text
from ..scheme.lifted import DiscreteModel, LiftedScheme
from ..scheme.tolerances import DENOMINATOR_MIN
from .batched_plant import BatchedPlant, BoundPlant, ParametricPlant
from .loop import MODEL_BLOW_UP
from .plant import BLOW_UP

if TYPE_CHECKING:
    from .sweep import SweepResult

LOOPS = ("auto", "numpy", "compiled")

#: ``loop="auto"`` compiles only sweeps of at least this many sample-steps N·K. Measured on
#: the 2-core machine, seed example (200 steps, RK4 with 4 substeps), fresh process: importing
#: Numba and compiling its loop take 2.5–2.7 s; the loop then costs 0.05 µs per sample-step
#: against the NumPy loop's 0.70–0.75 µs, so compiling pays from N·K ≈ 4·10⁶ on (2·10⁴ samples:
#: 2.7 s either way; 10⁴: NumPy 1.5 s, compiled 2.7 s). 5·10⁶ leaves a margin for models whose
#: larger source takes longer to compile; ``loop="compiled"`` forces it below.
AUTO_MIN_SAMPLE_STEPS = 5_000_000

#: the compiled loop's stop codes (any stopped sample is run again by the NumPy loop)
RUNNING, STOP_FEEDBACK, STOP_FEEDBACK_NOT_FINITE, STOP_PLANT, STOP_STEP, STOP_BLOW_UP = 0, 1, 2, 3, 4, 5

#: samples run side by side in the compiled loop: one sample's step is a long chain of
#: dependent operations, so the CPU overlaps the independent chains of a few samples
LANES = 2

#: NaN/inf like NumPy (never a Python exception); ``contract``: a*b + c may be one fused
#: multiply-add (rounded once: to rounding the same value, 0.85× the time of the seed example)
#: the most bytes of input noise drawn for one call of the compiled loop
NOISE_BYTES = 32 << 20

_OPTIONS = {"error_model": "numpy", "nogil": True, "fastmath": {"contract"}}


@dataclass(frozen=True)
class CompiledPlant:
    """The plant the compiled loop integrates: x' = f(x, u, p) by ``substeps`` RK4 steps of
    dt = h/substeps per interval (the arithmetic of :class:`.batched_plant.BatchedPlant`),
    and for a sweep with ``[uncertainty]`` (``bind``: the per-chunk plants of
    :class:`.batched_plant.ParametricPlant`) the q drawn parameters p of each sample, the
    input delay d and the input noise w: the plant of sample i receives u_i[k − d] + w_i[k]
    (u_i[0] for k < d)."""

    f: Any  # the generated VectorFunction f(x, u) or f(x, u, p)
    n: int
    m: int
    substeps: int
    info: dict
    q: int = 0
    delay: int = 0
    noisy: bool = False
    nominal: Any = None  # the plant object of a sweep without bind
    bind: Callable[[np.ndarray], Any] | None = None


def compiled_plant(plant: object, bind: Callable[[np.ndarray], Any] | None, h: float) -> CompiledPlant | str:
    """The :class:`CompiledPlant` of a sweep's plant (or its ``bind``), or why there is none."""
    if bind is None:
        if type(plant) is not BatchedPlant:
            return "the solve_ivp plant: the compiled loop integrates by the batched RK4 only"
        return CompiledPlant(plant.f, plant.n, plant.m, plant.substeps, plant.info(h), nominal=plant)
    probe = bind(np.zeros(1, dtype=int))  # sample 0's plant: what every chunk's is made of
    owner = getattr(probe, "owner", None)
    if not isinstance(owner, ParametricPlant) or not isinstance(probe, BoundPlant):
        return "a per-sample plant the compiled loop does not know"
    if owner.integrator != "rk4":
        return "the solve_ivp plant: the compiled loop integrates by the batched RK4 only"
    base = owner.base
    return CompiledPlant(
        base.f, owner.n, owner.m, base.substeps, probe.info(h), q=len(owner.names), delay=int(probe.delay),
        noisy=probe.noise is not None, bind=bind,
    )  # fmt: skip


def unsupported(model: DiscreteModel, plant: CompiledPlant | str) -> str | None:
    """Why the compiled loop cannot run this sweep (None: it can): Numba missing or
    disabled, a plant other than the batched RK4 (``solve_ivp``), a scheme other than the
    lifted F_h, a Newton Φ⁻¹, states on a manifold, or a generated function without a
    scalar source."""
    if not jit.available():
        if os.environ.get(jit.DISABLE_ENV, "").strip() not in ("", "0"):
            return f"Numba is disabled ({jit.DISABLE_ENV} is set)"
        return "Numba is not available (pip install 'flatdisc[numba]')"
    if isinstance(plant, str):
        return plant
    if not isinstance(model.scheme, LiftedScheme):
        return f"the scheme {getattr(model.scheme, 'name', type(model.scheme).__name__)!r}: only the lifted F_h is compiled"
    if not model.coords.space.is_euclidean or model.n_z != model.n_xi:
        return "states on a manifold"
    kern = model.scheme.kernel()
    if not kern.closed:
        return "a Newton inverse Φ⁻¹: only closed-form inverses are compiled"
    fns = [model.phi_fn, model.flat_fn, model.psi_fn, plant.f]
    den = model.psi._psi_den
    if den is not None:
        fns.append(den)
    for fn in fns:
        if getattr(fn, "_scalar", None) is None or not hasattr(fn._scalar, "source"):
            return f"the generated function {fn.name!r} has no scalar source"
    if not hasattr(getattr(kern, "_point", None), "source"):
        return "the fused step kernel has no scalar source"
    return None


_DEF = re.compile(r"\Adef [A-Za-z_][A-Za-z0-9_]*\(")


def _renamed(src: str, name: str) -> str:
    """A generated one-function source (``def NAME(...):`` first) with the function named ``name``."""
    if not _DEF.match(src) or len(re.findall(r"^def ", src, flags=re.M)) != 1:
        raise ValueError("not a generated one-function source")
    return _DEF.sub(f"def {name}(", src, count=1)


def _tuple(names: list[str]) -> str:
    return "(" + ", ".join(names) + ("," if len(names) == 1 else "") + ")"


def _args(names: list[str]) -> str:
    return ", ".join(names)


_HELPERS = """
def _fd_fmax(a, b):
    if a != a:
        return b
    if b != b:
        return a
    return a if a >= b else b


def _fd_max(a, b):
    if a != a or b != b:
        return a + b
    return a if a >= b else b
"""


def loop_source(model: DiscreteModel, plant: CompiledPlant) -> str:
    """The Numba source of the loop for this model and plant (see the module docstring):
    the model's generated scalar functions renamed ``_fd_*``, two NaN-aware maxima and
    ``_fd_loop``, unrolled over the components."""
    n, nx, mv, mu = plant.n, model.n_xi, model.n_v, model.n_u
    p = model.flat_fn.size
    den = model.psi._psi_den
    nd = 0 if den is None else den.size
    kern = model.scheme.kernel()
    parts = [
        _renamed(model.phi_fn._scalar.source, "_fd_phi"),
        _renamed(model.flat_fn._scalar.source, "_fd_flat"),
        _renamed(model.psi_fn._scalar.source, "_fd_psi"),
        _renamed(plant.f._scalar.source, "_fd_plant"),
        _renamed(kern._point.source, "_fd_step"),
    ]
    if den is not None:
        parts.append(_renamed(den._scalar.source, "_fd_den"))
    A = np.asarray(model.linear.A_h, dtype=float)
    B = np.asarray(model.linear.B_h, dtype=float)

    L: list[str] = []
    lanes = range(LANES)

    def put(level: int, text: str) -> None:
        L.append("    " * level + text)

    def nm(prefix: str, count: int, lane: int) -> list[str]:
        return [f"{prefix}{j}_{lane}" for j in range(count)]

    def observe(level: int, k: str, lane: int) -> None:
        """e = |φ(x_plant, y) − φ*[k]| of one lane and its maxima."""
        Pl, Yl = nm("p", n, lane), nm("x", nx, lane)[n:]
        put(level, f"{_tuple(nm('f', p, lane))} = _fd_flat({_args(Pl + Yl)})")
        for j in range(p):
            put(level, f"e{j}_{lane} = abs(f{j}_{lane} - FR[{k}, {j}])")
            put(level, f"mx{j}_{lane} = _fd_fmax(mx{j}_{lane}, e{j}_{lane})")
        put(level, f"if {k} >= tail_from:")
        for j in range(p):
            put(level + 1, f"tl{j}_{lane} = _fd_fmax(tl{j}_{lane}, e{j}_{lane})")
        put(level, f"elif {k} >= prev_from:")
        for j in range(p):
            put(level + 1, f"pv{j}_{lane} = _fd_fmax(pv{j}_{lane}, e{j}_{lane})")

    def check(level: int, lane: int, cond: str, code: int) -> None:
        """A lane still running whose ``cond`` fails stops at this step with ``code``."""
        put(level, f"if code_{lane} == 0 and not ({cond}):")
        put(level + 1, f"code_{lane} = {code}")

    q, delay, noisy = plant.q, plant.delay, plant.noisy
    put(
        0,
        "def _fd_loop(X0, Y0, K, VR, ZR, FR, dt, substeps, steps, reset_every, tail_from, prev_from, "
        "stop, exit_step, done_out, tef, relm, resm, temax, teini, tetail, teprev, P, W, H):",
    )
    put(1, "hdt = 0.5*dt")
    put(1, "sdt = dt/6.0")
    put(1, "N = X0.shape[0]")
    put(1, f"for first in range(0, N, {LANES}):")
    for ln in lanes:  # a last group of fewer samples repeats its last one
        put(2, f"i_{ln} = min(first + {ln}, N - 1)")
    for ln in lanes:
        Xl = nm("x", nx, ln)
        for j in range(n):
            put(2, f"p{j}_{ln} = X0[i_{ln}, {j}]")
            put(2, f"x{j}_{ln} = p{j}_{ln}")
        for j in range(n, nx):
            put(2, f"x{j}_{ln} = Y0[i_{ln}, {j - n}]")
        put(2, f"{_tuple(nm('z', nx, ln))} = _fd_phi({_args(Xl)})")
        for j in range(q):  # the sample's drawn plant parameters
            put(2, f"pp{j}_{ln} = P[i_{ln}, {j}]")
        for j in range(mu if delay else 0):
            put(2, f"uf{j}_{ln} = 0.0")  # u[0], held while k < d
        for j in range(p):
            put(2, f"mx{j}_{ln} = 0.0")
            put(2, f"tl{j}_{ln} = 0.0")
            put(2, f"pv{j}_{ln} = -inf")
        observe(2, "0", ln)
        for j in range(p):
            put(2, f"teini[i_{ln}, {j}] = e{j}_{ln}")
        put(2, f"rel_max_{ln} = 0.0")
        put(2, f"res_max_{ln} = 0.0")
        put(2, f"code_{ln} = 0")
        put(2, f"done_{ln} = 0")
    put(2, "since = 0")  # steps since the last reset
    if delay:
        put(2, "slot = 0")  # k mod d
    put(2, "k = 0")
    put(2, "while k < steps:")
    for ln in lanes:
        for i in range(mv):
            terms = " + ".join(f"K[{i}, {j}]*(z{j}_{ln} - ZR[k, {j}])" for j in range(nx))
            put(3, f"v{i}_{ln} = VR[k, {i}] + ({terms})")
    for ln in lanes:
        XV = nm("x", nx, ln) + nm("v", mv, ln)
        if nd:
            put(3, f"{_tuple(nm('d', nd, ln))} = _fd_den({_args(XV)})")
            check(3, ln, " and ".join(f"abs(d{j}_{ln}) > {DENOMINATOR_MIN!r}" for j in range(nd)), STOP_FEEDBACK)
        put(3, f"{_tuple(nm('u', mu, ln))} = _fd_psi({_args(XV)})")
        check(3, ln, " and ".join(f"math.isfinite(u{j}_{ln})" for j in range(mu)), STOP_FEEDBACK_NOT_FINITE)
    # the input the plant receives: u[k − d] (u[0] for k < d) + w[k] (all lanes read the
    # delay line before any writes: a last odd sample runs in both lanes)
    for ln in lanes:
        for j in range(mu):
            if not delay:
                put(3, f"ua{j}_{ln} = u{j}_{ln}")
                continue
            put(3, "if k == 0:")
            put(4, f"uf{j}_{ln} = u{j}_{ln}")
            put(3, f"ua{j}_{ln} = H[i_{ln}, slot, {j}] if k >= {delay} else uf{j}_{ln}")
    for ln in lanes if delay else ():
        for j in range(mu):
            put(3, f"H[i_{ln}, slot, {j}] = u{j}_{ln}")
    for ln in lanes if noisy else ():
        for j in range(mu):
            put(3, f"ua{j}_{ln} = ua{j}_{ln} + W[i_{ln}, k, {j}]")
    for ln in lanes:
        for j in range(n):
            put(3, f"q{j}_{ln} = p{j}_{ln}")
    put(3, "for _sub in range(substeps):")
    for prefix, arg in (("a", None), ("b", ("hdt", "a")), ("c", ("hdt", "b")), ("g", ("dt", "c"))):
        for ln in lanes:
            Q = nm("q", n, ln)
            ins = Q if arg is None else [f"q{j}_{ln} + {arg[0]}*{arg[1]}{j}_{ln}" for j in range(n)]
            put(4, f"{_tuple(nm(prefix, n, ln))} = _fd_plant({_args(ins + nm('ua', mu, ln) + nm('pp', q, ln))})")
    for ln in lanes:
        for j in range(n):
            put(4, f"q{j}_{ln} = q{j}_{ln} + sdt*(a{j}_{ln} + 2.0*b{j}_{ln} + 2.0*c{j}_{ln} + g{j}_{ln})")
    for ln in lanes:  # NaN fails too
        check(3, ln, " and ".join(f"abs(q{j}_{ln}) <= {BLOW_UP!r}" for j in range(n)), STOP_PLANT)
    for ln in lanes:
        put(3, f"{_tuple(nm('s', nx, ln) + [f'ok_{ln}'])} = _fd_step({_args(nm('x', nx, ln) + nm('v', mv, ln))})")
    for ln in lanes:
        check(3, ln, f"ok_{ln}", STOP_STEP)
        check(3, ln, " and ".join(f"abs(s{j}_{ln}) <= {MODEL_BLOW_UP!r}" for j in range(nx)), STOP_BLOW_UP)
    for ln in lanes:
        put(3, f"{_tuple(nm('zn', nx, ln))} = _fd_phi({_args(nm('s', nx, ln))})")
    for ln in lanes:
        ZL = linear_text(A, B, nm("z", nx, ln), nm("v", mv, ln))  # A_h z + B_h v per row
        put(3, f"res_{ln} = abs(zn0_{ln} - ({ZL[0]}))")
        for j in range(1, nx):
            put(3, f"res_{ln} = _fd_max(res_{ln}, abs(zn{j}_{ln} - ({ZL[j]})))")
        put(3, f"dd_{ln} = " + " + ".join(f"(s{j}_{ln} - q{j}_{ln})*(s{j}_{ln} - q{j}_{ln})" for j in range(n)))
        put(3, f"qq_{ln} = " + " + ".join(f"q{j}_{ln}*q{j}_{ln}" for j in range(n)))
    for ln in lanes:
        put(3, f"if code_{ln} == 0:")
        put(4, f"res_max_{ln} = _fd_max(res_max_{ln}, res_{ln})")
        put(4, f"rel_max_{ln} = _fd_max(rel_max_{ln}, math.sqrt(dd_{ln})/max(math.sqrt(qq_{ln}), 1e-300))")
    for ln in lanes:
        for j in range(n):
            put(3, f"p{j}_{ln} = q{j}_{ln}")
    put(3, "since += 1")
    put(3, "if since == reset_every:")
    put(4, "since = 0")
    for ln in lanes:
        for j in range(n):
            put(4, f"x{j}_{ln} = q{j}_{ln}")
        for j in range(n, nx):
            put(4, f"x{j}_{ln} = s{j}_{ln}")
        put(4, f"{_tuple(nm('z', nx, ln))} = _fd_phi({_args(nm('x', nx, ln))})")
    put(3, "else:")
    for ln in lanes:
        for j in range(nx):
            put(4, f"x{j}_{ln} = s{j}_{ln}")
            put(4, f"z{j}_{ln} = zn{j}_{ln}")
    put(3, "k += 1")
    if delay:
        put(3, "slot += 1")
        put(3, f"if slot == {delay}:")
        put(4, "slot = 0")
    for ln in lanes:
        put(3, f"if code_{ln} == 0:")
        put(4, f"done_{ln} = k")
        observe(4, "k", ln)
    put(3, f"if {' and '.join(f'code_{ln} != 0' for ln in lanes)}:")
    put(4, "break")
    for ln in lanes:
        put(2, f"stop[i_{ln}] = code_{ln}")
        put(2, f"exit_step[i_{ln}] = -1 if code_{ln} == 0 else done_{ln}")
        put(2, f"done_out[i_{ln}] = done_{ln}")
        put(2, f"relm[i_{ln}] = rel_max_{ln}")
        put(2, f"resm[i_{ln}] = res_max_{ln}")
        for j in range(p):
            put(2, f"tef[i_{ln}, {j}] = e{j}_{ln}")
            put(2, f"temax[i_{ln}, {j}] = mx{j}_{ln}")
            put(2, f"tetail[i_{ln}, {j}] = tl{j}_{ln}")
            put(2, f"teprev[i_{ln}, {j}] = pv{j}_{ln}")
    put(1, "return 0")
    return "\n\n".join([*parts, _HELPERS, "\n".join(L) + "\n"])


@dataclass
class CompiledRun:
    """The compiled loop's per-sample outcome: ``stop`` (:data:`RUNNING` for a complete
    sample, else why it stopped; such samples are for the NumPy loop), ``exit_step``,
    ``steps_completed`` and the figures of merit of :class:`~.sweep.SweepResult`."""

    stop: np.ndarray
    exit_step: np.ndarray
    steps_completed: np.ndarray
    tracking_error_final: np.ndarray
    relative_error_max: np.ndarray
    flatness_residual_max: np.ndarray
    tracking_error_max: np.ndarray
    tracking_error_initial: np.ndarray
    tracking_error_window_max: np.ndarray
    tracking_error_previous_window_max: np.ndarray


_CACHE: dict[str, Callable] = {}
_CACHE_SIZE = 8


def compiled(source: str) -> tuple[Callable, float]:
    """(``_fd_loop`` of ``source`` compiled, seconds spent compiling: 0 when cached).
    Compiled eagerly for its one signature, so the first call does not compile."""
    if source in _CACHE:
        return _CACHE[source], 0.0
    t = time.perf_counter()
    names = ["_fd_phi", "_fd_flat", "_fd_psi", "_fd_plant", "_fd_step", "_fd_fmax", "_fd_max"]
    if "def _fd_den(" in source:
        names.append("_fd_den")
    fns = jit.njit_source(source, [*names, "_fd_loop"], filename="<flatdisc-compiled-loop>", **_OPTIONS)
    loop = fns["_fd_loop"]
    f2, i8, b1 = "float64[:, ::1]", "int64", "int64[::1]"
    f1, f3 = "float64[::1]", "float64[:, :, ::1]"
    loop.compile(
        f"int64({f2}, {f2}, {f2}, {f2}, {f2}, {f2}, float64, {i8}, {i8}, {i8}, {i8}, {i8}, "
        f"int8[::1], {b1}, {b1}, {f2}, {f1}, {f1}, {f2}, {f2}, {f2}, {f2}, {f2}, {f3}, {f3})"
    )
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[source] = loop
    return loop, time.perf_counter() - t


class CompiledLoop:
    """The compiled loop of one model, plant and controller (compiled on construction,
    cached by its source)."""

    def __init__(
        self,
        model: DiscreteModel,
        plant: CompiledPlant | BatchedPlant,
        controller: TrackingController,
        reset_every: int,
    ):
        if not isinstance(plant, CompiledPlant):  # a nominal batched RK4 plant
            described = compiled_plant(plant, None, model.h)
            if isinstance(described, str):
                raise ConfigError(f"the compiled loop cannot run this plant: {described}")
            plant = described
        self.model, self.plant, self.controller = model, plant, controller
        self.reset_every = int(reset_every or 0)
        self.source = loop_source(model, plant)
        self.fn, self.compile_seconds = compiled(self.source)

    def run(
        self,
        x0: np.ndarray,
        y0: np.ndarray,
        *,
        tail_from: int,
        prev_from: int,
        chunk_size: int,
        progress: Callable[[int], None] | None = None,
    ) -> CompiledRun:
        """The loops of the samples x0 (N, n), y0 (N, r), ``chunk_size`` samples per call
        (fewer with input noise: its w[k] of a call's samples are drawn for every step at
        once, at most :data:`NOISE_BYTES`); ``progress`` gets the steps × chunks done of
        the NumPy sweep's count."""
        ref = self.controller.reference
        steps = self.controller.steps

        def c(a) -> np.ndarray:  # a fresh, writable C array: the one signature compiled
            return np.array(a, dtype=float, order="C")

        X0, Y0 = c(x0), c(y0)
        N = len(X0)
        p = self.model.flat_fn.size
        out = CompiledRun(
            stop=np.zeros(N, dtype=np.int8),
            exit_step=np.full(N, -1, dtype=np.int64),
            steps_completed=np.zeros(N, dtype=np.int64),
            tracking_error_final=np.zeros((N, p)),
            relative_error_max=np.zeros(N),
            flatness_residual_max=np.zeros(N),
            tracking_error_max=np.zeros((N, p)),
            tracking_error_initial=np.zeros((N, p)),
            tracking_error_window_max=np.zeros((N, p)),
            tracking_error_previous_window_max=np.zeros((N, p)),
        )
        K = c(self.controller.K)
        VR, ZR = c(np.reshape(ref.v, (len(ref.v), -1))), c(ref.z)
        FR = c(np.reshape(ref.flat, (len(ref.flat), -1)))
        pl = self.plant
        dt = float(self.model.h) / pl.substeps
        size = int(chunk_size)
        if pl.noisy:
            size = min(size, max(LANES, NOISE_BYTES // (8 * max(1, steps) * pl.m)))
        total = steps * -(-N // int(chunk_size))  # the NumPy sweep's steps × chunks
        for s in range(0, N, size):
            e = min(N, s + size)
            P, W = np.zeros((e - s, pl.q)), np.zeros((e - s, 0, pl.m))
            H = np.zeros((e - s, pl.delay, pl.m))  # the delay line u[k − d .. k − 1] (slot k mod d)
            if pl.bind is not None:
                bound = pl.bind(np.arange(s, e))  # a function of the indices alone
                P = c(np.reshape(bound.p, (e - s, pl.q)))
                if pl.noisy:
                    W = np.array(np.stack([bound.noise.at(k) for k in range(steps)], axis=1), order="C")
            self.fn(
                X0[s:e], Y0[s:e], K, VR, ZR, FR, dt, pl.substeps, steps, self.reset_every,
                int(tail_from), int(prev_from), out.stop[s:e], out.exit_step[s:e], out.steps_completed[s:e],
                out.tracking_error_final[s:e], out.relative_error_max[s:e], out.flatness_residual_max[s:e],
                out.tracking_error_max[s:e], out.tracking_error_initial[s:e], out.tracking_error_window_max[s:e],
                out.tracking_error_previous_window_max[s:e], P, W.reshape(e - s, -1, pl.m), H,
            )  # fmt: skip
            if progress is not None:
                progress(total if e == N else steps * e // int(chunk_size))
        return out


def choose(
    loop: str,
    model: DiscreteModel,
    plant: object,
    *,
    bind: Callable[[np.ndarray], Any] | None,
    sample_steps: int,
) -> tuple[str | None, CompiledPlant | None]:
    """(None, the plant) where the sweep runs compiled, else (why it runs the NumPy loop,
    None). ``loop``: ``"numpy"``; ``"compiled"`` (a :class:`ConfigError` saying why where it
    cannot); ``"auto"``: compiled where it can and N·K ≥ :data:`AUTO_MIN_SAMPLE_STEPS`."""
    if loop not in LOOPS:
        raise ConfigError(f"loop must be one of {LOOPS}, not {loop!r}")
    if loop == "numpy":
        return "the NumPy loop was asked for", None
    if loop == "auto" and sample_steps < AUTO_MIN_SAMPLE_STEPS:  # first: Numba is not even imported
        return f"{sample_steps:,} sample-steps: below {AUTO_MIN_SAMPLE_STEPS:,}, compiling would not pay", None
    cp = compiled_plant(plant, bind, model.h) if jit.available() else "no Numba"
    why = unsupported(model, cp)
    if why is not None:
        if loop == "compiled":
            raise ConfigError(f"the compiled loop cannot run this sweep: {why}; use loop 'auto' or 'numpy'")
        return why, None
    return None, cp


def build(
    model: DiscreteModel, plant: CompiledPlant, controller: TrackingController, reset_every: int, loop: str
) -> CompiledLoop | None:
    """The :class:`CompiledLoop`, or None where Numba refuses the source and ``loop`` is
    ``"auto"`` (a :class:`ConfigError` where it is ``"compiled"``)."""
    try:
        return CompiledLoop(model, plant, controller, reset_every)
    except Exception as exc:  # Numba's typing and lowering errors have many types
        if loop == "compiled":
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ConfigError(f"the compiled loop could not be compiled for this model: {first[:200]}") from None
        return None


def compiled_sweep(
    loop: CompiledLoop,
    x0: np.ndarray,
    y0: np.ndarray,
    *,
    record: list[int],
    progress: Callable[[int], None] | None,
    chunk_size: int,
    parameters: np.ndarray | None,
) -> SweepResult:
    """:func:`~.sweep.sweep` by the compiled loop: every sample compiled, then the samples
    it stopped and the recorded ones (their signals) run again by the NumPy loop, whose
    results they keep (status, step, reason, code, figures of merit, signals)."""
    from .sweep import COMPLETE, SweepResult, _Tracking, sweep, with_verdicts

    model, plant, controller = loop.model, loop.plant, loop.controller
    count, steps = len(x0), controller.steps
    flat_ref = controller.reference.flat
    track = _Tracking(model, flat_ref, 0, steps)
    t = time.perf_counter()
    run = loop.run(
        x0, y0, tail_from=track.tail_from, prev_from=track.prev_from, chunk_size=chunk_size, progress=progress
    )
    compiled_seconds = time.perf_counter() - t
    previous = run.tracking_error_previous_window_max
    if track.prev_from == track.tail_from:  # no window before the last (as _Tracking.previous)
        previous = np.full_like(previous, np.inf)
    out = SweepResult(
        x0=np.array(x0, dtype=float),
        y0=np.array(y0, dtype=float),
        h=model.h,
        steps=steps,
        status=[COMPLETE] * count,
        steps_completed=run.steps_completed.astype(int),
        exit_step=run.exit_step.astype(int),
        reason=[""] * count,
        chart_exit=np.zeros(count, dtype=np.int8),
        tracking_error_final=run.tracking_error_final,
        relative_error_max=run.relative_error_max,
        flatness_residual_max=run.flatness_residual_max,
        integrator=plant.info,
        tracking_error_max=run.tracking_error_max,
        tracking_error_initial=run.tracking_error_initial,
        tracking_error_window_max=run.tracking_error_window_max,
        tracking_error_previous_window_max=previous,
    )
    stopped = np.flatnonzero(run.stop != RUNNING)
    again = np.array(sorted(set(stopped.tolist()) | set(record)), dtype=int)
    if again.size:
        # with a sample the compiled loop completed beside them, the batch never shrinks to one
        # running sample, which would take the one-point code of `flatdisc run` (rounded
        # differently); where there is none, a sample alone runs twice (as a chunk of one)
        mates = np.flatnonzero(run.stop == RUNNING)
        mates = mates[~np.isin(mates, again)][:1]
        sel = np.concatenate([again, mates])
        if sel.size == 1 and count > 1:
            sel = np.concatenate([again, again])
        rec = [j for j, i in enumerate(again.tolist()) if i in set(record)]
        glob = sel
        rebind = None if plant.bind is None else (lambda idx: plant.bind(glob[idx]))  # the same samples' plants
        part = sweep(
            model, plant.nominal, controller, out.x0[sel], out.y0[sel], reset_every=loop.reset_every, record=rec,
            chunk_size=chunk_size, bind=rebind, loop="numpy",
        )  # fmt: skip
        m = again.size
        for name in (
            "steps_completed", "exit_step", "chart_exit", "tracking_error_final", "relative_error_max",
            "flatness_residual_max", "tracking_error_max", "tracking_error_initial", "tracking_error_window_max",
            "tracking_error_previous_window_max",
        ):  # fmt: skip
            getattr(out, name)[again] = getattr(part, name)[:m]
        for j, i in enumerate(again.tolist()):
            out.status[i], out.reason[i] = part.status[j], part.reason[j]
        out.errors = {int(again[j]): e for j, e in part.errors.items() if j < m}
        out.signals = {int(again[j]): s for j, s in part.signals.items() if j < m}
    out = with_verdicts(out, flat_ref, parameters)
    out.loop = {
        "kind": "compiled",
        "samples_compiled": int(count - again.size),
        "samples_rerun_numpy": int(again.size),
        "stopped_in_compiled_loop": int(stopped.size),
    }
    out.loop_seconds = {"compile": loop.compile_seconds, "compiled_loop": compiled_seconds}
    return out
