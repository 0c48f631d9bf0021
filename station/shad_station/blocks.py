"""The admittance block of the station's controller, with M and B as input ports.

The controller itself is :func:`shad_diagrams.controllers.station_controller`
(the application layer builds diagrams; the station takes them as arguments).

A study session changes the admittance term between trials while the robot
stays powered and supervised, so M and B must be able to change during one
live run. A parameter of the diagram is a run constant (``setup`` turns it
into discretised matrices once), so :class:`ScheduledAdmittance` takes M and
B as *signals* instead and discretises ``1/(M s + B)`` every tick (zero-order
hold, exact for a force held over the step, the same as
:class:`shad_blocks.shad.Admittance`). Its state is the desired velocity
itself, so a change of M or B never makes V_d jump; the session runner
changes them only at rest, as a ramp. With M and B constant it equals the
fixed-parameter block to rounding (tested to 1e-12).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from shad_blocks.core.block import Block, ParamView
from shad_blocks.shad import params as P

__all__ = ["ScheduledAdmittance"]


class ScheduledAdmittance(Block):
    """Admittance ``V_d = (F_D - F_S) / (M s + B)`` (eq. 11) with M and B read from input ports every tick.

    Per tick, with ``a = exp(-B dt / M)``: ``V_d[k+1] = a V_d[k] + (1 - a)/B (F_D - F_S)[k]``
    (the zero-order-hold discretisation of ``1/(M s + B)``), and
    ``X_d[k+1] = X_d[k] + dt V_d[k]`` as in :class:`shad_blocks.shad.Admittance`.
    Both outputs are strictly proper (no feedthrough). While M or B is not
    a finite number > 0, V_d is zero from the next tick (the robot is not
    driven); :class:`shad_station.study.StudyConfig` refuses such terms.

    Parameters
    ----------
    x_d0 : array_like, shape (3,)
        Initial desired position in m (the handle's start position).

    Ports
    -----
    ======  =======  ======  ===================================================
    name    shape    unit    meaning
    ======  =======  ======  ===================================================
    f_d     (3,)     N       in: force set point F_D (0 in the paper)
    f_s     (3,)     N       in: measured force F_S
    m       ()       kg      in: virtual mass, > 0, same on every axis
    b       ()       N s/m   in: virtual damping, > 0, same on every axis
    v_d     (3,)     m/s     out: desired task velocity V_d
    x_d     (3,)     m       out: desired task position X_d
    ======  =======  ======  ===================================================
    """

    def __init__(self, x_d0: Any = P.X_START) -> None:
        super().__init__()
        self.declare_parameter("x_d0", x_d0, doc="initial desired position, m")
        self.declare_input("f_d", 3, "N", "force set point F_D")
        self.declare_input("f_s", 3, "N", "measured force F_S")
        self.declare_input("m", (), "kg", "virtual mass")
        self.declare_input("b", (), "N s/m", "virtual damping")
        self.declare_output("v_d", 3, "m/s", "desired task velocity V_d", feedthrough=())
        self.declare_output("x_d", 3, "m", "desired task position X_d", feedthrough=())
        self.declare_state(6)  # V_d, then X_d

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        x_d0 = np.broadcast_to(np.asarray(p.x_d0, dtype=float).reshape(len(p.x_d0), -1), (len(p.x_d0), 3))
        return SimpleNamespace(dt=dt, x_d0=x_d0.copy())

    def initial_state(self, c: Any, n_batch: int) -> np.ndarray:
        return np.concatenate((np.zeros_like(c.x_d0), c.x_d0), axis=1)

    def output(self, t: float, x: np.ndarray, u: tuple, c: Any) -> tuple:
        return (x[:, :3], x[:, 3:])

    def update(self, t: float, x: np.ndarray, u: tuple, c: Any) -> np.ndarray:
        m, b = u[2], u[3]
        ok = (m > 0) & (b > 0) & np.isfinite(m) & np.isfinite(b)
        # No admittance without M, B > 0: V_d drops to zero, the one safe value (raising is no option,
        # the live runner's warm-up ticks feed zeros on every input). StudyConfig refuses such terms.
        m, b = np.where(ok, m, 1.0), np.where(ok, b, 1.0)
        a = np.where(ok, np.exp(-b * c.dt / m), 0.0)[:, None]
        gain = np.where(ok, (1.0 - a[:, 0]) / b, 0.0)[:, None]
        out = np.empty(x.shape)
        out[:, :3] = a * x[:, :3] + gain * (u[0] - u[1])
        out[:, 3:] = x[:, 3:] + c.dt * x[:, :3]
        return out
