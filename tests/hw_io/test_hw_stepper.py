"""The live per-tick path gives what the framework's own engine gives."""

from __future__ import annotations

import numpy as np
import pytest
from hw_rig import controller
from shad_hw.stepper import TickStepper

import shad_blocks as sb
from shad_blocks.core import SimulationError


def _inputs(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    k = np.arange(n + 1)[:, None]
    return {
        "q_enc": 1e-4 * np.sin(k / 50.0) * [1, 2, -1, 3] + 1e-6 * rng.standard_normal((n + 1, 4)),
        "f_meas": 10.0 * np.cos(k / 80.0) * [1.0, -0.5, 0.2],
    }


@pytest.mark.parametrize("avoidance", [False, True])
def test_stepper_equals_simulate(avoidance: bool) -> None:
    n = 300
    u = _inputs(n)
    d = controller(avoidance=avoidance)
    ref = d.simulate(n * 1e-3, inputs=u, log=["w_cmd", "D", "x_d"], mode="interpreted")
    st = TickStepper(controller(avoidance=avoidance))
    st.warm_up()
    j = {name: st.signal_index(name) for name in ("w_cmd", "D", "x_d")}
    got = {name: [] for name in j}
    for k in range(n + 1):
        st.step([u["q_enc"][k], u["f_meas"][k]])
        for name, i in j.items():
            got[name].append(st.signal(i).copy())
    for name in j:
        np.testing.assert_array_equal(np.array(got[name]), ref[name], err_msg=name)  # bit for bit
    assert st.ctx.tick == n + 1


def test_inputs_are_never_overwritten_in_place() -> None:
    # A UnitDelay keeps its input array as state: reusing one input buffer would corrupt it.
    d = sb.Diagram("delay", dt=1e-3)
    d.add("z", sb.UnitDelay(shape=(2,)))
    d.export_input("u", "z")
    d.export_output("y", "z")
    st = TickStepper(d)
    shape = st.shapes["u"]
    ys = []
    buf = np.zeros(shape)
    for k in range(5):
        buf[...] = k + 1.0  # the caller reuses its buffer
        st.step([buf])
        ys.append(st.signal(st.signal_index("y")).copy())
    np.testing.assert_array_equal(np.array(ys).reshape(5, -1)[:, 0], [0, 1, 2, 3, 4])


def test_an_exception_names_the_block_and_leaves_the_context() -> None:
    d = sb.Diagram("bad", dt=1e-3)

    def boom(t, u):  # noqa: ANN001, ANN202
        if t >= 0.003:
            raise ZeroDivisionError("boom")
        return u

    d.add("f", sb.Function(boom, inputs={"u": 1}, outputs={"y": 1}))
    d.add("i", sb.Integrator(shape=1))
    d.connect("f", "i")
    d.export_input("u", "f.u")
    d.export_output("y", "i")
    st = TickStepper(d)
    for _ in range(3):
        st.step([np.ones(1)])
    x = [s.copy() for s in st.ctx.states]
    with pytest.raises(SimulationError, match=r"block 'f' \(Function\) raised ZeroDivisionError: boom at tick 3"):
        st.step([np.ones(1)])
    assert st.ctx.tick == 3
    for a, b in zip(x, st.ctx.states):
        np.testing.assert_array_equal(a, b)


def test_batched_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="one member"):
        TickStepper(controller(), params={"adm.M": sb.Batch([100.0, 200.0])})


@pytest.mark.parametrize("avoidance", [False, True])
def test_c_stepper_equals_the_python_stepper_over_10000_ticks(avoidance: bool) -> None:
    """The live controller through the generated C, tick by tick, against the Python stepper."""
    n = 10_000
    u = _inputs(n)
    py = TickStepper(controller(avoidance=avoidance))
    c = controller(avoidance=avoidance).compile().stepper(executor="c")
    assert c.inputs == py.inputs == ["q_enc", "f_meas"]
    names = ("w_cmd", "D", "x_d") if avoidance else ("w_cmd", "x_d")
    jp = {name: py.signal_index(name) for name in names}
    jc = {name: c.signal_index(name) for name in names}
    worst = {name: 0.0 for name in names}
    scale = {name: 0.0 for name in names}
    for k in range(n):
        vals = [u["q_enc"][k], u["f_meas"][k]]
        py.step(vals)
        c.step(vals)
        for name in names:
            a, b = py.signal(jp[name]), c.signal(jc[name])
            worst[name] = max(worst[name], float(np.max(np.abs(a - b))))
            scale[name] = max(scale[name], float(np.max(np.abs(a))))
    for name in names:
        assert scale[name] > 0.0, name  # the signal moved
        assert worst[name] <= 1e-12 * max(1.0, scale[name]), (name, worst[name])
    assert c.ctx.tick == py.ctx.tick == n


def test_c_stepper_errors_name_the_block() -> None:
    c = controller(avoidance=True).compile().stepper(executor="c")
    # encoder readings that stretch the arm (th3 = th4 = 0): the exact pseudo-inverse is singular
    stretched = np.array([0.0, 0.0, 1.201923205885738, 1.0])
    with pytest.raises(SimulationError, match=r"block 'vc' \(VelocityCommand\).*singular"):
        for _ in range(3):
            c.step([stretched, np.zeros(3)])
