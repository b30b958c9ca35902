"""Peer baseline: the paper's experiment written by hand with NumPy and SciPy, the way a
user would without flatdisc (seed-paper.tex §V; CATALOG §1).

Explicit Euler on the linear side (α = 0): z*, v* are forward differences of the sampled
references; Φ⁻¹ in closed form; the plant is integrated per sample interval with
solve_ivp (RK45, rtol 1e-10, atol 1e-12, as in examples/seed.toml); reset every 20 steps.
Prints one JSON line: loop seconds (the closed loop only) and the final tracking error.
"""

import json
import time

import numpy as np
from scipy.integrate import solve_ivp

h, T, reset = 0.05, 10.0, 20
N = int(round(T / h))
K = np.array([[-10, -10, -10, 0, 0], [0, 0, 0, -10, -10]], dtype=float)
A_h = np.eye(5) + h * np.diag([1, 1, 0, 1, 0], 1)[:5, :5]
B_h = h * np.array([[0, 0], [0, 0], [1, 0], [0, 0], [0, 1]], dtype=float)


def f(x, u):
    x1, x2, x3, x4 = x
    u1, u2 = u
    return [x2 + 2 * x2 * x3 + 2 * x2 * x4 * u2, x3 + x4 * u2, u1, (1 + x3) * u2]


def phi(xi):
    x1, x2, x3, x4, y = xi
    return np.array([x1 - x2**2, x2, x3 + x4 * y, x4, (1 + x3) * y])


def phi_inv(z):
    z1, z2, z3, z4, z5 = z
    disc = (1 + z3) ** 2 - 4 * z4 * z5
    if disc < 0:
        raise RuntimeError("left the chart")
    y = 2 * z5 / ((1 + z3) + np.sqrt(disc))
    return np.array([z1 + z2**2, z2, z3 - z4 * y, z4, y])


def psi(xi, v):
    x1, x2, x3, x4, y = xi
    d = 1 + x3 - x4 * y
    return np.array([((1 + x3) * v[0] - x4 * v[1] - (1 + x3) ** 2 * y**2) / d, y])


def reference():
    """(z*, v*): the sampled references p1, p2 and their forward differences up to the
    chain lengths (3 and 2), z* over the N + 1 sample times, v* the highest differences."""
    t = h * np.arange(N + 4)
    p1 = 0.3 + 0.05 * np.sin(0.4 * np.pi * t)
    p2 = 0.1 + 0.05 * np.sin(0.2 * np.pi * t)
    d = lambda p, j: np.diff(p, j)[: N + 1] / h**j  # noqa: E731
    zref = np.column_stack([p1[: N + 1], d(p1, 1), d(p1, 2), p2[: N + 1], d(p2, 1)])
    vref = np.column_stack([d(p1, 3), d(p2, 2)])
    return zref, vref


def closed_loop(advance):
    """The discrete controller around a plant: ``advance(xp, u, k)`` integrates the plant
    over [k h, (k + 1) h] with u held; (seconds of the loop, final tracking error)."""
    zref, vref = reference()
    start = time.perf_counter()
    xi = np.array([0.5, 0.2, 0.1, 0.2, 0.0])
    xp = xi[:4].copy()
    for k in range(N):
        z = phi(xi)
        v = vref[k] + K @ (z - zref[k])
        u = psi(xi, v)
        xp = advance(xp, u, k)
        xi = phi_inv(A_h @ z + B_h @ v)
        if (k + 1) % reset == 0:
            xi[:4] = xp
    loop = time.perf_counter() - start
    err = np.abs([xp[0] - xp[1] ** 2 - zref[N, 0], xp[3] - zref[N, 3]])
    return loop, err


def main():
    def advance(xp, u, k):
        return solve_ivp(lambda _t, x: f(x, u), (k * h, (k + 1) * h), xp, rtol=1e-10, atol=1e-12).y[:, -1]

    loop, err = closed_loop(advance)
    print(json.dumps({"loop_seconds": loop, "tracking_error_final": err.tolist()}))


if __name__ == "__main__":
    main()
