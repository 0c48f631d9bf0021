"""What every peer script shares: the loop benchmark's constants, timing and the one-line JSON report.

The loop benchmark (benchmarks/loop_benchmark.py)::

    F(t) = 10 [t >= 1] + 2 sin(2 pi t)
    v_adm = ZOH{1 / (100 s + 100)} F
    v = v_adm + Kp (0.1 - x),  Kp = 5
    x[k+1] = x[k] + dt v[k],   dt = 1 ms, 20 s

Each peer script builds it in its tool, runs it (a single run, logging x),
and prints, per mode, a line holding one JSON object with the keys of a row of
``benchmarks/results/peers-*.json`` (tool, mode, steps_per_s, x_final, note)
plus ``versions``. ``run_peers.py`` runs each script in its own process.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable

REFERENCE = 0.11971201612110112
DT, T_END, KP = 1e-3, 20.0, 5.0
STEPS = 20000
#: zoh of 1/(100 s + 100) = 0.01/(s + 1): z[k+1] = A z[k] + B F[k], v_adm = z
ZOH_A = math.exp(-DT)
ZOH_B = (1.0 - ZOH_A) * 0.01


def force(t: float) -> float:
    """F(t) of the benchmark, for a tool that takes a Python callable of t."""
    return (10.0 if t >= 1.0 else 0.0) + 2.0 * math.sin(2.0 * math.pi * t)


def timed(run: Callable[[], float], budget_s: float = 20.0, repeats: int = 3) -> tuple[float, float]:
    """Best wall time of up to ``repeats`` runs (fewer if they exceed ``budget_s``) and the x[20000] returned."""
    best, x_final, spent = math.inf, math.nan, 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        x_final = run()
        wall = time.perf_counter() - t0
        best, spent = min(best, wall), spent + wall
        if spent > budget_s:
            break
    return best, x_final


def report(
    tool: str, mode: str, versions: dict[str, str], wall_s: float | None, x_final: float | None, note: str = ""
) -> None:
    """Print one result row as a line of JSON (run_peers.py reads every such line of a peer's output).

    ``versions`` names the packages the row depends on (the tool, its numerical backend).
    """
    row = {
        "tool": tool,
        "mode": mode,
        "versions": versions,
        "steps_per_s": None if wall_s is None else STEPS / wall_s,
        "x_final": x_final,
        "note": note,
    }
    sys.stdout.flush()
    print(json.dumps(row))
