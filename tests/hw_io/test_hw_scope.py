"""The notebook live scope reads committed telemetry rows only, and draws exactly them."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from shad_hw.scope import LiveScope
from shad_hw.telemetry import Column, TelemetryWriter


def _writer(tmp_path, rows: int, capacity: int = 1024) -> TelemetryWriter:
    wr = TelemetryWriter(
        tmp_path, [Column("tick"), Column("w_cmd", (4,), "m/s,rad/s"), Column("f")], 1e-3, capacity=capacity
    )
    for k in range(rows):
        wr.put("tick", k)
        wr.put("w_cmd", [k, -k, 0.5 * k, k * k])
        wr.put("f", np.sin(k))
        wr.commit()
        if k % 256 == 255:
            wr._drain()  # what the writer thread does every 50 ms: keeps the ring from filling up
    return wr


def test_window_holds_the_last_committed_rows(tmp_path) -> None:
    wr = _writer(tmp_path, 700)
    t, data = LiveScope(wr, ["w_cmd", "f"], window=0.25).window_data()
    k = np.arange(450, 700)  # 0.25 s at 1 ms: the last 250 rows
    np.testing.assert_array_equal(t, k * 1e-3)
    np.testing.assert_array_equal(data["w_cmd"], np.stack([k, -k, 0.5 * k, k * k], axis=1))
    np.testing.assert_array_equal(data["f"][:, 0], np.sin(k))
    wr.close()


def test_ring_wrap_keeps_order(tmp_path) -> None:
    wr = _writer(tmp_path, 2500, capacity=1024)  # the ring has wrapped twice
    t, data = LiveScope(wr, ["f"], window=0.5).window_data()
    np.testing.assert_array_equal(t, np.arange(2000, 2500) * 1e-3)
    np.testing.assert_array_equal(data["f"][:, 0], np.sin(np.arange(2000, 2500)))
    wr.close()


def test_a_read_overtaken_by_the_loop_is_discarded(tmp_path) -> None:
    wr = _writer(tmp_path, 600, capacity=1024)

    class RacingRing(np.ndarray):
        def __getitem__(self, item):  # the loop commits a whole ring's worth while we copy
            out = np.asarray(self).__getitem__(item)
            wr.head += wr.capacity
            return out

    wr.ring = wr.ring.view(RacingRing)
    scope = LiveScope(wr, ["f"], window=0.1)
    assert scope.window_data() is None and scope.torn_reads == 1
    wr.ring = np.asarray(wr.ring)
    wr.head -= wr.capacity
    wr.close()


def test_draw_shows_the_window(tmp_path) -> None:
    wr = _writer(tmp_path, 300)
    scope = LiveScope(wr, ["w_cmd", "f"], window=0.1)
    fig = scope.draw()
    assert len(fig.axes) == 2
    lines = fig.axes[0].get_lines()
    assert len(lines) == 4
    k = np.arange(200, 300)
    np.testing.assert_array_equal(lines[3].get_xdata(), k * 1e-3)
    np.testing.assert_array_equal(lines[3].get_ydata(), k * k)
    scope.watch(lambda: False)  # draws once more and returns (outside a notebook, display prints a repr)
    wr.close()


def test_bad_arguments_name_the_problem(tmp_path) -> None:
    wr = _writer(tmp_path, 10, capacity=1024)
    with pytest.raises(ValueError, match=r"no telemetry column \['x_nope'\]"):
        LiveScope(wr, ["x_nope"])
    with pytest.raises(ValueError, match="window must be between"):
        LiveScope(wr, ["f"], window=10.0)  # more than half the ring (0.512 s)
    with pytest.raises(ValueError, match="interval must be"):
        LiveScope(wr, ["f"], window=0.1).watch(lambda: False, interval=0.0)
    wr.close()
