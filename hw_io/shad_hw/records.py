"""The records of a live run: its folder, its result, and the final record written however it stopped.

A run folder holds one run and is never reused: :func:`new_run_folder`
refuses a folder that exists and is not empty, and :func:`discard_run_folder`
removes what a run created when it fails before its first tick (so an error
leaves no half-filled folder). However a run stops, the runner writes the
same final record, reason and tick included, in four places: the ``stop``
event of ``events.jsonl``, ``run.json``, a line on stderr, and the
:class:`LiveResult` that ``run()`` returns (or that the exception it raises
carries as ``live_result``). Disk space for it is reserved before the first
tick (:class:`shad_hw.telemetry.SpaceReserve`).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .safety import Trigger

__all__ = ["FeedbackStats", "LiveResult", "discard_run_folder", "new_run_folder", "write_final_record"]

RUN_FILES = ("telemetry.shlog", "events.jsonl", "timing.json", "run.json", ".final-record-reserve")


def new_run_folder(out_dir: str | os.PathLike[str]) -> tuple[Path, bool]:
    """The folder of a new run: ``out_dir``, created if missing; an existing non-empty folder is refused.

    Parameters
    ----------
    out_dir : str or path-like
        Where the run's files go.

    Returns
    -------
    tuple
        ``(path, created)``: the folder, and whether this call created it.

    Raises
    ------
    ValueError
        ``out_dir`` is a file, or a folder that already holds something
        (a run's record is never overwritten or mixed with another's).
    """
    p = Path(out_dir)
    if p.exists():
        if not p.is_dir():
            raise ValueError(f"run folder {p}: exists and is not a folder")
        held = sorted(q.name for q in p.iterdir())
        if held:
            shown = ", ".join(held[:4]) + (", ..." if len(held) > 4 else "")
            raise ValueError(
                f"run folder {p}: not empty (holds {shown}); give a new folder for every run "
                "(a run's record is never overwritten)"
            )
        return p, False
    p.mkdir(parents=True)
    return p, True


def discard_run_folder(path: Path, created: bool) -> None:
    """Remove the files a run created (and the folder, if the run created it): it failed before its first tick.

    Parameters
    ----------
    path : Path
        The run folder.
    created : bool
        The run created the folder (then it is removed once empty).
    """
    for name in RUN_FILES:
        try:
            (path / name).unlink()
        except OSError:
            pass
    if created:
        try:
            path.rmdir()
        except OSError:
            pass  # something else is in it now: leave it


@dataclass
class FeedbackStats:
    """How fresh the samples of a run were (the backend marks a sample stale when it brought nothing new).

    Attributes
    ----------
    ticks : int
        Samples read.
    stale : int
        Of them, stale.
    max_age_ticks : int
        Longest run of consecutive stale samples: the oldest the data the loop acted on ever was, ticks.
    worst_window_fraction : float
        Largest fraction of stale samples over a window of ``window`` ticks.
    window : int
        The window of ``worst_window_fraction`` and of the limit, ticks.
    limit : float
        The fraction of stale samples in a window that stops the run (STALE).
    """

    ticks: int = 0
    stale: int = 0
    max_age_ticks: int = 0
    worst_window_fraction: float = 0.0
    window: int = 1000
    limit: float = 0.5

    @property
    def fraction(self) -> float:
        """Stale samples over all samples."""
        return self.stale / self.ticks if self.ticks else 0.0

    def fresh_rate_hz(self, dt: float) -> float:
        """Fresh samples per second of run.

        Parameters
        ----------
        dt : float
            The tick period, s.

        Returns
        -------
        float
            ``(ticks - stale) / (ticks dt)``, Hz (0 for no ticks).
        """
        return (self.ticks - self.stale) / (self.ticks * dt) if self.ticks else 0.0

    def record(self, dt: float) -> dict[str, Any]:
        """The statistics as JSON values (``run.json``'s ``feedback``).

        Parameters
        ----------
        dt : float
            The tick period, s.

        Returns
        -------
        dict
            The attributes plus ``fraction`` and ``fresh_rate_hz``.
        """
        return {**asdict(self), "fraction": self.fraction, "fresh_rate_hz": self.fresh_rate_hz(dt)}

    def degraded(self) -> str:
        """A clause for the stop message when any sample was stale (``""`` otherwise)."""
        if not self.stale:
            return ""
        return (
            f"feedback degraded: {100 * self.fraction:.1f} % of the samples stale, up to {self.max_age_ticks} ticks "
            f"old, worst {self.window}-tick window {100 * self.worst_window_fraction:.1f} % "
            f"(limit {100 * self.limit:.0f} %)"
        )


@dataclass
class LiveResult:
    """How a live run ended.

    Attributes
    ----------
    trigger : Trigger
        ``Trigger.END`` for a normal end, otherwise the safety trigger
        (``Trigger.NONE``: the loop raised before any trigger).
    detail : str
        What the trigger saw.
    ticks : int
        Ticks run (the stop sequence included).
    trip_tick, zero_tick, disable_tick : int
        Tick of the trigger, of the first zero command, of the drive disable.
    outputs_safe : bool or None
        The backend confirmed 0 V and disabled drives at the end (None: cannot tell).
    later : list
        Triggers seen after the first one: (tick, name, detail).
    timing : dict
        The timing summary (also in ``timing.json``).
    out_dir : Path
        The run folder.
    dropped_rows : int
        Telemetry rows that found the ring buffer full (the run trips LOG_WRITE on the first).
    realtime : dict
        What the real-time setup achieved (the ``report`` of
        :class:`~shad_hw.realtime.RealtimeSession`).
    backend : dict
        What the samples came from (:meth:`shad_hw.device.Backend.describe`).
    feedback : dict
        Freshness of the samples (:meth:`FeedbackStats.record`).
    unwritten_rows : int
        Telemetry rows committed but not in the log (the disk refused them).
    record_errors : list of str
        Writes of the record that failed (the log, events, ``timing.json``, ``run.json``).
    other_threads : list of str
        Python threads alive in the process while the loop ran (none for the
        fake, Quanser and emulator backends: nothing competes with the loop
        for the interpreter).
    """

    trigger: Trigger
    detail: str
    ticks: int
    trip_tick: int
    zero_tick: int
    disable_tick: int
    outputs_safe: bool | None
    later: list[tuple[int, str, str]]
    timing: dict[str, Any]
    out_dir: Path
    dropped_rows: int = 0
    realtime: dict[str, Any] = field(default_factory=dict)
    backend: dict[str, Any] = field(default_factory=dict)
    feedback: dict[str, Any] = field(default_factory=dict)
    unwritten_rows: int = 0
    record_errors: list[str] = field(default_factory=list)
    other_threads: list[str] = field(default_factory=list)

    @property
    def normal(self) -> bool:
        """True when the run reached its duration without a safety trigger."""
        return self.trigger == Trigger.END

    def results(self) -> Any:
        """The telemetry log as :class:`shad_blocks.core.results.Results`."""
        from .telemetry import read_log

        return read_log(self.out_dir)

    def summary(self) -> str:
        """One line: how it stopped, at which tick, and why (the stderr line and the ``stop`` event's ``summary``)."""
        if self.trigger == Trigger.NONE:
            return f"live run failed at tick {self.trip_tick}: {self.detail}"
        what = "normal end" if self.normal else f"safety stop {self.trigger.name}"
        return f"live run stopped: {what} at tick {self.trip_tick}: {self.detail}"

    def message(self) -> str:
        """One paragraph for a person: how it stopped and whether the outputs reached the safe state."""
        dt = self.timing.get("dt_s", 1e-3)
        stats = FeedbackStats(**{k: v for k, v in self.feedback.items() if k in FeedbackStats.__dataclass_fields__})
        degraded = stats.degraded()
        if self.normal:
            head = f"normal end after {self.trip_tick} ticks ({self.trip_tick * dt:.3f} s)"
        elif self.trigger == Trigger.NONE:
            head = f"error at tick {self.trip_tick} (t = {self.trip_tick * dt:.3f} s): {self.detail}"
        else:
            head = (
                f"safety trigger {self.trigger.name} at tick {self.trip_tick} (t = {self.trip_tick * dt:.3f} s): "
                f"{self.detail}"
            )
        if self.zero_tick >= 0 and self.disable_tick >= 0:
            tail = (
                f"; commands reached 0 at tick {self.zero_tick} ({self.zero_tick - self.trip_tick} ticks after), "
                f"drives disabled at tick {self.disable_tick}"
            )
        else:
            tail = "; the stop sequence did not complete"
        safe = {
            True: "outputs in the safe state (0 V, drives disabled)",
            False: "OUTPUTS NOT CONFIRMED SAFE: check the card (the watchdog holds 0 V if it expired)",
            None: "outputs assumed safe (the backend cannot confirm)",
        }[self.outputs_safe]
        extra = "".join(f"; then {name} at tick {k}" for k, name, _ in self.later[:3])
        t = self.timing
        timing = (
            f" Timing ({t.get('clock')} clock): late p99 {t['late_us']['p99']:.0f} us, compute p99 "
            f"{t['compute_us']['p99']:.0f} us, {t['overruns']} overruns, {t['misses']} misses."
        )
        notes = f" {degraded[0].upper()}{degraded[1:]}." if degraded else ""
        if self.unwritten_rows:
            notes += f" {self.unwritten_rows} telemetry rows could not be written (log ends before the stop)."
        if self.record_errors:
            notes += f" RECORD INCOMPLETE: {'; '.join(self.record_errors)}."
        return f"stopped: {head}{tail}{extra}; {safe}.{timing}{notes}"

    def record(self) -> dict[str, Any]:
        """``run.json``: every field but the timing (in ``timing.json``), with the trigger's name and the message.

        Returns
        -------
        dict
            JSON-able fields.
        """
        info = {k: v for k, v in asdict(self).items() if k not in ("timing", "out_dir")}
        info["trigger"] = self.trigger.name
        info["summary"] = self.summary()
        info["message"] = self.message()
        return info


def write_final_record(result: LiveResult, writer: Any, reserve: Any, stop_fields: dict[str, Any]) -> None:
    """Write how the run stopped: stop event, ``timing.json``, ``run.json``, the stderr line; errors into the result.

    The writer is closed first (its process stopped, the rest of the log
    written in this process), then the reserved space is given back, so the
    final record fits even on a disk the log has filled.

    Parameters
    ----------
    result : LiveResult
        The run's result; its ``record_errors`` and ``unwritten_rows`` are filled in.
    writer : shad_hw.telemetry.TelemetryWriter
        The run's telemetry writer (closed here).
    reserve : shad_hw.telemetry.SpaceReserve
        The space held for this record (released here).
    stop_fields : dict
        Fields of the ``stop`` event.
    """
    writer.event("stop", summary=result.summary(), **stop_fields)
    writer.close(raise_errors=False)
    result.timing.setdefault("telemetry", {}).update(flushes=writer.flushes, max_write_ms=writer.max_write_s * 1e3)
    reserve.release()
    writer.flush_events()
    result.unwritten_rows = writer.head - writer.tail
    result.dropped_rows = writer.dropped
    result.record_errors = list(writer.errors)
    for name, data in (("timing.json", result.timing), ("run.json", None)):
        try:
            text = json.dumps(data if data is not None else result.record(), indent=2, default=str)
            with open(result.out_dir / name, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            result.record_errors.append(f"{exc.strerror or exc} (errno {exc.errno}) writing {name}")
    print(result.summary(), file=sys.stderr, flush=True)
