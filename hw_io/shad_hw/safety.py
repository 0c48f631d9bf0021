"""The safety supervisor of a live run: triggers, a latched stop, and the stop sequence.

Every tick the runner hands the supervisor the sample, the diagram's
command and the timing; any trigger latches a stop until :meth:`Supervisor.reset`:

==============  =================================================================
trigger         condition (defaults in :class:`SafetyConfig`)
==============  =================================================================
S1_LIMIT        s1 = th_i[0] + q_enc[0] within ``limit_margin`` of its stroke
                ends (or the backend reports s1 at its end stop)
JOINT_LIMIT     a revolute joint within ``limit_margin`` of its limits
JOINT_SPEED     a commanded or measured joint speed above ``joint_speed_max``
EE_SPEED        commanded (J(q) w_cmd) or measured (finite difference of FK over
                ``speed_window`` ticks) handle speed above ``ee_speed_max``
                (250 mm/s: ISO 10218-1 reduced speed for hand guiding)
FORCE           ``|f_meas_i| > force_max_i`` (95 % of 125/125/500 N) or the
                backend flags saturation
NAN             a non-finite encoder or force reading
STALE           ``stale_ticks`` consecutive samples the backend marks stale
ENCODER_JUMP    an encoder moved more than ``jump_limit`` in one tick
OVERRUN         more than ``max_overruns`` overruns in the last ``overrun_window`` ticks
CLEARANCE       a link clearance D_i below ``clearance_min`` (the diagram's ``D``
                output, when it exports one)
EXCEPTION       the diagram raised
BAD_OUTPUT      the diagram's command is not finite
SIGINT/SIGTERM  the process was asked to stop
IO_ERROR        the backend failed (lost device, watchdog, buffer overflow)
LOG_WRITE       the telemetry log cannot be written (full disk, writer process dead or hung, ring full)
END             the run reached its duration (a normal stop, same sequence)
==============  =================================================================

Response (stop category 2, then power off): from the tick of the trip the
command sent ramps linearly from the last command written to exactly zero
in ``ramp_ticks`` ticks (zero at ``trip + ramp_ticks - 1``), is held at zero
with the drives enabled for ``hold_ticks`` (the speed loops bring the
motors to standstill), then the drives are disabled. The first trigger wins;
later ones are recorded. The card watchdog covers the case where this code
stops running at all.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from shad_blocks.shad import params as P

__all__ = ["SafetyConfig", "State", "Supervisor", "Trigger", "ee_jacobian", "ee_position"]


class Trigger(IntEnum):
    """Why a run stopped (0 while running); the code is logged every tick."""

    NONE = 0
    END = 1
    S1_LIMIT = 2
    JOINT_LIMIT = 3
    JOINT_SPEED = 4
    EE_SPEED = 5
    FORCE = 6
    NAN = 7
    STALE = 8
    ENCODER_JUMP = 9
    OVERRUN = 10
    CLEARANCE = 11
    EXCEPTION = 12
    BAD_OUTPUT = 13
    SIGINT = 14
    SIGTERM = 15
    IO_ERROR = 16
    USER = 17
    LOG_WRITE = 18


class State(IntEnum):
    """Supervisor state, logged every tick."""

    RUN = 0
    RAMP = 1
    HOLD = 2
    DISABLED = 3


def ee_position(q: Any, a: tuple[float, float, float]) -> tuple[float, float, float]:
    """Handle position of the SHAD robot for one configuration (scalar maths, a few us).

    Same formula as :func:`shad_blocks.shad.kinematics.forward_kinematics`
    (tested against it), which is written for batches and costs ~30 us per
    call here: too much to spend twice per tick on supervision.

    Parameters
    ----------
    q : sequence of float, length 4
        Absolute joint positions: s1 (m), theta2, theta3, theta4 (rad).
    a : tuple of float
        Link lengths (a2, a3, a4), m.

    Returns
    -------
    tuple of float
        Handle position ``(x, y, z)``, m: ``x``, ``y`` in the plane of the
        revolute joints, ``z = s1``.
    """
    t2 = q[1]
    t23 = t2 + q[2]
    t234 = t23 + q[3]
    return (
        a[0] * math.cos(t2) + a[1] * math.cos(t23) + a[2] * math.cos(t234),
        a[0] * math.sin(t2) + a[1] * math.sin(t23) + a[2] * math.sin(t234),
        float(q[0]),
    )


def ee_jacobian(q: Any, a: tuple[float, float, float]) -> list[list[float]]:
    """Jacobian dX/dq (3x4, nested lists) for one configuration, as :func:`shad_blocks.shad.kinematics.jacobian`.

    Parameters
    ----------
    q : sequence of float, length 4
        Absolute joint positions: s1 (m), theta2, theta3, theta4 (rad).
    a : tuple of float
        Link lengths (a2, a3, a4), m.

    Returns
    -------
    list of list of float
        Rows x, y, z of the handle position (:func:`ee_position`), columns
        the joints s1, theta2, theta3, theta4 (m/m and m/rad).
    """
    t2 = q[1]
    t23 = t2 + q[2]
    t234 = t23 + q[3]
    s4, c4 = a[2] * math.sin(t234), a[2] * math.cos(t234)
    s3, c3 = a[1] * math.sin(t23) + s4, a[1] * math.cos(t23) + c4
    s2, c2 = a[0] * math.sin(t2) + s3, a[0] * math.cos(t2) + c3
    return [[0.0, -s2, -s3, -s4], [0.0, c2, c3, c4], [1.0, 0.0, 0.0, 0.0]]


#: what the OVERRUN trip tells a person to do (the options of ``shad-blocks live`` and ``study run``)
OVERRUN_HINT = (
    "the loop missed its deadlines: give it real-time settings (--fifo --mlock --cpu N, see the hardware guide), "
    "or allow more overruns (--max-overruns N) where no robot moves"
)


def _vec(v: Any, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()


@dataclass
class SafetyConfig:
    """Limits and the stop sequence of the supervisor (SI units; defaults documented in the module).

    ``disabled`` names triggers to ignore (e.g. ``{"OVERRUN"}`` on a VM);
    SIGINT, SIGTERM, EXCEPTION, BAD_OUTPUT, IO_ERROR, END, USER and LOG_WRITE cannot be disabled.

    Joint quantities are per joint s1, theta2, theta3, theta4 (m for s1,
    rad for the revolute joints); a scalar given for one applies to all.

    Attributes
    ----------
    th_i : array_like, shape (4,)
        Joint positions at the start of the run; the absolute position is
        ``th_i + q_enc`` (default :data:`shad_blocks.shad.params.TH_I`).
    q_min, q_max : array_like, shape (4,)
        Joint limits, m and rad (default ``JOINT_MIN``, ``JOINT_MAX`` of
        :mod:`shad_blocks.shad.params`).
    limit_margin : array_like, shape (4,)
        Distance from a limit at which S1_LIMIT / JOINT_LIMIT trip, m and rad.
    joint_speed_max : array_like, shape (4,)
        Largest commanded or measured joint speed, m/s and rad/s (JOINT_SPEED).
    ee_speed_max : float
        Largest commanded or measured handle speed, m/s (EE_SPEED).
    speed_window : int
        Ticks over which the measured speeds are finite differences.
    force_max : array_like, shape (3,)
        Largest ``|f_meas|`` per axis, N (FORCE; default 95 % of the F/T ranges).
    stale_ticks : int
        Consecutive stale samples that trip STALE.
    jump_limit : array_like, shape (4,)
        Largest encoder move in one tick, m and rad (ENCODER_JUMP).
    max_overruns : int
        Overruns allowed in ``overrun_window`` ticks; one more trips OVERRUN.
    overrun_window : int
        Length of the overrun window, ticks.
    clearance_min : float
        Smallest link clearance ``D_i``, m (CLEARANCE; when the diagram exports ``D``).
    links : array_like, shape (3,)
        Link lengths (a2, a3, a4) of the speed checks' kinematics, m.
    ramp_s : float
        Duration of the stop ramp to zero command, s (> 0).
    hold_s : float
        Time the zero command is held with the drives enabled, s (>= 0).
    post_s : float
        Time the run goes on after the drives are disabled, s (>= 0).
    disabled : set of str
        Names of the triggers to ignore (any case).

    Raises
    ------
    ValueError
        ``disabled`` names an unknown trigger or one that cannot be
        disabled; a limit that is not finite, negative, or zero where it
        must be positive (``joint_speed_max``, ``ee_speed_max``,
        ``force_max``, ``jump_limit``, ``links``, ``ramp_s``; ``>= 0``:
        ``limit_margin``, ``clearance_min``, ``hold_s``, ``post_s``), of the
        wrong length, or ``q_min + limit_margin`` not below ``q_max -
        limit_margin``; a count below its minimum (``speed_window``,
        ``stale_ticks``, ``overrun_window`` >= 1, ``max_overruns`` >= 0).
        The message names the attribute.
    """

    th_i: Any = P.TH_I
    q_min: Any = P.JOINT_MIN
    q_max: Any = P.JOINT_MAX
    limit_margin: Any = (0.02, 0.05, 0.05, 0.05)
    joint_speed_max: Any = (0.25, 0.5, 0.8, 1.2)
    ee_speed_max: float = 0.25
    speed_window: int = 10
    force_max: Any = tuple(0.95 * r for r in P.FT_RANGES)
    stale_ticks: int = 10
    jump_limit: Any = (0.005, 0.02, 0.02, 0.02)
    max_overruns: int = 10
    overrun_window: int = 1000
    clearance_min: float = 0.02
    links: Any = P.LINKS
    ramp_s: float = 0.2
    hold_s: float = 0.02
    post_s: float = 0.05
    disabled: set[str] = field(default_factory=set)

    _ALWAYS = frozenset({"SIGINT", "SIGTERM", "EXCEPTION", "BAD_OUTPUT", "IO_ERROR", "END", "USER", "LOG_WRITE"})

    def __post_init__(self) -> None:
        unknown = {d.upper() for d in self.disabled} - set(Trigger.__members__)
        if unknown:
            raise ValueError(
                f"SafetyConfig.disabled: unknown triggers {sorted(unknown)}; "
                f"known: {[t for t in Trigger.__members__ if t not in ('NONE',)]}"
            )
        locked = {d.upper() for d in self.disabled} & self._ALWAYS
        if locked:
            raise ValueError(f"SafetyConfig.disabled: {sorted(locked)} cannot be disabled")
        # a NaN limit compares False with everything and would switch its check off: every limit is checked here
        for name, n, lowest in _LIMITS:
            _check_limit(name, getattr(self, name), n, lowest)
        for name, lowest in _COUNTS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lowest:
                raise ValueError(f"SafetyConfig.{name} must be an integer >= {lowest}, got {v!r}")
        lo, hi = _vec(self.q_min, 4), _vec(self.q_max, 4)
        margin = _vec(self.limit_margin, 4)
        if not np.all(lo + margin < hi - margin):
            raise ValueError(
                f"SafetyConfig: q_min + limit_margin must be below q_max - limit_margin for every joint, "
                f"got q_min={lo.tolist()}, q_max={hi.tolist()}, limit_margin={margin.tolist()}"
            )


#: limits of SafetyConfig: (attribute, length (0: a scalar), the bound: "> 0", ">= 0" or "" for any finite value)
_LIMITS = (
    ("th_i", 4, ""),
    ("q_min", 4, ""),
    ("q_max", 4, ""),
    ("limit_margin", 4, ">= 0"),
    ("joint_speed_max", 4, "> 0"),
    ("ee_speed_max", 0, "> 0"),
    ("force_max", 3, "> 0"),
    ("jump_limit", 4, "> 0"),
    ("clearance_min", 0, ">= 0"),
    ("links", 3, "> 0"),
    ("ramp_s", 0, "> 0"),
    ("hold_s", 0, ">= 0"),
    ("post_s", 0, ">= 0"),
)
#: integer settings of SafetyConfig and their smallest value
_COUNTS = (("speed_window", 1), ("stale_ticks", 1), ("max_overruns", 0), ("overrun_window", 1))


def _check_limit(name: str, value: Any, n: int, bound: str) -> None:
    """Refuse a limit that is not finite, not of the length ``n``, or outside ``bound``, naming it."""
    what = f"{bound} and finite" if bound else "finite"
    what += " (one number)" if n == 0 else f" (one number, or one per {'axis' if n == 3 else 'joint'}: {n})"
    try:
        arr = np.asarray(value, dtype=float)
        v = arr.reshape(()) if n == 0 else np.broadcast_to(arr, (n,))
    except (TypeError, ValueError):
        raise ValueError(f"SafetyConfig.{name} must be {what}, got {value!r}") from None
    ok = bool(np.all(np.isfinite(v)))
    if ok and bound == "> 0":
        ok = bool(np.all(v > 0))
    elif ok and bound == ">= 0":
        ok = bool(np.all(v >= 0))
    if not ok:
        raise ValueError(f"SafetyConfig.{name} must be {what}, got {value!r}")


class Supervisor:
    """Latched safety supervisor; see the module docstring.

    Parameters
    ----------
    config : SafetyConfig
        Limits and stop timing.
    dt : float
        Tick period in s.
    """

    def __init__(self, config: SafetyConfig | None = None, dt: float = 1e-3) -> None:
        self.cfg = c = config if config is not None else SafetyConfig()
        self.dt = float(dt)
        self.th_i = _vec(c.th_i, 4)
        margin = _vec(c.limit_margin, 4)
        self.lo = _vec(c.q_min, 4) + margin
        self.hi = _vec(c.q_max, 4) - margin
        self.w_max = _vec(c.joint_speed_max, 4)
        self.f_max = _vec(c.force_max, 3)
        self.jump = _vec(c.jump_limit, 4)
        self.links = tuple(float(v) for v in _vec(c.links, 3))
        self.off = {t for t in (Trigger[d.upper()] for d in c.disabled)}
        # plain floats for the per-tick checks
        self._th, self._lo, self._hi = self.th_i.tolist(), self.lo.tolist(), self.hi.tolist()
        self._wmax, self._fmax, self._jump = self.w_max.tolist(), self.f_max.tolist(), self.jump.tolist()
        self.ramp_ticks = max(1, math.ceil(c.ramp_s / self.dt - 1e-9))
        self.hold_ticks = round(c.hold_s / self.dt)
        self.post_ticks = round(c.post_s / self.dt)
        self.reset(force=True)

    # -- state ------------------------------------------------------------------------------------
    def reset(self, force: bool = False) -> None:
        """Clear the latch (only once the drives are disabled; ``force`` for a fresh start)."""
        if not force and self.state not in (State.DISABLED,):
            raise RuntimeError(
                f"supervisor reset refused in state {State(self.state).name}: "
                "wait until the stop sequence has disabled the drives"
            )
        self.state = State.RUN
        self.trigger = Trigger.NONE
        self.detail = ""
        self.trip_tick = -1
        self.zero_tick = -1
        self.disable_tick = -1
        self.later: list[tuple[int, Trigger, str]] = []
        self.ramp_from = np.zeros(4)
        self.last_out = np.zeros(4)
        self._stale = 0
        self._prev_q: list[float] | None = None
        self._hist: deque[tuple[list[float], tuple[float, float, float]]] = deque(maxlen=self.cfg.speed_window + 1)
        self._overruns: deque[int] = deque()
        self.measured_ee_speed = 0.0
        self.commanded_ee_speed = 0.0

    @property
    def running(self) -> bool:
        """True until a trigger."""
        return self.state == State.RUN

    def trip(self, k: int, trigger: Trigger, detail: str = "") -> bool:
        """Latch a stop at tick ``k`` (True if this trigger is the one that stopped the run)."""
        if trigger in self.off:
            return False
        if self.state != State.RUN:
            if trigger != self.trigger and all(t != trigger for _, t, _ in self.later):
                self.later.append((k, trigger, detail))
            return False
        self.state = State.RAMP
        self.trigger = trigger
        self.detail = detail
        self.trip_tick = k
        self.ramp_from = self.last_out.copy()
        return True

    # -- checks -----------------------------------------------------------------------------------
    def check_sample(
        self,
        k: int,
        q_enc: np.ndarray,
        f: np.ndarray,
        f_sat: np.ndarray,
        stale: bool,
        at_limit: np.ndarray | None = None,
    ) -> None:
        """Sensor-side triggers for the sample of tick ``k``.

        Written with Python floats on purpose: a handful of comparisons per
        tick cost ~10 us this way, against ~100 us as separate numpy calls.
        """
        qe = q_enc.tolist()
        fl = f.tolist()
        if not all(map(math.isfinite, qe + fl)):
            self.trip(k, Trigger.NAN, f"non-finite sample: q_enc={qe}, f_meas={fl}")
            return
        self._stale = self._stale + 1 if stale else 0
        if self._stale >= self.cfg.stale_ticks:
            self.trip(k, Trigger.STALE, f"{self._stale} stale samples in a row")
        q = [a + b for a, b in zip(self._th, qe)]
        prev = self._prev_q
        if prev is not None:
            for j in range(4):
                dq = abs(q[j] - prev[j])
                if dq > self._jump[j]:
                    self.trip(
                        k, Trigger.ENCODER_JUMP, f"joint {j} moved {dq:.6g} in one tick (limit {self._jump[j]:g})"
                    )
                    break
        self._prev_q = q
        lo, hi = self._lo, self._hi
        lim = at_limit.tolist() if at_limit is not None else (0.0, 0.0, 0.0, 0.0)
        if q[0] < lo[0] or q[0] > hi[0] or lim[0]:
            self.trip(
                k,
                Trigger.S1_LIMIT,
                f"s1 = {q[0]:.4f} m outside [{lo[0]:.4f}, {hi[0]:.4f}]" + (" (at its end stop)" if lim[0] else ""),
            )
        for j in (1, 2, 3):
            if q[j] < lo[j] or q[j] > hi[j] or lim[j]:
                self.trip(
                    k,
                    Trigger.JOINT_LIMIT,
                    f"joint {j} at {q[j]:.4f} rad outside [{lo[j]:.4f}, {hi[j]:.4f}]"
                    + (" (at its end stop)" if lim[j] else ""),
                )
                break
        sat = f_sat.tolist()
        for i in range(3):
            if abs(fl[i]) > self._fmax[i] or sat[i]:
                self.trip(
                    k,
                    Trigger.FORCE,
                    f"force axis {'xyz'[i]} = {fl[i]:.1f} N (limit {self._fmax[i]:.1f} N"
                    + (", saturated)" if sat[i] else ")"),
                )
                break
        x = ee_position(q, self.links)
        hist = self._hist
        hist.append((q, x))
        if len(hist) == hist.maxlen:
            q0, x0 = hist[0]
            span = (len(hist) - 1) * self.dt
            v = math.dist(x, x0) / span
            self.measured_ee_speed = v
            for j in range(4):
                wj = abs(q[j] - q0[j]) / span
                if wj > self._wmax[j]:
                    self.trip(k, Trigger.JOINT_SPEED, f"measured speed of joint {j} {wj:.4g} > {self._wmax[j]:g}")
                    break
            if v > self.cfg.ee_speed_max:
                self.trip(
                    k,
                    Trigger.EE_SPEED,
                    f"measured handle speed {v * 1e3:.0f} mm/s > {self.cfg.ee_speed_max * 1e3:.0f} mm/s",
                )

    def check_command(self, k: int, w_cmd: np.ndarray, D: np.ndarray | None = None) -> None:
        """Command-side triggers: the diagram's ``w_cmd`` at tick ``k`` and its clearances ``D``."""
        w = w_cmd.tolist()
        if not all(map(math.isfinite, w)):
            self.trip(k, Trigger.BAD_OUTPUT, f"non-finite command {w}")
            return
        for j in range(4):
            if abs(w[j]) > self._wmax[j]:
                self.trip(k, Trigger.JOINT_SPEED, f"commanded speed of joint {j} {w[j]:.4g} > {self._wmax[j]:g}")
                break
        if self._prev_q is not None:
            J = ee_jacobian(self._prev_q, self.links)
            vx = J[0][1] * w[1] + J[0][2] * w[2] + J[0][3] * w[3]
            vy = J[1][1] * w[1] + J[1][2] * w[2] + J[1][3] * w[3]
            v = math.sqrt(vx * vx + vy * vy + w[0] * w[0])
            self.commanded_ee_speed = v
            if v > self.cfg.ee_speed_max:
                self.trip(
                    k,
                    Trigger.EE_SPEED,
                    f"commanded handle speed {v * 1e3:.0f} mm/s > {self.cfg.ee_speed_max * 1e3:.0f} mm/s",
                )
        if D is not None:
            d = D.tolist()
            m = min(d)
            if m < self.cfg.clearance_min and all(map(math.isfinite, d)):
                i = d.index(m)
                self.trip(
                    k,
                    Trigger.CLEARANCE,
                    f"clearance D_{i + 1} = {m * 1e3:.1f} mm < {self.cfg.clearance_min * 1e3:.0f} mm",
                )

    def note_overrun(self, k: int, overrun: bool) -> None:
        """Count an overrun at tick ``k``; trip past ``max_overruns`` in ``overrun_window`` ticks."""
        if not overrun:
            return
        w = self._overruns
        w.append(k)
        while w and w[0] <= k - self.cfg.overrun_window:
            w.popleft()
        if len(w) > self.cfg.max_overruns:
            n = self.cfg.overrun_window
            self.trip(k, Trigger.OVERRUN, f"{len(w)} overruns in the last {n} ticks; {OVERRUN_HINT}")

    # -- output -----------------------------------------------------------------------------------
    def output(self, k: int, w_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
        """Command and enable to send at tick ``k`` (the runner calls it once per tick)."""
        if self.state == State.RUN:
            out = np.asarray(w_cmd, dtype=float)
            self.last_out = out
            return out, True
        i = k - self.trip_tick
        n, h = self.ramp_ticks, self.hold_ticks
        if i < n:  # linear ramp, exactly zero at i = n - 1
            out = self.ramp_from * (1.0 - (i + 1) / n) if i < n - 1 else np.zeros(4)
            if i == n - 1:
                self.state = State.HOLD
                self.zero_tick = k
            self.last_out = out
            return out, True
        self.last_out = np.zeros(4)
        if i < n + h:  # standstill with the drives still enabled
            return np.zeros(4), True
        if self.state != State.DISABLED:
            self.state = State.DISABLED
            self.disable_tick = k
        return np.zeros(4), False

    def finished(self, k: int) -> bool:
        """True once the drives have been disabled for ``post_ticks`` ticks."""
        return self.state == State.DISABLED and k >= self.disable_tick + self.post_ticks
