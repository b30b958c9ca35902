"""The fused Newton step of :class:`~flatdisc.scheme.kernel.NewtonKernel` compiled for a
batch (Numba, optional; see :mod:`flatdisc.scheme.jit`):

    for each sample s:  z = Φ(ξ_s);  w = A_h z + B_h v_s;  ξ⁺_s = Φ⁻¹(w) by damped Newton from ξ_s

one compiled, serial loop over the samples, each running the kernel's own one-point
iteration (:attr:`NewtonKernel.point_source`, the same generated blocks: Φ and DΦ with
shared subexpressions, the static sparse elimination, κ₁, the rule of
:mod:`~flatdisc.scheme.tolerances`). The generated source is rewritten only at its exits:
every ``return None`` (the kernel does not decide the sample) becomes a ``False`` flag
with NaN for ξ⁺, the final return gets a ``True`` flag, so the compiled function has one
return type and raises nothing. Compiled with ``error_model="numpy"``, a domain error or a
division by zero gives NaN or ±inf instead of an exception; the kernel's finiteness tests
(``x − x == 0`` on the residual and on κ₁'s sums) and its comparisons, false on NaN, turn
them into the same rejection. Rejected samples go to :class:`PhiInverse` as with the NumPy
batch. Accepted samples equal the NumPy batch's to rounding: the same floating-point
operations in the same order, with LLVM's libm for the transcendental functions (no
``fastmath``, so no reassociation or contraction).

Compiling costs 1.2–2.8 s (the 6-state aircraft, the 8-state crane, on the 2-core
development machine); the compiled loop then takes 160–180 ns per sample against the NumPy
batch's 0.42–1.2 µs per sample plus 0.3–0.6 ms per call (1.7× instead of 4.4× and 7.5× an
explicit Euler step of the same system at B = 10⁵). Compiling pays only over many
batches, so a kernel compiles once the work it has been asked for would have paid for it
(the ski-rental rule, at most about twice the better of the two choices whatever comes
next): when the samples of its batches, each call counted with :data:`CALL_COST` extra,
reach :data:`JIT_AFTER`. ``FLATDISC_NO_NUMBA=1`` or
Numba not installed: never, and everything is as without this module.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from . import jit

if TYPE_CHECKING:
    from .kernel import NewtonKernel

JIT_AFTER = 3_000_000
"""Work (sample-equivalents) after which a kernel compiles its batch loop: about the
compile time over the NumPy batch's time per sample, measured 2.8·10⁶ (aircraft3d:
1.2 s / 0.42 µs) and 3.6·10⁶ (crane: 2.8 s / 0.76 µs). A sweep of 10⁵ samples compiles
in its 30th step; a one-off batch of 10⁴ (5–12 ms of NumPy work) never pays for 2 s of
compiling and is never compiled for."""

CALL_COST = 500
"""The NumPy batch's cost per call in samples (measured 0.33 ms / 0.46 µs ≈ 700 for the
aircraft, 0.56 ms / 1.16 µs ≈ 480 for the crane): many small batches count too."""


def batch_source(point_source: str, n: int, m: int) -> str:
    """Numba-compilable source from the kernel's one-point source ``point_source``
    (``def _newton_point(_a0…, _b0…): … return (_x0, …)``): ``_newton_one`` returning
    ``(ok, ξ⁺₀, …, ξ⁺ₙ₋₁)`` (ok False and NaN where the point function returns None), and
    ``_newton_loop(X, V, out, ok)`` over the rows of X (N, n), V (N, m). ValueError if the
    source is not of the expected shape."""
    lines = point_source.rstrip("\n").splitlines()
    head = f"def _newton_point({', '.join([*(f'_a{i}' for i in range(n)), *(f'_b{j}' for j in range(m))])}):"
    if not lines or lines[0] != head or not lines[-1].startswith("    return ("):
        raise ValueError("unexpected one-point Newton source")
    reject = f"return (False, {', '.join(['nan'] * n)})"
    body = []
    for ln in lines[1:-1]:
        if ln.strip() == "return None":
            ln = ln.replace("return None", reject)
        elif "return" in ln:
            raise ValueError("unexpected return in the one-point Newton source")
        body.append(ln)
    accept = lines[-1].replace("    return (", "    return (True, ", 1)
    args = ", ".join([*(f"_X[_i, {i}]" for i in range(n)), *(f"_V[_i, {j}]" for j in range(m))])
    loop = [
        "def _newton_loop(_X, _V, _out, _ok):",
        "    for _i in range(_X.shape[0]):",
        f"        _res = _newton_one({args})",
        "        _ok[_i] = _res[0]",
        *(f"        _out[_i, {i}] = _res[{i + 1}]" for i in range(n)),
    ]
    return "\n".join([head.replace("_newton_point(", "_newton_one(", 1), *body, accept, "", *loop]) + "\n"


RO = "Array(float64, 2, 'C', readonly=True)"
LOOP_SIGNATURE = f"void({RO}, {RO}, float64[:, ::1], boolean[::1])"
"""The one compiled version of the loop: X, V C-contiguous float64 (read only, which
writable arrays convert to), out and ok C-contiguous."""


class CompiledNewton:
    """The compiled batch loop of one :class:`NewtonKernel` (compiled on construction;
    RuntimeError where Numba is not available, any exception of Numba where it cannot
    compile the source). :attr:`compile_s`: the seconds compiling took."""

    def __init__(self, kernel: NewtonKernel) -> None:
        n, m = kernel.n, kernel.m
        self.n, self.m = n, m
        self.source = batch_source(kernel.point_source, n, m)
        t = time.perf_counter()
        fns = jit.njit_source(
            self.source,
            ["_newton_one", "_newton_loop"],
            filename="<flatdisc-newton-jit>",
            signatures={"_newton_loop": LOOP_SIGNATURE},  # compiled now, once
            error_model="numpy",
        )
        self._loop: Callable = fns["_newton_loop"]
        self.compile_s = time.perf_counter() - t

    def __call__(self, X: np.ndarray, V: np.ndarray, out: np.ndarray, ok: np.ndarray) -> None:
        """ξ⁺ into ``out`` (N, n) and the flags into ``ok`` (N,) for the samples X (N, n),
        V (N, m) (float arrays of those shapes, copied where not C-contiguous; out, ok
        C-contiguous and writable)."""
        self._loop(np.ascontiguousarray(X, dtype=np.float64), np.ascontiguousarray(V, dtype=np.float64), out, ok)


class _State:
    __slots__ = ("compiled", "failed", "work")

    def __init__(self) -> None:
        self.work = 0
        self.compiled: CompiledNewton | None = None
        self.failed: str | None = None


_STATES: weakref.WeakKeyDictionary[NewtonKernel, _State] = weakref.WeakKeyDictionary()


def _state(kernel: NewtonKernel) -> _State:
    st = _STATES.get(kernel)
    if st is None:
        st = _STATES[kernel] = _State()
    return st


def compiled(kernel: NewtonKernel) -> CompiledNewton | None:
    """The kernel's compiled loop, compiling it now if it is not yet (once per kernel);
    None where Numba is not available or cannot compile it (then the NumPy batch serves,
    and :func:`failure` says why)."""
    st = _state(kernel)
    if st.compiled is None and st.failed is None:
        if not jit.available():
            return None
        try:
            st.compiled = CompiledNewton(kernel)
        except Exception as exc:  # a function Numba does not type, …: the NumPy batch serves
            st.failed = f"{type(exc).__name__}: {exc}"
    return st.compiled


def failure(kernel: NewtonKernel) -> str | None:
    """Why the kernel's loop could not be compiled (None if it was not tried or succeeded)."""
    st = _STATES.get(kernel)
    return None if st is None else st.failed


def run(kernel: NewtonKernel, X: np.ndarray, V: np.ndarray, out: np.ndarray, ok: np.ndarray) -> bool:
    """The hook of :meth:`NewtonKernel.batch`: write ξ⁺ and ok of the samples X (N, n),
    V (N, m) into ``out``, ``ok`` with the compiled loop and return True, where Numba is
    available and the kernel's work so far has reached :data:`JIT_AFTER` (or it is
    compiled already); else change nothing and return False (the NumPy batch runs)."""
    if _NUMPY_ONLY or not jit.available():
        return False
    st = _state(kernel)
    if st.compiled is None:
        if st.failed is not None:
            return False
        st.work += X.shape[0] + CALL_COST
        if st.work < JIT_AFTER:
            return False
    fn = compiled(kernel)
    if fn is None:
        return False
    fn(X, V, out, ok)
    return True


_NUMPY_ONLY = 0


@contextmanager
def numpy_only() -> Iterator[None]:
    """Within: every batch takes the NumPy iteration and nothing is counted towards
    compiling (to time or compare the two paths side by side)."""
    global _NUMPY_ONLY
    _NUMPY_ONLY += 1
    try:
        yield
    finally:
        _NUMPY_ONLY -= 1
