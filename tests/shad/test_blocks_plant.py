"""DrivePlant, IdealKinematicPlant, Encoder and EncoderToAbsolute against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.shad import DrivePlant, Encoder, EncoderToAbsolute, IdealKinematicPlant, params

DT = 1e-3
TAU = 0.005
TH_I = np.array(params.TH_I)


def drive_diagram(plant: DrivePlant, noise: object = None) -> sb.Diagram:
    """w_cmd from the exported input ``w``, optional constant noise volts."""
    d = sb.Diagram("drive", dt=DT)
    d.add("plant", plant)
    d.export_input("w", "plant.w_cmd")
    if noise is not None:
        d.add("noise", sb.Constant(np.asarray(noise, dtype=float), unit="V"))
        d.connect("noise", "plant.v_noise")
    return d


def test_speed_loop_step_is_the_first_order_response() -> None:
    w0 = np.array([0.03, 0.2, -0.3, 0.5])  # well inside +-10 V
    res = drive_diagram(DrivePlant(q0=TH_I, tau=TAU, noise_input=False)).simulate(t_end=0.1, inputs={"w": w0})
    t = res.t[:, None]
    # zoh is exact for the held command: the samples of the continuous response
    np.testing.assert_allclose(res["plant.qd"], w0 * (1.0 - np.exp(-t / TAU)), rtol=1e-10, atol=1e-15)
    q_exact = TH_I + w0 * (t - TAU * (1.0 - np.exp(-t / TAU)))
    np.testing.assert_allclose(res["plant.q"], q_exact, rtol=0, atol=1e-14)
    assert np.all(res["plant.sat"] == 0.0) and np.all(res["plant.limit"] == 0.0)


def test_volt_scaling_by_hand() -> None:
    # 1 V <-> 300 rpm of the motor (10 V <-> 3000 rpm): 5 rev/s of a 10 mm/rev screw = 0.05 m/s;
    # 300 rpm / 70 = 0.4488 rad/s at a revolute joint.
    s1 = 300.0 / 60.0 * 0.010
    rev = 300.0 / 60.0 * 2.0 * math.pi / 70.0
    assert (round(s1, 6), round(rev, 4)) == (0.05, 0.4488)
    res = drive_diagram(DrivePlant(q0=TH_I, tau=TAU), noise=np.ones(4)).simulate(t_end=0.2, inputs={"w": np.zeros(4)})
    np.testing.assert_allclose(res["plant.qd"][-1], [s1, rev, rev, rev], rtol=1e-12)  # 40 tau: settled
    assert np.all(res["plant.sat"] == 0.0)  # noise is added after the DAQ: it never sets the flag


def test_saturation_clips_at_10_volts_and_is_flagged() -> None:
    # 0.6 m/s -> 60 rev/s = 3600 rpm -> 12 V > 10 V: clipped to 3000 rpm = 0.5 m/s.
    # 4 rad/s * 70 = 280 rad/s = 2674 rpm -> 8.9 V: passes. -7 rad/s -> -15.6 V: clipped to -4.488 rad/s.
    w = np.array([0.6, 4.0, -7.0, 0.0])
    res = drive_diagram(DrivePlant(q0=TH_I, tau=TAU, noise_input=False)).simulate(t_end=0.2, inputs={"w": w})
    v_max_rev = 3000.0 / 60.0 * 2.0 * math.pi / 70.0
    np.testing.assert_allclose(res["plant.qd"][-1], [0.5, 4.0, -v_max_rev, 0.0], rtol=1e-12)
    sat = res["plant.sat"]
    assert np.all(sat[0] == 0.0)  # the flag reports the command applied over the previous step
    assert np.all(sat[1:] == [1.0, 0.0, 1.0, 0.0])


def test_s1_limit_is_held_and_reported_then_released() -> None:
    q0 = TH_I.copy()
    q0[0] = 1.95
    w = lambda t: np.where((t < 1.0)[:, None], [0.1, 0.0, 0.0, 0.0], [-0.1, 0.0, 0.0, 0.0])  # noqa: E731
    res = drive_diagram(DrivePlant(q0=q0, tau=TAU, noise_input=False)).simulate(t_end=1.5, inputs={"w": w})
    s1, flag = res["plant.q"][:, 0], res["plant.limit"]
    assert np.max(s1) == 2.0  # never beyond the range end
    held = (res.t > 0.6) & (res.t <= 1.0)  # reached at ~0.505 s
    assert np.all(s1[held] == 2.0) and np.all(flag[held, 0] == 1.0) and np.all(res["plant.qd"][held, 0] == 0.0)
    assert np.all(flag[res.t < 0.5, 0] == 0.0)
    assert np.all(flag[:, 1:] == 0.0)
    # The reversed command leaves the stop at once, and the flag drops.
    assert np.all(flag[res.t > 1.01, 0] == 0.0) and s1[-1] < 2.0 - 0.04
    # Arrival time: 1.95 + 0.1 (t - tau (1 - exp(-t/tau))) = 2.0
    first = res.t[np.argmax(flag[:, 0] == 1.0)]
    assert abs(first - (0.5 + TAU)) < 2 * DT


def test_lower_limit_and_revolute_limits() -> None:
    q0 = np.array([0.0, 0.1, 0.2, 0.3])
    plant = DrivePlant(q0=q0, noise_input=False, q_min=[0.0, -1.0, -1.0, -1.0], q_max=[2.0, 0.15, 1.0, 1.0])
    res = drive_diagram(plant).simulate(t_end=0.5, inputs={"w": [-0.1, 0.5, 0.0, 0.0]})
    assert np.all(res["plant.q"][:, 0] == 0.0) and np.all(res["plant.limit"][:, 0] == 1.0)  # starts at the end
    assert res["plant.q"][-1, 1] == 0.15 and res["plant.limit"][-1, 1] == 1.0
    assert np.all(res["plant.limit"][:, 2:] == 0.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"q0": [2.5, 0.0, 0.0, 0.0]}, r"parameter 'q0' puts joint 0 at 2\.5, outside its range \[0, 2\]"),
        ({"q0": [1.0, 0.0, 0.0, 7.0]}, r"parameter 'q0' puts joint 3 at 7, outside its range"),
        (
            {"q_min": [0.0, 1.0, -1.0, -1.0], "q_max": [2.0, 0.5, 1.0, 1.0], "q0": [1.0, 0.7, 0.0, 0.0]},
            r"parameters 'q_min' < 'q_max' required in every joint; joint 1 has \[1, 0\.5\]",
        ),
    ],
)
def test_inconsistent_start_or_limits_are_refused(kwargs: dict, match: str) -> None:
    d = drive_diagram(DrivePlant(noise_input=False, **kwargs))
    with pytest.raises(sb.ParameterError, match=match):
        d.simulate(t_end=0.0, inputs={"w": np.zeros(4)})


def test_a_batch_member_outside_the_limits_is_named() -> None:
    d = drive_diagram(DrivePlant(noise_input=False))
    bad = sb.Batch([params.TH_I, (2.1, *params.TH_I[1:])])
    with pytest.raises(sb.ParameterError, match=r"joint 0 at 2\.1, outside its range \[0, 2\] \(batch member 1\)"):
        d.simulate(t_end=0.0, inputs={"w": np.zeros(4)}, params={"plant.q0": bad})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"tau": 0.0}, r"DrivePlant: parameter 'tau' must be > 0"),
        ({"rated_speed": -1.0}, r"parameter 'rated_speed' must be > 0"),
        ({"v_limit": [10.0, 10.0]}, r"parameter 'v_limit' must be a scalar or have shape \(4,\)"),
        ({"q0": [np.nan, 0.0, 0.0, 0.0]}, r"parameter 'q0' contains NaN"),
    ],
)
def test_invalid_drive_parameters_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(sb.ParameterError, match=match):
        DrivePlant(**kwargs)


def test_no_noise_input_when_asked() -> None:
    assert "v_noise" in DrivePlant().inputs and "v_noise" not in DrivePlant(noise_input=False).inputs
    d = sb.Diagram("unwired", dt=DT)
    d.add("plant", DrivePlant())
    d.add("w", sb.Constant(np.zeros(4)))
    d.connect("w", "plant.w_cmd")
    with pytest.raises(sb.WiringError, match=r"input port plant\.v_noise \(DrivePlant, 4\) is not connected"):
        d.compile()


def test_ideal_plant_is_forward_euler() -> None:
    w = np.array([0.01, -0.2, 0.3, 0.05])
    d = sb.Diagram("ideal", dt=DT)
    d.add("plant", IdealKinematicPlant(q0=TH_I))
    d.export_input("w", "plant.w_cmd")
    res = d.simulate(t_end=0.5, inputs={"w": w})
    k = np.arange(len(res.t))[:, None]
    np.testing.assert_allclose(res["plant.q"], TH_I + k * DT * w, rtol=0, atol=1e-13)
    assert IdealKinematicPlant().outputs["q"].feedthrough == ()


# --------------------------------------------------------------------------
# Encoders
# --------------------------------------------------------------------------
RES_S1 = 0.010 / 10000.0  # 10 mm per motor rev / 10000 counts = 1 um
RES_REV = 2.0 * math.pi / (10000.0 * 70.0)  # 8.976 urad


def encoder_diagram() -> sb.Diagram:
    d = sb.Diagram("enc", dt=DT)
    d.add("enc", Encoder(th_i=TH_I))
    d.add("abs", EncoderToAbsolute(th_i=TH_I))
    d.connect("enc", "abs")
    d.export_input("q", "enc.q")
    return d


def test_encoder_quantises_relative_positions_to_counts() -> None:
    assert math.isclose(RES_REV, 8.975979e-6, rel_tol=1e-6)
    motion = np.array([0.1234567, 111.49 * RES_REV, -0.51 * RES_REV, 0.52 * RES_REV])
    res = encoder_diagram().simulate(t_end=0.0, inputs={"q": TH_I + motion})
    q_enc = res["enc.q_enc"][0]
    counts = q_enc / np.array([RES_S1, RES_REV, RES_REV, RES_REV])
    np.testing.assert_allclose(counts, [123457, 111, -1, 1], rtol=0, atol=1e-6)
    assert np.all(np.abs(q_enc - motion) <= np.array([RES_S1, RES_REV, RES_REV, RES_REV]) / 2 * (1 + 1e-6))
    np.testing.assert_allclose(res["abs.q"][0], TH_I + q_enc, rtol=0, atol=0)


def test_encoder_reads_zero_at_the_start_and_tracks_a_ramp() -> None:
    slope = np.array([0.01, 0.1, -0.2, 0.05])
    res = encoder_diagram().simulate(t_end=0.2, inputs={"q": lambda t: TH_I + slope * t[:, None]})
    assert np.all(res["enc.q_enc"][0] == 0.0)
    err = res["enc.q_enc"] - slope * res.t[:, None]
    assert np.all(np.abs(err) <= np.array([RES_S1, RES_REV, RES_REV, RES_REV]) / 2 * (1 + 1e-6))


def test_invalid_encoder_parameters_are_named() -> None:
    with pytest.raises(sb.ParameterError, match=r"Encoder: parameter 'counts_per_rev' must be > 0"):
        Encoder(counts_per_rev=0)
    with pytest.raises(sb.ParameterError, match=r"EncoderToAbsolute: parameter 'th_i' must be a scalar or have shape"):
        EncoderToAbsolute(th_i=[0.0, 1.0])
