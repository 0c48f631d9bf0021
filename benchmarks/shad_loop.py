"""Per-tick cost of the SHAD loops (the velocity-command block dominates).

Prints microseconds per tick (best of a few runs) for:

1. the Sec. 4.1 tracking loop with avoidance on the ideal plant (15 s at 1 kHz);
2. the same without avoidance (eq. 4);
3. the admittance loop of Fig. 4: drive plant, command noise, P compensation,
   F/T sensor, driven by an exported ``f_human`` input (15 s);
4. a batch of 80 tracking runs whose avoidance settings (gamma, kg) differ per
   member (the case VelocityCommand used to evaluate group by group), 2 s;
5. a batch of 80 tracking runs that differ in Kp only (one settings group), 2 s.

Single runs also print steps/s and the multiple of real time (target of the
interpreted path on the admittance loop: >= 20x). Every block runs its one
numpy definition, batch of one or not.

Run: python benchmarks/shad_loop.py [--quick] [--only TEXT] [--mode MODE] [--save FILE] [--compare FILE]

``--save`` writes the logged signals of every run to an ``.npz`` file and
``--compare`` reports the largest difference against such a file, so a change
of the numerics can be checked to leave the results alone.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from shad_diagrams.factories import admittance_loop, tracking_loop
from shad_diagrams.obstacle import LOGGED, ObstacleStudy

import shad_blocks as sb
from shad_blocks.shad.robot import simulated_robot

N_BATCH = 80
DT = 1e-3


def _tracking(study: ObstacleStudy, avoidance: bool):  # -> compiled diagram
    robot = simulated_robot(th_i=study.th_i, plant="ideal", encoder=False)
    d = tracking_loop(
        robot,
        trajectory=study.trajectory(),
        th_i=study.th_i,
        avoidance=avoidance,
        controller=study.controller(),
        dt=study.dt,
    )
    return d.compile()


def f_human(t: np.ndarray) -> np.ndarray:
    """A slow circular push on the handle (N), vectorised over t."""
    t = np.asarray(t, dtype=float)
    w = 2.0 * np.pi * 0.2
    return np.stack((4.0 * np.sin(w * t), 4.0 * (1.0 - np.cos(w * t)), 2.0 * np.sin(0.5 * w * t)), axis=-1)


def cases(quick: bool, mode: str = "interpreted") -> dict[str, tuple[Callable[[float], sb.Results], float]]:
    """name -> (run for a given t_end, t_end)."""
    study = ObstacleStudy()
    t_single = 3.0 if quick else study.duration
    t_batch = 0.5 if quick else 2.0
    track_on = _tracking(study, True)
    track_off = _tracking(study, False)
    adm = admittance_loop(th_i=study.th_i, controller=study.controller()).compile()
    batch_params = {
        "vc.gamma": sb.Batch(np.linspace(2.0, 4.0, N_BATCH)),
        "vc.kg": sb.Batch(np.linspace(1.0, 8.0, N_BATCH)),
    }
    kp_params = {"vc.Kp": sb.Batch(np.linspace(3.0, 8.0, N_BATCH))}
    return {
        "tracking, avoidance, ideal plant": (lambda t: track_on.simulate(t, log=LOGGED, mode=mode), t_single),
        "tracking, no avoidance, ideal plant": (lambda t: track_off.simulate(t, log=LOGGED, mode=mode), t_single),
        "admittance, drive+noise+compensation": (
            lambda t: adm.simulate(
                t, mode=mode, inputs={"f_human": f_human}, log=["vc.D", "vc.e", "vc.f", "vc.w_cmd", "q_abs"]
            ),
            t_single,
        ),
        f"batch of {N_BATCH}, gamma/kg per member": (
            lambda t: track_on.simulate(t, params=batch_params, log=LOGGED, mode=mode),
            t_batch,
        ),
        f"batch of {N_BATCH}, Kp per member": (
            lambda t: track_on.simulate(t, params=kp_params, log=LOGGED, mode=mode),
            t_batch,
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--save", help="write the logged signals to this .npz file")
    ap.add_argument("--compare", help="compare the logged signals against this .npz file")
    ap.add_argument("--only", help="run only the cases whose name contains this text")
    ap.add_argument("--mode", default="interpreted", help="executor of simulate() (default interpreted)")
    args = ap.parse_args()
    saved: dict[str, np.ndarray] = {}
    for name, (run, t_end) in cases(args.quick, args.mode).items():
        if args.only and args.only not in name:
            continue
        run(0.01)  # warm-up: compiles the runner
        best, res = float("inf"), None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = run(t_end)
            best = min(best, time.perf_counter() - t0)
        ticks = int(round(t_end / DT)) + 1  # outputs are computed at ticks 0..n
        if "batch" in name:
            per = f"  ({best / ticks / N_BATCH * 1e6:.1f} us per member)"
        else:
            per = f"  ({ticks / best:9,.0f} steps/s, {ticks / best * DT:5.1f}x real time)"
        print(f"{name:42s} {best / ticks * 1e6:9.1f} us/tick{per}", flush=True)
        for sig in res.names:
            saved[f"{name}|{sig}"] = np.asarray(res[sig])
    if args.save:
        np.savez(args.save, **saved)
    if args.compare:
        ref = np.load(args.compare)
        worst = 0.0
        for key, v in saved.items():
            if key not in ref:
                continue
            r = ref[key]
            worst = max(worst, float(np.max(np.abs(v - r) / np.maximum(1.0, np.abs(r)))))
        print(f"largest difference against {args.compare}: {worst:.3g} (relative, or absolute below 1)")


if __name__ == "__main__":
    main()
