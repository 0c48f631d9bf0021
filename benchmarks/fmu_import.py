"""Per-step cost of driving an exported native FMU from Python: fmpy's FMU2Slave vs the sb.FMU block.

The FMU is a one-state diagram (an integrator: input u, output y) exported
with shad_fmi at dt = 1 ms, so nearly all of a step is call overhead. Timed,
best of several repeats, in us per step (one set-inputs / doStep /
get-outputs cycle):

* ``FMU2Slave high level``: ``setReal([vr], [u]); doStep(t, h); getReal([vr])``
  in a plain Python loop (what a hand-written fmpy master does);
* ``sb.FMU block``: the FMU inside a diagram (a Sine source driving it),
  minus the same diagram with a native Integrator in its place: the block's
  overhead over a native block (its one call path: the C functions fmpy
  declared, with preallocated ctypes arguments, every status checked).

Run: python benchmarks/fmu_import.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import shad_fmi
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

import shad_blocks as sb

DT = 1e-3


def one_state() -> sb.Diagram:
    d = sb.Diagram("one_state", dt=DT)
    d.add("i", sb.Integrator())
    d.export_input("u", "i")
    d.export_output("y", "i")
    return d


def around(block: sb.Block) -> sb.Diagram:
    d = sb.Diagram("bench", dt=DT)
    d.add("src", sb.Sine(amplitude=1.0, frequency=2.0))
    d.add("b", block)
    d.connect("src", "b.u")
    return d


def best(fn: Callable[[], object], repeats: int) -> float:
    out = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def high_level(path: Path, version: int, steps: int, repeats: int, tmp: Path) -> float:
    md = read_model_description(str(path))
    unzip = extract(str(path), str(tmp / f"unzip{version}"))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    cls = FMU2Slave if version == 2 else FMU3Slave
    s = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate()
    if version == 2:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        setter, getter = s.setReal, s.getReal
    else:
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        setter, getter = s.setFloat64, s.getFloat64
    vin, vout = [vr["u"]], [vr["y"]]
    k = [0]

    def run() -> None:
        k0 = k[0]
        for j in range(k0, k0 + steps):
            setter(vin, [1.0])
            s.doStep(j * DT, DT)
            getter(vout)
        k[0] += steps

    t = best(run, repeats)
    s.terminate()
    s.freeInstance()
    return t / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    n, r = args.steps, args.repeats
    t_end = n * DT
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        native = around(sb.Integrator())
        native.compile()
        t_native = best(lambda: native.simulate(t_end, log=["b.y"], mode="interpreted"), r) / (n + 1) * 1e6
        print(f"native Integrator in the diagram:       {t_native:7.2f} us/step (the diagram itself)")
        for version in (2, 3):
            path = Path(shad_fmi.export_fmu(one_state(), tmp / f"one_state_fmi{version}.fmu", version))
            hl = high_level(path, version, n, r, tmp)
            name = "FMU2Slave" if version == 2 else "FMU3Slave"
            print(f"FMI {version}: {name} high level loop:      {hl:7.2f} us/step")
            d = around(sb.FMU(path))
            d.compile()
            total = best(lambda d=d: d.simulate(t_end, log=["b.y"], mode="interpreted"), r) / (n + 1) * 1e6
            print(
                f"FMI {version}: sb.FMU block                  {total:7.2f} us/step in the diagram, "
                f"{total - t_native:5.2f} us/step over the native block"
            )


if __name__ == "__main__":
    main()
