"""Peer baseline: the same closed loop with python-control. A continuous plant cannot be
interconnected with a discrete controller ("incompatible timebases"), so the workaround
is one ``input_output_response`` of a NonlinearIOSystem of the plant per sample interval
(u held), with the same discrete controller as ``scipy_loop.py``. Prints one JSON line.
"""

import json
import time

import control as ct
import numpy as np
from scipy_loop import A_h, B_h, K, N, f, h, phi, phi_inv, psi, reference, reset


def main():
    plant = ct.nlsys(lambda t, x, u, params: np.array(f(x, u)), None, inputs=2, outputs=4, states=4, name="plant")
    controller = ct.ss(np.eye(5), np.zeros((5, 2)), np.zeros((2, 5)), np.zeros((2, 2)), dt=h)
    try:
        ct.interconnect([plant, controller], inplist=[], outlist=[])
        message = None
    except Exception as exc:  # noqa: BLE001 - report whatever python-control says
        message = f"{type(exc).__name__}: {exc}"
    zref, vref = reference()
    start = time.perf_counter()
    xi = np.array([0.5, 0.2, 0.1, 0.2, 0.0])
    xp = xi[:4].copy()
    for k in range(N):
        z = phi(xi)
        v = vref[k] + K @ (z - zref[k])
        u = psi(xi, v)
        T = [k * h, (k + 1) * h]
        resp = ct.input_output_response(
            plant, T, np.outer(u, np.ones(2)), xp, solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12}
        )
        xp = resp.states[:, -1]
        xi = phi_inv(A_h @ z + B_h @ v)
        if (k + 1) % reset == 0:
            xi[:4] = xp
    loop = time.perf_counter() - start
    err = np.abs([xp[0] - xp[1] ** 2 - zref[N, 0], xp[3] - zref[N, 3]])
    print(json.dumps({"loop_seconds": loop, "tracking_error_final": err.tolist(), "interconnect_error": message}))


if __name__ == "__main__":
    main()
