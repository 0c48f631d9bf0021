"""Frames for the operator display (Fig. 9a), produced outside the 1 kHz loop.

A :class:`Frame` is what the page draws: the handle, the two targets, the
trial timer and the current instruction. Positions are in **metres** in the
robot's task space (the page converts to mm). Feeds turn a source into
frames and publish them to a :class:`FrameHub`, which the display server
reads:

* :class:`TelemetryFeed` polls a live run's telemetry ring buffer
  (:class:`shad_hw.telemetry.TelemetryWriter`) from its own thread; the
  loop never waits for it and never knows it is there.
* :class:`ReplayFeed` replays a finished run folder or a simulated
  :class:`~shad_blocks.core.results.Results` at real time (or faster).
* :class:`SimulatedTrialFeed` simulates a simulated operator's trials
  (the admittance study's single trial) and replays them at real time:
  how the station is tested without a robot.

The trial clock follows Sec. 4.2: the timer runs during a trial and resets
when it ends; the instruction (``"hold"``, ``"move up"``, ``"move down"``)
and the time left in its phase come from
:meth:`shad_blocks.shad.human.TrialProcedure.instruction`.
"""

from __future__ import annotations

import json
import os
import struct
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shad_blocks.shad.human import TrialProcedure

__all__ = [
    "Frame",
    "FrameHub",
    "ReplayFeed",
    "SimulatedTrialFeed",
    "TelemetryFeed",
    "Trial",
    "TrialClock",
    "trials_from_meta",
]

#: Default centre of the lower target (m): the handle's start position FK(TH_I).
DEFAULT_X_LOWER = 1.3


@dataclass(frozen=True)
class Frame:
    """One picture of the display.

    Attributes
    ----------
    seq : int
        Sequence number, increasing by one per published frame (set by the hub).
    t : float
        Run time of the sample shown (s).
    x, y : float
        Handle position in task space (m).
    targets : tuple of (float, float)
        Centres (x, y) of the lower and the upper target (m), 300 mm apart along x.
    target_diameter : float
        Diameter of the target circles (m).
    inside : int
        Index of the target the handle is inside (0 lower, 1 upper), -1 for none.
    current_target : int
        The target the instruction asks for (0 or 1), -1 outside a trial.
    timer_running : bool
        The trial timer runs (during a trial).
    timer_s : float
        Trial time shown by the timer (s); 0 between trials.
    instruction : str
        ``"hold"``, ``"move up"``, ``"move down"``, ``"done"`` (procedure over) or ``""`` (no trial).
    time_left : float
        Time left in the current phase (s).
    trial_id : str
        Identifier of the trial, ``""`` outside a trial.
    """

    seq: int
    t: float
    x: float
    y: float
    targets: tuple[tuple[float, float], tuple[float, float]]
    target_diameter: float
    inside: int
    current_target: int
    timer_running: bool
    timer_s: float
    instruction: str
    time_left: float
    trial_id: str

    def to_dict(self) -> dict[str, Any]:
        """The frame as plain JSON-able values."""
        d = asdict(self)
        d["targets"] = [list(c) for c in self.targets]
        return d

    def to_json(self) -> str:
        """The frame as one line of JSON (what the server sends)."""
        return json.dumps(self.to_dict(), separators=(",", ":"), allow_nan=False)


def inside_target(x: float, y: float, centres: Sequence[tuple[float, float]], diameter: float) -> int:
    """Index of the circle (centre, diameter) containing the point (x, y), -1 for none."""
    for i, (cx, cy) in enumerate(centres):
        if (x - cx) ** 2 + (y - cy) ** 2 < (0.5 * diameter) ** 2:
            return i
    return -1


@dataclass(frozen=True)
class Trial:
    """A trial on a run's time line.

    Parameters
    ----------
    start : float
        Run time (s) at which the trial starts (its ``t = 0``).
    procedure : TrialProcedure
        Phases, target distance and diameter.
    x_lower : float
        x of the lower target's centre (m).
    trial_id : str
        Identifier shown with the frames.
    y : float
        y of both target centres (m).
    end : float or None
        Run time at which the trial is ended (the timer resets); default ``start + duration``.
    """

    start: float
    procedure: TrialProcedure
    x_lower: float
    trial_id: str
    y: float = 0.0
    end: float | None = None

    @property
    def stop(self) -> float:
        """Run time at which the timer resets."""
        return self.start + self.procedure.duration if self.end is None else self.end


class TrialClock:
    """Turns (run time, handle position) into frames, given the trial in progress (thread-safe).

    Parameters
    ----------
    procedure : TrialProcedure, optional
        Defines the targets shown between trials (default: the paper's).
    x_lower : float
        x of the lower target between trials (m).
    y : float
        y of the targets between trials (m).
    """

    def __init__(
        self, procedure: TrialProcedure | None = None, x_lower: float = DEFAULT_X_LOWER, y: float = 0.0
    ) -> None:
        self._lock = threading.Lock()
        self._idle = Trial(0.0, procedure or TrialProcedure(), float(x_lower), "", float(y))
        self._trial: Trial | None = None

    def begin(self, trial: Trial) -> None:
        """Start showing ``trial`` (its targets stay on screen after it ends)."""
        with self._lock:
            self._trial = trial
            self._idle = Trial(0.0, trial.procedure, trial.x_lower, "", trial.y)

    def end(self) -> None:
        """End the trial in progress: the timer stops and resets to 0."""
        with self._lock:
            self._trial = None

    @property
    def trial(self) -> Trial | None:
        """The trial in progress, if any."""
        return self._trial

    def frame(self, t: float, x: float, y: float) -> Frame:
        """The frame at run time ``t`` with the handle at (x, y) m (``seq`` 0: the hub numbers it)."""
        with self._lock:
            trial, idle = self._trial, self._idle
        active = trial is not None and trial.start <= t < trial.stop
        shown = trial if active else idle
        proc = shown.procedure
        centres = ((shown.x_lower, shown.y), (shown.x_lower + proc.distance, shown.y))
        if active:
            tau = t - shown.start
            instruction, left = proc.instruction(tau)
            running = tau < proc.duration
            timer = min(tau, proc.duration)
            current = int(proc.target_index(np.asarray(tau))) if running else -1
        else:
            instruction, left, running, timer, current = "", 0.0, False, 0.0, -1
        return Frame(
            seq=0,
            t=float(t),
            x=float(x),
            y=float(y),
            targets=centres,
            target_diameter=float(proc.target_diameter),
            inside=inside_target(x, y, centres, proc.target_diameter),
            current_target=current,
            timer_running=bool(running),
            timer_s=float(timer),
            instruction=instruction,
            time_left=float(left),
            trial_id=shown.trial_id if active else "",
        )


class FrameHub:
    """The latest frame, shared between one feed (writer) and the display's clients (readers)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._seq = 0
        self.published_unix = 0.0

    def publish(self, frame: Frame) -> Frame:
        """Store ``frame`` as the latest (numbered with the next sequence number) and wake the readers."""
        with self._cond:
            self._seq += 1
            frame = Frame(**{**frame.__dict__, "seq": self._seq})
            self._frame = frame
            self.published_unix = time.time()
            self._cond.notify_all()
        return frame

    def latest(self) -> Frame | None:
        """The latest frame (None before the first)."""
        with self._cond:
            return self._frame

    def wait_newer(self, seq: int, timeout: float) -> Frame | None:
        """The latest frame if its number is above ``seq``, waiting up to ``timeout`` s; else None."""
        with self._cond:
            self._cond.wait_for(lambda: self._frame is not None and self._frame.seq > seq, timeout)
            f = self._frame
        return f if f is not None and f.seq > seq else None


class _ThreadFeed:
    """A feed thread publishing frames to a hub at ``rate`` Hz until stopped."""

    def __init__(self, hub: FrameHub, rate: float, clock: TrialClock | None) -> None:
        if not (isinstance(rate, (int, float)) and 1.0 <= rate <= 1000.0):
            raise ValueError(f"feed rate must be in [1, 1000] Hz, got {rate!r}")
        self.hub = hub
        self.rate = float(rate)
        self.clock = clock or TrialClock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.published = 0
        self.error: BaseException | None = None

    def _step(self) -> bool:  # publish one frame if there is news; False when the source is finished
        raise NotImplementedError

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_t = time.monotonic()
        try:
            while not self._stop.is_set():
                if not self._step():
                    break
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -period:  # fell behind (a loaded machine): do not burst to catch up
                    next_t = time.monotonic()
                self._stop.wait(max(0.0, delay))
        except Exception as exc:  # noqa: BLE001 - a display fault must never reach the run; keep it for the owner
            self.error = exc

    def start(self) -> _ThreadFeed:
        """Start the feed thread (daemon: it never keeps the process alive)."""
        if self._thread is not None:
            raise RuntimeError(f"{type(self).__name__} already started")
        self._thread = threading.Thread(target=self._run, name=f"shad-{type(self).__name__}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the feed thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        """The thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> _ThreadFeed:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def _forward_kinematics(q: np.ndarray) -> np.ndarray:
    from shad_blocks.shad.kinematics import forward_kinematics

    return forward_kinematics(q)


class TelemetryFeed(_ThreadFeed):
    """Frames from a live run's telemetry ring buffer, polled by a thread at ``rate`` Hz.

    Each poll reads ``head``, copies the latest committed row, and reads
    ``head`` again: if the loop may have overwritten that slot meanwhile (it
    went round the ring), the copy is dropped and the next poll tries again.
    The loop is never locked or slowed.

    Parameters
    ----------
    hub : FrameHub
        Where frames go.
    writer : TelemetryWriter, optional
        The run's writer (``LiveRun(...).writer``); or :meth:`attach` one later.
    position : str
        Column of the handle position (3,) in m. ``"auto"``: ``backend.x_handle``
        (the emulator's plant) if logged, else ``diagram.x`` (a controller that
        exports its forward kinematics), else the forward kinematics of
        ``th_i + q_enc`` (the measured joints), computed here, outside the loop.
    th_i : array_like, shape (4,)
        Joint positions at zero encoder reading (for the ``q_enc`` fallback).
    rate : float
        Polls per second (>= 60 so the display gets >= 30 new frames/s).
    clock : TrialClock, optional
        The trial clock (one is made if omitted).
    """

    def __init__(
        self,
        hub: FrameHub,
        writer: Any = None,
        position: str = "auto",
        th_i: Any = None,
        rate: float = 100.0,
        clock: TrialClock | None = None,
    ) -> None:
        super().__init__(hub, rate, clock)
        from shad_blocks.shad import params as P

        self.position = position
        self.th_i = np.asarray(P.TH_I if th_i is None else th_i, dtype=float)
        self.writer: Any = None
        self.torn_reads = 0
        self._last_head = 0
        if writer is not None:
            self.attach(writer)

    def attach(self, writer: Any) -> TelemetryFeed:
        """Read from ``writer`` (a :class:`shad_hw.telemetry.TelemetryWriter`); checks the columns."""
        cols = writer.by_name
        if "tick" not in cols:
            raise ValueError("telemetry has no 'tick' column: not a live run's log")
        if self.position == "auto":
            found = next((n for n in ("backend.x_handle", "diagram.x") if n in cols), None)
            source = found or "q_enc"
        else:
            source = self.position
        if source not in cols:
            raise ValueError(f"TelemetryFeed position column {source!r} is not logged (columns: {sorted(cols)})")
        need = 4 if source == "q_enc" else 3
        if cols[source].size != need:
            raise ValueError(
                f"TelemetryFeed position column {source!r} has {cols[source].size} values, expected {need}"
            )
        self.source = source
        self._pos = slice(cols[source].offset, cols[source].offset + need)
        self._tick = cols["tick"].offset
        self._dt = _writer_dt(writer)
        self._last_head = 0
        self.writer = writer
        return self

    def begin_trial(
        self, procedure: TrialProcedure, start_tick: int, x_lower: float, trial_id: str, y: float = 0.0
    ) -> None:
        """A trial starts at loop tick ``start_tick`` (lower target centre ``x_lower`` m): the timer runs."""
        # no fixed end: after the procedure the timer shows its full time until end_trial() resets it
        dt = self._dt if self.writer is not None else 1e-3
        self.clock.begin(Trial(start_tick * dt, procedure, float(x_lower), str(trial_id), float(y), end=float("inf")))

    def end_trial(self) -> None:
        """The trial is over: the timer stops and resets."""
        self.clock.end()

    def read_latest(self) -> tuple[int, np.ndarray] | None:
        """(head, copy of the latest committed row), or None if nothing new or the read was torn."""
        wr = self.writer
        if wr is None:
            return None
        head = wr.head
        if head == 0 or head == self._last_head:
            return None
        cap = wr.capacity
        row = wr.ring[(head - 1) % cap].copy()
        # the loop rewrites slot (head-1) % cap only once it has committed cap-1 more rows
        if wr.head - head >= cap - 1:
            self.torn_reads += 1
            return None
        self._last_head = head
        return head, row

    def position_of(self, row: np.ndarray) -> tuple[float, float]:
        """Handle (x, y) in m from one telemetry row."""
        p = row[self._pos]
        if self.source == "q_enc":
            p = _forward_kinematics(self.th_i + p)
        return float(p[0]), float(p[1])

    def _step(self) -> bool:
        got = self.read_latest()
        if got is not None:
            _, row = got
            x, y = self.position_of(row)
            self.hub.publish(self.clock.frame(row[self._tick] * self._dt, x, y))
            self.published += 1
        return True


def _writer_dt(writer: Any) -> float:
    """The tick period of a telemetry writer, from its log header (the writer keeps no ``dt`` attribute)."""
    if hasattr(writer, "dt"):
        return float(writer.dt)
    with open(writer.path, "rb") as f:
        head = f.read(12)
        (n,) = struct.unpack("<I", head[8:12])
        return float(json.loads(f.read(n).decode())["dt"])


def trials_from_meta(meta: Mapping[str, Any]) -> list[Trial]:
    """Trials recorded in a log header: ``meta["trial"] = {"id", "start_tick", "x_lower", "y", "procedure"}``.

    ``procedure`` holds :class:`TrialProcedure`'s fields (missing ones take
    the paper's values). A header without ``trial`` gives no trials.

    Parameters
    ----------
    meta : mapping
        The log header (``Results.meta`` of a telemetry log): its ``trial``
        record (``x_lower`` in m is required; ``start_tick`` defaults to 0,
        ``id`` to ``""``, ``y`` to 0 m) and its ``dt`` (s, default 0.001),
        which turns ``start_tick`` into the trial's start time.

    Returns
    -------
    list of Trial
        No trial, or the one trial the header records.

    Raises
    ------
    ValueError
        ``trial`` is not a mapping, or is malformed (no ``x_lower``, a
        value that is not a number, an unknown procedure field).
    """
    rec = meta.get("trial")
    if not rec:
        return []
    if not isinstance(rec, Mapping):
        raise ValueError(f"log header field 'trial' must be an object, got {type(rec).__name__}")
    try:
        proc = TrialProcedure(**dict(rec.get("procedure") or {}))
        dt = float(meta.get("dt", 1e-3))
        return [
            Trial(
                float(rec.get("start_tick", 0)) * dt,
                proc,
                float(rec["x_lower"]),
                str(rec.get("id", "")),
                float(rec.get("y", 0.0)),
            )
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"log header field 'trial' is malformed ({exc}): {dict(rec)!r}") from exc


def _positions(res: Any, position: str | None) -> np.ndarray:
    """Handle positions (T, 3) m of a Results (a live log or a simulation)."""
    names = res.names
    if position is None:
        for cand in ("robot.x_handle", "backend.x_handle", "diagram.x", "x_handle"):
            if cand in names:
                position = cand
                break
        else:
            if "q_enc" not in names:
                raise ValueError(f"no handle position in the results (logged: {names}); pass position=")
            from shad_blocks.shad import params as P

            return _forward_kinematics(np.asarray(P.TH_I) + np.asarray(res["q_enc"]))
    if position not in names:
        raise ValueError(f"position signal {position!r} is not in the results (logged: {names})")
    p = np.asarray(res[position], dtype=float)
    if res.batched:
        if p.shape[0] != 1:
            raise ValueError(f"results are batched ({p.shape[0]} members): replay one member, e.g. res.member(0)")
        p = p[0]
    if p.ndim != 2 or p.shape[1] < 2:
        raise ValueError(f"position signal {position!r} has shape {p.shape}, expected (T, 3)")
    return p


class ReplayFeed(_ThreadFeed):
    """Replays a finished run (folder or ``Results``) at real time times ``speed``.

    The frame at replay time ``t`` shows the last sample at or before ``t``
    (sample and hold, so every shown position is a logged one).

    Parameters
    ----------
    hub : FrameHub
        Where frames go.
    source : str, Path or Results
        A live run folder (or its ``telemetry.shlog``), read with
        :func:`shad_hw.telemetry.read_log`, or simulation results.
    trials : sequence of Trial, optional
        The trials on the run's time line; default: those in the log header
        (:func:`trials_from_meta`), else none.
    position : str, optional
        The handle position signal (default: found by name, see :func:`_positions`).
    speed : float
        Replay speed factor (1 = real time).
    rate : float
        Frames per second published.
    clock : TrialClock, optional
        The trial clock.
    """

    def __init__(
        self,
        hub: FrameHub,
        source: Any,
        trials: Sequence[Trial] | None = None,
        position: str | None = None,
        speed: float = 1.0,
        rate: float = 100.0,
        clock: TrialClock | None = None,
    ) -> None:
        super().__init__(hub, rate, clock)
        if not (isinstance(speed, (int, float)) and speed > 0):
            raise ValueError(f"replay speed must be a positive number, got {speed!r}")
        if isinstance(source, (str, os.PathLike)):
            from shad_hw.telemetry import read_log

            path = Path(source)
            if not path.exists():
                raise ValueError(f"replay source {str(path)!r} does not exist")
            res = read_log(path)
        else:
            res = source
        p = _positions(res, position)
        self.t = np.asarray(res.t, dtype=float)
        if len(self.t) == 0:
            raise ValueError("replay source has no samples")
        self.xy = p[:, :2].copy()
        self.trials = list(trials_from_meta(res.meta) if trials is None else trials)
        self.speed = float(speed)
        self.finished = threading.Event()
        self._t0_wall = 0.0
        idle = self.trials[0] if self.trials else None
        if idle is not None:
            self.clock = clock or TrialClock(idle.procedure, idle.x_lower, idle.y)

    @property
    def duration(self) -> float:
        """Run time covered by the source (s)."""
        return float(self.t[-1] - self.t[0])

    def sample_index(self, t: float) -> int:
        """Index of the last sample at or before run time ``t``."""
        return max(0, int(np.searchsorted(self.t, t, side="right")) - 1)

    def trial_at(self, t: float) -> Trial | None:
        """The trial of the time line in progress at run time ``t``, if any."""
        return next((tr for tr in self.trials if tr.start <= t < tr.stop), None)

    def frame_at(self, t: float) -> Frame:
        """The frame at run time ``t`` (begins and ends the trials of the time line on the clock)."""
        tr = self.trial_at(t)
        if tr is None:
            self.clock.end()
        elif self.clock.trial is not tr:
            self.clock.begin(tr)
        i = self.sample_index(t)
        return self.clock.frame(t, self.xy[i, 0], self.xy[i, 1])

    def rewind(self) -> None:
        """Back to the start of the time line."""
        self.clock.end()

    def start(self) -> ReplayFeed:
        self._t0_wall = time.monotonic()
        self.rewind()
        super().start()
        return self

    def _step(self) -> bool:
        t = self.t[0] + (time.monotonic() - self._t0_wall) * self.speed
        done = t > self.t[-1]
        self.hub.publish(self.frame_at(min(t, self.t[-1]) if not done else self.t[-1] + 1e-9))
        self.published += 1
        if done:
            self.clock.end()
            self.hub.publish(self.clock.frame(self.t[-1], *self.xy[-1]))
            self.finished.set()
            return False
        return True


def simulate_trial(
    procedure: TrialProcedure | None = None,
    M: float = 100.0,
    B: float = 100.0,
    subject: int = 1,
    population_seed: int | None = None,
    mode: str = "interpreted",
    *,
    loop: Callable[..., Any],
    **operator: Any,
) -> Any:
    """One simulated operator's trial of the admittance study (the full loop), as ``Results``.

    Parameters
    ----------
    procedure : TrialProcedure, optional
        The trial (the paper's by default).
    M, B : float
        Admittance term (kg, N s/m).
    subject : int
        Which subject of the seeded population (1-based).
    population_seed : int, optional
        Seed of the population (the study's by default).
    mode : str
        Simulation mode (``"interpreted"``, ``"compiled"``, ``"auto"``).
    loop : callable
        ``loop(robot, M=..., B=..., th_i=..., operator=...) -> Diagram``: the closed
        admittance loop (:func:`shad_diagrams.factories.admittance_loop`).
    **operator
        Overrides of the subject's parameters (e.g. ``move_time=1.5`` for a short procedure).

    Returns
    -------
    Results
        ``robot.x_handle`` (T, 3) m and ``operator.x_target`` (T,) m, t = 0 at the trial's start.
    """
    from shad_blocks.shad import params as P
    from shad_blocks.shad.human import POPULATION_SEED, SimulatedOperator, operator_population
    from shad_blocks.shad.robot import simulated_robot

    procedure = procedure or TrialProcedure()
    pop = operator_population(max(10, subject), POPULATION_SEED if population_seed is None else population_seed)
    if not 1 <= subject <= len(pop["seed"]):
        raise ValueError(f"subject must be >= 1, got {subject!r}")
    params = {k: float(v[subject - 1]) for k, v in pop.items()}
    params["move_time"] = min(params["move_time"], procedure.move)
    params.update(operator)
    x0 = _forward_kinematics(np.asarray(P.TH_I, dtype=float))
    op = SimulatedOperator(B_felt=B, M_felt=M, x_lower=float(x0[0]), procedure=procedure, **params)
    robot = simulated_robot(th_i=P.TH_I, plant="drive", command_noise={"seed": subject}, sensor={"seed": subject + 100})
    d = loop(robot, M=M, B=B, th_i=P.TH_I, operator=op)
    res = d.simulate(procedure.duration, log=["robot.x_handle", "operator.x_target"], mode=mode)
    res.meta["x_lower"] = float(x0[0])
    res.meta["y"] = float(x0[1])
    return res


class _Concatenated:
    """Several results on one time line (what ReplayFeed needs: t, names, [], batched, meta)."""

    def __init__(self, t: np.ndarray, x: np.ndarray) -> None:
        self.t, self._x, self.batched, self.meta, self.names = t, x, False, {}, ["x_handle"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self._x


class SimulatedTrialFeed(ReplayFeed):
    """A simulated operator's trials, simulated first (fast) and replayed at real time.

    Parameters
    ----------
    hub : FrameHub
        Where frames go.
    n_trials : int
        Trials in a row (subjects ``subject, subject + 1, ...``), with ``rest`` s between them.
    procedure : TrialProcedure, optional
        The trial (the paper's 24 s procedure by default).
    M, B : float
        Admittance term (kg, N s/m).
    subject : int
        First subject of the seeded population.
    rest : float
        Rest between trials (s): the timer is reset and stopped.
    lead_in : float
        Time before the first trial (s), handle at rest on the lower target.
    speed : float
        Replay speed factor.
    rate : float
        Frames per second published.
    mode : str
        Simulation mode (``"auto"``: compiled C when a compiler is there, else interpreted).
    loop : callable
        ``loop(robot, M=..., B=..., th_i=..., operator=...) -> Diagram``: the closed
        admittance loop (:func:`shad_diagrams.factories.admittance_loop`).
    **operator
        Overrides of the subjects' parameters.
    """

    def __init__(
        self,
        hub: FrameHub,
        n_trials: int = 1,
        procedure: TrialProcedure | None = None,
        M: float = 100.0,
        B: float = 100.0,
        subject: int = 1,
        rest: float = 2.0,
        lead_in: float = 1.0,
        speed: float = 1.0,
        rate: float = 100.0,
        mode: str = "auto",
        *,
        loop: Callable[..., Any],
        **operator: Any,
    ) -> None:
        if not (isinstance(n_trials, int) and n_trials >= 1):
            raise ValueError(f"n_trials must be a positive integer, got {n_trials!r}")
        if rest < 0 or lead_in < 0:
            raise ValueError(f"rest and lead_in must be >= 0 s, got {rest!r}, {lead_in!r}")
        procedure = procedure or TrialProcedure()
        times, xs, trials = [], [], []
        t_next = 0.0
        for i in range(n_trials):
            res = simulate_trial(procedure, M, B, subject + i, mode=mode, loop=loop, **operator)
            x = np.asarray(res["robot.x_handle"], dtype=float)
            if i == 0 and lead_in > 0:  # at rest on the lower target before the first trial
                times.append(np.array([0.0]))
                xs.append(x[:1])
                t_next = lead_in
            trials.append(Trial(t_next, procedure, res.meta["x_lower"], f"sim-{i + 1}", res.meta["y"]))
            times.append(t_next + np.asarray(res.t))
            xs.append(x)
            t_next = float(times[-1][-1]) + rest
        if rest > 0:  # the handle stays where the last trial left it
            times.append(np.array([t_next]))
            xs.append(xs[-1][-1:])
        self.results = _Concatenated(np.concatenate(times), np.concatenate(xs))
        super().__init__(hub, self.results, trials=trials, position="x_handle", speed=speed, rate=rate)
        self.procedure = procedure
