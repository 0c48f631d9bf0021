"""The fake HIL card: buffer rules, converters, encoders, clock, overflow, latching watchdog, shared state."""

from __future__ import annotations

from array import array

import numpy as np
import pytest
from shad_hw.fake_hil import (
    QERR_BUFFER_OVERFLOW,
    QERR_CLOCK_FREQUENCY_TOO_HIGH,
    Clock,
    DigitalState,
    FakeCard,
    HILError,
    RealClock,
    VirtualClock,
    fake_quanser,
)

CH4 = array("I", [0, 1, 2, 3])


def open_card(card_type: str = "q8_usb", **kw: object) -> tuple[FakeCard, object]:
    card = FakeCard(card_type, clock=VirtualClock(), **kw)
    return card, fake_quanser(card).HIL(card_type, "0")


def test_open_unknown_card_and_double_open() -> None:
    card = FakeCard()
    q = fake_quanser(card)
    with pytest.raises(HILError) as e:
        q.HIL("q8_usb", "7")
    assert e.value.error_code == -108 and "not found" in e.value.get_error_message()
    h = q.HIL("q8_usb", "0")
    assert h.is_valid()
    with pytest.raises(HILError, match="in use"):
        q.HIL("q8_usb", "0")
    h.close()
    assert not h.is_valid()
    with pytest.raises(HILError, match="not open"):
        h.read_analog(CH4, 4, array("d", [0.0] * 4))


def test_buffers_are_caller_allocated_and_typed() -> None:
    _, h = open_card()
    with pytest.raises(TypeError, match=r"caller-allocated arrays \(array\('d'\)"):
        h.read_analog(CH4, 4, [0.0] * 4)
    with pytest.raises(TypeError, match="element type 'f'"):
        h.read_analog(CH4, 4, array("f", [0.0] * 4))
    with pytest.raises(TypeError, match="expected 32-bit integers"):
        h.read_analog(array("d", [0, 1]), 2, array("d", [0.0] * 2))
    with pytest.raises(ValueError, match="holds 3 elements, need 4"):
        h.read_encoder(CH4, 4, array("i", [0] * 3))
    ro = np.zeros(4)
    ro.setflags(write=False)
    with pytest.raises(ValueError, match="read-only"):
        h.read_analog(CH4, 4, ro)
    with pytest.raises(HILError, match="Invalid analog input channel"):
        h.read_analog(array("I", [8]), 1, array("d", [0.0]))
    buf = np.zeros(4, dtype=np.float64)  # numpy buffers work too, filled in place
    h.read_analog(CH4, 4, buf)
    counts = array("i", [7] * 4)
    h.read_encoder(CH4, 4, counts)
    assert list(counts) == [0, 0, 0, 0]


def test_16_bit_quantisation_and_clipping() -> None:
    card, h = open_card()
    lsb = 20.0 / 65536
    h.write_analog(CH4, 4, array("d", [0.0, 1.234567, 12.0, -12.0]))
    ao = card.state["ao"][:4]
    assert ao[0] == 0.0  # 0 V is a code of the bipolar converter
    assert ao[1] == pytest.approx(1.234567, abs=lsb / 2) and ao[1] != 1.234567
    assert ao[2] == pytest.approx(10.0 - lsb) and ao[3] == -10.0
    card.state["ai"][:2] = [3.3333333, 15.0]
    buf = array("d", [0.0, 0.0])
    h.read_analog(array("I", [0, 1]), 2, buf)
    assert abs(buf[0] - 3.3333333) <= lsb / 2 and round((buf[0] + 10) / lsb) == (buf[0] + 10) / lsb
    assert buf[1] == pytest.approx(10.0 - lsb)


def test_encoders_are_32_bit_and_wrap() -> None:
    card, h = open_card()
    h.set_encoder_counts(array("I", [0, 1]), 2, array("i", [2**31 - 2, -(2**31)]))
    card.state["enc"][:2] += [5, -1]  # the plant moves them on
    out = array("i", [0, 0])
    h.read_encoder(array("I", [0, 1]), 2, out)
    assert list(out) == [-(2**31) + 3, 2**31 - 1]


def test_virtual_clock_paces_the_reader_task() -> None:
    card, h = open_card()
    task = h.task_create_reader(10, CH4, 4, CH4, 4, None, 0, None, 0)
    h.task_start(task, Clock.HARDWARE_CLOCK_0, 1000.0, h.INFINITE)
    t0 = card.clock.now_ns()
    a, e = array("d", [0.0] * 4), array("i", [0] * 4)
    for _ in range(5):
        assert h.task_read(task, 1, a, e, None, None) == 1
    assert card.clock.now_ns() - t0 == 4_000_000  # samples 0..4, 1 ms apart
    h.task_stop(task)
    assert h.task_read(task, 1, a, e, None, None) == 0
    h.task_delete(task)
    with pytest.raises(HILError, match="Invalid task handle"):
        h.task_read(task, 1, a, e, None, None)


def test_a_reader_that_falls_behind_gets_buffer_overflow() -> None:
    card, h = open_card()
    task = h.task_create_encoder_reader(20, CH4, 4)
    h.task_start(task, Clock.HARDWARE_CLOCK_0, 1000.0, h.INFINITE)
    e = array("i", [0] * 4)
    h.task_read_encoder(task, 1, e)
    card.clock.advance(15_000_000)  # 15 samples behind: still inside the buffer
    for _ in range(16):
        h.task_read_encoder(task, 1, e)
    card.clock.advance(25_000_000)
    with pytest.raises(HILError) as exc:
        h.task_read_encoder(task, 1, e)
    assert exc.value.error_code == -QERR_BUFFER_OVERFLOW
    with pytest.raises(HILError):  # stays failed until the task is restarted
        h.task_read_encoder(task, 1, e)


def test_q8_usb_rate_limit() -> None:
    card, h = open_card()
    task = h.task_create_encoder_reader(100, CH4, 4)
    with pytest.raises(HILError) as exc:
        h.task_start(task, Clock.HARDWARE_CLOCK_0, 2000.0, h.INFINITE)
    assert exc.value.error_code == -QERR_CLOCK_FREQUENCY_TOO_HIGH
    h.set_card_specific_options("update_rate=fast", 17)
    h.task_start(task, Clock.HARDWARE_CLOCK_0, 8000.0, h.INFINITE)


def arm(h: object, tristate: bool = True) -> None:
    h.set_digital_directions(None, 0, array("I", [0]), 1)
    h.write_digital(array("I", [0]), 1, array("b", [0]))  # enable line low: drives enabled
    h.write_analog(CH4, 4, array("d", [1.0, -2.0, 3.0, 4.0]))
    h.watchdog_set_analog_expiration_state(CH4, 4, array("d", [0.0] * 4))
    if tristate:
        h.watchdog_set_digital_expiration_state(array("I", [0]), 1, array("i", [DigitalState.TRISTATE]))
    h.watchdog_start(0.05)


def test_watchdog_latches_and_drives_the_outputs_to_the_expiration_state() -> None:
    card, h = open_card()
    arm(h)
    card.clock.advance(40_000_000)
    assert h.watchdog_reload() is True
    card.clock.advance(40_000_000)
    assert h.watchdog_reload() is True  # reloaded in time: still alive 80 ms after start
    card.clock.advance(60_000_000)
    assert h.watchdog_is_expired()
    np.testing.assert_array_equal(card.effective_analog_outputs()[:4], 0.0)
    assert card.effective_digital_levels()[0] == 1  # tristated, pulled high: drives disabled
    assert h.watchdog_reload() is False
    with pytest.raises(HILError, match="watchdog has expired"):
        h.write_analog(CH4, 4, array("d", [5.0] * 4))
    with pytest.raises(HILError, match="watchdog has expired"):
        h.read_encoder(CH4, 4, array("i", [0] * 4))
    card.clock.advance(1_000_000_000)
    assert h.watchdog_is_expired()  # latched, however long
    h.watchdog_clear()
    assert not h.watchdog_is_expired()
    h.write_analog(CH4, 4, array("d", [0.5] * 4))  # access again
    assert card.state["ao"][0] == pytest.approx(0.5, abs=1e-3)


def test_q8_needs_tristate_digital_expiry_for_the_analog_reset() -> None:
    card, h = open_card()
    with pytest.raises(HILError, match="expiration state"):
        h.watchdog_set_analog_expiration_state(CH4, 1, array("d", [1.0]))  # Q8 series: 0 V only
    arm(h, tristate=False)
    card.clock.advance(100_000_000)
    assert h.watchdog_is_expired()
    assert card.effective_analog_outputs()[0] == pytest.approx(1.0, abs=1e-3)  # kept: the Q8 rule


def test_file_backed_registers_are_judged_from_another_process_view(tmp_path) -> None:
    path = tmp_path / "card.bin"
    card = FakeCard("q8_usb", path=path, clock=RealClock())
    h = fake_quanser(card).HIL("q8_usb", "0")
    arm(h)
    other = FakeCard.attach(path)  # what another process sees
    assert other.effective_analog_outputs()[2] == pytest.approx(3.0, abs=1e-3)
    assert not other.watchdog_expired_now()
    other.state["wd_deadline_ns"] = 0  # as if the owner stopped reloading long ago
    assert other.watchdog_expired_now()
    np.testing.assert_array_equal(other.effective_analog_outputs()[:4], 0.0)
    assert other.effective_digital_levels()[0] == 1
    with pytest.raises(ValueError, match="not a fake card register file"):
        (tmp_path / "junk.bin").write_bytes(b"\0" * card._rec.nbytes)
        FakeCard.attach(tmp_path / "junk.bin")
