"""The loop benchmark in bdsim: every state on one 1 ms clock (a purely discrete diagram).

Blocks: STEP + WAVEFORM(sine) -> SUM -> LTI_SS_S (the zoh-discretised admittance,
clocked) -> SUM with GAIN(Kp (0.1 - x)) -> DINTEGRATOR (forward Euler on the clock).
bdsim evaluates the diagram at each clock event and updates the clocked
states; the clock's log (``out.clock0``) holds the states after each event,
so x[20000] is the integrator's state after the event at t = 20 s.

bdsim's clock semantics differ from the benchmark's by one sample: its first
event is at t = T (not 0), and the event at t_k computes the new states from
the inputs at t_k, so the admittance sees F(t_{k+1}) where the benchmark
uses F(t_k): x[20000] differs by about 1.7e-6 (the step at t = 1 s enters one
sample early). A clock offset of -T, which would put the first event at 0,
logs no event at all in bdsim 1.4.0. The gap is reported, not corrected.
"""

from __future__ import annotations

import bdsim
import numpy as np
from common import DT, KP, STEPS, T_END, ZOH_A, ZOH_B, report, timed


def build():
    sim = bdsim.BDSim(animation=False, graphics=False, progress=False, quiet=True)
    bd = sim.blockdiagram()
    clock = bd.clock(DT, unit="s")
    step = bd.STEP(T=1.0, off=0.0, on=10.0)
    sine = bd.WAVEFORM(wave="sine", freq=1.0, amplitude=2.0)
    force = bd.SUM("++")
    adm = bd.LTI_SS_S(clock, A=np.array([[ZOH_A]]), B=np.array([ZOH_B]), C=np.array([1.0]), x0=np.zeros(1))
    ref = bd.CONSTANT(0.1)
    err = bd.SUM("+-")
    kp = bd.GAIN(KP)
    v = bd.SUM("++")
    x = bd.INTEGRATOR_S(clock, x0=0.0)
    bd.connect(step, force[0])
    bd.connect(sine, force[1])
    bd.connect(force, adm)
    bd.connect(ref, err[0])
    bd.connect(x, err[1])
    bd.connect(err, kp)
    bd.connect(adm, v[0])
    bd.connect(kp, v[1])
    bd.connect(v, x)
    bd.compile(report=False, verbose=False)
    return sim, bd


def run(sim, bd) -> float:
    out = sim.run(bd, T=T_END + DT / 2)
    t = np.asarray(out.clock0.t)
    xs = np.asarray(out.clock0.X)
    if len(t) != STEPS or abs(t[-1] - T_END) > DT / 4:
        raise RuntimeError(f"bdsim: expected {STEPS} clock events up to t = {T_END}, got {len(t)} up to {t[-1]}")
    return float(xs[-1, -1])  # the integrator's state after the event at t = 20 s


if __name__ == "__main__":
    sim, bd = build()  # bdsim 1.4.0 logs no clock in a second diagram of the same process: one diagram, run again
    wall, x_final = timed(lambda: run(sim, bd))
    note = (
        "1 ms clock, LTI_SS_S + INTEGRATOR_S; bdsim updates a clocked state at t_k from the inputs at t_k "
        "(first event at t = dt), so F enters one sample early: x differs"
    )
    report("bdsim", "discrete clock", {"bdsim": bdsim.__version__, "numpy": np.__version__}, wall, x_final, note=note)
