"""The loop benchmark in python-control, two ways, both discrete time with dt = 1 ms.

1. ``interconnect``: the blocks as discrete-time systems (the admittance
   ``sample_system(tf(1, [100, 100]), dt, "zoh")``, the forward-Euler integrator
   ``x[k+1] = x[k] + dt v[k]``, the sums and the gain Kp), joined by
   ``control.interconnect`` into one linear discrete-time system with inputs
   (F, x_ref) and simulated by ``control.forced_response`` over the sampled F.
2. ``nlsys``: the same loop as one ``control.nlsys`` with a Python update
   function per step, simulated by ``control.input_output_response``.

Each logs x at every step; x[20000] is the output at t = 20 s.
"""

from __future__ import annotations

import math

import control
import numpy as np
from common import DT, KP, STEPS, ZOH_A, ZOH_B, report, timed

T = np.arange(STEPS + 1) * DT  # t_k = k dt, never accumulated
F = np.where(np.arange(STEPS + 1) >= 1000, 10.0, 0.0) + 2.0 * np.sin(2.0 * math.pi * T)
X_REF = np.full(STEPS + 1, 0.1)


def loop_interconnect() -> control.StateSpace:
    adm = control.sample_system(control.tf([1.0], [100.0, 100.0]), DT, method="zoh")
    adm = control.ss(adm, inputs="F", outputs="v_adm", name="adm")
    integ = control.ss([[1.0]], [[DT]], [[1.0]], [[0.0]], DT, inputs="v", outputs="x", name="integrator")
    err = control.summing_junction(inputs=["x_ref", "-x"], output="e", name="err", dt=DT)
    kp = control.ss(
        np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[KP]], DT, inputs="e", outputs="u_p", name="kp"
    )
    v = control.summing_junction(inputs=["v_adm", "u_p"], output="v", name="v", dt=DT)
    return control.interconnect([adm, integ, err, kp, v], inputs=["F", "x_ref"], outputs="x")


def run_interconnect() -> float:
    sys = loop_interconnect()
    res = control.forced_response(sys, T, np.vstack((F, X_REF)))
    return float(np.asarray(res.outputs).ravel()[-1])


def _update(t, state, u, params):
    z, x = state
    return [ZOH_A * z + ZOH_B * u[0], x + DT * (z + KP * (0.1 - x))]


def run_nlsys() -> float:
    sys = control.nlsys(_update, lambda t, state, u, params: state[1:2], dt=DT, states=2, inputs=1, outputs=1)
    res = control.input_output_response(sys, T, F.reshape(1, -1), X0=[0.0, 0.0])
    return float(np.asarray(res.outputs).ravel()[-1])


if __name__ == "__main__":
    wall, x_final = timed(run_interconnect)
    report(
        "python-control",
        "interconnect + forced_response",
        {"control": control.__version__, "numpy": np.__version__},
        wall,
        x_final,
        note="discrete-time blocks (dt = 1 ms) joined by interconnect into one LTI system; forced_response",
    )
    wall, x_final = timed(run_nlsys)
    report(
        "python-control",
        "nlsys + input_output_response",
        {"control": control.__version__, "numpy": np.__version__},
        wall,
        x_final,
        note="the loop as one discrete-time nlsys (dt = 1 ms), a Python update function per step",
    )
