"""Hostile and malformed requests against the display while it shows a live run (fake Q8-USB, real 1 kHz clock).

After every test the run must still be ticking and the feed publishing; at the end the run stops by
our SIGTERM through the supervisor's normal ramp, with no other trigger.
"""

from __future__ import annotations

import re
import socket
import time

import pytest
from shad_hw.safety import Trigger
from shad_station.display import DisplayServer
from shad_station.feed import FrameHub, TelemetryFeed
from station_rig import RunInThread, fake_live_run, http_get, raw_exchange, read_events

MAX_CLIENTS = 3
pytestmark = pytest.mark.slow  # one live run at 1 kHz serves the whole module (about 30 s)


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    run = RunInThread(fake_live_run(tmp_path_factory.mktemp("live"), 600.0, real_time=True, force=(0.0, 0.0, 0.0)))
    run.start()
    hub = FrameHub()
    feed = TelemetryFeed(hub, run.run.writer).start()
    server = DisplayServer(
        hub,
        max_clients=MAX_CLIENTS,
        max_connections=12,
        request_timeout=1.0,
        send_timeout=0.5,
        client_buffer_bytes=4096,
    ).start()
    yield run, feed, server
    server.stop()
    feed.stop()
    result = run.stop()
    assert run.error is None, run.error
    assert result.trigger == Trigger.SIGTERM and not result.later, result.message()
    assert result.zero_tick >= result.trip_tick >= 0
    print(result.message())


@pytest.fixture(autouse=True)
def still_running(station):
    yield
    run, feed, server = station
    head, seq = run.run.writer.head, server.hub.latest().seq
    deadline = time.monotonic() + 5.0  # a loaded machine can hold the loop back for a moment
    while (run.run.writer.head - head < 50 or server.hub.latest().seq <= seq) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert run.thread.is_alive() and run.error is None, "the live run stopped"
    assert run.run.writer.head - head >= 50, "the run's ticks stopped coming"
    assert feed.running and feed.error is None and server.hub.latest().seq > seq, "the feed stopped publishing"
    assert http_get(server.port, "/health")[0] == 200, "the server stopped answering"


def test_default_bind_is_loopback(station) -> None:
    _, _, server = station
    assert server.address[0] == "127.0.0.1"
    assert server._server.socket.getsockname()[0] == "127.0.0.1"
    assert server.url.startswith("http://127.0.0.1:")


def test_non_loopback_bind_warns(station) -> None:
    with pytest.warns(UserWarning, match="reachable from other machines"):
        other = DisplayServer(station[2].hub, host="0.0.0.0").start()
    try:
        assert other.address[0] == "0.0.0.0"
    finally:
        other.stop()


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH", "OPTIONS", "HEAD"])
@pytest.mark.parametrize("path", ["/", "/events", "/health", "/static/display.js"])
def test_methods_other_than_get_are_refused(station, method, path) -> None:
    status, headers, _ = http_get(station[2].port, path, method=method, headers={"Content-Length": "0"})
    assert status == 405 and headers["allow"] == "GET"


def test_post_with_a_body_reaches_nothing(station) -> None:
    run, _, server = station
    head = run.run.writer.head
    body = b'{"command": "move", "adm.M": 1}' * 100
    answer = raw_exchange(
        server.port,
        b"POST /events HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: " + str(len(body)).encode() + b"\r\n\r\n" + body,
    )
    assert answer.startswith(b"HTTP/1.0 405")
    assert raw_exchange(server.port, b"FROB / HTTP/1.1\r\n\r\n").startswith(b"HTTP/1.0 501")
    # the run went on ticking: the writer's head moves in chunks, so wait for the next one rather than
    # count on one having landed during two quick exchanges (a loaded machine holds the loop back)
    deadline = time.monotonic() + 5.0
    while run.run.writer.head <= head and time.monotonic() < deadline:
        time.sleep(0.05)
    assert run.run.writer.head > head


@pytest.mark.parametrize(
    "path",
    [
        "/static/../../etc/passwd",
        "/static/..%2f..%2fetc%2fpasswd",
        "/static/%2e%2e/%2e%2e/etc/passwd",
        "/static/....//....//etc/passwd",
        "/../../../../etc/passwd",
        "//etc/passwd",
        "/static//etc/passwd",
        "/static/display.js/../../../etc/passwd",
        "/static/%252e%252e/etc/passwd",
        "/static/display.js%00.css",
        "/static/",
        "/static/index.html",
        "/static/../feed.py",
        "/index.html",
        "/etc/passwd",
        "/feed.py",
    ],
)
def test_path_traversal_is_refused(station, path) -> None:
    status, _, body = http_get(station[2].port, path)
    assert status == 404 and b"root:" not in body and b"import" not in body


def test_foreign_host_header_is_refused(station) -> None:
    assert http_get(station[2].port, "/", headers={"Host": "evil.example:80"})[0] == 421


def test_oversized_request_line_and_headers(station) -> None:
    port = station[2].port
    assert raw_exchange(port, b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n").startswith(b"HTTP/1.0 414")
    big = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: " + b"b" * 70000 + b"\r\n\r\n"
    assert raw_exchange(port, big).startswith(b"HTTP/1.0 431")
    many = b"GET / HTTP/1.1\r\n" + b"".join(b"X-H%d: 1\r\n" % i for i in range(200)) + b"\r\n"
    assert raw_exchange(port, many).startswith(b"HTTP/1.0 431")


@pytest.mark.parametrize(
    "junk",
    [
        b"\x00\xff\xfe garbage \x01\x02\r\n\r\n",
        b"GET\r\n\r\n",
        b"GET / HTTP/9.9\r\n\r\n",
        b"\r\n\r\n\r\n",
        b"GET / HTTP/1.1\r\nHost\r\n\r\n",
        bytes(range(256)) * 8,
        b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03",
    ],
)
def test_garbage_bytes_are_refused(station, junk) -> None:
    answer = raw_exchange(station[2].port, junk, timeout=3.0)
    # closed, or an error status (for a request without an HTTP version, HTTP/0.9 style, the bare error text)
    assert answer == b"" or re.match(rb"(HTTP/1\.0 )?[45]\d\d ", answer), answer[:80]


def test_half_open_connections_time_out_and_the_cap_holds(station) -> None:
    _, _, server = station
    socks = []
    srv = server._server
    evicted = srv.evicted_requests
    try:
        # more than max_connections (12) and max_pending_per_client (4) from one address: each one past the
        # fourth evicts the oldest unfinished request at once; the rest time out (request_timeout = 1 s)
        for i in range(20):
            s = socket.create_connection(("127.0.0.1", server.port), timeout=3.0)
            if i % 2:
                s.sendall(b"GET / HT")  # a request that never ends
            socks.append(s)
        # the server closes every one of them (evicted, timed out, or refused while full): each client reads
        # the end of its stream, whatever the order (a generous deadline for a loaded machine)
        deadline = time.monotonic() + 60.0
        for s in socks:
            s.settimeout(max(0.1, deadline - time.monotonic()))
            try:
                while s.recv(4096):  # a 408 or 503 answer may come first
                    pass
            except ConnectionResetError:
                pass
        assert srv.evicted_requests > evicted  # the cap evicted, not only the timeout
        assert srv.peak_active <= 12 and srv.peak_pending_per_client <= 4  # the caps held throughout
        deadline = time.monotonic() + 60.0
        while srv.active > 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert srv.active <= 1
        assert http_get(server.port, "/")[0] == 200
    finally:
        for s in socks:
            s.close()


def test_more_event_clients_than_the_cap(station) -> None:
    _, _, server = station
    streams = []
    try:
        for _ in range(MAX_CLIENTS):
            s = socket.create_connection(("127.0.0.1", server.port), timeout=3.0)
            s.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n\r\n" % server.port)
            assert s.recv(15).startswith(b"HTTP/1.0 200")
            streams.append(s)
        status, headers, _ = http_get(server.port, "/events")
        assert status == 503
        assert http_get(server.port, "/")[0] == 200  # the page itself is still served
    finally:
        for s in streams:
            s.close()
    deadline = time.monotonic() + 5
    while server.clients and time.monotonic() < deadline:
        time.sleep(0.05)
    frames, took = read_events(server.port, 1.0)  # a slot is free again: a new stream is accepted and served
    assert len(frames) >= 2  # (the frame rate is test_display's; here a 1 kHz run shares the interpreter)


def test_a_client_that_never_reads_is_dropped_without_blocking_others(station) -> None:
    _, _, server = station
    dropped = server.dropped_clients
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    s.connect(("127.0.0.1", server.port))
    try:
        s.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n\r\n" % server.port)
        frames, _ = read_events(server.port, 3.0)  # another client meanwhile keeps getting frames
        # not blocked: a server stuck on the silent client would send ~0 frames; 30 frames/s would give 90. The
        # rate itself is checked in test_display.py (here a 1 kHz live run shares the interpreter and slows every
        # thread, and a loaded machine slows it further: a count, not a rate)
        assert len(frames) >= 10
        deadline = time.monotonic() + 30
        while server.dropped_clients == dropped and time.monotonic() < deadline:
            time.sleep(0.1)
        assert server.dropped_clients > dropped, "the stalled client was never dropped"
    finally:
        s.close()
