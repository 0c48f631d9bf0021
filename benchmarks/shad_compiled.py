"""Compiled execution of the SHAD loops: interpreted vs ``simulate(mode="compiled")``.

Prints

1. the admittance loop of Fig. 4 at 1 kHz (drive plant with analog command
   noise, noisy F/T sensor, null-space avoidance, P noise compensation,
   driven by an exported ``f_human`` input): steps/s interpreted and compiled
   (logging the controller's signals), the compile time on a cache miss (a
   fresh cache folder) and on a hit, and the largest difference between the
   two runs;
2. the 80-run Table III study (:class:`shad_diagrams.admittance.AdmittanceStudy`:
   8 admittance terms x 10 simulated operators, 24 s each, one batched run),
   for the adapted (reference) and the learning operator: wall time of the
   study call and its metrics compiled, excluding compilation (the library is
   built first), the set-up before the first tick (also of a fresh process's
   first call), the C loop alone, and interpreted unless ``--quick``; the
   largest difference of the Table III metrics between the two.

Run: python benchmarks/shad_compiled.py [--quick] [--seconds S] [--threads N] [--batch-loop auto|lanes|members]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np
from shad_diagrams.admittance import LOGGED as STUDY_LOGGED
from shad_diagrams.admittance import LOGGED_LEARNING, OPERATORS, AdmittanceStudy, records, simulate_study
from shad_diagrams.factories import admittance_loop

import shad_blocks as sb
from shad_blocks.cgen import run as crun
from shad_blocks.shad.robot import simulated_robot

LOG = ["vc.D", "vc.e", "vc.f", "vc.w_cmd", "q_abs", "adm.x_d"]


def f_human(t: np.ndarray) -> np.ndarray:
    """A slow circular push on the handle (N), vectorised over t."""
    t = np.asarray(t, dtype=float)
    w = 2.0 * np.pi * 0.2
    return np.stack((4.0 * np.sin(w * t), 4.0 * (1.0 - np.cos(w * t)), 2.0 * np.sin(0.5 * w * t)), axis=-1)


def shad_loop() -> sb.Diagram:
    """The admittance loop with the drive plant, command noise, avoidance and P compensation."""
    robot = simulated_robot(plant="drive", command_noise=True)
    return admittance_loop(robot, avoidance=True, compensation=True)


def best(fn, repeats: int) -> tuple[float, sb.Results]:
    out, wall = None, float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        wall = min(wall, time.perf_counter() - t0)
    return wall, out


def max_diff(a: sb.Results, b: sb.Results) -> float:
    return max(float(np.max(np.abs(a[n] - b[n]))) for n in a.names)


#: a fresh process's first study call (packages imported, the library in the disk cache): its set-up
SETUP_PROBE = """
import sys, time
from dataclasses import replace
from shad_diagrams.admittance import AdmittanceStudy, simulate_study
t0 = time.perf_counter()
res = simulate_study(replace(AdmittanceStudy(), operator=sys.argv[1]), mode="compiled")
print(time.perf_counter() - t0 - res.meta["run_time_s"], res.meta["compile_cache"])
"""


def table3(study: AdmittanceStudy, quick: bool) -> None:
    """Time the Table III study as ``reproduce admittance`` runs it: the study call, then its metrics."""
    T = study.procedure.duration
    n_runs = len(study.table) * study.n_subjects
    print(f"\n== Table III study, {study.operator} operator: {n_runs} runs of {T:g} s at 1 kHz, one batched run ==")
    t0 = time.perf_counter()
    log = STUDY_LOGGED + (LOGGED_LEARNING if study.operator == "learning" else [])
    warm = study.diagram().simulate(0.01, log=log, mode="compiled")
    print(
        f"compile (first run of the structure): {warm.meta['compile_time_s']:.3f} s "
        f"({time.perf_counter() - t0:.2f} s with the setup of {n_runs} members)"
    )
    runs = []
    for _ in range(3):  # a new diagram each time (simulate_study builds one): set-up and code generation count
        c0, t0 = time.process_time(), time.perf_counter()
        res_c = simulate_study(study, mode="compiled")
        t1 = time.perf_counter()
        recs_c = records(study, res_c)
        t2 = time.perf_counter()
        if not runs or t2 - t0 < min(runs):
            best_run = (t1 - t0, t2 - t1, time.process_time() - c0, res_c, recs_c)
        runs.append(t2 - t0)
        del res_c, recs_c  # one study's log at a time
    wall = min(runs)
    t_study, t_metrics, cpu, res_c, recs_c = best_run
    meta = res_c.meta
    member_ticks = n_runs * (int(round(T * 1000)) + 1)
    print(
        f"compiled, excluding compilation: {wall:.3f} s wall for the whole study, its metrics included (best of "
        f"{len(runs)}; cache {meta['compile_cache']}; {cpu:.2f} CPU-s)"
    )
    print(
        f"  where it goes: set-up from the study call to the first tick (and the Results after the last) "
        f"{t_study - meta['run_time_s']:.3f} s (code generation {meta['codegen_time_s']:.3f}), C loop "
        f"{meta['run_time_s']:.3f} s ({member_ticks / meta['run_time_s']:,.0f} member-steps/s, "
        f"{crun._threads(n_runs, member_ticks // n_runs)} thread(s)), Table III metrics (records) {t_metrics:.3f} s"
    )
    probe = subprocess.run(
        [sys.executable, "-c", SETUP_PROBE, study.operator], capture_output=True, text=True, check=True
    ).stdout.split()
    print(f"  set-up of the first study call in a fresh process: {float(probe[0]):.3f} s (disk cache {probe[1]})")
    if not quick:
        t0 = time.perf_counter()
        res_i = simulate_study(study, mode="interpreted")
        wall_i = time.perf_counter() - t0
        print(f"interpreted: {wall_i:.2f} s wall -> compiled is {wall_i / wall:.0f}x faster")
        print(f"max |compiled - interpreted| over the logged signals: {max_diff(res_i, res_c):.2e}")
        ri, rc = records(study, res_i), recs_c
        keys = ("mse_mean", "effort_mean", "min_clearance_mm")
        rel = max(abs(a[k] - b[k]) / max(abs(a[k]), 1e-300) for a, b in zip(ri, rc) for k in keys)
        print(f"Table III metrics ({', '.join(keys)}): largest relative difference {rel:.2e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the interpreted Table III run")
    ap.add_argument("--seconds", type=float, default=15.0, help="simulated seconds of the admittance loop")
    ap.add_argument("--threads", type=int, default=None, help="threads of the compiled batch (default: all CPUs)")
    ap.add_argument(
        "--batch-loop",
        choices=("auto", "lanes", "members"),
        default=crun.BATCH_LOOP,
        help="how the compiled batch loops over its members (shad_blocks.cgen.run.BATCH_LOOP)",
    )
    args = ap.parse_args()
    crun.THREADS = args.threads
    crun.BATCH_LOOP = args.batch_loop
    steps = int(round(args.seconds * 1000))
    inputs = {"f_human": f_human}

    with tempfile.TemporaryDirectory(prefix="sb_bench_cache-") as cache:
        os.environ["SHAD_BLOCKS_CACHE_DIR"] = cache
        crun.clear_cache(disk=False)
        print(
            f"== admittance loop, drive plant + command noise + avoidance + P compensation, {args.seconds:g} s "
            "at 1 kHz =="
        )
        first = shad_loop().simulate(0.01, inputs=inputs, log=LOG, mode="compiled")
        hit = shad_loop().simulate(0.01, inputs=inputs, log=LOG, mode="compiled")  # a new diagram, same structure
        print(
            f"compile: miss {first.meta['compile_time_s']:.3f} s (code generation "
            f"{first.meta['codegen_time_s'] * 1e3:.1f} ms), same structure again {hit.meta['compile_time_s']:.3f} s "
            f"(cache {hit.meta['compile_cache']})"
        )
        d = shad_loop()
        wall_i, ref = best(lambda: d.simulate(args.seconds, inputs=inputs, log=LOG, mode="interpreted"), 2)
        wall_c, got = best(lambda: d.simulate(args.seconds, inputs=inputs, log=LOG, mode="compiled"), 5)
        print(f"interpreted: {steps / wall_i:12,.0f} steps/s ({wall_i:.3f} s)")
        print(
            f"compiled:    {steps / wall_c:12,.0f} steps/s ({wall_c * 1e3:.1f} ms per simulate() call; the C loop "
            f"alone {steps / got.meta['run_time_s']:,.0f} steps/s) -> {wall_i / wall_c:.0f}x"
        )
        print(f"max |compiled - interpreted| over {len(LOG)} logged signals: {max_diff(ref, got):.2e}")

        for operator in OPERATORS:  # the named reference first, then the learning operator
            table3(replace(AdmittanceStudy(), operator=operator), args.quick)
        del os.environ["SHAD_BLOCKS_CACHE_DIR"]


if __name__ == "__main__":
    main()
