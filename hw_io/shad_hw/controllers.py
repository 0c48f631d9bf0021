"""Controller diagrams for live runs (stand-ins until ``shad_diagrams`` provides its factories).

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
from shad_blocks.shad import Admittance, EncoderToAbsolute, PCompensation, VelocityCommand
from shad_blocks.shad import params as P
from shad_blocks.shad.kinematics import forward_kinematics

__all__ = ["admittance_controller", "DIAGRAMS"]


def admittance_controller(M: Any = P.M, B: Any = P.B, avoidance: bool = True, compensation: bool = False,
                          th_i: Any = P.TH_I, dt: float = 1e-3, export_clearance: bool = True,
                          **velocity: Any) -> sb.Diagram:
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
    th = np.asarray(th_i, dtype=float)
    d = sb.Diagram("admittance_live", dt=dt)
    d.add("abs", EncoderToAbsolute(th_i=th))
    d.add("f_d", sb.Constant(np.zeros(3), unit="N"))
    d.add("adm", Admittance(M=M, B=B, x_d0=forward_kinematics(th)))
    d.add("vc", VelocityCommand(avoidance=avoidance, **velocity))
    d.connect("f_d", "adm.f_d")
    d.connect("adm.v_d", "vc.v_d")
    d.connect("adm.x_d", "vc.x_d")
    d.connect("abs.q", "vc.q")
    d.export_input("q_enc", "abs.q_enc", description="encoder positions relative to th_i")
    d.export_input("f_meas", "adm.f_s", description="measured force F_S")
    if compensation:
        d.add("pcomp", PCompensation(th_i=th))
        d.connect("vc.w_cmd", "pcomp.w_cmd")
        d.connect("abs.q", "pcomp.q")
        d.export_output("w_cmd", "pcomp.w_out", description="joint speed commands")
    else:
        d.export_output("w_cmd", "vc.w_cmd", description="joint speed commands")
    if export_clearance:
        d.export_output("D", "vc.D", description="link clearances")
    d.export_output("x_d", "adm.x_d", description="desired handle position")
    return d


#: diagram names accepted by ``shad-blocks live`` -> factory
DIAGRAMS = {
    "admittance": admittance_controller,
    "admittance-noavoid": lambda **kw: admittance_controller(avoidance=False, **kw),
}
