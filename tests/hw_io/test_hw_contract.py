"""Contract of the HIL API the Quanser backend relies on, against the fake card and (marked) the real one.

The real-card run needs the Quanser HIL SDK for Python and a card; it writes
0 V only. Run it with the drives powered off or their enable chain open::

    SHAD_HW_CARD=q8_usb SHAD_HW_CARD_ID=0 pytest tests/hw_io/test_hw_contract.py -m hardware
"""

from __future__ import annotations

from array import array

import pytest

#: every contract test runs on the fake card and, marked ``hardware``, on the real one
TARGETS = pytest.mark.parametrize(
    "hil_target", ["fake", pytest.param("real", marks=pytest.mark.hardware)], indirect=True
)
CH4 = array("I", [0, 1, 2, 3])
CH6 = array("I", [0, 1, 2, 3, 4, 5])


@TARGETS
def test_immediate_io_fills_buffers_in_place(hil_target) -> None:  # type: ignore[no-untyped-def]
    mod, ctype, cid, _ = hil_target
    h = mod.HIL(ctype, cid)
    try:
        assert h.is_valid()
        h.set_analog_input_ranges(CH6, 6, array("d", [-10.0] * 6), array("d", [10.0] * 6))
        v = array("d", [99.0] * 6)
        h.read_analog(CH6, 6, v)
        assert all(-10.0 <= x <= 10.0 for x in v)
        h.write_analog(CH4, 4, array("d", [0.0] * 4))
        h.set_encoder_counts(CH4, 4, array("i", [1000, -1000, 0, 123456]))
        c = array("i", [0] * 4)
        h.read_encoder(CH4, 4, c)
        assert [abs(a - b) <= 2 for a, b in zip(c, [1000, -1000, 0, 123456])] == [True] * 4
    finally:
        h.close()
    assert not h.is_valid()


@TARGETS
def test_reader_task_returns_one_sample_per_call(hil_target) -> None:  # type: ignore[no-untyped-def]
    mod, ctype, cid, _ = hil_target
    h = mod.HIL(ctype, cid)
    try:
        task = h.task_create_reader(100, CH6, 6, CH4, 4, None, 0, None, 0)
        h.task_start(task, mod.Clock.HARDWARE_CLOCK_0, 1000.0, mod.HIL.INFINITE)
        a, e = array("d", [0.0] * 6), array("i", [0] * 4)
        assert [h.task_read(task, 1, a, e, None, None) for _ in range(50)] == [1] * 50
        h.task_stop(task)
        h.task_delete(task)
    finally:
        h.close()


@TARGETS
def test_falling_behind_is_a_buffer_overflow(hil_target) -> None:  # type: ignore[no-untyped-def]
    mod, ctype, cid, wait = hil_target
    h = mod.HIL(ctype, cid)
    try:
        task = h.task_create_encoder_reader(10, CH4, 4)
        h.task_start(task, mod.Clock.HARDWARE_CLOCK_0, 1000.0, mod.HIL.INFINITE)
        e = array("i", [0] * 4)
        h.task_read_encoder(task, 1, e)
        wait(0.1)  # 100 samples while the buffer holds 10
        with pytest.raises(mod.HILError) as exc:
            h.task_read_encoder(task, 1, e)
        assert exc.value.error_code == -111  # QERR_BUFFER_OVERFLOW
        h.task_stop(task)
        h.task_delete(task)
    finally:
        h.close()


@TARGETS
def test_watchdog_expires_latches_and_clears(hil_target) -> None:  # type: ignore[no-untyped-def]
    mod, ctype, cid, wait = hil_target
    h = mod.HIL(ctype, cid)
    try:
        h.set_digital_directions(None, 0, array("I", [0]), 1)
        h.write_digital(array("I", [0]), 1, array("b", [1]))  # enable line high = drives disabled
        h.write_analog(CH4, 4, array("d", [0.0] * 4))
        h.watchdog_set_analog_expiration_state(CH4, 4, array("d", [0.0] * 4))
        h.watchdog_set_digital_expiration_state(array("I", [0]), 1, array("i", [mod.DigitalState.TRISTATE]))
        h.watchdog_start(0.05)
        assert h.watchdog_reload() is True
        wait(0.2)
        assert h.watchdog_is_expired() is True
        assert h.watchdog_reload() is False
        with pytest.raises(mod.HILError):
            h.write_analog(CH4, 4, array("d", [0.0] * 4))  # access refused until cleared
        h.watchdog_stop()
        h.watchdog_clear()
        assert h.watchdog_is_expired() is False
        h.write_analog(CH4, 4, array("d", [0.0] * 4))
    finally:
        h.close()
