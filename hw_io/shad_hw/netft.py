"""Force sources for backends whose drives carry no F/T sensor: the ATI Net F/T over UDP, and a constant.

The ATI Net F/T box streams its readings with the RDT protocol over UDP
(port 49152):

* request (8 bytes, big-endian ``>HHI``): header ``0x1234``, command
  (``0x0002`` start real-time streaming, ``0x0000`` stop, ``0x0042`` set
  software bias), sample count (0 = stream until stopped);
* record (36 bytes, ``>III6i``): ``rdt_sequence`` (counts every record the
  box sends), ``ft_sequence`` (counts the box's internal samples),
  ``status`` (0 = healthy), then Fx, Fy, Fz, Tx, Ty, Tz in counts; divide by
  the box's counts per force / counts per torque (its configuration page,
  ``cfgcpf`` / ``cfgcpt``) to get the configured force and torque units.

:class:`NetFTSource` reads the newest record each tick without blocking: a
reading with no new ``rdt_sequence`` for ``stale_after`` s is *stale* (the
last force is held), a duplicate or older sequence is ignored, and no record for ``timeout`` s
raises :class:`~shad_hw.device.BackendError` (cable pulled, box rebooted).
A record with a non-zero status reads as NaN, which stops the run (the
supervisor's NAN trigger): the box itself says the reading is not to be
trusted. :class:`FakeNetFT` is a small UDP server speaking the same
protocol, for tests and for ``--netft fake``.
"""

from __future__ import annotations

import select
import socket
import struct
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shad_blocks.shad import params as P

from .conversions import TareRefused
from .device import BackendError

__all__ = [
    "CMD_SET_BIAS",
    "CMD_START_STREAMING",
    "CMD_STOP",
    "RDT_HEADER",
    "RDT_PORT",
    "ConstantForce",
    "FakeNetFT",
    "ForceReading",
    "ForceSource",
    "NetFTSource",
    "pack_record",
    "parse_record",
]

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_STREAMING = 0x0002
CMD_SET_BIAS = 0x0042
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")
_U32 = 2**32


@dataclass
class ForceReading:
    """One reading of a force source.

    Attributes
    ----------
    force : ndarray, shape (3,)
        Force in the robot frame (N); NaN when the sensor reports an error.
    torque : ndarray, shape (3,)
        Torque in the robot frame (N m).
    saturated : ndarray, shape (3,)
        1 where ``|force|`` is at or above ``saturation_fraction`` of its range.
    stale : bool
        No new record since the previous read.
    seq : int
        The sensor's record counter (``rdt_sequence``).
    status : int
        The sensor's status word (0 = healthy).
    """

    force: np.ndarray
    torque: np.ndarray = field(default_factory=lambda: np.zeros(3))
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stale: bool = False
    seq: int = 0
    status: int = 0


class ForceSource(ABC):
    """Where a backend gets ``f_meas`` when its drives have no F/T input."""

    name = "force"

    def open(self) -> None:  # noqa: B027 - optional hook
        """Connect (called from the backend's ``open``)."""

    def start(self) -> None:  # noqa: B027 - optional hook
        """Start streaming (called from the backend's ``start``)."""

    @abstractmethod
    def read(self) -> ForceReading:
        """The newest reading; never blocks. Raises BackendError when the sensor is lost."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Stop streaming and release the connection. Never raises."""


class ConstantForce(ForceSource):
    """A constant force (zero by default): drive-path tests and dry runs without a sensor.

    Parameters
    ----------
    force : array_like, shape (3,)
        The force returned by every read (robot frame, N).
    """

    name = "constant"

    def __init__(self, force: Any = (0.0, 0.0, 0.0)) -> None:
        self.force = np.asarray(force, dtype=float).reshape(3).copy()
        self.seq = 0

    def read(self) -> ForceReading:
        """The constant force, fresh every time."""
        self.seq += 1
        return ForceReading(self.force.copy(), seq=self.seq)


def parse_record(
    data: bytes, counts_per_force: float, counts_per_torque: float
) -> tuple[int, int, int, np.ndarray, np.ndarray]:
    """Decode one 36-byte RDT record: ``(rdt_sequence, ft_sequence, status, force (3,), torque (3,))``.

    Force and torque are in the box's configured units (counts divided by
    counts per force / torque). Raises ValueError for a datagram of the wrong size.

    Parameters
    ----------
    data : bytes
        The UDP datagram: one big-endian ``>III6i`` record.
    counts_per_force : float
        The box's counts per configured force unit (``cfgcpf``).
    counts_per_torque : float
        The box's counts per configured torque unit (``cfgcpt``).

    Returns
    -------
    rdt_sequence, ft_sequence, status : int
        The record's counters and status word (0 = healthy).
    force, torque : ndarray, shape (3,)
        Fx, Fy, Fz and Tx, Ty, Tz in the box's configured units.

    Raises
    ------
    ValueError
        ``data`` is not 36 bytes long.
    """
    if len(data) != RECORD.size:
        raise ValueError(f"RDT record must be {RECORD.size} bytes, got {len(data)}")
    rdt_seq, ft_seq, status, fx, fy, fz, tx, ty, tz = RECORD.unpack(data)
    force = np.array([fx, fy, fz], dtype=float) / counts_per_force
    torque = np.array([tx, ty, tz], dtype=float) / counts_per_torque
    return rdt_seq, ft_seq, status, force, torque


def pack_record(rdt_seq: int, ft_seq: int, status: int, counts: Sequence[int]) -> bytes:
    """Encode one RDT record (the inverse of :func:`parse_record`, for fakes and tests).

    Parameters
    ----------
    rdt_seq : int
        The RDT sequence number (wrapped modulo 2^32).
    ft_seq : int
        The F/T sample sequence number (wrapped modulo 2^32).
    status : int
        The status word (0 = healthy; wrapped modulo 2^32).
    counts : sequence of int
        Fx, Fy, Fz, Tx, Ty, Tz in counts (signed 32-bit).

    Returns
    -------
    bytes
        The 36-byte ``>III6i`` record.
    """
    return RECORD.pack(rdt_seq % _U32, ft_seq % _U32, status % _U32, *(int(c) for c in counts))


class NetFTSource(ForceSource):
    """The ATI Net F/T over UDP (RDT protocol); see the module docstring.

    Parameters
    ----------
    host : str
        Address of the Net F/T box.
    port : int
        Its RDT port (49152).
    counts_per_force, counts_per_torque : float
        The box's configured counts per force unit and per torque unit.
    force_unit_n, torque_unit_nm : float
        One configured force unit in N and torque unit in N m (1 when the box is set to N and N m).
    rotation : array_like, shape (3, 3), optional
        Sensor frame -> robot frame, signs included, so that ``f_meas``
        follows the diagram's convention ``F_S = FT_SIGN * F_human``.
    ranges : array_like, shape (3,)
        Force ranges in N for the saturation flags.
    saturation_fraction : float
        Fraction of the range flagged as saturated.
    stale_after : float
        Seconds without a new record after which a reading is marked stale
        (0: every read without a new record; the default 2.5 ms tolerates
        the phase jitter between a 1 kHz box and a 1 kHz loop).
    timeout : float
        Seconds without any new record before :meth:`read` raises BackendError.
    clock : callable, optional
        Monotonic time in s (``time.monotonic``); tests pass a fake one.
    """

    name = "netft"

    def __init__(
        self,
        host: str,
        port: int = RDT_PORT,
        counts_per_force: float = 1_000_000.0,
        counts_per_torque: float = 1_000_000.0,
        force_unit_n: float = 1.0,
        torque_unit_nm: float = 1.0,
        rotation: Any = None,
        ranges: Any = P.FT_RANGES,
        saturation_fraction: float = 0.95,
        stale_after: float = 0.0025,
        timeout: float = 0.05,
        clock: Any = None,
    ) -> None:
        if not (counts_per_force > 0 and counts_per_torque > 0):
            raise ValueError(
                f"NetFTSource: counts_per_force and counts_per_torque must be > 0, got "
                f"{counts_per_force!r}, {counts_per_torque!r}"
            )
        if not timeout > 0:
            raise ValueError(f"NetFTSource: timeout must be > 0 s, got {timeout!r}")
        self.host, self.port = host, int(port)
        self.counts_per_force = float(counts_per_force)
        self.counts_per_torque = float(counts_per_torque)
        self.force_unit_n, self.torque_unit_nm = float(force_unit_n), float(torque_unit_nm)
        self.R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        self.sat_level = saturation_fraction * np.broadcast_to(np.asarray(ranges, dtype=float), (3,))
        if not 0 <= stale_after < timeout:
            raise ValueError(f"NetFTSource: stale_after ({stale_after!r}) must be >= 0 and below timeout ({timeout!r})")
        self.stale_after = float(stale_after)
        self.timeout = float(timeout)
        self._clock = clock if clock is not None else time.monotonic
        self.sock: socket.socket | None = None
        self.last_seq: int | None = None
        self.last = ForceReading(np.zeros(3), stale=True)
        self.last_new_at = 0.0
        self.bad_packets = 0
        self.out_of_order = 0

    @property
    def where(self) -> str:
        """``host:port`` for messages."""
        return f"{self.host}:{self.port}"

    def open(self) -> None:
        """Open the UDP socket towards the box (no traffic yet)."""
        try:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.connect((self.host, self.port))
            s.setblocking(False)
        except OSError as exc:
            raise BackendError(f"Net F/T at {self.where}: cannot open a UDP socket: {exc}") from exc
        self.sock = s

    def _request(self, command: int, count: int = 0) -> None:
        if self.sock is None:
            raise BackendError(f"Net F/T at {self.where}: not open")
        try:
            self.sock.send(REQUEST.pack(RDT_HEADER, command, count))
        except OSError as exc:
            raise BackendError(f"Net F/T at {self.where}: sending the RDT request failed: {exc}") from exc

    def start(self, wait: float = 1.0) -> None:
        """Ask for continuous streaming and wait up to ``wait`` s for the first record."""
        self._request(CMD_START_STREAMING, 0)
        deadline = time.monotonic() + wait  # a real wait, whatever clock the per-tick checks use
        while self.last_seq is None:
            if self.sock is not None:
                select.select([self.sock], [], [], 0.01)
            self._drain()
            self.last_new_at = self._clock()
            if self.last_seq is None and time.monotonic() > deadline:
                raise BackendError(
                    f"Net F/T at {self.where}: no RDT record within {wait:g} s of the start "
                    "request (address, cable, or the box's RDT interface disabled?)"
                )

    def bias(self, at_rest: bool) -> None:
        """Tell the box to zero its readings (software bias); only with the robot verified at rest."""
        if not at_rest:
            raise TareRefused("Net F/T bias refused: the robot is not verified at rest (drives disabled, still)")
        self._request(CMD_SET_BIAS, 0)

    def _drain(self) -> bool:
        """Take every queued datagram, keep the newest in-sequence record; True if one was new."""
        new = False
        while True:
            try:
                data = self.sock.recv(512) if self.sock is not None else b""
            except BlockingIOError:
                break
            except OSError as exc:  # e.g. ICMP port unreachable reported on a connected socket
                raise BackendError(f"Net F/T at {self.where}: receive failed: {exc}") from exc
            if not data:
                break
            try:
                seq, _ft_seq, status, f, t = parse_record(data, self.counts_per_force, self.counts_per_torque)
            except ValueError:
                self.bad_packets += 1
                continue
            # sequence numbers wrap at 2^32: "newer" means ahead by less than half the range
            if self.last_seq is not None and not 0 < (seq - self.last_seq) % _U32 < _U32 // 2:
                self.out_of_order += 1
                continue
            self.last_seq = seq
            force = self.R @ (f * self.force_unit_n)
            torque = self.R @ (t * self.torque_unit_nm)
            if status != 0:
                force = np.full(3, np.nan)  # the box flags its own reading as bad: never feed it on
            sat = (np.abs(force) >= self.sat_level).astype(float)
            self.last = ForceReading(force, torque, sat, False, seq, status)
            new = True
        return new

    def read(self) -> ForceReading:
        """The newest record (stale after ``stale_after`` s without a new one); BackendError after ``timeout``."""
        now = self._clock()
        if self._drain():
            self.last_new_at = now
            return self.last
        if now - self.last_new_at > self.timeout:
            raise BackendError(
                f"Net F/T at {self.where}: no new RDT record for {(now - self.last_new_at) * 1e3:.0f} "
                f"ms (timeout {self.timeout * 1e3:.0f} ms)"
            )
        r = self.last
        stale = now - self.last_new_at > self.stale_after or self.stale_after == 0
        return ForceReading(r.force, r.torque, r.saturated, stale, r.seq, r.status)

    def close(self) -> None:
        """Stop streaming and close the socket; never raises."""
        if self.sock is None:
            return
        try:
            self.sock.send(REQUEST.pack(RDT_HEADER, CMD_STOP, 0))
        except OSError:
            pass
        self.sock.close()
        self.sock = None


class FakeNetFT:
    """A Net F/T stand-in: a UDP server on 127.0.0.1 speaking RDT (tests, ``--netft fake``).

    After a start request it streams at ``rate_hz`` (0: only what :meth:`send`
    is told to send, for deterministic tests). ``force``/``torque`` (robot
    units N, N m) and ``status`` are the values streamed; ``mute`` stops
    the stream without closing the socket.

    Parameters
    ----------
    counts_per_force, counts_per_torque : float
        The counts the fake box is configured with.
    rate_hz : float
        Streaming rate after a start request (0 = manual).
    """

    def __init__(
        self, counts_per_force: float = 1_000_000.0, counts_per_torque: float = 1_000_000.0, rate_hz: float = 0.0
    ) -> None:
        self.cpf, self.cpt = float(counts_per_force), float(counts_per_torque)
        self.rate_hz = float(rate_hz)
        self.force = np.zeros(3)
        self.torque = np.zeros(3)
        self.status = 0
        self.mute = False
        self.rdt_seq = 0
        self.ft_seq = 0
        self.requests: list[tuple[int, int, int]] = []
        self.peer: Any = None
        self.streaming = False
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, name="fake-netft", daemon=True)
        self._thread.start()

    def counts(self) -> list[int]:
        """The six counts of the current force and torque."""
        return [round(v * self.cpf) for v in self.force] + [round(v * self.cpt) for v in self.torque]

    def send(self, n: int = 1, seq: int | None = None, data: bytes | None = None) -> None:
        """Send ``n`` records now (or ``data`` as it is; ``seq`` forces the next rdt_sequence)."""
        with self._lock:
            if self.peer is None:
                raise RuntimeError("FakeNetFT: no client has sent a start request yet")
            for _ in range(n):
                if data is None:
                    if seq is not None:
                        self.rdt_seq = seq
                    else:
                        self.rdt_seq += 1
                    self.ft_seq += 1
                    payload = pack_record(self.rdt_seq, self.ft_seq, self.status, self.counts())
                else:
                    payload = data
                self.sock.sendto(payload, self.peer)

    def _serve(self) -> None:
        period = 1.0 / self.rate_hz if self.rate_hz > 0 else None
        next_t = time.monotonic()
        while not self._stop.is_set():
            timeout = 0.05 if not (period and self.streaming) else max(0.0, next_t - time.monotonic())
            r, _, _ = select.select([self.sock], [], [], timeout)
            if r:
                try:
                    data, peer = self.sock.recvfrom(64)
                except OSError:
                    return
                if len(data) == REQUEST.size:
                    header, command, count = REQUEST.unpack(data)
                    self.requests.append((header, command, count))
                    if header == RDT_HEADER and command == CMD_START_STREAMING:
                        self.peer, self.streaming = peer, True
                        next_t = time.monotonic()
                        if period is None:
                            self.send(1)  # one record answers the start, like the first of a stream
                    elif header == RDT_HEADER and command == CMD_STOP:
                        self.streaming = False
                    elif header == RDT_HEADER and command == CMD_SET_BIAS:
                        self.force[:] = 0.0
                        self.torque[:] = 0.0
                continue
            if period and self.streaming and not self.mute and time.monotonic() >= next_t:
                self.send(1)
                next_t += period
                if next_t < time.monotonic() - 0.1:  # far behind (machine stalled): do not burst
                    next_t = time.monotonic()

    def close(self) -> None:
        """Stop the server thread and close its socket."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()

    def __enter__(self) -> FakeNetFT:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
