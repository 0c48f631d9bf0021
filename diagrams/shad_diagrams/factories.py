"""Factories for the paper's diagrams.

Each takes the robot as an argument: the simulated robot of
:func:`shad_blocks.shad.robot.simulated_robot` (default), an imported plant
FMU wrapped in a subsystem with the same ports, or the hardware I/O
subsystem. The robot needs the input ``w_cmd`` and the outputs ``q_enc`` and
(for admittance control) ``f_meas``; ``f_human`` and ``x_handle`` are used
when present (simulation only).

=======================  ==========================================================
factory                  diagram
=======================  ==========================================================
:func:`tracking_loop`    Fig. 3: position tracking, eq. 4 or eq. 6a (avoidance),
                         optional P compensation of speed-command noise
:func:`admittance_loop`  Fig. 4: admittance control with avoidance (eq. 6a, 11),
                         optional P compensation and a simulated operator
=======================  ==========================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

import shad_blocks as sb
from shad_blocks.shad import params as P
from shad_blocks.shad.controller import Admittance, PCompensation, VelocityCommand
from shad_blocks.shad.robot import simulated_robot
from shad_blocks.shad.sensors import EncoderToAbsolute
from shad_blocks.shad.trajectory import WaypointTrajectory


def _check_robot(robot: sb.Block, needs: tuple[str, ...], outs: tuple[str, ...]) -> None:
    missing = [f"input {n!r}" for n in needs if n not in robot.inputs]
    missing += [f"output {n!r}" for n in outs if n not in robot.outputs]
    if missing:
        raise sb.WiringError(
            f"robot subsystem {getattr(robot, 'name', type(robot).__name__)!r} lacks {', '.join(missing)}; "
            "it must export the ports of shad_blocks.shad.robot.ROBOT_INPUTS / ROBOT_OUTPUTS"
        )


def _controller_tail(d: sb.Diagram, th_i: Any, compensation: bool, Kq: Any, *, robot: bool = True) -> str:
    """Encoders -> absolute q -> velocity command [-> P compensation]; returns the command port.

    With ``robot`` the encoders come from ``robot.q_enc`` and the command goes
    to ``robot.w_cmd``; otherwise the caller exports both.
    """
    d.add("q_abs", EncoderToAbsolute(th_i=th_i))
    d.connect("q_abs", "vc.q")
    command = "vc.w_cmd"
    if compensation:
        d.add("pcomp", PCompensation(th_i=th_i, Kq=Kq))
        d.connect("vc.w_cmd", "pcomp.w_cmd")
        d.connect("q_abs", "pcomp.q")
        command = "pcomp.w_out"
    if robot:
        d.connect("robot.q_enc", "q_abs")
        d.connect(command, "robot.w_cmd")
    return command


def _admittance_front(
    d: sb.Diagram, adm: sb.Block, avoidance: bool, controller: Mapping[str, Any] | None, links: Any
) -> None:
    """F_D = 0 -> admittance ``adm`` (eq. 11) -> X_d, V_d -> velocity command (its q and F_S left to the caller)."""
    d.add("f_d", sb.Constant(np.zeros(3), unit="N"))
    d.add("adm", adm)
    d.add("vc", VelocityCommand(avoidance=avoidance, a=links, **dict(controller or {})))
    d.connect("f_d", "adm.f_d")
    d.connect("adm.x_d", "vc.x_d")
    d.connect("adm.v_d", "vc.v_d")


def _live_controller(
    d: sb.Diagram,
    adm: sb.Block,
    th_i: Any,
    avoidance: bool,
    controller: Mapping[str, Any] | None,
    compensation: bool,
    Kq: Any,
    links: Any,
    export_clearance: bool,
) -> None:
    """The controller with the robot's ports as its own (``q_enc``, ``f_meas`` in; ``w_cmd``, ``D``, ``x_d`` out)."""
    _admittance_front(d, adm, avoidance, controller, links)
    command = _controller_tail(d, th_i, compensation, Kq, robot=False)
    d.export_input("q_enc", "q_abs.q_enc", description="encoder positions relative to th_i")
    d.export_input("f_meas", "adm.f_s", description="measured force F_S")
    d.export_output("w_cmd", command, description="joint speed commands")
    if export_clearance:
        d.export_output("D", "vc.D", description="link clearances")
    d.export_output("x_d", "adm.x_d", description="desired handle position")


def tracking_loop(
    robot: sb.Block | None = None,
    *,
    trajectory: WaypointTrajectory,
    th_i: Any = P.TH_I,
    avoidance: bool = True,
    controller: Mapping[str, Any] | None = None,
    compensation: bool = False,
    Kq: Any = P.KQ,
    dt: float = 1e-3,
    name: str = "tracking",
) -> sb.Diagram:
    """The position controller of Fig. 3 (eq. 4, or eq. 6a with ``avoidance``).

    Parameters
    ----------
    robot : Block, optional
        Robot subsystem (default: ``simulated_robot(th_i=th_i)``, drive plant).
    trajectory : WaypointTrajectory
        Reference X_d, V_d.
    th_i : array_like, shape (4,)
        Initial joint positions (the encoders' zero).
    avoidance : bool
        Null-space obstacle avoidance on (eq. 6a) or off (eq. 4).
    controller : mapping, optional
        Options of :class:`~shad_blocks.shad.controller.VelocityCommand` (Kp, gamma, kg, ...).
    compensation : bool
        Insert the P noise compensation of Fig. 3 with gain ``Kq``.
    Kq : array_like, shape (4,)
        P compensation gains (1/s).
    dt : float
        Base step (1 ms: the paper's 1 kHz).
    name : str
        Diagram name.

    Ports
    -----
    None exported: a closed loop. Log ``vc.D``, ``vc.e``, ``vc.f``, ``q_abs``.
    """
    robot = robot if robot is not None else simulated_robot(th_i=th_i)
    _check_robot(robot, ("w_cmd",), ("q_enc",))
    d = sb.Diagram(name, dt=dt)
    d.add("robot", robot)
    d.add("traj", trajectory)
    d.add("vc", VelocityCommand(avoidance=avoidance, **dict(controller or {})))
    d.connect("traj.x_d", "vc.x_d")
    d.connect("traj.v_d", "vc.v_d")
    _controller_tail(d, th_i, compensation, Kq)
    if "f_human" in robot.inputs:
        d.add("no_push", sb.Constant(np.zeros(3), unit="N"))
        d.connect("no_push", "robot.f_human")
    return d


def admittance_loop(
    robot: sb.Block | None = None,
    *,
    M: Any = P.M,
    B: Any = P.B,
    th_i: Any = P.TH_I,
    operator: sb.Block | None = None,
    avoidance: bool = True,
    controller: Mapping[str, Any] | None = None,
    compensation: bool = True,
    Kq: Any = P.KQ,
    links: Any = P.LINKS,
    dt: float = 1e-3,
    name: str = "admittance",
) -> sb.Diagram:
    """Admittance control with null-space avoidance (Fig. 4, eq. 6a and 11).

    ``F_D = 0`` (full backdrivability); the measured force drives
    ``A(s) = 1/(M s + B)`` per axis, whose ``V_d`` and ``X_d`` feed the
    velocity command.

    Parameters
    ----------
    robot : Block, optional
        Robot subsystem (default: ``simulated_robot(th_i=th_i)``).
    M, B : float or array_like, shape (3,)
        Admittance mass (kg) and damping (N s/m); batchable.
    th_i : array_like, shape (4,)
        Initial joint positions.
    operator : Block, optional
        A simulated operator (input ``x_handle`` (3,), output ``f_human``
        (3,)). Without one, ``f_human`` becomes an exported input of the
        diagram (drive it with ``inputs={"f_human": ...}``).
    avoidance : bool
        Null-space obstacle avoidance on or off.
    controller : mapping, optional
        Options of :class:`~shad_blocks.shad.controller.VelocityCommand`.
    compensation : bool
        P noise compensation (Fig. 3) on or off.
    Kq : array_like, shape (4,)
        Its gains (1/s).
    links : array_like, shape (3,)
        Link lengths for the start position X_d(0) = FK(th_i).
    dt : float
        Base step.
    name : str
        Diagram name.

    Ports
    -----
    f_human : in, (3,), N (only without ``operator`` and with a simulated robot).
    """
    robot = robot if robot is not None else simulated_robot(th_i=th_i)
    _check_robot(robot, ("w_cmd",), ("q_enc", "f_meas"))
    d = sb.Diagram(name, dt=dt)
    d.add("robot", robot)
    _admittance_front(d, Admittance(M=M, B=B, x_d0=start_position(th_i, links)), avoidance, controller, links)
    d.connect("robot.f_meas", "adm.f_s")
    _controller_tail(d, th_i, compensation, Kq)
    if "f_human" in robot.inputs:
        if operator is not None:
            d.add("operator", operator)
            d.connect("robot.x_handle", "operator.x_handle")
            d.connect("operator.f_human", "robot.f_human")
        else:
            d.export_input("f_human", "robot.f_human")
    elif operator is not None:
        raise sb.WiringError("admittance_loop: a simulated operator needs a robot with an f_human input")
    return d


def admittance_controller(
    *,
    M: Any = P.M,
    B: Any = P.B,
    th_i: Any = P.TH_I,
    avoidance: bool = True,
    controller: Mapping[str, Any] | None = None,
    compensation: bool = True,
    Kq: Any = P.KQ,
    links: Any = P.LINKS,
    export_clearance: bool = True,
    dt: float = 1e-3,
    name: str = "admittance_controller",
) -> sb.Diagram:
    """The controller of :func:`admittance_loop` alone, with the robot's ports as its own.

    This is what runs live (the robot replaced by hardware I/O) and what is
    exported as the controller FMU: the blocks and their paths are those of
    :func:`admittance_loop` (``adm``, ``vc``, ``q_abs``, ``pcomp``), so
    parameter names and noise streams agree between the two.

    Parameters
    ----------
    M, B : float or array_like, shape (3,)
        Admittance mass (kg) and damping (N s/m); batchable.
    th_i : array_like, shape (4,)
        Joint positions where the encoders read zero.
    avoidance : bool
        Null-space obstacle avoidance on (eq. 6a) or off (eq. 4).
    controller : mapping, optional
        Options of :class:`~shad_blocks.shad.controller.VelocityCommand`.
    compensation : bool
        P noise compensation on or off.
    Kq : array_like, shape (4,)
        Its gains (1/s).
    links : array_like, shape (3,)
        Link lengths.
    export_clearance : bool
        Also export the clearances ``D`` (for the safety supervisor).
    dt : float
        Base step.
    name : str
        Diagram name.

    Ports
    -----
    q_enc : in, (4,), m and rad. Encoder positions relative to th_i.
    f_meas : in, (3,), N. Measured force F_S.
    w_cmd : out, (4,), m/s and rad/s. Joint speed commands.
    D : out, (3,), m. Link clearances (with ``export_clearance``).
    x_d : out, (3,), m. Desired handle position.
    """
    d = sb.Diagram(name, dt=dt)
    adm = Admittance(M=M, B=B, x_d0=start_position(th_i, links))
    _live_controller(d, adm, th_i, avoidance, controller, compensation, Kq, links, export_clearance)
    return d


def start_position(th_i: Any, links: Any = P.LINKS) -> np.ndarray:
    """End-effector position of the joint vector ``th_i`` (what X_d starts from).

    Parameters
    ----------
    th_i : array_like, shape (4,)
        Joint vector [s1 m, th2, th3, th4 rad].
    links : array_like, shape (3,)
        Link lengths, m.
    """
    from shad_blocks.shad.kinematics import forward_kinematics

    return forward_kinematics(np.asarray(th_i, dtype=float), links)


__all__ = ["admittance_controller", "admittance_loop", "start_position", "tracking_loop"]
