"""A live scope for notebooks: the last seconds of a live run's telemetry, redrawn while it runs.

The scope reads the run's telemetry ring buffer (:class:`~shad_hw.telemetry.TelemetryWriter`)
from the notebook's thread, like the operator display's feed: it never runs in,
waits for or locks the 1 kHz loop. A read is discarded when the loop has
overwritten the copied rows meanwhile (a torn read), so what is drawn is always
rows the loop committed.

Typical use in a notebook::

    run = LiveRun(factory, backend, duration=10.0, out_dir="run1")
    thread = threading.Thread(target=run.run); thread.start()
    LiveScope(run.writer, ["w_cmd", "f_meas"]).watch(thread.is_alive)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .telemetry import TelemetryWriter

__all__ = ["LiveScope"]


class LiveScope:
    """The last ``window`` seconds of some telemetry columns, as matplotlib lines.

    Parameters
    ----------
    writer : TelemetryWriter
        The live run's telemetry (``LiveRun.writer``).
    signals : sequence of str
        Column names (``"w_cmd"``, ``"f_meas"``, ``"diagram.x_d"``, ``"backend.x_handle"`` ...);
        one axis per signal, one line per element.
    window : float
        Seconds of history shown (at most the ring's capacity less a margin).
    """

    def __init__(self, writer: TelemetryWriter, signals: Sequence[str], window: float = 5.0) -> None:
        missing = [s for s in signals if s not in writer.by_name]
        if missing:
            raise ValueError(f"LiveScope: no telemetry column {missing} (columns: {sorted(writer.by_name)})")
        if not signals:
            raise ValueError("LiveScope: give at least one signal")
        self.writer = writer
        self.signals = list(signals)
        self.dt = float(writer.dt)
        n = int(round(float(window) / self.dt))
        # keep clear of the slots the loop is about to overwrite
        if not 1 <= n <= writer.capacity // 2:
            raise ValueError(
                f"LiveScope: window must be between {self.dt:g} s and {writer.capacity // 2 * self.dt:g} s "
                f"(half the ring), got {window!r}"
            )
        self.n = n
        self.torn_reads = 0
        self._fig: Any = None
        self._lines: list[list[Any]] = []
        self._axes: list[Any] = []

    def window_data(self) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
        """The committed rows of the last window: ``(t, {signal: (rows, size)})``, or None (empty or torn).

        Returns
        -------
        tuple or None
            Times in s (from the ``tick`` column) and, per signal, its values per row.
        """
        wr = self.writer
        head = wr.head
        if head == 0:
            return None
        first = max(0, head - self.n)
        cap = wr.capacity
        idx = np.arange(first, head) % cap
        rows = wr.ring[idx]  # fancy indexing copies
        # the slot of row i is rewritten when row i + cap is committed: all copied rows still valid?
        if wr.head > first + cap - 1:
            self.torn_reads += 1
            return None
        tick = wr.by_name["tick"]
        t = rows[:, tick.offset] * self.dt
        out = {}
        for s in self.signals:
            c = wr.by_name[s]
            out[s] = rows[:, c.offset : c.offset + c.size]
        return t, out

    def draw(self) -> Any:
        """Redraw the lines from the latest window and return the figure.

        Returns
        -------
        matplotlib.figure.Figure
            One axis per signal.
        """
        import matplotlib.pyplot as plt

        if self._fig is None:
            self._fig, axes = plt.subplots(
                len(self.signals), 1, sharex=True, squeeze=False, figsize=(8, 2.2 * len(self.signals))
            )
            self._axes = list(axes[:, 0])
            for ax, s in zip(self._axes, self.signals):
                c = self.writer.by_name[s]
                self._lines.append([ax.plot([], [], label=f"{s}[{i}]" if c.size > 1 else s)[0] for i in range(c.size)])
                ax.set_ylabel(f"{s} [{c.unit}]" if c.unit else s)
                ax.legend(loc="upper left", fontsize="small")
            self._axes[-1].set_xlabel("t [s]")
            plt.close(self._fig)  # shown through display handles, not by pyplot's own loop
        got = self.window_data()
        if got is not None:
            t, data = got
            for ax, lines, s in zip(self._axes, self._lines, self.signals):
                for i, line in enumerate(lines):
                    line.set_data(t, data[s][:, i])
                ax.relim()
                ax.autoscale_view()
        return self._fig

    def watch(self, running: Callable[[], bool], interval: float = 0.2, timeout: float | None = None) -> None:
        """Redraw in the notebook every ``interval`` s while ``running()`` is true (then once more).

        Parameters
        ----------
        running : callable
            Returns False when the run is over (e.g. ``thread.is_alive``).
        interval : float
            Seconds between redraws (>= 0.05: drawing costs the notebook, never the loop).
        timeout : float, optional
            Stop watching after this many seconds even if the run goes on.
        """
        if not interval >= 0.05:
            raise ValueError(f"LiveScope.watch: interval must be >= 0.05 s, got {interval!r}")
        from IPython.display import display

        handle = display(self.draw(), display_id=True)
        t_end = None if timeout is None else time.monotonic() + float(timeout)
        while running() and (t_end is None or time.monotonic() < t_end):
            time.sleep(interval)
            if handle is not None:
                handle.update(self.draw())
        if handle is not None:
            handle.update(self.draw())
