"""The loop benchmark of the core issue: speed of the general executor.

F(t) = 10*[t >= 1] + 2 sin(2 pi t); v_adm = ZOH{1/(100 s + 100)} F;
v = v_adm + Kp (0.1 - x); x[k+1] = x[k] + dt v[k]; dt = 1 ms, 20 s.
Prints x[20000] against the reference 0.11971201612110112 and steps/s for a
single run (logging x) and per member for a batch of 1,000 Kp values, both
interpreted and compiled (``simulate(mode="compiled")``: one generated C loop),
and the compile time on a cache miss (a fresh cache folder) and a hit. Every
steps/s figure says what its time covers: a whole ``simulate()`` call, or the
C loop inside that same call (always the faster of the two).

Run: python benchmarks/loop_benchmark.py
"""

from __future__ import annotations

import math
import os
import tempfile
import time

import control
import numpy as np

import shad_blocks as sb

REFERENCE = 0.11971201612110112
DT, T_END = 1e-3, 20.0


def build(kp: object = 5.0) -> sb.Diagram:
    """The benchmark diagram, with Kp a plain or batched parameter."""
    d = sb.Diagram("loop_benchmark", dt=DT)
    d.add("step", sb.Step(amplitude=10.0, t_step=1.0))
    d.add("sine", sb.Sine(amplitude=2.0, frequency=1.0))
    d.add("force", sb.Sum("++"))
    d.add("adm", sb.TransferFunction(control.tf([1.0], [100.0, 100.0]), method="zoh"))
    d.add("ref", sb.Constant(0.1))
    d.add("err", sb.Sum("+-"))
    d.add("kp", sb.Gain(kp))
    d.add("v", sb.Sum("++"))
    d.add("x", sb.Integrator(method="forward_euler"))
    d.connect("step", "force.u1")
    d.connect("sine", "force.u2")
    d.connect("force", "adm")
    d.connect("ref", "err.u1")
    d.connect("x", "err.u2")
    d.connect("err", "kp")
    d.connect("adm", "v.u1")
    d.connect("kp", "v.u2")
    d.connect("v", "x")
    return d


def plain_python(kp: float = 5.0) -> float:
    """The same maths as a plain Python loop (independent reference)."""
    a = math.exp(-DT)  # ZOH of 1/(100 s + 100) = 0.01/(s + 1)
    b = (1 - a) * 0.01
    z = x = 0.0
    for k in range(int(round(T_END / DT))):
        t = k * DT
        f = (10.0 if k >= 1000 else 0.0) + 2.0 * math.sin(2 * math.pi * t)
        v = z + kp * (0.1 - x)
        z = a * z + b * f
        x = x + DT * v
    return x


def best_of(fn, repeats: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    steps = int(round(T_END / DT))
    d = build()
    d.compile()
    wall, res = best_of(lambda: d.simulate(T_END, log=["x"], mode="interpreted"))
    x_end = float(res["x"][-1])
    print(f"x[20000] = {x_end!r} (reference {REFERENCE!r}, |diff| = {abs(x_end - REFERENCE):.2e})")
    print(f"plain Python loop: x[20000] = {plain_python()!r}")
    print(
        f"single run, interpreted:  {steps / wall:12,.0f} steps/s  "
        f"(whole simulate() call, best of 3: {wall * 1e3:.1f} ms, logging x)"
    )
    n = 1000
    kps = np.linspace(1.0, 10.0, n)
    db = build(sb.Batch(kps))
    db.compile()
    wall_b, res_b = best_of(lambda: db.simulate(T_END, log=["x"], mode="interpreted"), repeats=2)
    per_member = steps * n / wall_b
    print(
        f"batch of {n}, interpreted: {per_member:12,.0f} steps/s per member  (whole call, best of 2: {wall_b:.2f} s; "
        f"{per_member / (steps / wall):.0f}x the single-run throughput)"
    )
    i5 = int(np.argmin(abs(kps - 5.0)))
    single = float(build(float(kps[i5])).simulate(T_END, log=["x"], mode="interpreted")["x"][-1])
    print(f"batch member Kp={kps[i5]:.4f} equals its single run exactly: {float(res_b['x'][i5, -1]) == single}")
    t0 = time.perf_counter()
    for _ in range(3):
        plain_python()
    py = steps * 3 / (time.perf_counter() - t0)
    print(f"plain Python loop:        {py:12,.0f} steps/s")
    compiled(steps, d, db, kps, res, res_b)


def compiled(steps: int, d: sb.Diagram, db: sb.Diagram, kps: np.ndarray, res: sb.Results, res_b: sb.Results) -> None:
    """The same runs with mode="compiled" (a fresh cache folder, so the first build is a miss)."""
    from shad_blocks.cgen import run as crun

    with tempfile.TemporaryDirectory(prefix="sb_bench_cache-") as cache:
        os.environ["SHAD_BLOCKS_CACHE_DIR"] = cache
        crun.clear_cache(disk=False)
        first = d.simulate(T_END, log=["x"], mode="compiled")
        second = build().simulate(T_END, log=["x"], mode="compiled")  # a new diagram, same structure
        print(
            f"compile: miss {first.meta['compile_time_s']:.3f} s (cache {first.meta['compile_cache']}, "
            f"code generation {first.meta['codegen_time_s'] * 1e3:.1f} ms); same structure again: "
            f"{second.meta['compile_time_s']:.3f} s (cache {second.meta['compile_cache']})"
        )
        # both figures from the same (fastest) call: the C loop's time is part of that call's wall time
        calls = []
        for _ in range(20):
            t0 = time.perf_counter()
            rc = d.simulate(T_END, log=["x"], mode="compiled")
            calls.append((time.perf_counter() - t0, rc.meta["run_time_s"]))
        wall, loop = min(calls)
        print(
            f"x[20000] compiled = {float(rc['x'][-1])!r}, equal to interpreted: "
            f"{bool(np.array_equal(rc['x'], res['x']))}"
        )
        print(
            f"single run, compiled:     {steps / wall:12,.0f} steps/s  (whole simulate() call, fastest of 20: "
            f"{wall * 1e3:.2f} ms, logging x)"
        )
        print(
            f"  of which the C loop:    {steps / loop:12,.0f} steps/s  ({loop * 1e3:.2f} ms of that call; the other "
            f"{(wall - loop) * 1e3:.2f} ms are Python: inputs, context, results)"
        )
        n = len(kps)
        wall_b, rb = best_of(lambda: db.simulate(T_END, log=["x"], mode="compiled"), repeats=3)
        print(
            f"batch of {n}, compiled:    {steps * n / wall_b:12,.0f} steps/s per member  "
            f"(whole call, best of 3: {wall_b:.3f} s; "
            f"cache {rb.meta['compile_cache']}; equal to interpreted: "
            f"{bool(np.array_equal(rb['x'], res_b['x']))})"
        )
        del os.environ["SHAD_BLOCKS_CACHE_DIR"]


if __name__ == "__main__":
    main()
