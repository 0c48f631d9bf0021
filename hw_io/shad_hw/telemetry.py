"""Telemetry of a live run: a ring buffer filled by the loop, drained by a writer thread to a crash-safe log.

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

The header is written and flushed before the first row. The writer thread
appends whatever rows the loop has produced every ``flush_interval``
(default 50 ms) with one ``write`` and a ``flush``, so a killed process
loses at most the rows of the last interval (the kernel keeps everything
written); ``fsync_interval`` (default 1 s) bounds the loss on a power cut.
A torn last row (killed mid-write) is dropped by the reader.
:func:`read_log` returns a :class:`shad_blocks.core.results.Results` with
``t = tick * dt`` and every column as ``(T, 1, *shape)``.

Events (trips, messages) go to ``events.jsonl`` (one JSON object a line,
flushed on every line) next to it.
"""

from __future__ import annotations

import json
import os
import struct
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Column", "TelemetryWriter", "read_events", "read_log"]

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
    """Ring buffer (written by the loop, no allocation) drained by a writer thread.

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
    ) -> None:
        if not 0 < flush_interval <= 0.1:
            raise ValueError(f"flush_interval must be in (0, 0.1] s, got {flush_interval!r}")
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
        self.head = 0  # rows committed (monotonic)
        self.tail = 0  # rows written to the file
        self.dropped = 0
        self.flush_interval = float(flush_interval)
        self.fsync_interval = float(fsync_interval)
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
        self._f = open(self.path, "wb")  # noqa: SIM115 - held for the run, closed in close()
        self._f.write(MAGIC + struct.pack("<I", len(text)) + text)
        self._f.flush()
        os.fsync(self._f.fileno())
        self._ev = open(self.events_path, "a", encoding="utf-8")  # noqa: SIM115
        self._events: deque[dict[str, Any]] = deque()
        self._stop = threading.Event()
        self._lock = threading.Lock()  # serialises file writes between the thread and close()
        self._thread = threading.Thread(target=self._run, name="shad-telemetry", daemon=True)
        self.flushes = 0
        self.max_write_s = 0.0

    # -- loop side (no allocation, no locks) ------------------------------------------------------
    def put(self, name: str, value: Any) -> None:
        """Set one column of the current row."""
        c = self.by_name[name]
        if c.size == 1:
            self.row[c.offset] = value
        else:
            self.row[c.offset : c.offset + c.size] = np.ravel(value)

    def commit(self) -> None:
        """Append the current row to the ring (the writer thread takes it from there)."""
        if self.head - self.tail >= self.capacity:
            self.dropped += 1  # the writer is stalled: keep the loop running, count the loss
            return
        self.ring[self.head % self.capacity] = self.row
        self.head += 1

    def event(self, kind: str, **fields: Any) -> None:
        """Queue an event line for ``events.jsonl``."""
        self._events.append({"kind": kind, "unix": time.time(), **fields})

    # -- writer thread ----------------------------------------------------------------------------
    def start(self) -> None:
        """Start the writer thread (before the loop switches to a real-time policy, so it stays normal)."""
        self._thread.start()

    def _drain(self) -> None:
        with self._lock:
            head = self.head
            t0 = time.perf_counter()
            if head > self.tail:
                a, b = self.tail % self.capacity, head % self.capacity
                if head - self.tail == self.capacity or b <= a:
                    chunk = np.concatenate((self.ring[a:], self.ring[:b])) if b else self.ring[a:].copy()
                else:
                    chunk = self.ring[a:b]
                self._f.write(chunk.astype("<f8", copy=False).tobytes())
                self._f.flush()
                self.tail = head
                self.flushes += 1
            while self._events:
                self._ev.write(json.dumps(self._events.popleft(), default=str) + "\n")
                self._ev.flush()
            self.max_write_s = max(self.max_write_s, time.perf_counter() - t0)

    def _run(self) -> None:
        last_sync = time.monotonic()
        while not self._stop.wait(self.flush_interval):
            self._drain()
            if self.fsync_interval and time.monotonic() - last_sync >= self.fsync_interval:
                os.fsync(self._f.fileno())
                last_sync = time.monotonic()

    def close(self) -> None:
        """Stop the thread, write what is left, fsync and close."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._drain()
        os.fsync(self._f.fileno())
        self._f.close()
        self._ev.close()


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
