"""doStep throughput of exported native FMUs: a small C master vs fmpy, plus the sb.FMU block's overhead.

For each FMU (the SHAD ``admittance`` example, and a small core diagram: a
second-order transfer function), exported with shad_fmi as a native FMI 2.0
FMU at dt = 1 ms and extracted once, the same loop of N steps
(set one input ``u_k = A sin(w k dt)``, ``doStep(k dt, dt)``, get one
output) runs

* in ``benchmarks/fmu_c_master.c``, compiled here with gcc (dlopen the
  binary, fmi2Instantiate, setup / enter / exit initialisation, the loop);
* in Python through fmpy's ``FMU2Slave`` high-level methods
  (``setReal([vr], [u])``, ``doStep``, ``getReal([vr])``);
* in Python through fmpy's low-level calls with preallocated ctypes arrays
  (``fmi2SetReal(c, vr, 1, value)``, ``fmi2DoStep``, ``fmi2GetReal``).

It prints one table (steps/s and us/step, best of several repeats) and the
largest difference between the C master's outputs and fmpy's (they run the
same binary, so it should be 0). The last rows are the ``sb.FMU`` import
block's per-step overhead over a native block, measured with the helpers of
``benchmarks/fmu_import.py`` on its one-state FMU. For scale, one row
drives the small diagram exported through the python route (pythonfmu; N/20
steps): fmpy only, since that binary runs inside a Python process.

Figures depend on the machine and its load: they are printed, never asserted.

Run: python benchmarks/fmu_doStep.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import functools
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import control
import numpy as np
import shad_fmi
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2True, fmi2ValueReference
from shad_diagrams.examples import admittance

import shad_blocks as sb

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import fmu_import  # noqa: E402  (the import block's measurement, reused)

DT = 1e-3
AMPLITUDE, OMEGA = 20.0, 7.0  # the input: u_k = AMPLITUDE * sin(OMEGA * k * DT)


def lti(dt: float = DT) -> sb.Diagram:
    """A small core diagram: u -> 1 / (0.01 s^2 + 0.1 s + 1) -> y (two states)."""
    d = sb.Diagram("lti2", dt=dt)
    d.add("tf", sb.TransferFunction(control.tf([1.0], [0.01, 0.1, 1.0])))
    d.export_input("u", "tf")
    d.export_output("y", "tf")
    return d


#: name -> (diagram factory, input variable, output variable)
CASES = {
    "admittance (SHAD loop)": (admittance, "f_human[0]", "x_handle[0]"),
    "lti2 (core, 2 states)": (lti, "u", "y"),
}


def build_master(tmp: Path) -> Path:
    import fmpy

    exe = tmp / "fmu_c_master"
    headers = Path(fmpy.__file__).parent / "c-code"
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise SystemExit("fmu_doStep: no C compiler (gcc) found")
    cmd = [cc, "-O2", "-I", str(headers), str(HERE / "fmu_c_master.c"), "-ldl", "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True)
    return exe


def c_master(
    exe: Path, unzip: str, md: object, vin: int, vout: int, n: int, repeats: int, out: Path
) -> tuple[float, np.ndarray]:
    """Best us/step of the C master, and its outputs."""
    best = math.inf
    for _ in range(repeats):
        args = [str(exe), unzip, md.coSimulation.modelIdentifier, md.guid, repr(DT), str(n), str(vin), str(vout),
                repr(AMPLITUDE), repr(OMEGA), str(out)]  # fmt: skip
        line = subprocess.run(args, check=True, capture_output=True, text=True).stdout.split()
        best = min(best, float(line[line.index("us_per_step") + 1]))
    return best, np.fromfile(out, dtype=np.float64)


def new_slave(unzip: str, md: object) -> FMU2Slave:
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s


def fmpy_high(unzip: str, md: object, vin: int, vout: int, n: int, repeats: int) -> tuple[float, np.ndarray]:
    """Best us/step through FMU2Slave's setReal / doStep / getReal, and the outputs of the last run."""
    u = AMPLITUDE * np.sin(OMEGA * np.arange(n) * DT)
    best, y = math.inf, np.empty(n)
    for _ in range(repeats):
        s = new_slave(unzip, md)
        out: list[float] = []

        def run(s: FMU2Slave = s, out: list[float] = out) -> None:
            for k in range(n):
                s.setReal([vin], [float(u[k])])
                s.doStep(k * DT, DT)
                out.append(s.getReal([vout])[0])

        best = min(best, fmu_import.best(run, 1))
        y = np.array(out)
        s.terminate()
        s.freeInstance()
    return best / n * 1e6, y


def _low_level_loop(s: FMU2Slave, vin: int, vout: int, u: np.ndarray, out: np.ndarray) -> None:
    vr_in, vr_out = (fmi2ValueReference * 1)(vin), (fmi2ValueReference * 1)(vout)
    value, result = (fmi2Real * 1)(), (fmi2Real * 1)()
    c, set_real, get_real, do_step = s.component, s.fmi2SetReal, s.fmi2GetReal, s.fmi2DoStep
    for k in range(len(u)):
        value[0] = u[k]
        set_real(c, vr_in, 1, value)
        do_step(c, k * DT, DT, fmi2True)
        get_real(c, vr_out, 1, result)
        out[k] = result[0]


def fmpy_low(unzip: str, md: object, vin: int, vout: int, n: int, repeats: int) -> tuple[float, np.ndarray]:
    """Best us/step through fmpy's low-level fmi2SetReal / fmi2DoStep / fmi2GetReal with preallocated arrays."""
    u = AMPLITUDE * np.sin(OMEGA * np.arange(n) * DT)
    best, y = math.inf, np.empty(n)
    for _ in range(repeats):
        s = new_slave(unzip, md)
        y = np.empty(n)
        best = min(best, fmu_import.best(functools.partial(_low_level_loop, s, vin, vout, u, y), 1))
        s.terminate()
        s.freeInstance()
    return best / n * 1e6, y


def import_block_overhead(tmp: Path, n: int, repeats: int) -> float:
    """us/step of the sb.FMU block over a native Integrator (fmu_import.py's one-state FMU and diagrams)."""
    t_end = n * DT
    native = fmu_import.around(sb.Integrator())
    native.compile()
    t_native = fmu_import.best(lambda: native.simulate(t_end, log=["b.y"], mode="interpreted"), repeats) / (n + 1) * 1e6
    path = Path(shad_fmi.export_fmu(fmu_import.one_state(), tmp / "one_state.fmu", 2))
    d = fmu_import.around(sb.FMU(path))
    d.compile()
    total = fmu_import.best(lambda: d.simulate(t_end, log=["b.y"], mode="interpreted"), repeats) / (n + 1) * 1e6
    return total - t_native


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    n, r = args.steps, args.repeats
    print(f"FMI 2.0 native FMUs, dt = {DT:g} s, {n} steps, best of {r}; one input set and one output read per step")
    print(f"{'FMU':26} {'master':28} {'steps/s':>12} {'us/step':>9}")
    with tempfile.TemporaryDirectory(prefix="fmu_doStep-") as tmpdir:
        tmp = Path(tmpdir)
        exe = build_master(tmp)
        diffs = []
        for label, (factory, in_name, out_name) in CASES.items():
            path = shad_fmi.export_fmu(factory(dt=DT), tmp / f"case{len(diffs)}.fmu", 2)
            md = read_model_description(str(path))
            vr = {v.name: v.valueReference for v in md.modelVariables}
            unzip = extract(str(path), str(tmp / f"unzip-{len(diffs)}"))
            vin, vout = vr[in_name], vr[out_name]
            t_c, y_c = c_master(exe, unzip, md, vin, vout, n, r, tmp / "y.bin")
            t_hi, y_hi = fmpy_high(unzip, md, vin, vout, n, r)
            t_lo, y_lo = fmpy_low(unzip, md, vin, vout, n, r)
            for master, t in (("C master (fmu_c_master.c)", t_c), ("fmpy FMU2Slave high level", t_hi),
                              ("fmpy low-level calls", t_lo)):  # fmt: skip
                print(f"{label:26} {master:28} {1e6 / t:12,.0f} {t:9.3f}")
            diff = max(float(np.max(np.abs(y_c - y_hi))), float(np.max(np.abs(y_c - y_lo))))
            diffs.append((label, out_name, diff, float(np.max(np.abs(y_c)))))
        # the python route (pythonfmu) for scale: fmpy only, since its binary needs the Python process
        py_path = shad_fmi.export_fmu(lti(), tmp / "lti2_python.fmu", 2, route="python")
        md = read_model_description(str(py_path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        unzip = extract(str(py_path), str(tmp / "unzip-python"))
        t_py, _ = fmpy_high(unzip, md, vr["u"], vr["y"], max(n // 20, 10), r)
        print(f"{'lti2, python route FMU':26} {'fmpy FMU2Slave high level':28} {1e6 / t_py:12,.0f} {t_py:9.3f}")
        over = import_block_overhead(tmp, n, r)
        print(f"{'one_state (fmu_import.py)':26} {'sb.FMU block':28} {'':>12} {over:9.3f}  (over a native block)")
    for label, out_name, diff, scale in diffs:
        print(f"{label}: max |C master - fmpy| of {out_name} over {n} steps = {diff:.3g} (max |{out_name}| = "
              f"{scale:.3g})")  # fmt: skip


if __name__ == "__main__":
    main()
