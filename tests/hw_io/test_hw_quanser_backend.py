"""The Quanser backend's own code against the fake Q8-USB: configuration, conversions, errors, stop."""

from __future__ import annotations

import builtins
import importlib
import sys

import numpy as np
import pytest
from hw_rig import make_rig
from shad_hw.conversions import TareRefused
from shad_hw.device import BackendError
from shad_hw.fake_hil import DigitalState
from shad_hw.quanser import QuanserBackend, load_quanser


def test_missing_sdk_names_the_package(monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def no_quanser(name: str, *a: object, **k: object) -> object:
        if name.startswith("quanser"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_quanser)
    monkeypatch.setattr(importlib, "import_module", lambda name: no_quanser(name))
    monkeypatch.delitem(sys.modules, "quanser.hardware", raising=False)
    with pytest.raises(ImportError, match=r"'quanser' Python package \(quanser.hardware\).*not on PyPI"):
        load_quanser()
    be = QuanserBackend(calibration=str(__import__("hw_rig").CAL))
    with pytest.raises(ImportError, match="--backend fake / --backend emulator"):
        be.open()


def test_needs_a_calibration() -> None:
    with pytest.raises(ValueError, match=r"calibration \(.cal file\)"):
        QuanserBackend()


def test_open_configures_the_card_safely() -> None:
    r = make_rig()
    r.backend.open()
    s = r.card.state
    assert np.all(s["ao"][:4] == 0.0)
    assert s["dio_dir"][0] == 1 and r.card.effective_digital_levels()[0] == 1  # enable output, high = disabled
    assert np.all(s["enc_mode"][:4] == 4)  # x4 quadrature
    assert np.all(s["enc"][:4] == 0)
    assert np.all(s["ao_exp_set"][:4] == 1) and np.all(s["ao_exp"][:4] == 0.0)
    assert s["dio_exp"][0] == DigitalState.TRISTATE  # needed for the Q8's 0 V expiry
    assert not s["wd_running"]
    r.backend.start()
    assert s["wd_running"]
    r.backend.safe_state()
    r.backend.close()
    assert not s["wd_running"] and r.card.open_count == 0


def test_read_and_write_convert_units() -> None:
    r = make_rig(force=[12.0, -3.0, 40.0])
    be = r.backend
    be.open()
    be.start()
    s0 = be.read()
    np.testing.assert_allclose(s0.f_meas, [12.0, -3.0, 40.0], atol=0.3)  # gauge noise, 16-bit steps
    np.testing.assert_array_equal(s0.q_enc, 0.0)
    w = np.array([0.01, 0.1, -0.2, 0.05])
    be.write(w, True)
    np.testing.assert_allclose(r.card.state["ao"][:4], be.speed.volts(w), atol=20 / 65536)
    assert r.card.effective_digital_levels()[0] == 0  # enabled: line driven low
    for _ in range(100):
        s = be.read()
        be.write(w, True)
    # 100 ms at w through a 5 ms speed loop: q = w (0.1 - tau (1 - e^-20)), to the encoder resolution
    expect = w * (0.1 - 0.005 * (1 - np.exp(-20)))
    np.testing.assert_allclose(s.q_enc, expect, atol=2 / be.encoders.counts_per_unit.min() + 1e-6)
    tel = be.telemetry()
    assert tel["volts"].shape == (4,) and tel["ft_volts"].shape == (6,)
    assert be.safe_state()
    assert np.all(r.card.effective_analog_outputs()[:4] == 0.0)
    assert be.outputs_safe()
    be.close()


def test_buffer_overflow_is_a_backend_error() -> None:
    # with the default 50 ms watchdog a 100 ms stall expires the watchdog first (next test)
    r = make_rig(watchdog_timeout=1.0)
    be = r.backend
    be.open()
    be.start()
    be.read()
    be.write(np.zeros(4), True)
    r.card.clock.advance(40_000_000)  # 40 samples behind: inside the 100-sample buffer
    for _ in range(41):
        be.read()
    be.write(np.zeros(4), True)
    r.card.clock.advance(101_000_000)
    with pytest.raises(BackendError, match="more than 100 samples behind"):
        be.read()
    be.close()


def test_watchdog_expiry_is_a_backend_error_and_leaves_the_outputs_safe() -> None:
    r = make_rig()
    be = r.backend
    be.open()
    be.start()
    be.read()
    be.write(np.full(4, 0.01), True)
    r.card.clock.advance(60_000_000)  # the loop stalled past the 50 ms watchdog
    with pytest.raises(BackendError, match="watchdog expired"):
        be.read()
    np.testing.assert_array_equal(r.card.effective_analog_outputs()[:4], 0.0)
    assert r.card.effective_digital_levels()[0] == 1
    assert be.safe_state() is True  # the card holds the safe state by itself
    assert be.outputs_safe() is True
    be.close()


def test_tare_only_at_rest() -> None:
    r = make_rig(force=[2.0, 1.0, -3.0])  # a constant offset on the sensor, robot still
    be = r.backend
    be.open()
    bias = be.tare(n_samples=50)
    assert bias.shape == (6,)
    be.start()
    np.testing.assert_allclose(be.read().f_meas, 0.0, atol=0.3)
    with pytest.raises(TareRefused, match="only before the loop starts"):
        be.tare()
    be.close()
    r2 = make_rig()
    r2.backend.open()

    def moving(card, t):  # the robot moves during the tare window: 5 counts per reading  # noqa: ANN001, ANN202
        r2.plant.encoder_glitch[0] = 5
        type(r2.plant).step(r2.plant, card, t)

    r2.plant.step = moving  # type: ignore[method-assign]
    with pytest.raises(TareRefused, match="not verified at rest"):
        r2.backend.tare(n_samples=20)
    r2.backend.close()
