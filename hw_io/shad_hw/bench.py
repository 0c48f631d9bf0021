"""Timing figures for the hardware guide (printed, never asserted).

``python -m shad_diagrams.bench [--seconds S] [--fifo] [--mlock] [--cpu N]`` prints

1. the per-tick cost of ``CompiledDiagram.advance(ctx, 1, ...)``, of the
   Python stepper (:class:`shad_hw.stepper.TickStepper`) and of the C stepper
   (``stepper(executor="c")``, what live runs use by default) for the live
   admittance controller with and without null-space avoidance (the
   application layer hands them to :func:`main`), and for the emulated
   robot's plant;
2. the lateness of an empty 1 kHz loop paced by sleep-then-spin (what the
   runner does without a hardware clock), with the real-time options given.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .realtime import RealtimeOptions, RealtimeSession, summarise_timing, wait_until


def _cost(fn: Callable[[], None], n: int) -> dict[str, float]:
    for _ in range(50):
        fn()
    ts = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        ts[i] = time.perf_counter_ns() - t0
    us = ts / 1e3
    return {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99)), "max": float(us.max())}


def tick_costs(
    n: int = 2000, controllers: Mapping[str, Callable[[], Any]] | None = None
) -> dict[str, dict[str, dict[str, float]]]:
    """Per-tick cost in us of advance() and of TickStepper.step() for the live diagrams.

    The diagrams are the ``controllers`` given (the live admittance
    controller with and without null-space avoidance, from
    ``python -m shad_diagrams.bench``) and the emulated robot's plant, all
    with zero inputs; each measurement follows 50 warm-up calls.

    Parameters
    ----------
    n : int
        Number of timed calls per measurement.
    controllers : mapping of str to callable, optional
        ``{name: factory}`` of the controller diagrams to measure (default: none).

    Returns
    -------
    dict
        ``{diagram: {"advance" | "TickStepper" | "CStepper": {"p50", "p99", "max": cost in us}}}``.
    """
    import shad_blocks as sb
    from shad_blocks.shad import simulated_robot

    from .stepper import TickStepper

    def plant() -> sb.Diagram:
        d = sb.Diagram("emulated_robot", dt=1e-3)
        d.add("robot", simulated_robot())
        d.export_input("w_cmd", "robot.w_cmd")
        d.export_input("f_human", "robot.f_human")
        d.export_output("q_enc", "robot.q_enc")
        return d

    out = {}
    for name, make in (*dict(controllers or {}).items(), ("emulated robot plant", plant)):
        d = make()
        cd = d.compile()
        ctx = cd.create_context()
        vals = {k: np.zeros(cd.signals[j].shape) for k, j in cd.ext_sig.items()}
        prov = {k: (lambda ticks, v=v: v[None]) for k, v in vals.items()}
        st = TickStepper(make())
        st.warm_up()
        cst = cd.stepper(executor="c")
        cst.warm_up()
        args = list(vals.values())
        out[name] = {
            "advance": _cost(
                lambda cd=cd, ctx=ctx, prov=prov: cd.advance(ctx, 1, providers=prov, final_outputs=False), n
            ),
            "TickStepper": _cost(lambda st=st, args=args: st.step(args), n),
            "CStepper": _cost(lambda st=cst, args=args: st.step(args), n),
        }
    return out


def pacing(seconds: float, options: RealtimeOptions) -> dict[str, object]:
    """Lateness of an empty loop at 1 kHz with sleep-then-spin deadlines.

    Parameters
    ----------
    seconds : float
        Length of the test, s (``round(seconds * 1000)`` ticks).
    options : RealtimeOptions
        Real-time setup applied to the calling thread for the test (and
        restored afterwards); its ``spin_us`` is the spin before each deadline.

    Returns
    -------
    dict
        The ``ticks``, ``late_us`` (statistics of the lateness, us),
        ``misses`` (ticks started more than 1 ms late), ``realtime`` (what
        the setup achieved) and ``host`` entries of :func:`summarise_timing`.
    """
    n = round(seconds * 1000)
    late = np.zeros(n, dtype=np.int64)
    rt = RealtimeSession(options)
    rt.apply()
    try:
        spin = round(options.spin_us * 1e3)
        t0 = time.perf_counter_ns() + 2_000_000
        for k in range(n):
            d = t0 + k * 1_000_000
            wait_until(d, spin)
            late[k] = time.perf_counter_ns() - d
    finally:
        rt.restore()
    s = summarise_timing(late, np.zeros(n), late > 1_000_000, 1e-3, "software", rt.report)
    return {key: s[key] for key in ("ticks", "late_us", "misses", "realtime", "host")}


def main(argv: Sequence[str] | None = None, controllers: Mapping[str, Callable[[], Any]] | None = None) -> int:
    """Print the figures as JSON.

    Parameters
    ----------
    argv : sequence of str, optional
        Command-line arguments (default: ``sys.argv[1:]``): ``--seconds``,
        ``--ticks``, ``--fifo``, ``--mlock``, ``--cpu``, ``--skip-costs``.
    controllers : mapping of str to callable, optional
        ``{name: factory}`` of the controller diagrams whose tick cost is
        measured (:func:`tick_costs`); ``python -m shad_diagrams.bench`` gives
        the live admittance controllers.

    Returns
    -------
    int
        The exit status, 0.
    """
    p = argparse.ArgumentParser(prog="python -m shad_diagrams.bench", description=(__doc__ or "").splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="length of the pacing test")
    p.add_argument("--ticks", type=int, default=2000, help="ticks per cost measurement")
    p.add_argument("--fifo", action="store_true")
    p.add_argument("--mlock", action="store_true")
    p.add_argument("--cpu", type=int, default=None)
    p.add_argument("--skip-costs", action="store_true")
    a = p.parse_args(argv)
    res: dict[str, object] = {}
    if not a.skip_costs:
        res["tick_cost_us"] = tick_costs(a.ticks, controllers)
    res["pacing"] = pacing(a.seconds, RealtimeOptions(fifo=a.fifo, mlock=a.mlock, cpu=a.cpu))
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
