"""The demo study: a one-axis admittance loop, simulated, plotted and saved.

It is the smallest complete use of the framework (python-control transfer
function, integrator, feedback gain) and checks itself against the
closed-form response before it writes anything.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np

import shad_blocks as sb


def admittance_axis(M: float = 100.0, B: float = 100.0, dt: float = 1e-3) -> sb.Diagram:
    """Force step -> A(s) = 1/(M s + B) -> position, one axis (Table III, experiment 1).

    Parameters
    ----------
    M, B : float
        Admittance mass (kg) and damping (N s/m).
    dt : float
        Base step, s.
    """
    d = sb.Diagram("admittance_axis", dt=dt)
    d.add("force", sb.Step(amplitude=10.0, t_step=1.0, unit="N"))
    d.add("adm", sb.TransferFunction(control.tf([1.0], [M, B]), unit_in="N", unit_out="m/s"))
    d.add("pos", sb.Integrator(unit_in="m/s", unit_out="m"))
    d.connect("force", "adm")
    d.connect("adm", "pos")
    return d


@dataclass
class DemoStudy:
    """Configuration of the demo (``shad-blocks reproduce demo --param demo.M=200``).

    Parameters
    ----------
    M, B : float
        Admittance mass (kg) and damping (N s/m), > 0.
    t_end : float
        Simulated time, s (> 1: the force steps at 1 s).
    """

    M: float = 100.0
    B: float = 100.0
    t_end: float = 20.0

    def __post_init__(self) -> None:
        for name in ("M", "B"):
            if not getattr(self, name) > 0:
                raise sb.ParameterError(f"DemoStudy: parameter {name!r} must be > 0, got {getattr(self, name)!r}")
        if not self.t_end > 1.0:
            raise sb.ParameterError(
                f"DemoStudy: parameter 't_end' must be > 1 s (the force steps at 1 s), got {self.t_end!r}"
            )


def run(out: Path, study: DemoStudy | None = None) -> dict:
    """Simulate the demo diagram; write ``demo.csv``, ``demo.png`` and ``demo.json`` into ``out``.

    Parameters
    ----------
    out : Path
        Output folder.
    study : DemoStudy, optional
        M, B and the simulated time (default: Table III experiment 1, 20 s).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    study = study or DemoStudy()
    M, B, t_end = study.M, study.B, study.t_end
    res = admittance_axis(M, B).simulate(t_end)
    t = res.t
    v_exact = np.where(t >= 1.0, 10.0 / B * (1 - np.exp(-(B / M) * (t - 1.0))), 0.0)
    x_exact = np.where(t >= 1.0, 10.0 / B * ((t - 1.0) - (M / B) * (1 - np.exp(-(B / M) * (t - 1.0)))), 0.0)
    summary = {
        "diagram": "admittance_axis",
        "M": M,
        "B": B,
        "corner_frequency_rad_s": B / M,
        "final_position_m": float(res["pos"][-1]),
        "final_position_exact_m": float(x_exact[-1]),
        "max_velocity_error_m_s": float(np.max(np.abs(res["adm"] - v_exact))),
        "relative_position_error": float(abs(res["pos"][-1] / x_exact[-1] - 1)),
    }
    if not summary["relative_position_error"] < 1e-3 or not math.isfinite(summary["final_position_m"]):
        raise RuntimeError(f"demo diagram disagrees with the closed form: {summary}")
    out.mkdir(parents=True, exist_ok=True)
    res.to_csv(out / "demo.csv")
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    a1.plot(t, res["adm"], label="simulated V_d")
    a1.plot(t, v_exact, "--", label="closed form")
    a1.set_ylabel("velocity [m/s]")
    a1.legend()
    a2.plot(t, res["pos"], label="simulated X_d")
    a2.plot(t, x_exact, "--", label="closed form")
    a2.set_ylabel("position [m]")
    a2.set_xlabel("t [s]")
    a2.legend()
    fig.suptitle(f"Admittance 1/(Ms+B), M={M:g} kg, B={B:g} Ns/m, 10 N step at 1 s")
    fig.tight_layout()
    fig.savefig(out / "demo.png", dpi=120)
    plt.close(fig)
    (out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
