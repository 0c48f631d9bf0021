"""The real-time runner: a controller diagram against a backend at 1 kHz.

Each tick ``k``: read the device (the inputs ``u[k]``), check them, advance
the diagram one tick with them held (outputs at ``k``, then the state
update), check the command, send it (or the supervisor's stop ramp) with
the drive enable, record the tick. See :func:`run_live`.

Pacing: a backend with a hardware clock (the Quanser reader task, the fake
card) paces the loop through its blocking ``read``; otherwise the runner
waits for absolute deadlines ``t0 + k dt`` (sleep, then spin the last
200 us). Ticks are never skipped: a late tick runs late, so the diagram's
time base stays ``k dt``; lateness, compute time and overruns are recorded
(``timing.json``) and the supervisor stops the run when overruns pile up.
If the hardware clock fails mid-run (e.g. a buffer overflow), the stop
sequence is paced by software deadlines.

Output folder::

    telemetry.shlog   every tick (see shad_hw.telemetry; read_log() -> Results)
    events.jsonl      start, trips, stop
    timing.json       lateness / compute percentiles, overruns, misses
    run.json          how the run stopped
"""

from __future__ import annotations

import json
import signal
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shad_blocks.core import CompiledDiagram, Diagram, ExecutorUnavailable, WiringError
from shad_blocks.core.results import Results

from .device import Backend, BackendError, Sample
from .realtime import RealtimeOptions, RealtimeSession, summarise_timing, wait_until
from .safety import SafetyConfig, State, Supervisor, Trigger
from .stepper import TickStepper
from .telemetry import Column, TelemetryWriter, read_log

__all__ = ["LiveResult", "LiveRun", "run_live"]

SAMPLE_FIELDS: dict[str, tuple[int, ...]] = {"q_enc": (4,), "f_meas": (3,), "f_saturated": (3,)}


@dataclass
class LiveResult:
    """How a live run ended.

    Attributes
    ----------
    trigger : Trigger
        ``Trigger.END`` for a normal end, otherwise the safety trigger.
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
        Telemetry rows lost because the log writer fell behind (the ring
        buffer was full; the loop ran on).
    realtime : dict
        What the real-time setup achieved (the ``report`` of
        :class:`~shad_hw.realtime.RealtimeSession`).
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

    @property
    def normal(self) -> bool:
        """True when the run reached its duration without a safety trigger."""
        return self.trigger == Trigger.END

    def results(self) -> Results:
        """The telemetry log as :class:`shad_blocks.core.results.Results`."""
        return read_log(self.out_dir)

    def message(self) -> str:
        """One paragraph for a person: how it stopped and whether the outputs reached the safe state."""
        dt = self.timing.get("dt_s", 1e-3)
        if self.normal:
            head = f"normal end after {self.trip_tick} ticks ({self.trip_tick * dt:.3f} s)"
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
        return f"stopped: {head}{tail}{extra}; {safe}.{timing}"


class SteppingWarning(UserWarning):
    """A live run steps its diagram with the Python stepper because the C stepper cannot run it."""


def make_stepper(
    diagram: Diagram | CompiledDiagram, params: Mapping[str, Any] | None, watch: Sequence[str], executor: str = "auto"
) -> tuple[Any, str]:
    """The stepper of a live run and why it was chosen (see ``LiveRun(executor=...)``).

    Parameters
    ----------
    diagram : Diagram or CompiledDiagram
        The controller.
    params : mapping, optional
        Parameter overrides.
    watch : sequence of str
        Signals to keep current (the logged ones).
    executor : {"auto", "c", "python"}
        ``"auto"``: C where it can run, else Python with a :class:`SteppingWarning`.

    Returns
    -------
    tuple
        ``(stepper, reason)``.
    """
    if executor not in ("auto", "c", "python"):
        raise ValueError(f"executor must be 'auto', 'c' or 'python', got {executor!r}")
    cd = diagram if isinstance(diagram, CompiledDiagram) else diagram.compile()
    if executor == "python":
        return TickStepper(cd, params, watch=watch), "executor='python' asked for"
    try:
        return cd.stepper(params, watch=watch, executor="c"), "the generated C (every block has a C emitter)"
    except ExecutorUnavailable as exc:
        if executor == "c":
            raise
        why = f"the C stepper cannot run this diagram: {exc}"
        warnings.warn(f"live run of {cd.diagram.name!r}: running the Python stepper ({why})", SteppingWarning, 2)
        return TickStepper(cd, params, watch=watch), why


class LiveRun:
    """One live run (built by :func:`run_live`; exposed for tests that inject faults through ``on_tick``).

    Constructing it checks the wiring and writes the log header; :meth:`run`
    runs the loop.

    Parameters
    ----------
    diagram : Diagram, CompiledDiagram or callable
        The controller (or a factory returning it, called once). Its
        exported inputs are taken from the backend's samples by name and
        must have the shapes the backend provides; it must export ``w_cmd``
        (4,); an exported ``D`` feeds the clearance trigger.
    backend : Backend
        Where the samples come from and the commands go; its sample period
        must equal the diagram's ``dt``.
    duration : float
        Seconds of normal operation (> 0); then the normal stop sequence runs.
    out_dir : str or Path
        Folder for the telemetry log, events, timing and run summaries
        (created if missing).
    params : mapping, optional
        Parameter overrides of the diagram (``"block.param": value``).
    safety : SafetyConfig, optional
        Limits and stop timing (default: ``SafetyConfig()``).
    realtime : RealtimeOptions, optional
        Real-time setup of the loop thread (default: ``RealtimeOptions()``).
    log : sequence of str, optional
        Diagram signals to log (default: its exported outputs other than ``w_cmd``).
    on_tick : callable, optional
        ``on_tick(k, run)`` at the start of every tick ``k`` (fault injection in tests).
    flush_interval : float
        Seconds between log writes, in (0, 0.1].
    handle_signals : bool
        Turn SIGINT/SIGTERM into a safety stop (only when run in the main thread).
    meta : mapping, optional
        Extra fields for the log header.
    executor : {"auto", "c", "python"}
        What steps the diagram: ``"auto"`` (default) the generated C (one call per tick that releases
        the GIL, see :class:`shad_blocks.cgen.stepper.CStepper`) when every block has a C emitter and a
        C compiler is found, else the Python stepper with a :class:`SteppingWarning` saying why;
        ``"c"`` or ``"python"`` force one. The log header records which ran (``stepper``).

    Raises
    ------
    ValueError
        ``duration`` is not a positive number, the diagram's step differs
        from the backend's sample period, or ``flush_interval`` is out of range.
    WiringError
        The diagram exports no ``w_cmd`` of shape (4,), or has an input the
        backend does not provide (or of another shape).
    """

    def __init__(
        self,
        diagram: Diagram | CompiledDiagram | Callable[[], Diagram],
        backend: Backend,
        duration: float,
        out_dir: str | Path,
        *,
        params: Mapping[str, Any] | None = None,
        safety: SafetyConfig | None = None,
        realtime: RealtimeOptions | None = None,
        log: Sequence[str] | None = None,
        on_tick: Callable[[int, LiveRun], None] | None = None,
        flush_interval: float = 0.05,
        handle_signals: bool = True,
        meta: Mapping[str, Any] | None = None,
        executor: str = "auto",
    ) -> None:
        if callable(diagram) and not isinstance(diagram, (Diagram, CompiledDiagram)):
            diagram = diagram()
        if not (isinstance(duration, (int, float)) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        self.backend = backend
        self.stepper, self.stepper_reason = make_stepper(diagram, params, list(log or ()), executor)
        cd = self.stepper.cd
        self.dt = cd.dt
        if abs(self.dt - backend.dt) > 1e-12:
            raise ValueError(f"diagram step {self.dt} s differs from the backend's sample period {backend.dt} s")
        outs = self.stepper.output_names()
        if "w_cmd" not in outs:
            raise WiringError(
                f"diagram {cd.diagram.name!r} exports no 'w_cmd' output (it exports {outs}); "
                "a live controller must export its joint speed commands as 'w_cmd'"
            )
        self.j_w = self.stepper.signal_index("w_cmd")
        if cd.signals[self.j_w].shape != (4,):
            raise WiringError(f"'w_cmd' has shape {cd.signals[self.j_w].shape}, expected (4,)")
        self.j_D = self.stepper.signal_index("D") if "D" in outs else None
        fields = dict(SAMPLE_FIELDS)
        fields.update(getattr(backend, "extra_fields", {}))
        for name in self.stepper.inputs:
            if name not in fields:
                raise WiringError(
                    f"diagram input {name!r} has no source in backend {backend.name!r} (it provides {sorted(fields)})"
                )
            if fields[name] != self.stepper.shapes[name]:
                raise WiringError(
                    f"diagram input {name!r} has shape {self.stepper.shapes[name]}, the backend provides {fields[name]}"
                )
        self.duration = float(duration)
        self.n_ticks = round(self.duration / self.dt)
        self.out_dir = Path(out_dir)
        self.sup = Supervisor(safety, self.dt)
        self.rt = RealtimeSession(realtime or RealtimeOptions())
        self.on_tick = on_tick
        self.handle_signals = handle_signals
        self._signal: int | None = None
        self.log_names = list(log) if log is not None else [n for n in outs if n != "w_cmd"]
        self.log_idx = [self.stepper.signal_index(n) for n in self.log_names]
        cols = [
            Column("tick"),
            Column("late_us", unit="us"),
            Column("compute_us", unit="us"),
            Column("overrun"),
            Column("state"),
            Column("trigger"),
            Column("enable"),
            Column("w_cmd", (4,), "m/s,rad/s"),
            Column("w_out", (4,), "m/s,rad/s"),
            Column("q_enc", (4,), "m,rad"),
            Column("f_meas", (3,), "N"),
            Column("f_saturated", (3,)),
            Column("stale"),
            Column("seq"),
            Column("ee_speed_meas", unit="m/s"),
            Column("ee_speed_cmd", unit="m/s"),
        ]
        cols += [Column(f"backend.{n}", s) for n, s in backend.telemetry_channels.items()]
        cols += [
            Column(f"diagram.{n}", cd.signals[j].shape, cd.signals[j].unit)
            for n, j in zip(self.log_names, self.log_idx)
        ]
        self.meta = {
            "diagram": cd.diagram.name,
            "backend": backend.name,
            "stepper": getattr(self.stepper, "executor", "python"),
            "stepper_reason": self.stepper_reason,
            "duration_s": self.duration,
            "params": {k: repr(v) for k, v in (params or {}).items()},
            "safety": {k: repr(v) for k, v in asdict(self.sup.cfg).items()},
            "ramp_ticks": self.sup.ramp_ticks,
            "hold_ticks": self.sup.hold_ticks,
            "post_ticks": self.sup.post_ticks,
            **dict(meta or {}),
        }
        self.writer = TelemetryWriter(self.out_dir, cols, self.dt, self.meta, flush_interval=flush_interval)
        self.k = 0

    # -- helpers ----------------------------------------------------------------------------------
    def _inputs(self, s: Sample, last: list[np.ndarray] | None) -> list[np.ndarray]:
        vals = []
        for i, name in enumerate(self.stepper.inputs):
            v = s.extra[name] if name in s.extra else getattr(s, name)
            v = np.asarray(v, dtype=float)
            if last is not None and not np.all(np.isfinite(v)):
                v = last[i]  # never feed NaN into the diagram: hold the last good value
            vals.append(v)
        return vals

    def set_params(self, values: Mapping[str, Any]) -> None:
        """Change tunable parameters of the controller between ticks (from ``on_tick`` or the backend's read).

        The stepper recomputes the constants derived from them once; a structural parameter or a
        refused value raises :class:`~shad_blocks.core.errors.ParameterError` and changes nothing.

        Parameters
        ----------
        values : mapping
            ``{"block path.parameter": value}``.
        """
        self.stepper.set_params(values)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._signal = signum

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> LiveResult:
        """Run until the stop sequence after the duration (or a trigger) has finished."""
        be, sup, st, wr = self.backend, self.sup, self.stepper, self.writer
        P = round(self.dt * 1e9)
        cap = self.n_ticks + sup.ramp_ticks + sup.hold_ticks + sup.post_ticks + 16
        late = np.zeros(cap, dtype=np.int64)
        comp = np.zeros(cap, dtype=np.int64)
        over = np.zeros(cap, dtype=bool)
        st.warm_up()
        sl = {c.name: slice(c.offset, c.offset + c.size) for c in wr.columns}
        fixed = ["tick", "late_us", "compute_us", "overrun", "state", "trigger", "enable"]
        assert [wr.by_name[n].offset for n in fixed] == list(range(7))
        row = wr.row
        sl_w, sl_wo, sl_q, sl_f, sl_fs = sl["w_cmd"], sl["w_out"], sl["q_enc"], sl["f_meas"], sl["f_saturated"]
        i_stale, i_seq = wr.by_name["stale"].offset, wr.by_name["seq"].offset
        i_vm, i_vc = wr.by_name["ee_speed_meas"].offset, wr.by_name["ee_speed_cmd"].offset
        sl_be = {n: sl[f"backend.{n}"] for n in be.telemetry_channels}
        sl_sig = [(sl[f"diagram.{n}"], j) for n, j in zip(self.log_names, self.log_idx)]
        wr.event("start", diagram=self.meta["diagram"], backend=be.name, duration_s=self.duration)
        opened = False
        k = 0
        outputs_safe: bool | None = None
        old_handlers: dict[int, Any] = {}
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old_handlers[sig] = signal.signal(sig, self._on_signal)
        try:
            be.open()
            opened = True
            wr.start()  # before the real-time switch: the writer thread keeps the normal policy
            self.rt.apply()
            wr.event("realtime", **self.rt.report)
            spin = round(self.rt.options.spin_us * 1e3)
            hw = be.hardware_clock
            now = be.now_ns if hw else time.perf_counter_ns
            be.start()
            t0 = time.perf_counter_ns() + 2_000_000
            last_sample: Sample | None = None
            last_vals: list[np.ndarray] | None = None
            w = np.zeros(4)
            diagram_ok = True
            read_ok = True
            while True:
                self.k = k
                if self.on_tick is not None:
                    self.on_tick(k, self)
                # 1. the sample of tick k (the hardware clock, or our own deadline)
                sample: Sample | None = None
                if hw and read_ok:
                    try:
                        sample = be.read()
                    except BackendError as exc:
                        read_ok = False
                        sup.trip(k, Trigger.IO_ERROR, str(exc))
                        wr.event("io_error", tick=k, error=str(exc))
                        hw, now = False, time.perf_counter_ns
                        t0 = time.perf_counter_ns() - k * P
                    t_start = now()
                    if k == 0 and sample is not None:
                        t0 = t_start
                else:
                    wait_until(t0 + k * P, spin)
                    t_start = now()
                    if read_ok:
                        try:
                            sample = be.read()
                        except BackendError as exc:
                            read_ok = False
                            sup.trip(k, Trigger.IO_ERROR, str(exc))
                            wr.event("io_error", tick=k, error=str(exc))
                deadline = t0 + k * P
                late[k] = max(0, t_start - deadline)
                c_start = time.perf_counter_ns()
                if sample is None:
                    sample = last_sample if last_sample is not None else Sample(np.zeros(4), np.zeros(3))
                    sample = Sample(sample.q_enc, sample.f_meas, sample.f_saturated, True, sample.seq, sample.extra)
                else:
                    sup.check_sample(
                        k, sample.q_enc, sample.f_meas, sample.f_saturated, sample.stale, sample.extra.get("limit")
                    )
                # 2. the diagram
                vals = self._inputs(sample, last_vals)
                if diagram_ok:
                    try:
                        st.step(vals)
                        w = st.signal(self.j_w).copy()
                    except Exception as exc:  # noqa: BLE001 - any failure of the diagram stops the robot
                        diagram_ok = False
                        sup.trip(k, Trigger.EXCEPTION, f"{type(exc).__name__}: {exc}")
                if all(np.isfinite(v).all() for v in vals):
                    last_vals = vals
                last_sample = sample
                if diagram_ok and sup.running:
                    D = st.signal(self.j_D) if self.j_D is not None else None
                    sup.check_command(k, w, D)
                if k > 0:
                    sup.note_overrun(k, bool(over[k - 1]))  # the previous tick's overrun acts from this tick
                if self._signal is not None:
                    sig = self._signal
                    sup.trip(
                        k,
                        Trigger.SIGINT if sig == signal.SIGINT else Trigger.SIGTERM,
                        f"received {signal.Signals(sig).name}",
                    )
                if k >= self.n_ticks and sup.running:
                    sup.trip(k, Trigger.END, f"duration {self.duration:g} s reached")
                # 3. the output
                state_before = sup.state
                w_out, enable = sup.output(k, w)
                try:
                    be.write(w_out, enable)
                except BackendError as exc:
                    sup.trip(k, Trigger.IO_ERROR, str(exc))
                    wr.event("io_error", tick=k, error=str(exc))
                t_end = now()
                comp[k] = time.perf_counter_ns() - c_start
                over[k] = t_end > deadline + P
                if state_before == State.RUN and sup.state != State.RUN:
                    wr.event("trip", tick=k, trigger=sup.trigger.name, detail=sup.detail)
                # 4. telemetry (precomputed slices into the row: a few us)
                row[0] = k
                row[1] = late[k] / 1e3
                row[2] = comp[k] / 1e3
                row[3] = over[k]
                row[4] = sup.state
                row[5] = sup.trigger
                row[6] = enable
                row[sl_w] = w
                row[sl_wo] = w_out
                row[sl_q] = sample.q_enc
                row[sl_f] = sample.f_meas
                row[sl_fs] = sample.f_saturated
                row[i_stale] = sample.stale
                row[i_seq] = sample.seq
                row[i_vm] = sup.measured_ee_speed
                row[i_vc] = sup.commanded_ee_speed
                for name, v in be.telemetry().items():
                    row[sl_be[name]] = v
                for sl_j, j in sl_sig:
                    row[sl_j] = st.signal(j)
                wr.commit()
                if sup.finished(k) or k + 1 >= cap:
                    break
                k += 1
        finally:
            self.rt.restore()
            for sig, h in old_handlers.items():
                signal.signal(sig, h)
            if opened:
                outputs_safe = be.safe_state()
                confirmed = be.outputs_safe()
                if confirmed is not None:
                    outputs_safe = bool(outputs_safe) and confirmed
                be.close()
            n = k + 1
            timing = summarise_timing(
                late[:n], comp[:n], over[:n], self.dt, "hardware" if be.hardware_clock else "software", self.rt.report
            )
            wr.event("stop", tick=k, trigger=sup.trigger.name, detail=sup.detail, outputs_safe=outputs_safe)
            timing["telemetry"] = {
                "dropped_rows": wr.dropped,
                "flushes": wr.flushes,
                "max_write_ms": wr.max_write_s * 1e3,
            }
            wr.close()
            (self.out_dir / "timing.json").write_text(json.dumps(timing, indent=2))
        result = LiveResult(
            trigger=sup.trigger,
            detail=sup.detail,
            ticks=n,
            trip_tick=sup.trip_tick,
            zero_tick=sup.zero_tick,
            disable_tick=sup.disable_tick,
            outputs_safe=outputs_safe,
            later=[(kk, t.name, d) for kk, t, d in sup.later],
            timing=timing,
            out_dir=self.out_dir,
            dropped_rows=wr.dropped,
            realtime=dict(self.rt.report),
        )
        run_info = {k2: v for k2, v in asdict(result).items() if k2 not in ("timing", "out_dir")}
        run_info["trigger"] = result.trigger.name
        run_info["message"] = result.message()
        (self.out_dir / "run.json").write_text(json.dumps(run_info, indent=2, default=str))
        return result


def run_live(
    diagram: Diagram | CompiledDiagram | Callable[[], Diagram],
    backend: Backend,
    duration: float,
    out_dir: str | Path,
    **kwargs: Any,
) -> LiveResult:
    """Run ``diagram`` live against ``backend`` for ``duration`` s at the backend's rate; results in ``out_dir``.

    Parameters
    ----------
    diagram : Diagram, CompiledDiagram or callable
        The controller (or a factory returning it). Its exported inputs are
        taken from the sample by name (``q_enc``, ``f_meas``, ``f_saturated``
        and the backend's ``extra_fields``); it must export ``w_cmd`` (4,);
        an exported ``D`` (3,) feeds the clearance trigger.
    backend : Backend
        :class:`~shad_hw.quanser.QuanserBackend`, the fake card through it,
        or :class:`~shad_hw.emulator.EmulatorBackend`.
    duration : float
        Seconds of normal operation; then the normal stop sequence runs.
    out_dir : str or Path
        Folder for the telemetry log, events, timing and run summaries.
    params : mapping, optional
        Parameter overrides of the diagram (``"block.param": value``).
    safety : SafetyConfig, optional
        Limits and stop timing (:mod:`shad_hw.safety`).
    realtime : RealtimeOptions, optional
        SCHED_FIFO / mlockall / gc / CPU pinning (all optional, failing soft).
    log : sequence of str, optional
        Diagram signals to log (default: its exported outputs).
    on_tick : callable, optional
        ``on_tick(k, run)`` at the start of every tick (fault injection in tests).
    flush_interval : float
        Seconds between log writes (<= 0.1).
    handle_signals : bool
        Turn SIGINT/SIGTERM into a safety stop (main thread only).
    meta : mapping, optional
        Extra fields for the log header.

    Returns
    -------
    LiveResult
        How the run stopped; ``.message()`` says it for a person.
    """
    return LiveRun(diagram, backend, duration, out_dir, **kwargs).run()
