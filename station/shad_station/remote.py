"""The operator display in its own process, fed through one shared-memory frame slot.

In-process, the display's HTTP threads share the interpreter (and its lock)
with the 1 kHz loop: a burst of requests, hostile or not, costs the loop
time, and a bug in request handling lives in the process that drives the
robot. :class:`DisplayProcess` runs :class:`~shad_station.display.DisplayServer`
in a child process instead. The parent's feed publishes frames into a
:class:`RemoteHub`, which writes the latest one into a shared-memory slot
under a sequence lock (writer: odd version while writing, even when done;
reader: retry on an odd or changed version); the child polls the slot and
serves it. Nothing flows back: the child cannot block, slow or reach the
parent, and if it dies the parent's publishing carries on unchanged.
"""

from __future__ import annotations

import json
import os
import select
import struct
import subprocess
import sys
import time
import warnings
from multiprocessing import shared_memory
from typing import Any

from .feed import Frame, FrameHub

__all__ = ["DisplayProcess", "RemoteHub"]

SLOT_BYTES = 8192  # a frame is ~400 bytes of JSON
_HEADER = struct.Struct("<QQI")  # version (seqlock), frame number, payload length


class RemoteHub:
    """The parent's side of the slot: the :class:`~shad_station.feed.FrameHub` interface feeds publish to.

    Parameters
    ----------
    slot : multiprocessing.shared_memory.SharedMemory
        The frame slot (``SLOT_BYTES``), owned by :class:`DisplayProcess`.
    """

    def __init__(self, slot: shared_memory.SharedMemory) -> None:
        self._slot = slot
        self._version = 0
        self._seq = 0
        self._latest: Frame | None = None
        self.published_unix = 0.0

    def publish(self, frame: Frame) -> Frame:
        """Number ``frame`` and write it into the slot (never blocks; one writer: the feed thread).

        Parameters
        ----------
        frame : Frame
            The picture to show.

        Returns
        -------
        Frame
            The frame as numbered.
        """
        self._seq += 1
        frame = Frame(**{**frame.__dict__, "seq": self._seq})
        payload = json.dumps(frame.__dict__).encode()
        if len(payload) > SLOT_BYTES - _HEADER.size:
            raise ValueError(f"display frame of {len(payload)} bytes does not fit the {SLOT_BYTES}-byte slot")
        buf = self._slot.buf
        self._version += 1  # odd: a write is in progress
        _HEADER.pack_into(buf, 0, self._version, self._seq, len(payload))
        buf[_HEADER.size : _HEADER.size + len(payload)] = payload
        self._version += 1  # even: the slot is consistent again
        _HEADER.pack_into(buf, 0, self._version, self._seq, len(payload))
        self._latest = frame
        self.published_unix = time.time()
        return frame

    def latest(self) -> Frame | None:
        """The last frame published (None before the first)."""
        return self._latest


def read_slot(buf: Any) -> tuple[int, dict[str, Any]] | None:
    """One consistent frame from the slot: ``(frame number, fields)``, or None (empty, or being written).

    Parameters
    ----------
    buf : memoryview
        The slot's buffer.

    Returns
    -------
    tuple or None
        The frame number and the frame's fields.
    """
    for _ in range(8):
        v0, seq, n = _HEADER.unpack_from(buf, 0)
        if v0 == 0:
            return None
        if v0 % 2 or n > SLOT_BYTES - _HEADER.size:
            continue  # a write is in progress: read again
        payload = bytes(buf[_HEADER.size : _HEADER.size + n])
        if _HEADER.unpack_from(buf, 0)[0] == v0:
            return seq, json.loads(payload)
    return None


def _serve(slot_name: str, host: str, port: int, options: dict[str, Any]) -> int:
    """Child process: serve the slot's frames until the parent closes our stdin or dies."""
    from multiprocessing import resource_tracker

    from .display import DisplayServer

    parent_pid = os.getppid()
    slot = shared_memory.SharedMemory(name=slot_name)
    # the parent owns (and unlinks) the slot: an attaching process must not be counted as an owner too
    resource_tracker.unregister(slot._name, "shared_memory")  # type: ignore[attr-defined]
    hub = FrameHub()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            server = DisplayServer(hub, host=host, port=port, **options).start()
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it with context
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)
        slot.close()
        return 1
    print(json.dumps({"port": server.port, "warnings": [str(w.message) for w in caught]}), flush=True)
    last = 0
    try:
        while os.getppid() == parent_pid:
            readable, _, _ = select.select([sys.stdin], [], [], 0.005)
            if readable and not sys.stdin.buffer.read1(1024):
                break  # the parent closed our stdin: stop
            got = read_slot(slot.buf)
            if got is not None and got[0] != last:
                last = got[0]
                fields = got[1]
                fields["targets"] = tuple(tuple(c) for c in fields["targets"])
                hub.publish(Frame(**fields))
    finally:
        server.stop()
        slot.close()
    return 0


class DisplayProcess:
    """:class:`~shad_station.display.DisplayServer` in a child process, fed by its ``hub`` (a :class:`RemoteHub`).

    Parameters
    ----------
    host : str
        Address to bind (127.0.0.1 unless told otherwise; the child's warning is re-raised here).
    port : int
        Port (0: any free one; the ``port`` attribute holds the bound one after :meth:`start`).
    start_timeout : float
        Seconds to wait for the child's server to listen.
    **server_options
        Passed to :class:`~shad_station.display.DisplayServer` (``send_rate``, ``max_clients``, ...).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, start_timeout: float = 20.0, **server_options: Any):
        from .display import DisplayServer

        # check the options here, in the parent, so a typo fails before a process starts
        DisplayServer(FrameHub(), host="127.0.0.1", port=0, **server_options)
        self.host = str(host)
        self.port = int(port)
        self.start_timeout = float(start_timeout)
        self.options = dict(server_options)
        self._slot: shared_memory.SharedMemory | None = None
        self._proc: Any = None
        self.hub: RemoteHub | None = None

    def start(self) -> DisplayProcess:
        """Start the child and wait until it listens.

        Returns
        -------
        DisplayProcess
            ``self``.
        """
        if self._proc is not None:
            raise RuntimeError("DisplayProcess already started")
        self._slot = shared_memory.SharedMemory(create=True, size=SLOT_BYTES)
        self._slot.buf[: _HEADER.size] = bytes(_HEADER.size)
        self.hub = RemoteHub(self._slot)
        # a fresh interpreter (not multiprocessing: spawn would re-import the user's script or notebook)
        args = [sys.executable, "-m", "shad_station.remote", self._slot.name, self.host, str(self.port)]
        self._proc = subprocess.Popen(
            [*args, json.dumps(self.options)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        ready, _, _ = select.select([self._proc.stdout], [], [], self.start_timeout)
        line = self._proc.stdout.readline() if ready else ""
        try:
            reply = json.loads(line)
        except ValueError:
            self.stop()
            raise RuntimeError(
                f"the display process did not start within {self.start_timeout:g} s (it said {line!r})"
            ) from None
        if "error" in reply:
            self.stop()
            raise RuntimeError(f"the display process failed to start: {reply['error']}")
        self.port = int(reply["port"])
        for m in reply["warnings"]:
            warnings.warn(m, UserWarning, stacklevel=2)
        return self

    @property
    def url(self) -> str:
        """The page's address."""
        return f"http://{self.host}:{self.port}/"

    @property
    def alive(self) -> bool:
        """The child process is running."""
        return self._proc is not None and self._proc.poll() is None

    def stop(self) -> None:
        """Stop the child (asks, then terminates) and free the slot; idempotent."""
        if self._proc is not None:
            try:
                self._proc.stdin.close()  # the child's signal to stop
            except OSError:
                pass  # the child is gone already
            try:
                self._proc.wait(2.0)
            except subprocess.TimeoutExpired:
                self._proc.terminate()
                self._proc.wait(2.0)
            self._proc.stdout.close()
            self._proc = None
        if self._slot is not None:
            self._slot.close()
            try:
                self._slot.unlink()
            except FileNotFoundError:
                pass
            self._slot = None

    def __enter__(self) -> DisplayProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


if __name__ == "__main__":  # the child: python -m shad_station.remote SLOT HOST PORT OPTIONS_JSON
    sys.exit(_serve(sys.argv[1], sys.argv[2], int(sys.argv[3]), json.loads(sys.argv[4])))
