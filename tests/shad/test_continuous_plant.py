"""The continuous form of the drive plant against the exactly discretised one."""

from __future__ import annotations

import numpy as np

import shad_blocks as sb
from shad_blocks.shad import ContinuousDrivePlant, DrivePlant
from shad_blocks.shad import params as P


def _run(plant: sb.Block, n: int = 2000) -> sb.Results:
    d = sb.Diagram("drive", dt=1e-3)
    d.add("plant", plant)
    # a joint-speed command held over each step (a sampled controller): a chirp-like pattern per joint
    t = np.arange(n + 1) * 1e-3
    cmd = np.stack([0.02 * np.sin(3 * t), 0.3 * np.sin(2 * t), -0.2 * np.cos(5 * t), 0.4 * np.sin(7 * t)], axis=1)
    d.add("cmd", sb.FromArray(t, cmd))
    d.add("noise", sb.Constant(np.zeros(4)))
    d.connect("cmd", "plant.w_cmd")
    d.connect("noise", "plant.v_noise")
    return d.simulate(n * 1e-3, log=["plant.q", "plant.qd", "plant.sat"], solver="ode4")


def test_continuous_drive_plant_agrees_with_the_exact_discretisation() -> None:
    """DrivePlant integrates w' = (r - w)/tau, q' = w exactly for r held over each step (zoh); the
    continuous form integrates the same equations with RK4. Bound: with h/tau = 0.2 the RK4 amplification
    factor of the lag differs from exp(-h/tau) by (h/tau)^5/120 = 2.7e-6, times |r - w| <= 0.2 rad/s here
    (the largest speed change per step, 0.036 rad/s, over 1 - exp(-0.2)); the error decays by exp(-0.2) per
    step, so it accumulates to at most 1/(1 - exp(-0.2)) = 5.5 times that: 3e-6 rad/s (test: 5e-6), and
    the positions integrate it over about tau: 1.5e-8 rad (test: 2e-8). Measured: 1.2e-6 and 5.8e-9."""
    ref = _run(DrivePlant())
    got = _run(ContinuousDrivePlant())
    assert got.meta["mode"] == "interpreted" and ref.meta["mode"] == "compiled"
    assert np.max(np.abs(ref["plant.qd"])) > 0.1  # the joints moved
    np.testing.assert_allclose(got["plant.q"], ref["plant.q"], rtol=0, atol=2e-8)
    np.testing.assert_allclose(got["plant.qd"], ref["plant.qd"], rtol=0, atol=5e-6)
    np.testing.assert_array_equal(got["plant.sat"], ref["plant.sat"])


def test_continuous_drive_plant_has_the_ports_and_parameters_of_the_discrete_one() -> None:
    a, b = DrivePlant(), ContinuousDrivePlant(tau=P.SPEED_LOOP_TAU)
    assert list(a.inputs) == list(b.inputs) and list(a.outputs) == list(b.outputs)
    assert list(a.params) == list(b.params)
    assert b.num_cstates == 8 and b.num_states == 4
