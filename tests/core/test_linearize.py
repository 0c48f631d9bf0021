"""Linearisation of diagrams into python-control models."""

from __future__ import annotations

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
