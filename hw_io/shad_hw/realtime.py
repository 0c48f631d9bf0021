"""Real-time setup of the loop thread, deadline waits and the timing summary.

Everything here is optional and fails soft: without the privileges (or on a
kernel without them) the run goes on and the summary records what failed.

* ``SCHED_FIFO`` at ``priority`` for the loop thread only (the writer thread
  is started before, so it keeps the normal policy);
* ``mlockall(MCL_CURRENT | MCL_FUTURE)`` against page faults;
* ``gc.collect(); gc.freeze(); gc.disable()`` for the run (a collection of
  a big heap costs milliseconds), restored afterwards;
* pinning to one CPU.

Waiting for a deadline never spins unboundedly: :func:`wait_until` sleeps to
``spin_ns`` (200 us) before the deadline, then spins on ``perf_counter_ns``.
A pure spin under ``SCHED_FIFO`` would be throttled by the kernel's RT
bandwidth limit (about 50 ms lost every second) and starve everything else.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import platform
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RealtimeOptions", "RealtimeSession", "summarise_timing", "wait_until"]

MCL_CURRENT, MCL_FUTURE = 1, 2


def wait_until(deadline_ns: int, spin_ns: int = 200_000) -> int:
    """Sleep until ``spin_ns`` before ``deadline_ns`` (``perf_counter_ns`` time), then spin; returns the wake time.

    Parameters
    ----------
    deadline_ns : int
        The deadline, ns on the ``time.perf_counter_ns`` clock.
    spin_ns : int
        How long before the deadline to stop sleeping and spin, ns.

    Returns
    -------
    int
        The ``time.perf_counter_ns`` time on return: at or after the
        deadline (immediately when it has already passed).
    """
    while True:
        now = time.perf_counter_ns()
        rem = deadline_ns - now
        if rem <= 0:
            return now
        if rem > spin_ns:
            time.sleep((rem - spin_ns) * 1e-9)
        else:
            while time.perf_counter_ns() < deadline_ns:
                pass
            return time.perf_counter_ns()


@dataclass
class RealtimeOptions:
    """What to ask of the OS for the loop thread (all optional, failing soft).

    Attributes
    ----------
    fifo : bool
        Run the loop thread under ``SCHED_FIFO``.
    priority : int
        ``SCHED_FIFO`` priority (1-99; 80 leaves room above for IRQ threads on PREEMPT_RT).
    mlock : bool
        ``mlockall`` current and future pages.
    gc : str
        ``"freeze"`` (collect, freeze, disable for the run), ``"disable"`` or ``"none"``.
    cpu : int, optional
        Pin the loop thread to this CPU.
    spin_us : float
        Spin this long before each software deadline (after sleeping).
    """

    fifo: bool = False
    priority: int = 80
    mlock: bool = False
    gc: str = "freeze"
    cpu: int | None = None
    spin_us: float = 200.0


@dataclass
class RealtimeSession:
    """Applies :class:`RealtimeOptions` to the calling thread and undoes them; ``report`` says what worked.

    Only ``options`` (and possibly ``report``) are passed; the private fields
    hold the state :meth:`restore` goes back to, set by :meth:`apply`.

    Attributes
    ----------
    options : RealtimeOptions
        What to ask of the OS.
    report : dict
        What :meth:`apply` achieved, by setting (``"gc"``, ``"cpu"``,
        ``"mlockall"``, ``"sched"``): the setting reached, or why it failed.
    """

    options: RealtimeOptions
    report: dict[str, Any] = field(default_factory=dict)
    #: scheduling policy and parameters before ``SCHED_FIFO`` (None: not changed)
    _old_policy: Any = None
    #: CPU affinity before pinning (None: not changed)
    _old_affinity: Any = None
    #: whether the garbage collector was enabled before :meth:`apply`
    _gc_was_enabled: bool = True
    #: whether ``mlockall`` succeeded (so :meth:`restore` calls ``munlockall``)
    _locked: bool = False

    def apply(self) -> dict[str, Any]:
        """Switch the calling thread to the requested policy; an OS refusal is reported, not raised.

        Returns
        -------
        dict
            ``report``, filled in.

        Raises
        ------
        ValueError
            ``options.gc`` is not ``"freeze"``, ``"disable"`` or ``"none"``.
        """
        o = self.options
        rep = self.report
        if o.gc not in ("freeze", "disable", "none"):
            raise ValueError(f"gc must be 'freeze', 'disable' or 'none', got {o.gc!r}")
        self._gc_was_enabled = gc.isenabled()
        if o.gc == "freeze":
            gc.collect()
            gc.freeze()
            gc.disable()
            rep["gc"] = "frozen and disabled"
        elif o.gc == "disable":
            gc.disable()
            rep["gc"] = "disabled"
        else:
            rep["gc"] = "unchanged"
        if o.cpu is not None:
            try:
                self._old_affinity = os.sched_getaffinity(0)
                os.sched_setaffinity(0, {int(o.cpu)})
                rep["cpu"] = int(o.cpu)
            except (OSError, AttributeError) as exc:
                rep["cpu"] = f"failed: {exc}"
        if o.mlock:
            rep["mlockall"] = self._mlock()
        if o.fifo:
            try:
                self._old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(o.priority)))
                rep["sched"] = f"SCHED_FIFO {int(o.priority)}"
            except (OSError, AttributeError) as exc:
                self._old_policy = None
                rep["sched"] = f"SCHED_FIFO failed ({exc}); normal policy"
        else:
            rep["sched"] = "normal"
        return rep

    def _mlock(self) -> str:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                return f"failed: {os.strerror(ctypes.get_errno())}"
            self._locked = True
            return "locked"
        except OSError as exc:
            return f"failed: {exc}"

    def restore(self) -> None:
        """Back to the normal policy, unlocked memory and the collector as it was."""
        if self._old_policy is not None:
            try:
                os.sched_setscheduler(0, self._old_policy[0], self._old_policy[1])
            except OSError:
                pass
            self._old_policy = None
        if self._locked:
            try:
                ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").munlockall()
            except OSError:
                pass
            self._locked = False
        if self._old_affinity is not None:
            try:
                os.sched_setaffinity(0, self._old_affinity)
            except OSError:
                pass
            self._old_affinity = None
        if self.options.gc == "freeze":
            gc.unfreeze()
        if self._gc_was_enabled:
            gc.enable()


def _stats(x_us: np.ndarray) -> dict[str, float]:
    if x_us.size == 0:
        return {k: float("nan") for k in ("p50", "p99", "p99.9", "max", "mean")}
    return {
        "p50": float(np.percentile(x_us, 50)),
        "p99": float(np.percentile(x_us, 99)),
        "p99.9": float(np.percentile(x_us, 99.9)),
        "max": float(np.max(x_us)),
        "mean": float(np.mean(x_us)),
    }


def _host() -> dict[str, Any]:
    info: dict[str, Any] = {"cpus": os.cpu_count(), "kernel": platform.release(), "python": platform.python_version()}
    try:
        with open("/sys/kernel/realtime") as f:
            info["preempt_rt"] = f.read().strip() == "1"
    except OSError:
        info["preempt_rt"] = "PREEMPT_RT" in platform.version()
    try:
        info["loadavg"] = os.getloadavg()
    except OSError:
        pass
    return info


def summarise_timing(
    late_ns: np.ndarray,
    compute_ns: np.ndarray,
    overrun: np.ndarray,
    dt: float,
    clock: str,
    realtime: dict[str, Any] | None = None,
    miss_threshold_s: float | None = None,
) -> dict[str, Any]:
    """The JSON timing summary of a run.

    ``late`` is how far after its deadline each tick started (after the
    hardware sample arrived, or after the software wait); ``compute`` the
    time from then to the end of the write. An *overrun* is a tick whose
    write ended after the next tick's deadline; a *miss* a tick that started
    more than ``miss_threshold_s`` (default one period) late.

    Parameters
    ----------
    late_ns : array_like of int
        Lateness of each tick's start, ns.
    compute_ns : array_like of int
        Compute time of each tick (start to end of the write), ns.
    overrun : array_like of bool
        Whether each tick overran (its write ended after the next deadline).
    dt : float
        The loop period, s.
    clock : str
        What paced the loop: ``"hardware"`` or ``"software"``.
    realtime : dict, optional
        The ``report`` of the run's :class:`RealtimeSession` (copied).
    miss_threshold_s : float, optional
        Lateness above which a tick counts as a miss, s (default: ``dt``).

    Returns
    -------
    dict
        ``ticks``, ``dt_s``, ``clock``; ``late_us`` and ``compute_us``
        (``p50``, ``p99``, ``p99.9``, ``max``, ``mean``, us; NaN when there
        are no ticks); ``overruns`` and ``longest_overrun_streak`` (ticks);
        ``misses`` and ``miss_threshold_us``; ``budget_used_p99`` (p99
        compute time over the period); ``realtime``; ``host`` (CPUs, kernel,
        Python, PREEMPT_RT, load average).
    """
    late_us = np.asarray(late_ns, dtype=float) / 1e3
    comp_us = np.asarray(compute_ns, dtype=float) / 1e3
    thr = (miss_threshold_s if miss_threshold_s is not None else dt) * 1e6
    ov = np.asarray(overrun, dtype=bool)
    longest = 0
    run = 0
    for v in ov:
        run = run + 1 if v else 0
        longest = max(longest, run)
    return {
        "ticks": int(late_us.size),
        "dt_s": dt,
        "clock": clock,
        "late_us": _stats(late_us),
        "compute_us": _stats(comp_us),
        "overruns": int(ov.sum()),
        "longest_overrun_streak": int(longest),
        "misses": int(np.sum(late_us > thr)),
        "miss_threshold_us": thr,
        "budget_used_p99": float(np.percentile(comp_us, 99) / (dt * 1e6)) if comp_us.size else float("nan"),
        "realtime": dict(realtime or {}),
        "host": _host(),
    }
