"""The SHAD example diagrams that ``shad-blocks export`` turns into FMUs (names in :mod:`shad_diagrams.registry`).

=========================  ====================================  ==========================================
name                       inputs                                outputs
=========================  ====================================  ==========================================
``admittance``             f_human (3,) N                        x_handle, x_d, v_d, f_meas, q, D, w_cmd
``tracking``               none (the reference is inside)        x_handle, x_d, e, q, D, f, w_cmd
``controller-admittance``  q_enc (4,), f_meas (3,)               w_cmd (4,)
``plant``                  w_cmd (4,), f_human (3,)              q_enc (4,), f_meas (3,), x_handle (3,),
                                                                 limit (4,)
=========================  ====================================  ==========================================

* ``admittance``: :func:`shad_diagrams.factories.admittance_loop` (Fig. 4)
  with the simulated robot (speed-mode drives with analog command noise,
  encoders, F/T sensor) and no simulated operator, so the operator's force
  on the handle is the FMU input ``f_human``. Admittance ``M = B = 100``
  (Table III, experiment 1), null-space avoidance and P compensation on.
* ``tracking``: :func:`shad_diagrams.factories.tracking_loop` (Fig. 3) on the
  obstacle-avoidance study of Sec. 4.1 (:class:`shad_diagrams.obstacle.ObstacleStudy`):
  its 15 s reference, start configuration and gains, avoidance on, with the
  study's ideal kinematic plant and exact joint measurement. A closed loop:
  no inputs.
* ``controller-admittance`` and ``plant`` split the ``admittance`` loop in
  two for co-simulation: the controller (admittance, velocity command, P
  compensation) and the simulated robot. Their blocks have the paths they
  have in ``admittance`` (``adm``, ``vc``, ``pcomp``; ``robot/plant``,
  ``robot/ft``, ...), so parameter names and noise streams are the same.
  The robot's ``q_enc`` does not feed through from ``w_cmd``: a master that
  reads the plant, then sets and reads the controller, then sets ``w_cmd``
  and steps both reproduces ``admittance`` exactly.

Outputs: ``x_handle`` true handle position (m), ``x_d``/``v_d`` desired
position/velocity (m, m/s), ``f_meas`` F/T reading (N), ``q`` absolute joint
positions (m, rad), ``D`` link clearances (m), ``e`` task error (m), ``f``
null-space term and ``w_cmd`` joint speed command (m/s, rad/s), ``limit``
joints held at a limit (0/1).
"""

from __future__ import annotations

import shad_blocks as sb
from shad_blocks.shad import params as P
from shad_blocks.shad.robot import simulated_robot

from .factories import admittance_controller, admittance_loop, tracking_loop
from .obstacle import ObstacleStudy


def _export_outputs(d: sb.Diagram, outputs: dict[str, str]) -> sb.Diagram:
    for name, source in outputs.items():
        d.export_output(name, source)
    return d


def admittance(dt: float = 1e-3) -> sb.Diagram:
    """Admittance control with the simulated robot; the operator's force is the input ``f_human``.

    Parameters
    ----------
    dt : float
        Base step of the diagram, s.

    Returns
    -------
    shad_blocks.Diagram
        The ``admittance`` diagram, its outputs exported (see the module's table).
    """
    d = admittance_loop(simulated_robot(th_i=P.TH_I), M=P.M, B=P.B, th_i=P.TH_I, dt=dt, name="admittance")
    return _export_outputs(
        d,
        {
            "x_handle": "robot.x_handle",
            "x_d": "adm.x_d",
            "v_d": "adm.v_d",
            "f_meas": "robot.f_meas",
            "q": "q_abs",
            "D": "vc.D",
            "w_cmd": "pcomp.w_out",
        },
    )


def tracking(dt: float = 1e-3) -> sb.Diagram:
    """The obstacle-avoidance tracking loop of Sec. 4.1 (closed; no inputs).

    Parameters
    ----------
    dt : float
        Base step of the diagram, s.

    Returns
    -------
    shad_blocks.Diagram
        The ``tracking`` diagram, its outputs exported (see the module's table).
    """
    study = ObstacleStudy()
    study.validate()
    robot = simulated_robot(th_i=study.th_i, plant="ideal", encoder=False)
    d = tracking_loop(
        robot,
        trajectory=study.trajectory(),
        th_i=study.th_i,
        avoidance=True,
        controller=study.controller(),
        dt=dt,
        name="tracking",
    )
    return _export_outputs(
        d,
        {
            "x_handle": "robot.x_handle",
            "x_d": "traj.x_d",
            "e": "vc.e",
            "q": "q_abs",
            "D": "vc.D",
            "f": "vc.f",
            "w_cmd": "vc.w_cmd",
        },
    )


def controller_admittance(dt: float = 1e-3) -> sb.Diagram:
    """The controller of ``admittance`` alone: q_enc, f_meas in; w_cmd out (same block paths).

    Parameters
    ----------
    dt : float
        Base step of the diagram, s.

    Returns
    -------
    shad_blocks.Diagram
        The ``controller_admittance`` diagram.
    """
    return admittance_controller(th_i=P.TH_I, M=P.M, B=P.B, export_clearance=False, dt=dt, name="controller_admittance")


def plant(dt: float = 1e-3) -> sb.Diagram:
    """The simulated robot of ``admittance`` alone (its blocks under ``robot/``).

    Parameters
    ----------
    dt : float
        Base step of the diagram, s.

    Returns
    -------
    shad_blocks.Diagram
        The ``plant`` diagram: inputs ``w_cmd``, ``f_human``; outputs
        ``q_enc``, ``f_meas``, ``x_handle``, ``limit``.
    """
    d = sb.Diagram("plant", dt=dt)
    d.add("robot", simulated_robot(th_i=P.TH_I))
    d.export_input("w_cmd", "robot.w_cmd", description="joint speed commands")
    d.export_input("f_human", "robot.f_human", description="force of the operator on the handle")
    for name in ("q_enc", "f_meas", "x_handle", "limit"):
        d.export_output(name, f"robot.{name}")
    return d


__all__ = ["admittance", "controller_admittance", "plant", "tracking"]
