"""FTSensor and SpeedCommandNoise: clipping, flags, filter, noise statistics, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.shad import FTSensor, SpeedCommandNoise

DT = 1e-3


def sensor_diagram(ft: FTSensor) -> sb.Diagram:
    d = sb.Diagram("ft", dt=DT)
    d.add("ft", ft)
    d.export_input("f", "ft.f_true")
    return d


def test_saturation_clips_at_the_ranges_and_flags_it() -> None:
    d = sensor_diagram(FTSensor(noise_std=0.0))  # ranges (125, 125, 500) N, sign -1
    forces = np.array([[-130.0, 100.0, -600.0], [125.0, -125.0, 500.0], [10.0, -126.0, 499.0]])
    res = d.simulate(t_end=2 * DT, inputs={"f": forces})
    np.testing.assert_array_equal(
        res["ft.f_s"], [[125.0, -100.0, 500.0], [-125.0, 125.0, -500.0], [-10.0, 125.0, -499.0]]
    )
    np.testing.assert_array_equal(res["ft.saturated"], [[1, 0, 1], [0, 0, 0], [0, 1, 0]])  # at the range: not yet


def test_sign_and_bias() -> None:
    d = sensor_diagram(FTSensor(noise_std=0.0, sign=1.0, bias=[0.5, -1.0, 2.0]))
    res = d.simulate(t_end=0.0, inputs={"f": [3.0, 4.0, -5.0]})
    np.testing.assert_array_equal(res["ft.f_s"][0], [3.5, 3.0, -3.0])


def test_noise_statistics() -> None:
    std = np.array([0.5, 1.0, 2.0])
    bias = np.array([1.0, -2.0, 3.0])
    n = 20000
    res = sensor_diagram(FTSensor(noise_std=std, bias=bias, seed=7)).simulate(
        t_end=(n - 1) * DT, inputs={"f": np.zeros(3)}
    )
    f = res["ft.f_s"]
    assert f.shape == (n, 3)
    assert np.all(np.abs(f.mean(axis=0) - bias) < 4.0 * std / math.sqrt(n))
    np.testing.assert_allclose(f.std(axis=0), std, rtol=0.03)
    assert abs(np.corrcoef(f[:, 0], f[:, 1])[0, 1]) < 0.03  # axes independent
    assert abs(np.corrcoef(f[1:, 0], f[:-1, 0])[0, 1]) < 0.03  # white: no correlation between steps


def test_noise_is_reproducible_and_seeded() -> None:
    d = sensor_diagram(FTSensor())
    run = dict(t_end=0.2, inputs={"f": np.zeros(3)})
    a, b = d.simulate(**run), d.simulate(**run)
    assert np.array_equal(a["ft.f_s"], b["ft.f_s"])
    other = d.simulate(**run, params={"ft.seed": 1})
    assert not np.any(other["ft.f_s"] == a["ft.f_s"])
    batch = d.simulate(**run, params={"ft.seed": sb.Batch([0, 1])})
    assert np.array_equal(batch["ft.f_s"][0], a["ft.f_s"]) and np.array_equal(batch["ft.f_s"][1], other["ft.f_s"])
    # the stream is keyed by the block path: another name, another stream
    d2 = sb.Diagram("ft2", dt=DT)
    d2.add("sensor", FTSensor())
    d2.export_input("f", "sensor.f_true")
    assert not np.array_equal(d2.simulate(**run)["sensor.f_s"], a["ft.f_s"])


def test_low_pass_step_response() -> None:
    fc = 5.0
    res = sensor_diagram(FTSensor(noise_std=0.0, cutoff=fc)).simulate(t_end=0.5, inputs={"f": [-10.0, 0.0, 20.0]})
    k = np.arange(len(res.t))[:, None]
    alpha = 1.0 - math.exp(-2 * math.pi * fc * DT)
    target = np.array([10.0, 0.0, -20.0])
    np.testing.assert_allclose(res["ft.f_s"], target * (1.0 - (1.0 - alpha) ** (k + 1)), rtol=1e-12, atol=1e-14)
    cont = target * (1.0 - np.exp(-2 * math.pi * fc * res.t[:, None]))
    assert np.max(np.abs(res["ft.f_s"] - cont)) < 2 * math.pi * fc * DT * 20.0  # O(dt): one sample ahead


def test_batched_cutoff_mixes_filtered_and_raw_members() -> None:
    d = sensor_diagram(FTSensor(noise_std=0.0))
    res = d.simulate(t_end=0.01, inputs={"f": [1.0, 2.0, 3.0]}, params={"ft.cutoff": sb.Batch([0.0, 50.0])})
    assert np.all(res["ft.f_s"][0] == [-1.0, -2.0, -3.0])
    assert np.all(np.abs(res["ft.f_s"][1]) < [1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sign": 0.5}, r"FTSensor: parameter 'sign' must be \+1 or -1"),
        ({"ranges": [125.0, 0.0, 500.0]}, r"parameter 'ranges' must be > 0"),
        ({"noise_std": -0.1}, r"parameter 'noise_std' must be >= 0"),
        ({"cutoff": -1.0}, r"parameter 'cutoff' must be >= 0"),
        ({"seed": 1.5}, r"parameter 'seed' must be a whole number >= 0"),
        ({"bias": [0.0, 0.0]}, r"parameter 'bias' must be a scalar or have shape \(3,\)"),
    ],
)
def test_invalid_sensor_parameters_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(sb.ParameterError, match=match):
        FTSensor(**kwargs)


# --------------------------------------------------------------------------
# SpeedCommandNoise
# --------------------------------------------------------------------------
def noise_run(t_end: float, **kwargs: object) -> sb.Results:
    d = sb.Diagram("cmd_noise", dt=DT)
    d.add("noise", SpeedCommandNoise(**kwargs))
    return d.simulate(t_end=t_end)


def test_hum_and_offset_are_the_analytic_signal() -> None:
    phase = np.array([0.0, 2.0, 4.0, 1.0])
    res = noise_run(0.1, std=0.0, hum_amplitude=[0.1, 0.2, 0.3, 0.0], hum_phase=phase, mean=[0.0, 0.01, -0.02, 0.0])
    t = res.t[:, None]
    expected = np.array([0.0, 0.01, -0.02, 0.0]) + np.array([0.1, 0.2, 0.3, 0.0]) * np.sin(2 * np.pi * 50.0 * t + phase)
    np.testing.assert_allclose(res["noise"], expected, rtol=0, atol=1e-15)


def test_white_part_statistics_and_reproducibility() -> None:
    std = np.array([0.005, 0.01, 0.02, 0.0])
    res = noise_run(20.0, std=std, hum_amplitude=0.0, mean=0.0, seed=3)
    y = res["noise"]
    n = len(y)
    assert np.all(np.abs(y.mean(axis=0)) <= 4.0 * std / math.sqrt(n))
    np.testing.assert_allclose(y.std(axis=0)[:3], std[:3], rtol=0.03)
    assert np.all(y[:, 3] == 0.0)
    again = noise_run(20.0, std=std, hum_amplitude=0.0, mean=0.0, seed=3)
    assert np.array_equal(again["noise"], y)
    assert not np.array_equal(noise_run(20.0, std=std, hum_amplitude=0.0, mean=0.0, seed=4)["noise"], y)


def test_invalid_noise_parameters_are_named() -> None:
    with pytest.raises(sb.ParameterError, match=r"SpeedCommandNoise: parameter 'hum_frequency' must be > 0"):
        SpeedCommandNoise(hum_frequency=0.0)
    with pytest.raises(sb.ParameterError, match=r"parameter 'hum_amplitude' must be >= 0"):
        SpeedCommandNoise(hum_amplitude=-1.0)
    with pytest.raises(sb.ParameterError, match=r"parameter 'std' must be a scalar or have shape \(4,\)"):
        SpeedCommandNoise(std=[0.1, 0.1, 0.1])
