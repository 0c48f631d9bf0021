"""A diagram with continuous states exported as a native C co-simulation FMU: its ode4 solver inside.

The FMU validates with fmpy and, driven tick by tick, reproduces ``simulate()`` (ode4, the default
solver of both) to 1e-12; the exported input feeds a continuous block through a feedthrough path.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
import shad_fmi
from fmpy.validation import validate_fmu
from fmu_harness import Fmu, run_fmu

import shad_blocks as sb


def _plant() -> sb.Diagram:
    # force -> continuous admittance 1/(M s + B) -> continuous position integrator, a spring back
    d = sb.Diagram("cont_plant", dt=1e-3)
    d.add("sum", sb.Sum("+-"))
    d.add("adm", sb.TransferFunction(control.tf([1.0], [2.0, 3.0]), method="continuous"))
    d.add("pos", sb.Integrator(x0=0.05, method="continuous"))
    d.add("spring", sb.Gain(40.0))
    d.add("lag", sb.UnitDelay())
    d.export_input("force", "sum.u1")
    d.connect("spring", "sum.u2")
    d.connect("sum", "adm")
    d.connect("adm", "pos")
    d.connect("pos", "spring")
    d.connect("pos", "lag")
    d.export_output("position", "pos")
    d.export_output("velocity", "adm")
    d.export_output("delayed", "lag")
    return d


@pytest.mark.parametrize("version", [2, 3])
def test_a_continuous_diagram_exports_validates_and_reproduces_simulate(version: int, tmp_path: Path) -> None:
    d = _plant()
    path = shad_fmi.export_fmu(d, tmp_path / f"cont{version}.fmu", version, extra_cflags=("-Wall", "-Werror"))
    assert validate_fmu(str(path)) == []
    n = 2000
    t = np.arange(n + 1) * d.dt
    force = np.where(t >= 0.2, 1.5, 0.0) + 0.3 * np.sin(7.0 * t)
    res = d.simulate(n * d.dt, inputs={"force": force}, mode="interpreted")
    assert res.meta["solver"] == "ode4"
    fmu = Fmu(path, tmp_path / "unzip")
    fmu.init()
    got = run_fmu(fmu, {"force": force}, {"position": (), "velocity": (), "delayed": ()}, n, d.dt)
    fmu.close()
    for name in ("position", "velocity", "delayed"):
        np.testing.assert_allclose(got[name], res[name], rtol=0, atol=1e-12, err_msg=name)
    assert np.ptp(got["position"]) > 0.01  # the plant moved
