"""Linearisation of diagrams into python-control models."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

import shad_blocks as sb


def chain() -> sb.Diagram:
    d = sb.Diagram("chain", dt=1e-3)
    d.add("adm", sb.TransferFunction(control.tf([1.0], [100.0, 100.0])))
    d.add("k", sb.Gain(3.0))
    d.add("lag", sb.TransferFunction(control.tf([1.0], [0.005, 1.0])))
    d.connect("adm", "k")
    d.connect("k", "lag")
    d.export_input("f", "adm")
    return d


def test_linear_diagram_matches_the_discretised_product() -> None:
    lin = sb.linearize(chain(), ["f"], ["lag"])
    ref = control.sample_system(control.tf([1.0], [100.0, 100.0]), 1e-3, "zoh") * 3.0
    ref = ref * control.sample_system(control.tf([1.0], [0.005, 1.0]), 1e-3, "zoh")
    w = np.logspace(-2, 3, 50)
    a = np.asarray(control.frequency_response(lin, w).complex).reshape(-1)
    b = np.asarray(control.frequency_response(ref, w).complex).reshape(-1)
    np.testing.assert_allclose(a, b, rtol=1e-7)
    assert lin.dt == 1e-3
    assert lin.input_labels == ["f"] and lin.output_labels == ["lag"]


def test_the_model_is_named_after_the_diagram_and_its_ports() -> None:
    d = sb.Diagram("shad.loop/1d", dt=1e-3)
    d.add("sub", chain())  # a subsystem: signals "sub/adm.y"
    d.add("vec", sb.Integrator(shape=2))
    d.export_input("force", "sub.f")
    d.export_input("v", "vec")
    lin = sb.linearize(d, ["force", "v[1]"], ["sub/lag", "vec"])
    assert lin.name == "shad_loop__1d"
    assert lin.input_labels == ["force", "v[1]"]
    assert lin.output_labels == ["sub__lag", "vec[0]", "vec[1]"]
    assert lin.nstates == 4  # two first-order lags and two integrators
    # the names address the model: the force-to-lag channel alone is 3 A(s) lag(s), DC gain 3/100
    sub = lin[["sub__lag"], ["force"]]
    dc = abs(np.asarray(control.frequency_response(sub, [1e-4]).complex).reshape(-1)[0])
    assert dc == pytest.approx(0.03, rel=1e-5)
    assert sb.linearize(chain(), ["f"], ["lag"]).name == "chain"


def test_corner_frequency_of_the_admittance_is_minus_3db() -> None:
    lin = sb.linearize(chain(), ["f"], ["adm"])
    mag = abs(np.asarray(control.frequency_response(lin, [1.0]).complex).reshape(-1)[0])
    assert mag == pytest.approx(1 / (100 * np.sqrt(2)), rel=1e-6)


def test_nonlinear_block_gives_the_tangent_at_the_operating_point() -> None:
    d = sb.Diagram("sq", dt=0.01)
    d.add("sq", sb.Function(lambda t, u: u**2, inputs={"u": ()}, outputs={"y": ()}))
    d.add("i", sb.Integrator())
    d.connect("sq", "i")
    d.export_input("u", "sq")
    lin = sb.linearize(d, ["u"], ["sq", "i"], u0={"u": 1.5})
    np.testing.assert_allclose(lin.D[:, 0], [3.0, 0.0], atol=1e-8)  # d(u^2)/du = 2 u0
    np.testing.assert_allclose(lin.B[:, 0], [0.03], atol=1e-8)  # state update T * 2 u0
    np.testing.assert_allclose(lin.A, [[1.0]])


def test_operating_point_after_ticks_and_vector_elements() -> None:
    d = sb.Diagram("vec", dt=0.1)
    d.add("i", sb.Integrator(shape=2))
    d.add("f", sb.Function(lambda t, x: x * x[:, ::-1], inputs={"x": 2}, outputs={"y": 2}))
    d.connect("i", "f")
    d.export_input("u", "i")
    lin = sb.linearize(d, ["u[1]"], ["f[0]"], u0={"u": [1.0, 2.0]}, ticks=10)
    # after 10 ticks x = (1, 2); y0 = x0 x1; dy0/du1 = 0 now, dy0/dx = (x1, x0) = (2, 1)
    np.testing.assert_allclose(lin.C, [[2.0, 1.0]], atol=1e-7)
    np.testing.assert_allclose(lin.B, [[0.0], [0.1]], atol=1e-12)


def test_linearize_errors() -> None:
    with pytest.raises(sb.WiringError, match=r"no exported input 'ff'.*Did you mean 'f'"):
        sb.linearize(chain(), ["ff"], ["lag"])
    with pytest.raises(sb.WiringError, match=r"no signal 'lagg'"):
        sb.linearize(chain(), ["f"], ["lagg"])
    with pytest.raises(sb.DiagramError, match="batched parameters"):
        sb.linearize(chain(), ["f"], ["lag"], params={"k.k": sb.Batch([1.0, 2.0])})
    d = chain()
    d.add("h", sb.ZeroOrderHold(sample_period=2e-3))
    d.connect("lag", "h")
    with pytest.raises(sb.DiagramError, match=r"multi-rate blocks are not supported.*'h'"):
        sb.linearize(d, ["f"], ["h"])


G_PLANT = control.tf([2.0, 1.0], [1.0, 0.5, 2.0])  # (2 s + 1) / (s^2 + 0.5 s + 2)


def feedback_loop(dt: float = 0.01, K: float = 3.0) -> sb.Diagram:
    # r -> (+) -> G (continuous) -> y, y -> K -> (-)
    d = sb.Diagram("loop", dt=dt)
    d.add("e", sb.Sum("+-"))
    d.add("G", sb.TransferFunction(G_PLANT, method="continuous"))
    d.add("K", sb.Gain(K))
    d.connect("e", "G")
    d.connect("G", "K")
    d.connect("K", "e.u2")
    d.export_input("r", "e.u1")
    return d


def _response(sys: control.StateSpace, w: np.ndarray) -> np.ndarray:
    return np.asarray(control.frequency_response(sys, w).complex).reshape(-1)


def test_a_continuous_diagram_gives_a_continuous_model_equal_to_control_feedback() -> None:
    lin = sb.linearize(feedback_loop(), ["r"], ["G"])
    ref = control.feedback(G_PLANT, 3.0)
    assert lin.dt == 0 and lin.isctime()
    w = np.logspace(-2, 2, 40)
    np.testing.assert_allclose(_response(lin, w), _response(ref, w), rtol=1e-7)
    np.testing.assert_allclose(np.sort_complex(lin.poles()), np.sort_complex(ref.poles()), rtol=1e-7)


def test_the_discretised_model_is_the_runs_one_tick_map() -> None:
    # ode4 with the input held over the step: x+ = T4(h A) x + h phi4(h A) B u, T4 the 4th-order Taylor
    # polynomial of exp and phi4 = sum_{k<4} (h A)^k / (k + 1)!, of the closed loop (A, B) = control.feedback's
    dt = 0.05
    lin = sb.linearize(feedback_loop(dt), ["r"], ["G"], model="discrete")
    ref = control.ss(control.feedback(G_PLANT, 3.0))
    Ah = ref.A * dt
    P = [np.linalg.matrix_power(Ah, k) for k in range(5)]
    T4 = sum(P[k] / math.factorial(k) for k in range(5))
    phi4 = sum(P[k] / math.factorial(k + 1) for k in range(4))
    want = control.ss(T4, dt * phi4 @ ref.B, ref.C, ref.D, dt)
    assert lin.dt == dt
    w = np.logspace(-2, 1.5, 30)
    np.testing.assert_allclose(_response(lin, w), _response(want, w), rtol=1e-7)
    # and it differs from the exact zoh discretisation by the solver's O(dt^5) per step only
    zoh = control.sample_system(control.feedback(G_PLANT, 3.0), dt, "zoh")
    np.testing.assert_allclose(_response(lin, w), _response(zoh, w), rtol=1e-4)


def test_continuous_linearisation_errors() -> None:
    d = feedback_loop()
    d.add("z", sb.UnitDelay())
    d.connect("G", "z")
    with pytest.raises(sb.DiagramError, match=r"model='continuous'\): block 'z' \(UnitDelay\) has discrete states"):
        sb.linearize(d, ["r"], ["G"], model="continuous")
    assert sb.linearize(d, ["r"], ["z"]).dt == 0.01  # auto: a hybrid diagram gives the discrete map
    with pytest.raises(sb.DiagramError, match="model='continuous'\\): the diagram has no continuous states"):
        sb.linearize(chain(), ["f"], ["lag"], model="continuous")
    with pytest.raises(sb.ParameterError, match="model must be 'auto', 'continuous' or 'discrete', got 'zoh'"):
        sb.linearize(chain(), ["f"], ["lag"], model="zoh")
    with pytest.raises(sb.ParameterError, match=r"solver must be a fixed-step solver .* got 'dopri5'"):
        sb.linearize(feedback_loop(), ["r"], ["G"], solver="dopri5")
