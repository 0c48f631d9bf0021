"""A refused call on a python-route FMU frees nothing twice (the segfault of test_sweep + test_python_route_types).

pythonfmu's and pythonfmu3's binaries release the slave instance, its class
and its log queue when a slave method raises, and again at ``freeInstance``
(see :mod:`shad_fmi.python_slave_refs`). The freed instance was found by a
later garbage collection: a segfault some tests on, in whatever ran next.
These tests run in a subprocess (a crash fails the test instead of killing
pytest) under ``PYTHONMALLOC=debug``, whose allocator overwrites freed memory,
so a use after free crashes at once instead of now and then.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Instantiate, make one refused call (a value reference no variable has, or a
#: blob that is no serialised state), free, collect; a few rounds, then count
#: the slave instances still alive.
ROUNDS_SCRIPT = """
import gc, json, sys
from pathlib import Path
import shad_fmi
from fmpy.fmi1 import FMICallException
from fmu_harness import Fmu
from shad_diagrams import examples

version, folder, rounds = int(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
path = shad_fmi.export_fmu(examples.admittance(), folder / "a.fmu", version, route="python")
messages, refused = [], []
for i in range(rounds):
    fmu = Fmu(path, folder / f"x{i}", logger=lambda status, msg: messages.append(msg), name=f"i{i}")
    if version == 2:
        fmu.slave.setDebugLogging(True, [])
    fmu.init()
    try:
        if i % 3 == 0:
            (fmu.slave.setReal if version == 2 else fmu.slave.setFloat64)([99999], [1.0])
        elif i % 3 == 1:
            if version == 2:
                fmu.slave.setFMUstate(fmu.slave.deSerializeFMUstate(b"not a state"))
            else:
                fmu.slave.setFMUState(fmu.slave.deserializeFMUState(b"not a state"))
        else:  # a round without a refusal: the count of live instances must still come back to zero
            fmu.slave.doStep(0.0, 0.001)
    except FMICallException:
        refused.append(i)
    fmu.slave.freeInstance()
    gc.collect()
live = sum(type(o).__name__.startswith("ShadDiagramSlave") for o in gc.get_objects())
print(json.dumps({"refused": refused, "messages": messages, "live": live}))
"""


def run_python(args: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    """Run this interpreter with the debug allocator, the project's packages first on the path."""
    paths = [ROOT, ROOT / "diagrams", ROOT / "fmus", ROOT / "hw_io", ROOT / "station", ROOT / "tests" / "fmus"]
    env = dict(os.environ, PYTHONMALLOC="debug", PYTHONFAULTHANDLER="1")
    env["PYTHONPATH"] = os.pathsep.join([str(p) for p in paths] + [env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.mark.parametrize("version", [2, 3])
def test_refused_calls_then_free_instance_leave_the_heap_intact(version: int, tmp_path: Path) -> None:
    rounds = 6
    proc = run_python(["-c", ROUNDS_SCRIPT, str(version), str(tmp_path), str(rounds)], timeout=240)
    assert proc.returncode == 0, f"exit {proc.returncode} (-11/139: segfault)\n{proc.stderr[-3000:]}"
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["refused"] == [0, 1, 3, 4]  # every refused call came back as an FMI error, the others did not
    setter = "fmi2SetReal" if version == 2 else "fmi3SetFloat64"
    assert sum(f"admittance: {setter}: no variable has value reference 99999" in m for m in out["messages"]) == 2
    unreadable = "setFMUstate: not a serialised state of this FMU (JSONDecodeError"
    assert sum(unreadable in m for m in out["messages"]) == 2, out["messages"]
    # the reference taken on a refusal is exactly the one the binary releases too many: nothing leaks
    assert out["live"] == 0


@pytest.mark.slow
def test_process_pool_sweeps_then_python_route_types_in_one_process() -> None:
    # the order that crashed (the sweep's worker processes only moved the heap so the freed instance was hit)
    sweep_tests = [
        "test_two_worker_processes_give_the_same_table",
        "test_errors_in_worker_processes_come_back_with_their_context",
        "test_build_must_give_a_picklable_diagram",
    ]
    ids = [f"tests/analysis/test_sweep.py::{name}" for name in sweep_tests] + ["tests/fmus/test_python_route_types.py"]
    proc = run_python(["-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "", *ids], timeout=600)
    tail = (proc.stdout + proc.stderr)[-3000:]
    assert proc.returncode == 0, f"exit {proc.returncode} (-11/139: segfault)\n{tail}"
    assert "31 passed" in proc.stdout, tail  # 3 sweep tests and the 28 of test_python_route_types.py
