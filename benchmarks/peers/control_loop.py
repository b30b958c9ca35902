"""Peer baseline: the same closed loop with python-control. A continuous plant cannot be
interconnected with a discrete controller ("incompatible timebases"), so the workaround
is one ``input_output_response`` of a NonlinearIOSystem of the plant per sample interval
(u held), with the same discrete controller as ``scipy_loop.py``. Prints one JSON line.
"""

import json

import control as ct
import numpy as np
from scipy_loop import closed_loop, f, h


def main():
    plant = ct.nlsys(lambda t, x, u, params: np.array(f(x, u)), None, inputs=2, outputs=4, states=4, name="plant")
    controller = ct.ss(np.eye(5), np.zeros((5, 2)), np.zeros((2, 5)), np.zeros((2, 2)), dt=h)
    try:
        ct.interconnect([plant, controller], inplist=[], outlist=[])
        message = None
    except Exception as exc:  # noqa: BLE001 - report whatever python-control says
        message = f"{type(exc).__name__}: {exc}"

    def advance(xp, u, k):
        T = [k * h, (k + 1) * h]
        resp = ct.input_output_response(
            plant, T, np.outer(u, np.ones(2)), xp, solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12}
        )
        return resp.states[:, -1]

    loop, err = closed_loop(advance)
    print(json.dumps({"loop_seconds": loop, "tracking_error_final": err.tolist(), "interconnect_error": message}))


if __name__ == "__main__":
    main()
