"""Conversions between card units and the diagram's: ATI calibration, F/T, encoders, drive volts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hw_rig import CAL
from shad_hw.conversions import (
    EncoderInput,
    FTInput,
    SpeedOutput,
    TareRefused,
    load_calibration,
    parse_calibration,
)

from shad_blocks.shad import DrivePlant
from shad_blocks.shad import params as P

ROWS = """
<FTSensor Serial="X"><Calibration ForceUnits="{fu}" TorqueUnits="{tu}">
  <UserAxis Name="Fx" values="1 0 0 0 0 0"/><UserAxis Name="Fy" values="0 2 0 0 0 0"/>
  <UserAxis Name="Fz" values="0 0 3 0 0 0"/><UserAxis Name="Tx" values="0 0 0 4 0 0"/>
  <UserAxis Name="Ty" values="0 0 0 0 5 0"/>{tz}
</Calibration></FTSensor>"""
TZ = '<UserAxis Name="Tz" values="0 0 0 0 0 6"/>'


def test_calibration_file_rows_units_and_ranges() -> None:
    cal = load_calibration(CAL)
    assert cal.matrix.shape == (6, 6)
    assert cal.matrix[0, 0] == 31.5 and cal.matrix[5, 5] == -420.0  # UserAxis rows, not the Axis row
    assert (cal.force_units, cal.torque_units) == ("N", "N-mm")
    assert cal.serial == "FT-TEST-0001" and cal.body_style == "Nano25"
    np.testing.assert_array_equal(cal.force_max_n, [125.0, 125.0, 500.0])
    si = cal.si_matrix
    np.testing.assert_array_equal(si[:3], cal.matrix[:3])
    np.testing.assert_allclose(si[3:], cal.matrix[3:] * 1e-3)  # N-mm -> N m


def test_units_from_the_file_are_applied() -> None:
    cal = parse_calibration(ROWS.format(fu="lbf", tu="lbf-in", tz=TZ))
    f = FTInput(cal)
    force, _, _, _ = f.convert([1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(force, np.array([1, 2, 3]) * 4.4482216152605)
    np.testing.assert_allclose(f.torque, np.array([4, 5, 6]) * 0.1129848290276167)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (ROWS.format(fu="N", tu="N-m", tz=""), r"missing <UserAxis> rows \['Tz'\]"),
        (ROWS.format(fu="furlong", tu="N-m", tz=TZ), "unknown ForceUnits 'furlong'"),
        (ROWS.format(fu="N", tu="N-parsec", tz=TZ), "unknown TorqueUnits 'N-parsec'"),
        (ROWS.format(fu="N", tu="N-m", tz='<UserAxis Name="Tz" values="0 0 0 0 6"/>'), "has 5 values, expected 6"),
        (ROWS.format(fu="N", tu="N-m", tz='<UserAxis Name="Tz" values="0 0 0 0 x 6"/>'), "non-numeric"),
        ("<FTSensor><Calibration>", "not a valid ATI calibration XML"),
        ("<FTSensor/>", "no <Calibration> element"),
    ],
)
def test_calibration_errors_name_the_problem(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_calibration(text)


def test_force_roundtrip_with_rotation_and_bias() -> None:
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # sensor mounted turned 90 deg about z
    ft = FTInput(load_calibration(CAL), rotation=R)
    ft.bias = np.array([0.1, -0.2, 0.05, 0.0, 0.3, -0.1])
    v = ft.volts_for([10.0, -5.0, 40.0], [0.1, 0.2, -0.3])
    f, sat, finite, stale = ft.convert(v)
    np.testing.assert_allclose(f, [10.0, -5.0, 40.0], atol=1e-9)
    np.testing.assert_allclose(ft.torque, [0.1, 0.2, -0.3], atol=1e-9)
    assert finite and not stale and not sat.any()


def test_tare_only_at_rest() -> None:
    ft = FTInput(load_calibration(CAL))
    v = np.tile(ft.volts_for([3.0, 0.0, 0.0]), (50, 1))
    with pytest.raises(TareRefused, match="not verified at rest"):
        ft.tare(v, at_rest=False)
    bad = v.copy()
    bad[3, 2] = np.nan
    with pytest.raises(TareRefused, match="NaN"):
        ft.tare(bad, at_rest=True)
    rail = v.copy()
    rail[0, 0] = 9.9
    with pytest.raises(TareRefused, match="rail"):
        ft.tare(rail, at_rest=True)
    ft.tare(v, at_rest=True)
    f, *_ = ft.convert(v[0])
    np.testing.assert_allclose(f, 0.0, atol=1e-9)


def test_lowpass_step_response() -> None:
    dt, fc = 1e-3, 20.0
    ft = FTInput(load_calibration(CAL), cutoff=fc, dt=dt)
    alpha = 1 - math.exp(-2 * math.pi * fc * dt)
    ft.convert(ft.volts_for([0.0, 0.0, 0.0]))
    v = ft.volts_for([10.0, 0.0, 0.0])
    for n in range(1, 30):
        f, *_ = ft.convert(v)
        assert f[0] == pytest.approx(10.0 * (1 - (1 - alpha) ** n), abs=1e-9)


def test_saturation_near_the_ranges_and_at_the_gauge_rail() -> None:
    ft = FTInput(load_calibration(CAL))  # ranges 125/125/500 N, flagged from 95 %
    _, sat, _, _ = ft.convert(ft.volts_for([118.0, 0.0, 470.0]))
    np.testing.assert_array_equal(sat, [0, 0, 0])
    _, sat, _, _ = ft.convert(ft.volts_for([119.0, 0.0, 476.0]))
    np.testing.assert_array_equal(sat, [1, 0, 1])
    v = ft.volts_for([1.0, 0.0, 0.0])
    v[4] = 9.9  # one gauge at its +10 V rail: every axis is suspect
    _, sat, _, _ = ft.convert(v)
    np.testing.assert_array_equal(sat, [1, 1, 1])


def test_nan_and_frozen_readings() -> None:
    ft = FTInput(load_calibration(CAL), frozen_samples=5)
    v = ft.volts_for([1.0, 2.0, 3.0])
    flags = [ft.convert(v)[3] for _ in range(7)]
    assert flags == [False] * 5 + [True, True]  # identical 6 times in a row = frozen converter
    assert ft.convert(v + 1e-4)[3] is False
    _, _, finite, _ = ft.convert([np.nan, 0, 0, 0, 0, 0])
    assert finite is False


def test_encoder_scaling_matches_the_simulated_encoder() -> None:
    enc = EncoderInput()
    enc.reset(np.zeros(4, dtype=np.int64))
    q = enc.convert([1_000_000, 700_000, -70_000, 0])
    # 10000 counts/rev: 1e6 counts per metre of s1 (10 mm lead), 10000*70/(2 pi) per radian
    np.testing.assert_allclose(q, [1.0, 700_000 * 2 * math.pi / 700_000, -70_000 * 2 * math.pi / 700_000, 0.0])


@pytest.mark.parametrize("start", [2**31 - 5, -(2**31) + 3])
def test_encoder_wraps_across_the_32_bit_boundary(start: int) -> None:
    enc = EncoderInput()
    wrap = lambda c: ((c + 2**31) % 2**32) - 2**31  # noqa: E731
    c = np.array([start] * 4, dtype=np.int64)
    enc.convert(wrap(c))
    step = np.array([10, -10, 10, -10])
    for _ in range(3):
        c = c + step
        q = enc.convert(wrap(c))
    np.testing.assert_allclose(q * enc.counts_per_unit, 3 * step)


def test_encoder_sign_and_inverse() -> None:
    enc = EncoderInput(sign=[1, -1, 1, -1])
    enc.reset(np.zeros(4, dtype=np.int64))
    q = np.array([0.001, 0.02, -0.3, 1.0])
    np.testing.assert_allclose(enc.convert(enc.counts_for(q)), q, atol=1 / enc.counts_per_unit.min())


def test_speed_output_is_the_drive_plant_scaling() -> None:
    out = SpeedOutput()
    # DrivePlant: volts = volts_at_rated * transmission / rated_speed * w
    expected = P.VOLTS_AT_RATED * np.array(P.TRANSMISSION) / P.RATED_SPEED
    np.testing.assert_allclose(out.volts_per_unit, expected)
    np.testing.assert_allclose(out.volts([0.05, 0.0, 0.0, 0.0])[0], 1.0)  # 1 V = 0.05 m/s of s1
    np.testing.assert_allclose(out.speed([0.0, 1.0, 0.0, 0.0])[1], 0.4488, atol=1e-4)  # 1 V = 0.449 rad/s
    assert DrivePlant().params["volts_at_rated"].value == P.VOLTS_AT_RATED


def test_speed_output_clamps_and_flags() -> None:
    out = SpeedOutput()
    v = out.volts([1.0, -5.0, 0.1, np.nan])
    np.testing.assert_allclose(v, [10.0, -10.0, 0.1 * out.volts_per_unit[2], 0.0])
    np.testing.assert_array_equal(out.saturated, [True, True, False, False])


def test_enable_line_is_active_low() -> None:
    out = SpeedOutput()
    assert out.enable_level(True) == 0 and out.enable_level(False) == 1
    assert out.is_enabled(0) and not out.is_enabled(1)  # a tristated line pulled high disables
    hi = SpeedOutput(enable_active_low=False)
    assert hi.enable_level(True) == 1 and not hi.is_enabled(0)
