"""Controller diagrams for live runs and the station (names in :mod:`shad_diagrams.registry`).

A live controller is the paper's controller with the robot subsystem
removed: exported inputs ``q_enc`` (4,) and ``f_meas`` (3,), exported
output ``w_cmd`` (4,). :func:`admittance_controller` builds Fig. 3-4:
``EncoderToAbsolute(q_enc) -> q``, ``Admittance(F_D = 0, F_S = f_meas) ->
(V_d, X_d)``, ``VelocityCommand(X_d, V_d, q) -> w_cmd`` (eq. 4, or eq. 6a
with the null-space avoidance), optionally through ``PCompensation``.
:func:`station_controller` is the same controller with the P compensation
on; the station's session retunes its M and B between trials.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import shad_blocks as sb
from shad_blocks.shad import Admittance
from shad_blocks.shad import params as P

from .factories import _live_controller, start_position
from .factories import admittance_controller as shared

__all__ = ["admittance_controller", "admittance_controller_noavoid", "station_controller"]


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


def admittance_controller_noavoid(**options: Any) -> sb.Diagram:
    """:func:`admittance_controller` without the null-space avoidance (eq. 4).

    Parameters
    ----------
    **options
        Further arguments of :func:`admittance_controller` (not ``avoidance``).

    Returns
    -------
    Diagram
        Inputs ``q_enc``, ``f_meas``; outputs ``w_cmd``, ``D``, ``x_d``.
    """
    return admittance_controller(avoidance=False, **options)


def station_controller(
    th_i: Any = P.TH_I,
    avoidance: bool = True,
    compensation: bool = True,
    Kq: Any = P.KQ,
    links: Any = P.LINKS,
    dt: float = 1e-3,
    export_clearance: bool = True,
    name: str = "station_admittance",
    M: Any = P.M,
    B: Any = P.B,
) -> sb.Diagram:
    """The live admittance controller of the station: the session retunes ``adm.M`` and ``adm.B`` between trials.

    The blocks and paths of :func:`shad_diagrams.factories.admittance_controller`
    (``adm``, ``vc``, ``q_abs``, ``pcomp``) with the P compensation on by
    default, as in the simulated study. M and B are parameters of the one
    :class:`~shad_blocks.shad.Admittance` block; the session changes them
    during the live run through the stepper (the admittance keeps its
    velocity across a change, ``Admittance.retune_state``).

    Parameters
    ----------
    th_i : array_like, shape (4,)
        Joint positions where the encoders read zero.
    avoidance : bool
        Null-space obstacle avoidance on (eq. 6a) or off (eq. 4).
    compensation : bool
        P noise compensation on or off.
    Kq : array_like, shape (4,)
        Its gains (1/s).
    links : array_like, shape (3,)
        Link lengths.
    dt : float
        Base step.
    export_clearance : bool
        Also export the clearances ``D`` (for the safety supervisor).
    name : str
        Diagram name.
    M, B : float
        The first term (kg, N s/m); the session sets each trial's.

    Returns
    -------
    Diagram
        Inputs ``q_enc`` (4,), ``f_meas`` (3,); outputs ``w_cmd``, ``x_d`` and (optionally) ``D``.
    """
    th_i = np.asarray(th_i, dtype=float)
    d = sb.Diagram(name, dt=dt)
    adm = Admittance(M=M, B=B, x_d0=start_position(th_i, links))
    _live_controller(d, adm, th_i, avoidance, None, compensation, Kq, links, export_clearance)
    return d
