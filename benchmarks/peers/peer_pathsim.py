"""The loop benchmark in pathsim: its discrete-time blocks on 1 ms scheduled events.

Blocks: StepSource + SinusoidalSource -> Adder -> DiscreteStateSpace (the
zoh-discretised admittance, T = 1 ms) -> Adder with Amplifier(Kp (0.1 - x))
-> DiscreteIntegrator (forward Euler, T = 1 ms). The diagram has no
continuous state, so pathsim's ODE solver has nothing to integrate; its
global time step is 1 ms (fixed, ``adaptive=False``) and the discrete blocks
update at their scheduled events.

pathsim's event semantics add a sample of delay to the x feedback: at its
event the DiscreteIntegrator publishes its state and advances it with the
input the diagram computed before the event, from the previous x. The
logged x equals ``x[k+1] = x[k] + dt (v_adm[k] + Kp (0.1 - x[k-1]))`` to
1e-14 (checked while writing this peer), so x[20000] differs from the
benchmark's by about 1.5e-6. Reported as such, not corrected.
"""

from __future__ import annotations

import numpy as np
import pathsim
from common import DT, KP, STEPS, T_END, ZOH_A, ZOH_B, report, timed
from pathsim import Connection, Simulation
from pathsim.blocks import (
    Adder,
    Amplifier,
    Constant,
    DiscreteIntegrator,
    DiscreteStateSpace,
    Scope,
    SinusoidalSource,
    StepSource,
)


def build() -> tuple[Simulation, DiscreteIntegrator, Scope]:
    step = StepSource(amplitude=10.0, tau=1.0)
    sine = SinusoidalSource(frequency=1.0, amplitude=2.0)
    force = Adder()
    adm = DiscreteStateSpace(A=[[ZOH_A]], B=[ZOH_B], C=[1.0], D=[0.0], T=DT)
    ref = Constant(0.1)
    err = Adder("+-")
    kp = Amplifier(KP)
    v = Adder()
    x = DiscreteIntegrator(T=DT)
    scope = Scope()
    connections = [
        Connection(step, force[0]),
        Connection(sine, force[1]),
        Connection(force, adm),
        Connection(ref, err[0]),
        Connection(x, err[1], scope),
        Connection(err, kp),
        Connection(adm, v[0]),
        Connection(kp, v[1]),
        Connection(v, x),
    ]
    blocks = [step, sine, force, adm, ref, err, kp, v, x, scope]
    return Simulation(blocks, connections, dt=DT, log=False), x, scope


def run() -> float:
    sim, _, scope = build()
    sim.run(T_END, adaptive=False)
    t, data = scope.read()
    t, x = np.asarray(t).ravel(), np.asarray(data).ravel()
    if len(t) != STEPS + 1 or abs(t[-1] - T_END) > DT / 4:
        raise RuntimeError(f"pathsim: expected {STEPS + 1} logged samples up to t = {T_END}, got {len(t)}")
    return float(x[-1])  # x logged at t = 20 s


if __name__ == "__main__":
    wall, x_final = timed(run)
    note = (
        "dt = 1 ms fixed, DiscreteStateSpace + DiscreteIntegrator on 1 ms events; the integrator takes the input "
        "computed before its event, so the x feedback lags one extra sample: x differs"
    )
    report(
        "pathsim",
        "discrete events",
        {"pathsim": pathsim.__version__, "numpy": np.__version__},
        wall,
        x_final,
        note=note,
    )
