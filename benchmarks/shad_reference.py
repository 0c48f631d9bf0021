"""The hand-written reference loop of the SHAD admittance loop, against ``simulate(mode="compiled")``.

Issue 6 asks the compiled SHAD admittance loop (admittance, velocity command
with null-space avoidance, P compensation, drive plant, F/T and command noise,
1 kHz) to run within 3 times the speed of a hand-written loop of the same
maths. That loop is ``benchmarks/shad_reference.c``: plain C with no framework,
built here with ``gcc -O2`` (the compiled mode's flags, so both sides get the
same compiler help) and called through ctypes. C rather than numba: the
compiled mode is generated C, so a C reference compares the framework's code
with hand-written code under the same compiler, and needs no extra dependency.

The diagram is the one of ``benchmarks/shad_compiled.py``
(``admittance_loop(simulated_robot(plant="drive", command_noise=True))`` with
its default parameters, driven by the same ``f_human``). Prints

1. the largest difference between the reference's trajectories and the
   compiled run's logged signals (D, e, f, w_cmd, q_abs, X_d), first with every
   noise amplitude 0, then with the default noise;
2. steps/s of the reference (logging the same 21 values per tick) and of the
   compiled run (per ``simulate()`` call, and its C loop alone), measured in
   the same run, and their ratio (target: compiled within 3x of the reference).

Run: python benchmarks/shad_reference.py [--seconds S] [--repeats N]
"""

from __future__ import annotations

import argparse
import ctypes
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from shad_diagrams.factories import admittance_loop, start_position

import shad_blocks as sb
from shad_blocks.cgen.run import host_cflags
from shad_blocks.core.rng import stream_key
from shad_blocks.shad import params as P
from shad_blocks.shad.robot import simulated_robot

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "shad_reference.c"
DT = 1e-3
#: logged signals of the diagram, in the column order of the reference's log rows
LOG = {"vc.D": 3, "vc.e": 3, "vc.f": 4, "vc.w_cmd": 4, "q_abs": 4, "adm.x_d": 3}
NO_NOISE = {"command_noise": {"std": 0.0, "hum_amplitude": 0.0, "mean": 0.0}, "sensor": {"noise_std": 0.0}}

sys.path.insert(0, str(HERE))
from shad_compiled import f_human  # noqa: E402  (the force of benchmarks/shad_compiled.py)

D3, D4, D2 = ctypes.c_double * 3, ctypes.c_double * 4, ctypes.c_double * 2


class Params(ctypes.Structure):
    """``shad_ref_params`` of shad_reference.c, field for field."""

    _fields_ = [
        ("dt", ctypes.c_double),
        ("adm_a", D3), ("adm_b", D3), ("adm_c", D3), ("x_d0", D3),
        ("Kp", D3), ("U", D3), ("center", D2), ("links", D3),
        ("gamma", ctypes.c_double), ("kg", ctypes.c_double), ("radius", ctypes.c_double),
        ("link_width", ctypes.c_double), ("min_manipulability", ctypes.c_double),
        ("Kq", D4), ("th_i", D4),
        ("drive_a", D4), ("drive_tau_1ma", D4), ("volts_per_unit", D4), ("v_limit", D4), ("q_min", D4),
        ("q_max", D4),
        ("counts_per_unit", D4),
        ("ft_ranges", D3), ("ft_sign", ctypes.c_double), ("ft_bias", D3), ("ft_std", D3),
        ("ft_key", ctypes.c_uint64),
        ("cmd_std", D4), ("cmd_mean", D4), ("cmd_hum", D4), ("cmd_omega", ctypes.c_double),
        ("cmd_phase", ctypes.c_double),
        ("cmd_key", ctypes.c_uint64),
    ]  # fmt: skip


def reference_params(noise: bool = True) -> Params:
    """The run constants of the benchmark diagram's default parameters (shad_blocks.shad.params)."""
    p = Params()
    p.dt = DT
    for i in range(3):  # zoh of 1/(M s + B): a = exp(-B/M dt), b = (1 - a)/B, c = 1/M
        x = -(P.B / P.M) * DT
        p.adm_a[i], p.adm_b[i], p.adm_c[i] = math.exp(x), math.expm1(x) / x * DT, 1.0 / P.M
    p.x_d0[:] = [float(v) for v in start_position(P.TH_I, P.LINKS)]
    p.Kp[:], p.U[:], p.center[:], p.links[:] = P.KP, P.U, P.OBSTACLE_CENTER, P.LINKS
    p.gamma, p.kg, p.radius, p.link_width = P.GAMMA, P.KG, P.OBSTACLE_RADIUS, P.LINK_WIDTH
    p.min_manipulability = 1e-6  # VelocityCommand's default
    p.Kq[:], p.th_i[:] = P.KQ, P.TH_I
    for j in range(4):
        a = math.exp(-DT / P.SPEED_LOOP_TAU)
        p.drive_a[j], p.drive_tau_1ma[j] = a, P.SPEED_LOOP_TAU * (1.0 - a)
        p.volts_per_unit[j] = P.VOLTS_AT_RATED * P.TRANSMISSION[j] / P.RATED_SPEED
        p.v_limit[j], p.q_min[j], p.q_max[j] = P.V_LIMIT, P.JOINT_MIN[j], P.JOINT_MAX[j]
        p.counts_per_unit[j] = P.ENCODER_COUNTS_PER_REV * P.TRANSMISSION[j] / (2.0 * math.pi)
    p.ft_ranges[:], p.ft_sign, p.ft_bias[:] = P.FT_RANGES, P.FT_SIGN, (0.0, 0.0, 0.0)
    p.ft_std[:] = P.FT_NOISE_STD if noise else (0.0, 0.0, 0.0)
    p.cmd_std[:] = P.CMD_NOISE_STD if noise else (0.0,) * 4
    p.cmd_mean[:] = P.CMD_OFFSET if noise else (0.0,) * 4
    p.cmd_hum[:] = P.CMD_HUM_AMPLITUDE if noise else (0.0,) * 4
    p.cmd_omega, p.cmd_phase = 2.0 * math.pi * P.CMD_HUM_FREQUENCY, 0.0
    # noise streams are keyed by (seed 0, block path), as the blocks' own
    p.ft_key = int(stream_key(0, "robot/ft"))
    p.cmd_key = int(stream_key(0, "robot/cmd_noise"))
    return p


def build_library(folder: Path) -> ctypes.CDLL:
    """Compile shad_reference.c with the compiled mode's flags and load it."""
    so = folder / "shad_reference.so"
    cmd = ["gcc", "-O2", "-ffp-contract=off", *host_cflags(), "-shared", "-fPIC", str(SOURCE), "-o", str(so), "-lm"]
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    except FileNotFoundError:
        sys.exit("shad_reference: gcc not found; install a C compiler")
    except subprocess.CalledProcessError as err:
        sys.exit(f"shad_reference: compiling {SOURCE.name} failed:\n{err.stderr}")
    lib = ctypes.CDLL(str(so))
    lib.shad_reference_run.restype = ctypes.c_int64
    lib.shad_reference_run.argtypes = [ctypes.POINTER(Params), ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p]
    return lib


def run_reference(lib: ctypes.CDLL, params: Params, force: np.ndarray, n_ticks: int) -> np.ndarray:
    """Ticks 0..n_ticks of the reference loop: the log, shape (n_ticks + 1, 21)."""
    log = np.empty((n_ticks + 1, sum(LOG.values())))
    failed = lib.shad_reference_run(ctypes.byref(params), n_ticks, force.ctypes.data, log.ctypes.data)
    if failed >= 0:
        raise RuntimeError(f"shad_reference: singular configuration at tick {failed}")
    return log


def diagram(noise: bool = True) -> sb.Diagram:
    """The diagram of benchmarks/shad_compiled.py (noise amplitudes 0 without ``noise``)."""
    robot = simulated_robot(plant="drive", command_noise=True) if noise else simulated_robot(plant="drive", **NO_NOISE)
    return admittance_loop(robot, avoidance=True, compensation=True)


def max_difference(log: np.ndarray, res: sb.Results) -> dict[str, float]:
    """Largest |reference - diagram| per logged signal."""
    out, col = {}, 0
    for name, width in LOG.items():
        got = np.asarray(res[name]).reshape(len(log), width)
        out[name] = float(np.max(np.abs(log[:, col : col + width] - got)))
        col += width
    return out


def best_of(fn, repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds (default 10)")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of each side; the best counts")
    args = ap.parse_args()
    n_ticks = int(round(args.seconds / DT))
    force = np.ascontiguousarray(f_human(np.arange(n_ticks + 1) * DT), dtype=float)
    inputs = {"f_human": f_human}
    log_names = list(LOG)
    with tempfile.TemporaryDirectory(prefix="shad_reference-") as folder:
        lib = build_library(Path(folder))
        print(f"== SHAD admittance loop, {args.seconds:g} s at 1 kHz: hand-written C reference vs compiled ==")
        logs = {}
        for noise in (False, True):
            log = logs[noise] = run_reference(lib, reference_params(noise), force, n_ticks)
            res = diagram(noise).simulate(args.seconds, inputs=inputs, log=log_names, mode="compiled")
            diffs = max_difference(log, res)
            worst = max(diffs, key=diffs.get)
            label = "default noise (F/T, command)" if noise else "noise amplitudes 0"
            print(
                f"{label:29s}: max |reference - compiled| = {diffs[worst]:.2e} (worst {worst}; "
                + ", ".join(f"{k} {v:.1e}" for k, v in diffs.items())
                + ")"
            )
        print(
            f"(for scale: the noise moves the reference's logged values by up to "
            f"{float(np.max(np.abs(logs[True] - logs[False]))):.2e})"
        )

        params = reference_params(True)
        wall_ref, _ = best_of(lambda: run_reference(lib, params, force, n_ticks), args.repeats)
        d = diagram(True)
        d.simulate(0.01, inputs=inputs, log=log_names, mode="compiled")  # build (or load) the library first
        wall_c, res = best_of(
            lambda: d.simulate(args.seconds, inputs=inputs, log=log_names, mode="compiled"), args.repeats
        )
        loop_c = res.meta["run_time_s"]
        steps = n_ticks + 1
        print(f"reference (C, logging 21 values/tick): {steps / wall_ref:12,.0f} steps/s ({wall_ref * 1e3:.1f} ms)")
        print(f"compiled, per simulate() call:         {steps / wall_c:12,.0f} steps/s ({wall_c * 1e3:.1f} ms)")
        print(f"compiled, its C loop alone:            {steps / loop_c:12,.0f} steps/s ({loop_c * 1e3:.1f} ms)")
        print(
            f"ratio reference / compiled: {wall_c / wall_ref:.2f}x per simulate() call, {loop_c / wall_ref:.2f}x "
            "for the C loop alone (target: compiled within 3x)"
        )


if __name__ == "__main__":
    main()
