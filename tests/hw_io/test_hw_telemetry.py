"""The telemetry log: format, reader, torn tails, and what survives a killed writer."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from shad_hw.telemetry import Column, TelemetryWriter, read_events, read_log

from shad_blocks.core.results import Results


def _write(tmp: Path, n: int) -> TelemetryWriter:
    wr = TelemetryWriter(tmp, [Column("tick"), Column("w", (4,), "m/s"), Column("m", (2, 3))], 1e-3, {"who": "test"})
    wr.start()
    for k in range(n):
        wr.put("tick", k)
        wr.put("w", np.arange(4) + k)
        wr.put("m", np.full((2, 3), -k))
        wr.commit()
    wr.event("trip", tick=3, trigger="FORCE")
    wr.close()
    return wr


def test_roundtrip_to_results(tmp_path: Path) -> None:
    _write(tmp_path, 250)
    r = read_log(tmp_path)
    assert isinstance(r, Results) and not r.batched
    np.testing.assert_allclose(r.t, np.arange(250) * 1e-3)
    assert r["w"].shape == (250, 4) and r["m"].shape == (250, 2, 3)
    np.testing.assert_array_equal(r["w"][7], [7, 8, 9, 10])
    np.testing.assert_array_equal(r["m"][9], np.full((2, 3), -9))
    assert r._data["w"].shape == (250, 1, 4)  # (T, 1, *shape) as the framework stores unbatched runs
    assert r.meta["who"] == "test" and r.meta["torn_bytes"] == 0
    assert read_events(tmp_path)[-1]["trigger"] == "FORCE"


def test_torn_last_row_is_dropped(tmp_path: Path) -> None:
    _write(tmp_path, 10)
    with open(tmp_path / "telemetry.shlog", "ab") as f:
        f.write(b"\x01\x02\x03\x04\x05")
    with open(tmp_path / "events.jsonl", "a") as f:
        f.write('{"kind": "torn')
    r = read_log(tmp_path / "telemetry.shlog")
    assert len(r.t) == 10 and r.meta["torn_bytes"] == 5
    assert len(read_events(tmp_path)) == 1


def test_a_full_ring_refuses_rows_and_counts_them(tmp_path: Path) -> None:
    wr = TelemetryWriter(tmp_path, [Column("tick")], 1e-3, capacity=8)
    stored = []
    for k in range(12):  # writer never started: the ring fills; commit says so (the runner trips LOG_WRITE)
        wr.put("tick", k)
        stored.append(wr.commit())
    assert stored == [True] * 8 + [False] * 4 and wr.dropped == 4
    wr.close()
    np.testing.assert_array_equal(read_log(tmp_path)["tick"], np.arange(8))


class _FullDisk:
    """A file that takes nothing: every write raises ENOSPC, as a full disk does."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "ab")  # noqa: SIM115

    def fileno(self) -> int:
        return self._f.fileno()

    def write(self, data: bytes) -> int:
        self._f.write(data[: len(data) // 2])  # part of it reached the file before the disk was full
        self._f.flush()
        raise OSError(errno.ENOSPC, "No space left on device")

    def flush(self) -> None:
        pass

    def __enter__(self) -> _FullDisk:
        return self

    def __exit__(self, *exc: object) -> None:
        self._f.close()


def test_a_write_that_meets_a_full_disk_leaves_no_torn_row_and_keeps_the_events(tmp_path: Path, monkeypatch) -> None:
    wr = TelemetryWriter(tmp_path, [Column("tick"), Column("v", (3,))], 1e-3)
    size = (tmp_path / "telemetry.shlog").stat().st_size
    for k in range(5):
        wr.put("tick", k)
        wr.commit()
    wr.event("stop", tick=4, trigger="LOG_WRITE")
    monkeypatch.setattr(TelemetryWriter, "_open", staticmethod(_FullDisk))
    with pytest.raises(OSError, match="No space left"):
        wr._drain()
    wr.close(raise_errors=False)
    assert wr.errors and "No space left on device (errno 28)" in wr.errors[0]
    assert (tmp_path / "telemetry.shlog").stat().st_size == size  # cut back: no half row
    assert wr.head - wr.tail == 5  # the rows are still counted as not written
    assert not wr.flush_events()  # still full: the stop event stays queued
    monkeypatch.undo()  # space again (the runner frees its reserve here)
    assert wr.flush_events()
    assert read_events(tmp_path)[-1] == {**read_events(tmp_path)[-1], "kind": "stop", "trigger": "LOG_WRITE"}
    assert read_log(tmp_path).meta["rows"] == 0 and read_log(tmp_path).meta["torn_bytes"] == 0


def test_the_writer_process_reports_enospc(tmp_path: Path) -> None:
    wr = TelemetryWriter(tmp_path, [Column("tick")], 1e-3)
    (tmp_path / "telemetry.shlog").unlink()
    (tmp_path / "telemetry.shlog").symlink_to("/dev/full")  # the kernel's ENOSPC on every write
    wr.start()
    assert wr.check() == ""
    wr.put("tick", 1)
    wr.commit()
    deadline = time.monotonic() + 60
    while not wr.check() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert wr.check().startswith("telemetry writer failed: No space left on device (errno 28)")
    wr.close(raise_errors=False)
    assert wr.head - wr.tail == 1 and wr.errors


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"flush_interval must be in \(0, 0.1\]"):
        TelemetryWriter(tmp_path, [Column("tick")], 1e-3, flush_interval=0.5)
    with pytest.raises(ValueError, match="given twice"):
        TelemetryWriter(tmp_path, [Column("a"), Column("a")], 1e-3)
    (tmp_path / "x.shlog").write_bytes(b"NOTALOG!....")
    with pytest.raises(ValueError, match="bad magic"):
        read_log(tmp_path / "x.shlog")


WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from shad_hw.telemetry import Column, TelemetryWriter
    wr = TelemetryWriter(sys.argv[1], [Column("tick"), Column("v", (3,))], 1e-3, flush_interval=0.05)
    wr.start()
    k = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 30:
        wr.put("tick", k); wr.put("v", [k, 2 * k, 3 * k]); wr.commit()
        k += 1
        time.sleep(0.001)
""")


def test_a_killed_writer_keeps_every_flushed_row(tmp_path: Path) -> None:
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path)])
    log = tmp_path / "telemetry.shlog"
    try:
        deadline = time.monotonic() + 30
        sizes = []
        while time.monotonic() < deadline:
            if log.exists():
                sizes.append(log.stat().st_size)
                if read_log(log).meta["rows"] >= 300:
                    break
            time.sleep(0.02)
        assert len(set(sizes)) > 2, "the log did not grow while the process ran (no periodic flush)"
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    r = read_log(log)
    n = len(r.t)
    assert n >= 300
    np.testing.assert_array_equal(r["tick"], np.arange(n))  # a prefix, no gaps
    np.testing.assert_array_equal(r["v"][:, 2], 3 * np.arange(n))
