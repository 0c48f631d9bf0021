"""The per-tick input checks of the SHAD blocks: cheap, but exact at their edges.

``controller._surely_finite`` tests a sum of squares; an element beyond
1e154 overflows it although it is finite, and the block must then fall back
to the exact test and run as usual. An infinite input must still stop the
run naming the input.
"""

from __future__ import annotations

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.shad import ForwardKinematics, VelocityCommand, controller, params
from shad_blocks.shad import avoidance as av
from shad_blocks.shad import kinematics as kin


def run_command(x_d: list[float], v_d: list[float]) -> sb.Results:
    """Two ticks of a velocity command at the start configuration, X_d and V_d given as inputs."""
    d = sb.Diagram("checks", dt=1e-3)
    d.add("vc", VelocityCommand(Kp=5.0))
    d.add("q", sb.Constant(params.TH_I))
    d.connect("q", "vc.q")
    d.export_input("x_d", "vc.x_d")
    d.export_input("v_d", "vc.v_d")
    return d.simulate(0.002, inputs={"x_d": x_d, "v_d": v_d}, mode="interpreted", log=["vc.w_cmd", "vc.e"])


def test_surely_finite_is_exact_except_on_overflow() -> None:
    finite = np.array([[1.0, -2.0, 3e150]])
    assert controller._surely_finite(finite, np.zeros((2, 3)))
    for bad in (np.inf, -np.inf, np.nan):
        assert not controller._surely_finite(finite, np.array([[0.0, bad, 0.0]]))
    assert not controller._surely_finite(np.array([[1e200, 0.0, 0.0]]))  # finite, but its square overflows


def test_huge_finite_inputs_run_as_the_function() -> None:
    x_d = [1e200, 0.2, 0.5]  # X_d^2 overflows: the exact check must let it through
    res = run_command(x_d, [0.0, 0.0, 0.0])
    ob = av.Obstacle(center=params.OBSTACLE_CENTER, radius=params.OBSTACLE_RADIUS, link_width=params.LINK_WIDTH)
    w, _ = av.velocity_command(
        params.TH_I, x_d, np.zeros(3), np.full(3, 5.0), obstacle=ob, gamma=params.GAMMA, kg=params.KG, weights=params.U
    )
    assert np.all(np.isfinite(res["vc.w_cmd"]))
    np.testing.assert_array_equal(res["vc.w_cmd"], np.broadcast_to(w, (3, 4)))
    np.testing.assert_array_equal(res["vc.e"][:, 0], 1e200 - kin.forward_kinematics(params.TH_I)[0])


@pytest.mark.parametrize(
    ("x_d", "v_d", "name"),
    [([np.inf, 0.0, 0.5], [0.0, 0.0, 0.0], "X_d"), ([1.0, 0.0, 0.5], [0.0, -np.inf, 0.0], "V_d")],
)
def test_infinite_inputs_stop_the_run_naming_them(x_d: list[float], v_d: list[float], name: str) -> None:
    with pytest.raises(sb.SimulationError, match=rf"block 'vc' .*{name} contains non-finite values .* at tick 0 "):
        run_command(x_d, v_d)


def test_forward_kinematics_block_checks_exactly() -> None:
    fkb = ForwardKinematics()
    c = kin._link_scale(np.array(kin.LINKS))
    q = np.array([[0.1, 1e200, 0.0, 0.3]])  # finite: cos and sin of 1e200 are
    np.testing.assert_array_equal(fkb.output(0.0, None, (q,), c)[0], kin.forward_kinematics(q))
    q[0, 3] = -np.inf
    with pytest.raises(ValueError, match="q contains non-finite values"):
        fkb.output(0.0, None, (q,), c)
