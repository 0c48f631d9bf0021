"""The operator display of Fig. 9a: a display-only web page fed by server-sent events.

:class:`DisplayServer` serves, on the standard library's
:class:`http.server.ThreadingHTTPServer` (no framework, nothing fetched
from the network, no build step):

=================  ==============================================================
``GET /``          the page (``static/index.html``)
``GET /static/X``  ``display.js`` and ``display.css`` only (a fixed allow-list,
                   loaded into memory at start: no file path is ever built from
                   a request)
``GET /events``    server-sent events: one JSON :class:`~shad_station.feed.Frame`
                   per event, at up to ``send_rate`` (50) frames/s
``GET /health``    JSON status (frames, clients)
=================  ==============================================================

**Display-only.** Nothing a browser sends reaches the feed or the diagram:
the server only *reads* the :class:`~shad_station.feed.FrameHub`. Every other
method is answered 405, every other path 404; a Host header naming another
site is refused (421, against DNS rebinding). It binds to 127.0.0.1 unless
given another ``host=`` explicitly, and then warns.

**Never in the way of the run.** Each connection has its own daemon thread;
connections are capped (``max_connections``, beyond which a socket is closed
at once) and so are event streams (``max_clients``, beyond which the answer
is 503). A whole request must arrive within ``request_timeout`` s of the
accept (a deadline, so a client trickling a header line every few seconds
is cut off like a half-open one), a client address may have at most
``max_pending_per_client`` requests on the way, and a full server makes
room by evicting the oldest unfinished request: slow clients cannot keep a
page load out (slowloris). An event stream whose client stops reading is
dropped once its small send buffer stays full for ``send_timeout`` s. The
feed publishes to the hub without waiting for any client.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import math
import socket
import threading
import time
import warnings
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from .feed import FrameHub

__all__ = ["DisplayServer", "STATIC_FILES"]

log = logging.getLogger("shad_station.display")

#: request path -> (file in shad_station/static, content type): everything the server will ever send from disk
STATIC_FILES: dict[str, tuple[str, str]] = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/static/display.js": ("display.js", "text/javascript; charset=utf-8"),
    "/static/display.css": ("display.css", "text/css; charset=utf-8"),
}

#: headers on every answer: no caching, no sniffing, no framing, scripts and connections to this origin only
SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; img-src 'self'; "
        "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    ),
}


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


class _Server(ThreadingHTTPServer):
    """ThreadingHTTPServer with a cap on live connections (each is one daemon thread) and on slow requests.

    A connection is *pending* from its accept until its request line and
    headers have arrived. A pending connection gets ``request_timeout`` s for
    the whole request (a deadline, not a timeout per read: a client that
    trickles one header line every few seconds is still cut off), checked by
    :meth:`service_actions` in the serving thread. A client (an address) may
    hold at most ``max_pending_per_client`` pending connections: one more
    evicts its oldest; and when every connection slot is taken, a newcomer
    evicts the oldest pending connection, if any. A page load sends its
    request at once, so a slow client can never keep it out.
    """

    daemon_threads = True
    allow_reuse_address = True  # restart on the same port while old sockets are in TIME_WAIT
    request_queue_size = 16

    def __init__(self, address: tuple[str, int], display: DisplayServer) -> None:
        self.display = display
        self.active = 0
        self.peak_active = 0
        self.refused_connections = 0
        self.evicted_requests = 0
        self.timed_out_requests = 0
        self.peak_pending_per_client = 0
        # accept order is eviction order: dicts keep insertion order
        self._pending: dict[Any, tuple[float, str]] = {}
        self._evicting: set[Any] = set()  # shut down, their threads ending
        self._count_lock = threading.Lock()
        super().__init__(address, _Handler)

    def _evict(self, request: Any) -> None:
        """Cut a pending connection off (its thread sees the end of its stream and ends). Lock held."""
        self._pending.pop(request, None)
        self._evicting.add(request)
        try:
            request.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # already closed by its thread

    def process_request(self, request: Any, client_address: Any) -> None:
        d = self.display
        who = str(client_address[0]) if isinstance(client_address, tuple) else str(client_address)
        with self._count_lock:
            mine = [r for r, (_, w) in self._pending.items() if w == who]
            if len(mine) >= d.max_pending_per_client:
                self._evict(mine[0])
                self.evicted_requests += 1
            if self.active - len(self._evicting) >= d.max_connections and self._pending:
                self._evict(next(iter(self._pending)))
                self.evicted_requests += 1
            # evicted threads end within moments; a bounded number may still be running
            full = (
                self.active - len(self._evicting) >= d.max_connections
                or self.active >= d.max_connections + d.max_pending_per_client
            )
            if full:
                self.refused_connections += 1
            else:
                self.active += 1
                self.peak_active = max(self.peak_active, self.active - len(self._evicting))
                self._pending[request] = (time.monotonic() + d.request_timeout, who)
                n_mine = sum(w == who for _, w in self._pending.values())
                self.peak_pending_per_client = max(self.peak_pending_per_client, n_mine)
        if full:  # too many connections: close this one at once, never queue a thread for it
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except Exception:
            self._release(request)
            raise

    def service_actions(self) -> None:
        # called by serve_forever every poll_interval: the per-request deadline
        now = time.monotonic()
        with self._count_lock:
            for request in [r for r, (deadline, _) in self._pending.items() if deadline <= now]:
                self._evict(request)
                self.timed_out_requests += 1

    def request_arrived(self, request: Any) -> None:
        """The request line and headers of ``request`` are in: it is no longer pending."""
        with self._count_lock:
            self._pending.pop(request, None)

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._release(request)

    def _release(self, request: Any) -> None:
        with self._count_lock:
            self.active -= 1
            self._pending.pop(request, None)
            self._evicting.discard(request)

    def handle_error(self, request: Any, client_address: Any) -> None:
        # a broken client connection is routine for a display: one log line, no traceback on stderr
        log.debug("display: connection from %s ended with an error", client_address, exc_info=True)


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    server_version = "shad-station"
    sys_version = ""
    protocol_version = "HTTP/1.0"  # one request per connection: nothing lingers between requests

    def setup(self) -> None:
        self.timeout = self.server.display.request_timeout  # the request must arrive within this
        super().setup()

    def parse_request(self) -> bool:
        ok = super().parse_request()  # reads the headers: after it the whole request is in
        self.server.request_arrived(self.request)
        return ok

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        log.debug("display %s: " + format, self.address_string(), *args)

    def send_error(self, code: int, message: str | None = None, explain: str | None = None) -> None:
        # the base class's error page, without echoing anything of the request back
        self.close_connection = True
        body = f"{int(code)} {HTTPStatus(code).phrase}\n".encode()
        try:
            self.send_response(code)
            self.send_header("Content-Type", "text/plain; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Connection", "close")
            for k, v in SECURITY_HEADERS.items():
                self.send_header(k, v)
            if code == HTTPStatus.METHOD_NOT_ALLOWED:
                self.send_header("Allow", "GET")
            self.end_headers()
            if self.command != "HEAD" and code >= 200 and code not in (204, 304):
                self.wfile.write(body)
        except OSError:
            pass

    # -- refused methods: a display takes nothing from the browser -----------------------------------
    def _refuse(self) -> None:
        self.server.display.count("refused_requests")
        self.send_error(HTTPStatus.METHOD_NOT_ALLOWED)

    do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = do_HEAD = do_TRACE = do_CONNECT = _refuse

    # -- GET ---------------------------------------------------------------------------------------
    def _host_ok(self) -> bool:
        allowed = self.server.display.allowed_hosts
        return allowed is None or (self.headers.get("Host") or "").lower() in allowed

    def do_GET(self) -> None:
        display = self.server.display
        if not self._host_ok():
            display.count("refused_requests")
            self.send_error(HTTPStatus.MISDIRECTED_REQUEST)
            return
        path = urlsplit(self.path).path
        if path in display.static:
            body, ctype = display.static[path]
            self._send(HTTPStatus.OK, body, ctype)
        elif path == "/events":
            self._events()
        elif path == "/health":
            self._send(HTTPStatus.OK, json.dumps(display.health()).encode(), "application/json")
        else:
            display.count("refused_requests")
            self.send_error(HTTPStatus.NOT_FOUND)

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        for k, v in SECURITY_HEADERS.items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _events(self) -> None:
        display = self.server.display
        if not display._client_slots.acquire(blocking=False):
            display.count("refused_requests")
            self.send_error(HTTPStatus.SERVICE_UNAVAILABLE)
            return
        try:
            display.count("clients")
            self.connection.settimeout(display.send_timeout)
            # a small send buffer: a client that stops reading blocks our write within seconds, and is dropped
            self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, display.client_buffer_bytes)
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/event-stream")
            for k, v in SECURITY_HEADERS.items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(f"retry: {display.retry_ms}\n\n".encode())
            self._stream(display)
        except OSError:  # the client left, or stopped reading for send_timeout s
            display.count("dropped_clients")
        finally:
            display.count("clients", -1)
            display._client_slots.release()
            self.close_connection = True

    def _stream(self, display: DisplayServer) -> None:
        period = 1.0 / display.send_rate
        seq = 0
        last_write = time.monotonic()
        while not display._stopping.is_set():
            frame = display.hub.wait_newer(seq, timeout=0.25)
            now = time.monotonic()
            if frame is not None:
                seq = frame.seq
                self.wfile.write(f"id: {frame.seq}\ndata: {frame.to_json()}\n\n".encode())
                display.count("frames_sent")
                last_write = now
                # at most send_rate frames/s per client, whatever the feed's rate
                display._stopping.wait(max(0.0, period - (time.monotonic() - now)))
            elif now - last_write > 1.0:
                self.wfile.write(b": keepalive\n\n")  # lets the page tell a silent feed from a dead server
                last_write = now


class DisplayServer:
    """Serves the operator display of :class:`~shad_station.feed.FrameHub` frames (see the module docstring).

    Parameters
    ----------
    hub : FrameHub
        Where the frames come from (read only).
    host : str
        Address to bind; 127.0.0.1 by default. Anything that is not a
        loopback address makes the display reachable from other machines:
        the server then warns (``UserWarning`` and the log).
    port : int
        TCP port; 0 picks a free one (see :attr:`url`).
    send_rate : float
        Frames per second sent to each client at most (>= 30, default 50).
    max_clients : int
        Event streams served at once; more get 503.
    max_connections : int
        Connections open at once (each a thread); when all are taken a new
        one evicts the oldest connection still sending its request, or is
        closed at once if there is none.
    max_pending_per_client : int
        Connections one client address may have still sending their
        request; one more evicts that client's oldest.
    request_timeout : float
        Seconds a connection may take to send its whole request (a deadline
        from the accept, not a timeout per read).
    send_timeout : float
        Seconds an event stream may stay blocked on a client that does not read.
    client_buffer_bytes : int
        Socket send buffer of an event stream (bounds what a stalled client costs).
    retry_ms : int
        Reconnection delay the page is told (server-sent events ``retry``).
    """

    def __init__(
        self,
        hub: FrameHub,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        send_rate: float = 50.0,
        max_clients: int = 8,
        max_connections: int = 32,
        max_pending_per_client: int = 4,
        request_timeout: float = 5.0,
        send_timeout: float = 2.0,
        client_buffer_bytes: int = 16384,
        retry_ms: int = 500,
    ) -> None:
        if not isinstance(hub, FrameHub):
            raise TypeError(f"DisplayServer needs a FrameHub, got {type(hub).__name__}")
        if not (isinstance(send_rate, (int, float)) and 30 <= send_rate <= 240):
            raise ValueError(f"DisplayServer send_rate must be in [30, 240] frames/s, got {send_rate!r}")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ValueError(f"DisplayServer port must be an integer in [0, 65535], got {port!r}")
        for name, v in (
            ("max_clients", max_clients),
            ("max_connections", max_connections),
            ("max_pending_per_client", max_pending_per_client),
        ):
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"DisplayServer {name} must be a positive integer, got {v!r}")
        for name, t in (("request_timeout", request_timeout), ("send_timeout", send_timeout)):
            if not (isinstance(t, (int, float)) and math.isfinite(t) and t > 0):
                raise ValueError(f"DisplayServer {name} must be a finite number of seconds > 0, got {t!r}")
        if max_connections < max_clients + 2:
            raise ValueError(
                f"DisplayServer max_connections ({max_connections}) must exceed max_clients "
                f"({max_clients}) by 2, so the page and /health stay reachable with every stream open"
            )
        self.hub = hub
        self.host = str(host)
        self.port = port
        self.send_rate = float(send_rate)
        self.max_clients = max_clients
        self.max_connections = max_connections
        self.max_pending_per_client = max_pending_per_client
        self.request_timeout = float(request_timeout)
        self.send_timeout = float(send_timeout)
        self.client_buffer_bytes = int(client_buffer_bytes)
        self.retry_ms = int(retry_ms)
        self.static = self._load_static()
        self.allowed_hosts: set[str] | None = None
        self.clients = 0
        self.frames_sent = 0
        self.dropped_clients = 0
        self.refused_requests = 0
        self._client_slots = threading.BoundedSemaphore(max_clients)
        self._count_lock = threading.Lock()
        self._stopping = threading.Event()
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None

    @staticmethod
    def _load_static() -> dict[str, tuple[bytes, str]]:
        folder = resources.files("shad_station") / "static"
        out = {}
        for route, (name, ctype) in STATIC_FILES.items():
            try:
                out[route] = ((folder / name).read_bytes(), ctype)
            except OSError as exc:
                raise RuntimeError(
                    f"display page file shad_station/static/{name} is missing ({exc}); reinstall the package"
                ) from exc
        return out

    # -- life cycle --------------------------------------------------------------------------------
    def start(self) -> DisplayServer:
        """Bind and serve from a daemon thread; returns self."""
        if self._server is not None:
            raise RuntimeError("DisplayServer already started")
        try:
            server = _Server((self.host, self.port), self)
        except OSError as exc:
            raise OSError(f"display server cannot bind {self.host}:{self.port}: {exc.strerror or exc}") from exc
        bound_host, bound_port = server.server_address[:2]
        self.port = int(bound_port)
        if _is_loopback(str(bound_host)):
            names = {"127.0.0.1", "localhost", "[::1]", str(bound_host)}
            self.allowed_hosts = {f"{n}:{self.port}" for n in names}
        else:
            self.allowed_hosts = None  # reachable by other names on purpose: the caller chose the address
            msg = (
                f"the operator display listens on {bound_host}:{self.port}, reachable from other machines "
                f"(host={self.host!r} was given); it stays display-only"
            )
            log.warning(msg)
            warnings.warn(msg, UserWarning, stacklevel=2)
        self._stopping.clear()
        self._server = server
        self._thread = threading.Thread(
            target=server.serve_forever, kwargs={"poll_interval": 0.1}, name="shad-display", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving: end the event streams, close the socket (the port can be bound again at once)."""
        server, self._server = self._server, None
        if server is None:
            return
        self._stopping.set()
        server.shutdown()
        server.server_close()
        if self._thread is not None:
            self._thread.join(2.0)
        deadline = time.monotonic() + 2.0  # the stream threads see _stopping within 0.25 s
        while self.clients and time.monotonic() < deadline:
            time.sleep(0.02)

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port) of the listening socket."""
        if self._server is None:
            raise RuntimeError("DisplayServer is not running")
        host, port = self._server.socket.getsockname()[:2]
        return str(host), int(port)

    @property
    def url(self) -> str:
        """The page's address, e.g. ``http://127.0.0.1:8123/``."""
        host, port = self.address
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{port}/"

    @property
    def refused_connections(self) -> int:
        """Connections closed at once because ``max_connections`` were open."""
        return self._server.refused_connections if self._server is not None else 0

    def health(self) -> dict[str, Any]:
        """What ``GET /health`` answers."""
        f = self.hub.latest()
        return {
            "status": "ok",
            "frames": 0 if f is None else f.seq,
            "frame_age_s": None if f is None else round(time.time() - self.hub.published_unix, 3),
            "clients": self.clients,
            "max_clients": self.max_clients,
            "frames_sent": self.frames_sent,
        }

    def count(self, counter: str, delta: int = 1) -> None:
        """Add ``delta`` to one of the statistics counters (from any connection thread)."""
        with self._count_lock:
            setattr(self, counter, getattr(self, counter) + delta)

    def __enter__(self) -> DisplayServer:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
