"""Slowloris against the display: slow requests can neither hold every slot nor keep a page load out.

The issue's attack, bounded in count and time on 127.0.0.1: the display's own
browser holds one event stream, 31 clients each send one header line every
2 s (reconnecting 0.5 s after being cut off, at most 100 connections each), and page loads
go on meanwhile. With the old timeout per read the 32 connection slots stayed
taken and no page load got through; now every one must succeed.
"""

from __future__ import annotations

import socket
import threading
import time

import pytest
from shad_station.display import DisplayServer
from shad_station.feed import FrameHub
from station_rig import http_get

pytestmark = pytest.mark.slow  # about 15 s of attack

ATTACKERS = 31
LINE_EVERY_S = 2.0
ATTACK_S = 14.0
MAX_CONNECTS = 100  # per attacker
BACK_OFF_S = 0.5  # an attacker cut off comes back after this


def _slow_client(port: int, source: str, stop: threading.Event, stats: dict[str, int], lock: threading.Lock) -> None:
    """One slowloris client: a request line, then a header line every 2 s, never the blank line that ends it."""
    for _ in range(MAX_CONNECTS):
        if stop.is_set():
            return
        stop.wait(BACK_OFF_S * (stats["connects"] >= ATTACKERS))
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=3.0, source_address=(source, 0))
        except OSError:
            stop.wait(0.2)
            continue
        with lock:
            stats["connects"] += 1
        try:
            s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n" % port)
            while not stop.is_set():
                s.settimeout(LINE_EVERY_S)
                try:
                    if s.recv(1024) == b"":  # the server cut us off: come back at once
                        with lock:
                            stats["cut_off"] += 1
                        break
                except TimeoutError:
                    s.sendall(b"X-Slow: 1\r\n")
        except OSError:
            with lock:
                stats["cut_off"] += 1
        finally:
            s.close()
    with lock:
        stats["exhausted"] += 1  # out of connections before the end: the attack weakened


@pytest.mark.parametrize("spread", [False, True], ids=["one address", "31 addresses"])
def test_slowloris_cannot_lock_the_page_out(spread: bool) -> None:
    # from one address the per-client bound holds it; from 31 (127.0.0.2-32) every slot is taken and
    # a page load evicts the oldest unfinished request
    hub = FrameHub()
    server = DisplayServer(hub).start()  # the defaults: 32 connections, 8 streams, 5 s per request
    stop = threading.Event()
    lock = threading.Lock()
    stats = {"connects": 0, "cut_off": 0, "exhausted": 0}
    stream = socket.create_connection(("127.0.0.1", server.port), timeout=5.0)  # the display's browser
    threads = [
        threading.Thread(
            target=_slow_client,
            args=(server.port, f"127.0.0.{i + 2}" if spread else "127.0.0.1", stop, stats, lock),
            daemon=True,
        )
        for i in range(ATTACKERS)
    ]
    loads: list[int | str] = []
    srv = server._server
    assert srv is not None
    try:
        stream.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n\r\n" % server.port)
        assert stream.recv(15).startswith(b"HTTP/1.0 200")
        for t in threads:
            t.start()
        while stats["connects"] < ATTACKERS:  # every attacker holds a connection before the first load
            time.sleep(0.05)
        t_end = time.monotonic() + ATTACK_S - 2.0
        while time.monotonic() < t_end:
            try:
                status, _, body = http_get(server.port, "/", timeout=5.0)
                loads.append(status if b"<canvas" in body else "no page")
            except OSError as exc:
                loads.append(type(exc).__name__)
            time.sleep(0.4)
    finally:
        stop.set()
        for t in threads:
            t.join(10)
        stream.close()
        server.stop()
    assert len(loads) >= 10, loads
    assert loads == [200] * len(loads), loads  # every page load got through
    # the attack lasted: every attacker kept coming back to the end, and was cut off again and again
    assert stats["exhausted"] == 0 and stats["cut_off"] >= 2 * ATTACKERS, stats
    assert srv.timed_out_requests + srv.evicted_requests >= 2 * ATTACKERS
    # no address ever had more than max_pending_per_client unfinished requests (31 addresses: one each)
    assert srv.peak_pending_per_client == (1 if spread else server.max_pending_per_client)
    if spread:  # every slot was taken, and never more
        assert srv.peak_active == server.max_connections, srv.peak_active


def test_a_trickled_request_is_cut_off_at_its_deadline() -> None:
    # one header line every 0.3 s never lets a 0.3 s per-read timeout fire; the 1 s deadline does
    server = DisplayServer(FrameHub(), request_timeout=1.0).start()
    try:
        s = socket.create_connection(("127.0.0.1", server.port), timeout=5.0)
        s.sendall(b"GET / HTTP/1.1\r\n")
        lines = 0
        s.settimeout(0.3)
        while lines < 30:  # 9 s: far past the deadline
            try:
                if s.recv(1024) == b"":
                    break
            except TimeoutError:
                try:
                    s.sendall(b"X-Slow: 1\r\n")
                except OSError:
                    break
                lines += 1
        s.close()
        assert lines < 30, "the trickled request was never cut off"
        assert lines >= 2  # it was let in and trickled for a while first
        assert server._server is not None and server._server.timed_out_requests == 1
    finally:
        server.stop()


def test_one_client_holds_a_bounded_number_of_unfinished_requests() -> None:
    server = DisplayServer(FrameHub(), max_pending_per_client=3).start()
    socks = []
    try:
        for _ in range(6):  # six half-open requests from one address: the three oldest are evicted
            s = socket.create_connection(("127.0.0.1", server.port), timeout=5.0)
            s.sendall(b"GET / HT")
            socks.append(s)
        time.sleep(0.5)
        closed = []
        for s in socks:
            s.settimeout(0.5)
            try:
                closed.append(s.recv(16) == b"")
            except TimeoutError:
                closed.append(False)
        assert closed == [True, True, True, False, False, False]
        assert http_get(server.port, "/")[0] == 200  # and a whole request still gets in at once
        assert server._server is not None and server._server.evicted_requests >= 4
    finally:
        for s in socks:
            s.close()
        server.stop()


@pytest.mark.parametrize("bad", [0, -1, float("nan"), float("inf")])
def test_request_timeout_must_be_finite_and_positive(bad: float) -> None:
    with pytest.raises(ValueError, match="DisplayServer request_timeout must be a finite number of seconds > 0"):
        DisplayServer(FrameHub(), request_timeout=bad)
