"""Telemetry of a live run: a ring buffer filled by the loop, drained by a writer process to a crash-safe log.

File format (``telemetry.shlog``), little-endian, append-only:

=========  =====================================================================
bytes      content
=========  =====================================================================
0-7        magic ``b"SHADLOG1"``
8-11       ``uint32`` length H of the JSON header
12-12+H    JSON header, UTF-8, space-padded so the rows start on an 8-byte
           boundary: ``{"format": "shad-blocks live telemetry", "version": 1,
           "dt": ..., "dtype": "<f8", "row_values": N, "columns": [{"name",
           "shape", "offset", "unit"}, ...], ...run metadata}``
12+H-...   rows of N float64 values, one per tick, in tick order
=========  =====================================================================

The header is written and flushed before the first row. During a run the
ring lives in shared memory and a writer process of its own
(:mod:`shad_hw.log_writer`: the loop thread never waits for an interpreter
lock held by file I/O) appends whatever rows the loop has produced every
``flush_interval`` (default 50 ms) with one ``write``, so a killed process
loses at most the rows of the last interval (the kernel keeps everything
written); ``fsync_interval`` (default 1 s) bounds the loss on a power cut.
A write error, a full ring, or a writer that dies or hangs is reported by
:meth:`TelemetryWriter.check` (the runner trips ``LOG_WRITE`` on it), never
dropped silently; a failed write leaves no torn row or line behind.
A torn last row (killed mid-write) is dropped by the reader.
:func:`read_log` returns a :class:`shad_blocks.core.results.Results` with
``t = tick * dt`` and every column as ``(T, 1, *shape)``.

Events (trips, messages) go to ``events.jsonl`` (one JSON object a line)
next to it, through the same writer process.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import select
import struct
import subprocess
import sys
import time
from collections import deque
from collections.abc import Mapping, Sequence
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np

from . import log_writer as lw

__all__ = ["Column", "SpaceReserve", "TelemetryWriter", "read_events", "read_log"]

MAGIC = b"SHADLOG1"
LOG_NAME = "telemetry.shlog"
EVENTS_NAME = "events.jsonl"


class Column:
    """One logged quantity: name, shape and unit; ``offset`` into the row is assigned by the writer.

    Parameters
    ----------
    name : str
        Column name (unique in a log), e.g. ``"q_enc"`` or ``"diagram.x_d"``.
    shape : sequence of int
        Shape of one tick's value (``()`` for a scalar); it takes
        ``prod(shape)`` float64 values of the row.
    unit : str
        Unit of the values (``""``: none), stored in the log header.
    """

    def __init__(self, name: str, shape: Sequence[int] = (), unit: str = "") -> None:
        self.name = name
        self.shape = tuple(int(s) for s in shape)
        self.size = int(np.prod(self.shape)) if self.shape else 1
        self.unit = unit
        self.offset = 0


class TelemetryWriter:
    """Ring buffer (written by the loop, no allocation, no lock) drained to the log by a writer process.

    Before :meth:`start` the ring is private memory and :meth:`close` writes
    it out in this process (how tests and the station's segment files use
    it). :meth:`start` moves the ring into shared memory and starts the
    writer process (:mod:`shad_hw.log_writer`), which appends the rows and
    events every ``flush_interval``; :meth:`check` tells the loop whether it
    is still writing; :meth:`close` stops it and writes what is left.

    Parameters
    ----------
    out_dir : str or Path
        Folder for ``telemetry.shlog`` and ``events.jsonl``.
    columns : sequence of Column
        What a row holds.
    dt : float
        Tick period in s (stored in the header).
    meta : mapping, optional
        Extra header fields (diagram, backend, parameters).
    capacity : int
        Rows in the ring (default 2^14 = 16 s at 1 kHz).
    flush_interval : float
        Seconds between writes to the file (at most 0.1 s for the crash guarantee).
    fsync_interval : float
        Seconds between ``fsync`` calls (0 disables them).
    stall_timeout : float
        Seconds without a sign of life from the writer process after which
        :meth:`check` reports it hung (or dead), > ``flush_interval``.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        columns: Sequence[Column],
        dt: float,
        meta: Mapping[str, Any] | None = None,
        capacity: int = 1 << 14,
        flush_interval: float = 0.05,
        fsync_interval: float = 1.0,
        stall_timeout: float = 3.0,
    ) -> None:
        if not 0 < flush_interval <= 0.1:
            raise ValueError(f"flush_interval must be in (0, 0.1] s, got {flush_interval!r}")
        if not stall_timeout > flush_interval:
            raise ValueError(f"stall_timeout must exceed flush_interval ({flush_interval} s), got {stall_timeout!r}")
        self.dir = Path(out_dir)
        self.dt = float(dt)  # tick period (s), for readers of the ring (scope, display feed)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        off = 0
        names = set()
        for c in self.columns:
            if c.name in names:
                raise ValueError(f"telemetry column {c.name!r} given twice")
            names.add(c.name)
            c.offset = off
            off += c.size
        self.width = off
        self.by_name = {c.name: c for c in self.columns}
        self.capacity = int(capacity)
        self.ring = np.zeros((self.capacity, self.width))
        self.row = np.zeros(self.width)  # the loop fills this, then commit() copies it into the ring
        self._ctl = np.zeros(lw.CTL_WORDS, dtype=np.uint64)  # head, tail, ... (shared once started)
        self.dropped = 0
        self.flush_interval = float(flush_interval)
        self.fsync_interval = float(fsync_interval)
        self.stall_timeout = float(stall_timeout)
        self.path = self.dir / LOG_NAME
        self.events_path = self.dir / EVENTS_NAME
        header = {
            "format": "shad-blocks live telemetry",
            "version": 1,
            "dt": float(dt),
            "dtype": "<f8",
            "row_values": self.width,
            "columns": [
                {"name": c.name, "shape": list(c.shape), "offset": c.offset, "unit": c.unit} for c in self.columns
            ],
            "created_unix": time.time(),
            **dict(meta or {}),
        }
        text = json.dumps(header, default=str).encode()
        pad = (-(12 + len(text))) % 8
        text += b" " * pad
        with open(self.path, "wb") as f:
            f.write(MAGIC + struct.pack("<I", len(text)) + text)
            f.flush()
            os.fsync(f.fileno())
        self.events_path.touch()
        self._events: deque[str] = deque()  # lines not yet handed to the writer process or written
        self._shm: shared_memory.SharedMemory | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._pipe = -1
        self._pipe_r = -1
        self._failure = ""
        self.flushes = 0
        self.max_write_s = 0.0
        self.errors: list[str] = []  # write errors met by close(raise_errors=False)

    # -- the shared counters ----------------------------------------------------------------------
    @property
    def head(self) -> int:
        """Rows committed so far (monotonic)."""
        return int(self._ctl[lw.HEAD])

    @head.setter
    def head(self, value: int) -> None:
        self._ctl[lw.HEAD] = value

    @property
    def tail(self) -> int:
        """Rows written to the file so far."""
        return int(self._ctl[lw.TAIL])

    @property
    def running(self) -> bool:
        """The writer process has been started and not yet stopped."""
        return self._proc is not None

    # -- loop side (no allocation, no locks) ------------------------------------------------------
    def put(self, name: str, value: Any) -> None:
        """Set one column of the current row.

        Parameters
        ----------
        name : str
            The column.
        value : float or array_like
            Its value (``prod(shape)`` values).
        """
        c = self.by_name[name]
        if c.size == 1:
            self.row[c.offset] = value
        else:
            self.row[c.offset : c.offset + c.size] = np.ravel(value)

    def commit(self) -> bool:
        """Append the current row to the ring; False (and counted in ``dropped``) when the ring is full.

        Returns
        -------
        bool
            True when the row is in the ring. A full ring means the writer
            has fallen ``capacity`` rows behind: the live runner treats it as
            a log failure and stops the run.
        """
        ctl = self._ctl
        head = int(ctl[lw.HEAD])
        if head - int(ctl[lw.TAIL]) >= self.capacity:
            self.dropped += 1
            return False
        self.ring[head % self.capacity] = self.row
        ctl[lw.HEAD] = head + 1
        return True

    def event(self, kind: str, **fields: Any) -> None:
        """Queue an event line for ``events.jsonl`` (handed to the writer process when it runs).

        Parameters
        ----------
        kind : str
            What happened (``"start"``, ``"trip"``, ``"stop"``, ...).
        **fields
            free-form fields of the logged event
        """
        line = json.dumps({"kind": kind, "unix": time.time(), **fields}, default=str) + "\n"
        data = line.encode()
        if self._pipe >= 0 and not self._events and len(data) <= select.PIPE_BUF:
            try:
                if os.write(self._pipe, data) == len(data):  # all or nothing up to PIPE_BUF
                    return
            except (BlockingIOError, BrokenPipeError):
                pass  # the pipe is full or the writer is gone: keep it for close()
        self._events.append(line)

    def check(self) -> str:
        """Why the log is not being written (``""``: all is well); a few hundred ns, for every tick.

        Returns
        -------
        str
            ``""``, or a one-line reason: the writer process failed (its
            error, e.g. a full disk), died, or showed no sign of life for
            ``stall_timeout`` s.
        """
        if self._failure or self._proc is None:
            return self._failure
        ctl = self._ctl
        status = int(ctl[lw.STATUS])
        if status == lw.FAILED:
            self._failure = f"telemetry writer failed: {lw.read_message(self._shm.buf)}"  # type: ignore[union-attr]
        elif time.monotonic_ns() - int(ctl[lw.HEARTBEAT]) > self.stall_timeout * 1e9:
            code = self._proc.poll()
            self._failure = (
                f"telemetry writer process died (exit status {code})"
                if code is not None
                else f"telemetry writer process hung: no progress for more than {self.stall_timeout:g} s"
            )
        return self._failure

    # -- the writer process -----------------------------------------------------------------------
    def start(self, timeout: float = 30.0) -> None:
        """Move the ring into shared memory and start the writer process; returns once it writes.

        Parameters
        ----------
        timeout : float
            Seconds to wait for the process to start.

        Raises
        ------
        RuntimeError
            The process did not start within ``timeout`` or exited at once.
        """
        if self._proc is not None:
            raise RuntimeError("TelemetryWriter already started")
        self._drain()  # the events queued so far, in this process
        shm = shared_memory.SharedMemory(create=True, size=lw.block_size(self.capacity, self.width))
        ctl = np.ndarray((lw.CTL_WORDS,), np.uint64, shm.buf, 0)
        ctl[:] = self._ctl
        ctl[lw.STATUS] = lw.STARTING
        ring = np.ndarray((self.capacity, self.width), np.float64, shm.buf, lw.RING_OFFSET)
        ring[:] = self.ring
        self._shm, self._ctl, self.ring = shm, ctl, ring
        r, w = os.pipe()
        for fd in (r, w):
            fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_NONBLOCK)
        self._pipe_r = os.dup(r)  # kept: what a dead writer left in the pipe is read back at close
        args = [str(self.capacity), str(self.width), repr(self.flush_interval), repr(self.fsync_interval), str(r)]
        try:
            # a fresh interpreter on the script (standard library only): never the user's script
            self._proc = subprocess.Popen(
                [sys.executable, lw.__file__, shm.name, str(self.path), str(self.events_path), *args],
                pass_fds=(r,),
                stdin=subprocess.DEVNULL,
            )
        finally:
            os.close(r)
        self._pipe = w
        deadline = time.monotonic() + timeout
        while int(ctl[lw.STATUS]) == lw.STARTING:
            if self._proc.poll() is not None or time.monotonic() > deadline:
                code = self._proc.poll()
                self._stop_process()
                raise RuntimeError(
                    f"the telemetry writer process did not start (exit status {code}) within {timeout:g} s"
                )
            time.sleep(0.005)

    def _stop_process(self) -> None:
        """Ask the writer process to finish (EOF on its pipe), wait, and take the ring back into this process."""
        if self._pipe >= 0:
            os.close(self._pipe)
            self._pipe = -1
        proc, shm = self._proc, self._shm
        if proc is not None:
            self._ctl[lw.STOP] = 1
            try:
                proc.wait(1.0 if self._failure else 10.0)
            except subprocess.TimeoutExpired:
                proc.kill()  # hung in a write: nothing more will come from it
                proc.wait(5.0)
            self._proc = None
            self._recover_events()
        if shm is not None:
            if int(self._ctl[lw.STATUS]) == lw.FAILED and not self._failure:
                self._failure = f"telemetry writer failed: {lw.read_message(shm.buf)}"
            self.flushes = int(self._ctl[lw.FLUSHES])
            self.max_write_s = max(self.max_write_s, int(self._ctl[lw.MAX_WRITE_NS]) * 1e-9)
            self.ring, self._ctl = self.ring.copy(), self._ctl.copy()  # readable after close
            shm.close()
            shm.unlink()
            self._shm = None

    def _recover_events(self) -> None:
        """Event lines still in the pipe (the writer died or hung before reading them) go first in the queue."""
        chunks = []
        while True:
            try:
                data = os.read(self._pipe_r, 1 << 16)
            except BlockingIOError:
                break
            if not data:
                break
            chunks.append(data)
        os.close(self._pipe_r)
        self._pipe_r = -1
        text = b"".join(chunks).decode(errors="replace")
        if text and not text.startswith("{"):  # the dead writer had taken the start of this line
            text = text[text.find("\n") + 1 :]
        if text:
            self._events.appendleft(text)

    # -- in this process --------------------------------------------------------------------------
    @staticmethod
    def _open(path: Path) -> Any:
        """The files of the in-process drain (a seam for tests that make writes fail)."""
        return open(path, "ab")  # noqa: SIM115 - closed by the caller

    def _drain(self) -> None:
        """Write the committed rows and the queued events in this process; on an error cut back and raise."""
        head, tail = self.head, self.tail
        t0 = time.perf_counter()
        if head > tail:
            a, b = tail % self.capacity, head % self.capacity
            if b <= a:
                chunk = np.concatenate((self.ring[a:], self.ring[:b])) if b else self.ring[a:].copy()
            else:
                chunk = self.ring[a:b]
            _append(self._open(self.path), chunk.astype("<f8", copy=False).tobytes())
            self._ctl[lw.TAIL] = head
            self.flushes += 1
        if self._events:
            _append(self._open(self.events_path), "".join(self._events).encode())
            self._events.clear()
        self.max_write_s = max(self.max_write_s, time.perf_counter() - t0)

    def close(self, raise_errors: bool = True) -> None:
        """Stop the writer process, write what is left in this process, fsync and close.

        Parameters
        ----------
        raise_errors : bool
            Raise a write error (``OSError``); when False it is appended to
            ``errors`` instead and the rows or events it could not write stay
            queued (:meth:`flush_events` may retry the events).
        """
        self._stop_process()
        try:
            self._drain()
        except OSError as exc:
            if raise_errors:
                raise
            self.errors.append(f"{exc.strerror or exc} (errno {exc.errno}) writing the log in {self.dir}")

    def flush_events(self) -> bool:
        """Write the queued events in this process (after :meth:`close`); True when none is left.

        Returns
        -------
        bool
            All events are in ``events.jsonl``.
        """
        if not self._events:
            return True
        try:
            _append(self._open(self.events_path), "".join(self._events).encode())
        except OSError as exc:
            self.errors.append(f"{exc.strerror or exc} (errno {exc.errno}) writing {self.events_path}")
            return False
        self._events.clear()
        return True


def _append(f: Any, data: bytes) -> None:
    """Append ``data`` to the open file ``f`` and fsync; on an error cut it back to its old size and raise."""
    with f:
        size = os.fstat(f.fileno()).st_size
        try:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        except OSError:
            try:
                os.ftruncate(f.fileno(), size)  # no torn row or line left behind
            except OSError:
                pass
            raise


class SpaceReserve:
    """Disk space held for a run's final record, given back just before that record is written.

    A full disk must not cost the record of how a run stopped: the runner
    reserves ``size`` bytes in the run folder before the first tick (a
    hidden file, allocated with ``posix_fallocate``) and removes it right
    before it writes the stop event, ``timing.json`` and ``run.json``.

    Parameters
    ----------
    folder : str or Path
        The run folder.
    size : int
        Bytes to hold.

    Raises
    ------
    OSError
        The space is not there (the disk is already full).
    """

    NAME = ".final-record-reserve"

    def __init__(self, folder: str | os.PathLike[str], size: int = 256 * 1024) -> None:
        self.path = Path(folder) / self.NAME
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            try:
                os.posix_fallocate(fd, 0, size)
            except OSError as exc:
                if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                    raise
                os.write(fd, bytes(size))  # a file system without fallocate: real blocks then
                os.fsync(fd)
        except OSError:
            os.close(fd)
            self.path.unlink(missing_ok=True)
            raise
        os.close(fd)

    def release(self) -> None:
        """Give the space back (idempotent)."""
        self.path.unlink(missing_ok=True)


def _read_header(buf: bytes, path: Path) -> tuple[dict[str, Any], int]:
    if len(buf) < 12 or buf[:8] != MAGIC:
        raise ValueError(f"{path}: not a shad-blocks telemetry log (bad magic)")
    (h,) = struct.unpack("<I", buf[8:12])
    if len(buf) < 12 + h:
        raise ValueError(f"{path}: header truncated")
    return json.loads(buf[12 : 12 + h].decode()), 12 + h


def read_log(path: str | os.PathLike[str]) -> Any:
    """Read a telemetry log (a file, or the run folder holding ``telemetry.shlog``) into ``Results``.

    Rows up to the last complete one are returned, so a log of a killed run
    reads as far as it was flushed. ``results.meta`` holds the header plus
    ``rows`` and ``torn_bytes`` (bytes of a partial last row, dropped).

    Parameters
    ----------
    path : str or path-like
        A ``.shlog`` file, or a run folder (then its ``telemetry.shlog``).

    Returns
    -------
    shad_blocks.core.results.Results
        One unbatched entry per column, shape ``(rows, 1, *shape)``; time is
        the ``tick`` column (or the row index) times the header's ``dt``, s.

    Raises
    ------
    OSError
        The file cannot be read.
    ValueError
        The file is not a telemetry log, or its header is truncated.
    """
    from shad_blocks.core.results import Results  # here, so a writer process needs only numpy

    p = Path(path)
    if p.is_dir():
        p = p / LOG_NAME
    buf = p.read_bytes()
    header, start = _read_header(buf, p)
    width = int(header["row_values"])
    body = len(buf) - start
    n = body // (8 * width)
    rows = np.frombuffer(buf, dtype="<f8", count=n * width, offset=start).reshape(n, width)
    data: dict[str, np.ndarray] = {}
    for c in header["columns"]:
        shape = tuple(c["shape"])
        size = int(np.prod(shape)) if shape else 1
        data[c["name"]] = rows[:, c["offset"] : c["offset"] + size].reshape(n, 1, *shape).copy()
    ticks = data["tick"][:, 0] if "tick" in data else np.arange(n, dtype=float)
    meta = dict(header)
    meta.update(rows=n, torn_bytes=body - n * 8 * width, path=str(p))
    return Results(ticks * float(header["dt"]), data, batched=False, meta=meta)


def read_events(run_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The events of a run (``events.jsonl``), ignoring a torn last line.

    Parameters
    ----------
    run_dir : str or path-like
        The run folder (then its ``events.jsonl``), or the events file itself.

    Returns
    -------
    list of dict
        The events in file order, up to the first line that is not valid
        JSON (a torn last line); empty when the file does not exist.
    """
    p = Path(run_dir)
    p = p / EVENTS_NAME if p.is_dir() else p
    out = []
    if not p.exists():
        return out
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out
