"""ATI Net F/T over UDP (RDT): record parsing against hand-built packets, sequence/stale logic, timeout, errors."""

from __future__ import annotations

import select
import socket
import time

import numpy as np
import pytest
from shad_hw.conversions import TareRefused
from shad_hw.device import BackendError
from shad_hw.netft import (
    CMD_SET_BIAS,
    CMD_START_STREAMING,
    CMD_STOP,
    RDT_HEADER,
    ConstantForce,
    FakeNetFT,
    NetFTSource,
    pack_record,
    parse_record,
)

# rdt_sequence 1, ft_sequence 0x0A0B0C0D, status 0, then Fx..Tz in counts:
# 1500000, -2000000, 12345678, 1000, -1000, 250000 (two's complement written out by hand)
HAND_BUILT = bytes.fromhex("000000010A0B0C0D000000000016E360FFE17B8000BC614E000003E8FFFFFC180003D090")


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_parse_hand_built_record() -> None:
    rdt, ft, status, f, t = parse_record(HAND_BUILT, counts_per_force=1e6, counts_per_torque=1e6)
    assert (rdt, ft, status) == (1, 0x0A0B0C0D, 0)
    np.testing.assert_allclose(f, [1.5, -2.0, 12.345678], rtol=0, atol=1e-12)
    np.testing.assert_allclose(t, [0.001, -0.001, 0.25], rtol=0, atol=1e-12)
    # another box configuration: 1000000 counts per lbf would read 1/4.448 of that in lbf, here simply scale
    _, _, _, f2, t2 = parse_record(HAND_BUILT, counts_per_force=1e5, counts_per_torque=1e3)
    np.testing.assert_allclose(f2, [15.0, -20.0, 123.45678])
    np.testing.assert_allclose(t2, [1.0, -1.0, 250.0])
    assert pack_record(1, 0x0A0B0C0D, 0, [1500000, -2000000, 12345678, 1000, -1000, 250000]) == HAND_BUILT


def test_parse_rejects_wrong_size() -> None:
    with pytest.raises(ValueError, match="RDT record must be 36 bytes, got 35"):
        parse_record(HAND_BUILT[:-1], 1e6, 1e6)


@pytest.fixture
def box() -> FakeNetFT:
    with FakeNetFT() as fake:
        yield fake


def _source(box: FakeNetFT, **kw: object) -> NetFTSource:
    src = NetFTSource("127.0.0.1", box.port, **kw)  # type: ignore[arg-type]
    src.open()
    src.start()
    return src


def _settle(src: NetFTSource) -> None:
    # loopback UDP: the datagram is normally there at once; give a loaded machine a moment
    select.select([src.sock], [], [], 1.0)


def test_start_request_and_reading(box: FakeNetFT) -> None:
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # sensor x -> robot y
    src = _source(box, rotation=rot)
    assert box.requests[0] == (RDT_HEADER, CMD_START_STREAMING, 0)
    box.force[:] = [10.0, -5.0, 30.0]
    box.torque[:] = [0.5, 0.0, -0.25]
    box.send()
    _settle(src)
    r = src.read()
    assert not r.stale and r.seq == 2  # the first record answered the start request
    np.testing.assert_allclose(r.force, [5.0, 10.0, 30.0], atol=1e-6)  # R @ (10, -5, 30)
    np.testing.assert_allclose(r.torque, [0.0, 0.5, -0.25], atol=1e-6)
    src.close()
    deadline = time.monotonic() + 1.0
    while box.requests[-1][1] != CMD_STOP and time.monotonic() < deadline:
        time.sleep(0.001)
    assert box.requests[-1] == (RDT_HEADER, CMD_STOP, 0)


def test_saturation_and_error_status(box: FakeNetFT) -> None:
    src = _source(box)
    box.force[:] = [0.0, 120.0, -490.0]  # 95 % of 125 N is 118.75 N; of 500 N 475 N
    box.send()
    _settle(src)
    np.testing.assert_array_equal(src.read().saturated, [0.0, 1.0, 1.0])
    box.status = 0x80010000
    box.send()
    _settle(src)
    r = src.read()
    assert r.status == 0x80010000 and np.isnan(r.force).all()


def test_stale_sequence_and_timeout(box: FakeNetFT) -> None:
    clock = FakeClock()
    src = _source(box, clock=clock, stale_after=0.002, timeout=0.05)
    assert not src.read().stale
    box.force[:] = [1.0, 2.0, 3.0]
    clock.t += 0.001
    assert not src.read().stale  # nothing new yet, but within stale_after
    clock.t += 0.002
    r = src.read()
    assert r.stale and r.seq == 1
    box.send(seq=1)  # a duplicate of the last sequence: not new
    box.send(seq=0)  # an older one: not new
    _settle(src)
    time.sleep(0.05)
    r = src.read()
    assert r.stale and src.out_of_order == 2 and np.allclose(r.force, 0.0)
    box.send(data=b"\x00" * 20)  # not a record
    for seq in (0x70000000, 0xE0000000, 2**32 - 1, 0):  # each ahead by less than half the range
        box.send(seq=seq)  # the last one wrapped around: newer than 2^32 - 1
    _settle(src)
    time.sleep(0.05)
    r = src.read()
    assert not r.stale and r.seq == 0 and src.bad_packets == 1
    np.testing.assert_allclose(r.force, [1.0, 2.0, 3.0], atol=1e-6)
    clock.t += 0.049
    assert src.read().stale
    clock.t += 0.002
    with pytest.raises(
        BackendError,
        match=r"Net F/T at 127\.0\.0\.1:\d+: no new RDT record for 51 ms "
        r"\(timeout 50 ms\)",
    ):
        src.read()
    src.close()


def test_start_without_answer_names_the_box() -> None:
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    try:
        src = NetFTSource("127.0.0.1", silent.getsockname()[1])
        src.open()
        with pytest.raises(BackendError, match=r"Net F/T at 127\.0\.0\.1:\d+: no RDT record within 0\.05 s"):
            src.start(wait=0.05)
        src.close()
    finally:
        silent.close()


def test_bias_only_at_rest(box: FakeNetFT) -> None:
    src = _source(box)
    with pytest.raises(TareRefused, match="not verified at rest"):
        src.bias(at_rest=False)
    src.bias(at_rest=True)
    deadline = time.monotonic() + 1.0
    while box.requests[-1][1] != CMD_SET_BIAS and time.monotonic() < deadline:
        time.sleep(0.001)
    assert box.requests[-1] == (RDT_HEADER, CMD_SET_BIAS, 0)
    src.close()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"counts_per_force": 0.0}, "counts_per_force and counts_per_torque must be > 0"),
        ({"timeout": 0.0}, "timeout must be > 0 s"),
        ({"stale_after": 0.1, "timeout": 0.05}, r"stale_after \(0.1\) must be >= 0 and below timeout"),
    ],
)
def test_bad_parameters(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NetFTSource("127.0.0.1", **kw)  # type: ignore[arg-type]


def test_constant_force_is_always_fresh() -> None:
    src = ConstantForce([1.0, -2.0, 3.0])
    a, b = src.read(), src.read()
    assert not a.stale and not b.stale and b.seq == a.seq + 1
    np.testing.assert_array_equal(b.force, [1.0, -2.0, 3.0])
