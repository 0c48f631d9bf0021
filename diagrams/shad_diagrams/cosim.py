"""The co-simulation showcase: a 1-D admittance controller and a drive plant as two diagrams.

Each diagram can be simulated as a subsystem of :func:`loop` (the monolithic
reference) or exported as an FMU and imported back with ``sb.FMU`` (the
co-simulation); :func:`loop` takes either kind of block for ``ctrl`` and
``plant``, so both runs share one wiring.

* :func:`controller` -- inputs ``force`` [N], ``x_meas`` [m]; outputs
  ``v_cmd`` [m/s], ``x_ref`` [m]::

      v_adm = 1/(M s + B) force          (ZOH: strictly proper, no feedthrough)
      x_ref = integral of v_adm          (forward Euler)
      v_cmd = v_adm + Kp (x_ref - x_meas)   (direct feedthrough from x_meas only)

* :func:`plant` -- input ``v_cmd``; outputs ``x``, ``v``: a first-order
  speed drive ``v = 1/(tau s + 1) v_cmd`` (ZOH) and ``x = integral of v``
  (forward Euler). No feedthrough.

* :func:`loop` -- native blocks around them: the operator's force (a step
  and a sine) plus an environment spring ``-k_env x`` drive ``ctrl.force``;
  ``ctrl.v_cmd -> plant.v_cmd`` and ``plant.x -> ctrl.x_meas`` close the loop.

When both are imported as FMUs, the co-simulation differs from the monolithic
diagram only on the FMU-to-FMU connection that ends in a direct-feedthrough
input (:data:`FEEDTHROUGH_LINKS`: ``plant.x -> ctrl.x_meas``): the
controller's ``v_cmd`` at t_k sees ``x_meas`` of t_(k-1). ``loop(...,
delay=FEEDTHROUGH_LINKS)`` inserts a UnitDelay exactly there and reproduces the
co-simulation.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import control

import shad_blocks as sb

#: default physical parameters (SI)
M, B, KP, TAU, K_ENV = 2.0, 10.0, 20.0, 0.05, 50.0

#: every connection between the two subsystems (FMUs when imported)
FMU_LINKS = (("ctrl.v_cmd", "plant.v_cmd"), ("plant.x", "ctrl.x_meas"))
#: the FMU-to-FMU connections that end in a direct-feedthrough input: where co-simulation delays by one step
FEEDTHROUGH_LINKS = (("plant.x", "ctrl.x_meas"),)


def controller(dt: float = 1e-3, M: float = M, B: float = B, Kp: float = KP) -> sb.Diagram:
    """The admittance controller: force and measured position in, velocity command out.

    Parameters
    ----------
    dt : float
        Base step, s.
    M, B : float
        Admittance mass (kg) and damping (N s/m).
    Kp : float
        Position feedback gain, 1/s.
    """
    d = sb.Diagram("adm_controller", dt=dt)
    d.add("adm", sb.TransferFunction(control.tf([1.0], [M, B]), method="zoh"))
    d.add("x_ref", sb.Integrator(method="forward_euler"))
    d.add("err", sb.Sum("+-"))
    d.add("kp", sb.Gain(Kp))
    d.add("v_cmd", sb.Sum("++"))
    d.export_input("force", "adm")
    d.export_input("x_meas", "err.u2")
    d.connect("adm", "x_ref")
    d.connect("x_ref", "err.u1")
    d.connect("err", "kp")
    d.connect("adm", "v_cmd.u1")
    d.connect("kp", "v_cmd.u2")
    d.export_output("v_cmd", "v_cmd")
    d.export_output("x_ref", "x_ref")
    return d


def plant(dt: float = 1e-3, tau: float = TAU) -> sb.Diagram:
    """The first-order speed drive with its position integrator.

    Parameters
    ----------
    dt : float
        Base step, s.
    tau : float
        Time constant of the speed loop, s.
    """
    d = sb.Diagram("drive_plant", dt=dt)
    d.add("drive", sb.TransferFunction(control.tf([1.0], [tau, 1.0]), method="zoh"))
    d.add("pos", sb.Integrator(method="forward_euler"))
    d.export_input("v_cmd", "drive")
    d.connect("drive", "pos")
    d.export_output("x", "pos")
    d.export_output("v", "drive")
    return d


def loop(
    ctrl: sb.Block,
    plant_block: sb.Block,
    dt: float = 1e-3,
    *,
    delay: Iterable[tuple[str, str]] = (),
    disturbance: bool = False,
    k_env: float = K_ENV,
) -> sb.Diagram:
    """The closed loop around ``ctrl`` and ``plant_block`` (subsystems or ``sb.FMU`` blocks).

    Parameters
    ----------
    ctrl : Block
        The controller (:func:`controller`, or its FMU).
    plant_block : Block
        The plant (:func:`plant`, or its FMU).
    dt : float
        Base step, s.
    delay : iterable of (str, str)
        Connections (``(src, dst)`` as in ``FMU_LINKS``) that get a ``UnitDelay``
        (x0 = 0, the FMU inputs' start value).
    disturbance : bool
        Add an exported input ``d`` to the velocity command
        (``plant.v_cmd = ctrl.v_cmd + d``), e.g. for an impulse response.
    k_env : float
        Stiffness of the environment spring (``-k_env x`` is added to the controller's force), N/m.
    """
    delayed = set(delay)
    unknown = delayed - set(FMU_LINKS)
    if unknown:
        raise ValueError(f"loop: delay names unknown connections {sorted(unknown)}; known: {FMU_LINKS}")
    d = sb.Diagram("adm_cosim", dt=dt)
    d.add("ctrl", ctrl)
    d.add("plant", plant_block)
    d.add("push", sb.Step(amplitude=10.0, t_step=0.2))
    d.add("wobble", sb.Sine(amplitude=2.0, frequency=1.0))
    d.add("env", sb.Gain(-k_env))
    d.add("fsum", sb.Sum("+++"))
    d.connect("push", "fsum.u1")
    d.connect("wobble", "fsum.u2")
    d.connect("env", "fsum.u3")
    d.connect("fsum", "ctrl.force")
    d.connect("plant.x", "env")

    def link(src: str, dst: str, key: tuple[str, str] | None = None) -> None:
        if (key or (src, dst)) in delayed:
            name = "delay_" + dst.replace(".", "_")
            d.add(name, sb.UnitDelay(x0=0.0))
            d.connect(src, name)
            src = name
        d.connect(src, dst)

    if disturbance:
        d.add("dsum", sb.Sum("++"))
        link("ctrl.v_cmd", "dsum.u1", key=("ctrl.v_cmd", "plant.v_cmd"))
        d.export_input("d", "dsum.u2")
        d.connect("dsum", "plant.v_cmd")
    else:
        link("ctrl.v_cmd", "plant.v_cmd")
    link("plant.x", "ctrl.x_meas")
    return d


def export_pair(out_dir: str | Path, fmi_version: int = 2, dt: float = 1e-3) -> tuple[Path, Path]:
    """Export :func:`controller` and :func:`plant` as FMUs into ``out_dir``; returns their paths.

    Parameters
    ----------
    out_dir : str or Path
        Folder for the two ``.fmu`` files.
    fmi_version : {2, 3}
        FMI version of the export.
    dt : float
        Base step of both diagrams, s.
    """
    from shad_fmi import export_fmu

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = export_fmu(controller(dt), out / f"adm_controller_fmi{fmi_version}.fmu", fmi_version)
    p = export_fmu(plant(dt), out / f"drive_plant_fmi{fmi_version}.fmu", fmi_version)
    return Path(c), Path(p)
