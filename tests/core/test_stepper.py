"""CompiledDiagram.stepper(): one tick at a time with inputs held gives what simulate() gives."""

from __future__ import annotations

import control
import numpy as np
import pytest

import shad_blocks as sb


def _diagram() -> sb.Diagram:
    # an exported input through a zoh admittance, a source, a P loop and an integrator (feedthrough and state)
    d = sb.Diagram("stepped", dt=1e-3)
    d.add("adm", sb.TransferFunction(control.tf([1.0], [100.0, 100.0]), method="zoh"))
    d.add("sine", sb.Sine(amplitude=0.5, frequency=2.0))
    d.add("err", sb.Sum("+-"))
    d.add("kp", sb.Gain(5.0))
    d.add("v", sb.Sum("+++"))
    d.add("x", sb.Integrator(method="forward_euler"))
    d.export_input("f", "adm")
    d.connect("sine", "err.u1")
    d.connect("x", "err.u2")
    d.connect("err", "kp")
    d.connect("adm", "v.u1")
    d.connect("kp", "v.u2")
    d.connect("sine", "v.u3")
    d.connect("v", "x")
    d.export_output("x", "x")
    return d


def test_stepper_equals_simulate_bit_for_bit() -> None:
    n = 2500  # more than two source chunks of 1000 ticks
    f = 10.0 * np.cos(np.arange(n + 1) / 80.0)
    ref = _diagram().simulate(n * 1e-3, inputs={"f": f}, log=["x", "adm"])
    st = _diagram().compile().stepper(watch=["adm"])
    assert st.inputs == ["f"] and st.ctx.tick == 0
    jx, ja = st.signal_index("x"), st.signal_index("adm")
    xs, adm = [], []
    for k in range(n + 1):
        st.step([f[k]])
        xs.append(float(st.signal(jx)))
        adm.append(float(st.signal(ja)))
    np.testing.assert_array_equal(xs, ref["x"])
    np.testing.assert_array_equal(adm, ref["adm"])
    assert st.ctx.tick == n + 1


def test_stepper_refuses_a_batch_and_unknown_signals() -> None:
    cd = _diagram().compile()
    with pytest.raises(ValueError, match="one member"):
        cd.stepper(params={"kp.k": sb.Batch([1.0, 2.0])})
    with pytest.raises(sb.WiringError, match="no signal 'nope'"):
        cd.stepper().signal_index("nope")
