"""Controller diagrams for live runs (the shared factory of ``shad_diagrams``, live defaults).

A live controller is the paper's controller with the robot subsystem
removed: exported inputs ``q_enc`` (4,) and ``f_meas`` (3,), exported
output ``w_cmd`` (4,). :func:`admittance_controller` builds Fig. 3-4:
``EncoderToAbsolute(q_enc) -> q``, ``Admittance(F_D = 0, F_S = f_meas) ->
(V_d, X_d)``, ``VelocityCommand(X_d, V_d, q) -> w_cmd`` (eq. 4, or eq. 6a
with the null-space avoidance), optionally through ``PCompensation``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import shad_blocks as sb
from shad_blocks.shad import params as P

__all__ = ["admittance_controller", "DIAGRAMS"]


def admittance_controller(
    M: Any = P.M,
    B: Any = P.B,
    avoidance: bool = True,
    compensation: bool = False,
    th_i: Any = P.TH_I,
    dt: float = 1e-3,
    export_clearance: bool = True,
    **velocity: Any,
) -> sb.Diagram:
    """The hand-guiding controller (Fig. 3-4) with live ports ``q_enc``, ``f_meas`` -> ``w_cmd``.

    Parameters
    ----------
    M, B : float or array_like, shape (3,)
        Admittance mass (kg) and damping (N s/m), default Table III experiment 1.
    avoidance : bool
        Null-space obstacle avoidance (eq. 6a) on or off (eq. 4).
    compensation : bool
        Add the P compensation of the speed-command noise.
    th_i : array_like, shape (4,)
        Joint positions where the encoders read zero (the robot's start pose).
    dt : float
        Step in s.
    export_clearance : bool
        Export the clearances ``D`` (3,) for the supervisor's clearance trigger.
    **velocity
        Further options of :class:`shad_blocks.shad.VelocityCommand`.

    Returns
    -------
    Diagram
        Inputs ``q_enc``, ``f_meas``; outputs ``w_cmd`` and (optionally) ``D``, ``x_d``.
    """
    from shad_diagrams.factories import admittance_controller as shared

    return shared(
        M=M,
        B=B,
        th_i=np.asarray(th_i, dtype=float),
        avoidance=avoidance,
        controller=velocity,
        compensation=compensation,
        export_clearance=export_clearance,
        dt=dt,
        name="admittance_live",
    )


#: diagram names accepted by ``shad-blocks live`` -> factory
DIAGRAMS = {
    "admittance": admittance_controller,
    "admittance-noavoid": lambda **kw: admittance_controller(avoidance=False, **kw),
}
