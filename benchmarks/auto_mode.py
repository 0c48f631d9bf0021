"""What ``simulate(mode="auto")`` costs against each executor: one-shot and repeated runs.

For three diagrams (the README's first diagram, 20 s; the loop benchmark,
20 s; the SHAD admittance loop of ``benchmarks/shad_loop.py``, 15 s) prints
the wall time of a ``simulate()`` call

* interpreted: first call (generates the Python loop) and a repeated call;
* compiled, cold: a new process would see this with an empty cache (gcc runs);
* compiled, warm: the library on disk, not yet loaded (a new process, same structure);
* compiled, repeated: the library loaded and the model memoised (a second call).

The default rule follows from these figures (README, "Execution modes").
Run: python benchmarks/auto_mode.py
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable

import control
import loop_benchmark
import numpy as np

import shad_blocks as sb
from shad_blocks.cgen import run as crun


def first_diagram() -> tuple[sb.Diagram, dict[str, object], float]:
    d = sb.Diagram("admittance_1d", dt=1e-3)
    d.add("force", sb.Step(amplitude=10.0, t_step=1.0))
    d.add("adm", sb.TransferFunction(control.tf([1.0], [100.0, 100.0])))
    d.add("pos", sb.Integrator())
    d.connect("force", "adm")
    d.connect("adm", "pos")
    return d, {}, 20.0


def loop() -> tuple[sb.Diagram, dict[str, object], float]:
    return loop_benchmark.build(), {"log": ["x"]}, 20.0


def shad_admittance() -> tuple[sb.Diagram, dict[str, object], float]:
    from shad_diagrams.factories import admittance_loop
    from shad_diagrams.obstacle import ObstacleStudy

    study = ObstacleStudy()
    d = admittance_loop(th_i=study.th_i, controller=study.controller())

    def f_human(t: np.ndarray) -> np.ndarray:
        w = 2.0 * np.pi * 0.2
        t = np.asarray(t, dtype=float)
        return np.stack((4.0 * np.sin(w * t), 4.0 * (1.0 - np.cos(w * t)), 2.0 * np.sin(0.5 * w * t)), axis=-1)

    return d, {"inputs": {"f_human": f_human}, "log": ["vc.w_cmd", "q_abs"]}, 15.0


def timed(fn: Callable[[], sb.Results]) -> tuple[float, sb.Results]:
    t0 = time.perf_counter()
    res = fn()
    return time.perf_counter() - t0, res


def main() -> None:
    print(f"{'diagram':28s} {'interp 1st':>10s} {'interp rep':>10s} {'C cold':>8s} {'C warm':>8s} {'C rep':>8s}")
    for make in (first_diagram, loop, shad_admittance):
        with tempfile.TemporaryDirectory(prefix="sb_auto_cache-") as cache:
            os.environ["SHAD_BLOCKS_CACHE_DIR"] = cache
            crun.clear_cache(disk=False)
            d, kw, t_end = make()
            i1, ref = timed(lambda: d.simulate(t_end, mode="interpreted", **kw))  # noqa: B023
            i2, _ = timed(lambda: d.simulate(t_end, mode="interpreted", **kw))  # noqa: B023
            d, kw, t_end = make()  # a new diagram: nothing memoised
            c1, got = timed(lambda: d.simulate(t_end, mode="compiled", **kw))  # noqa: B023
            crun.clear_cache(disk=False)  # as a new process: the library only on disk
            d, kw, t_end = make()
            c2, _ = timed(lambda: d.simulate(t_end, mode="compiled", **kw))  # noqa: B023
            c3, _ = timed(lambda: d.simulate(t_end, mode="compiled", **kw))  # noqa: B023
            worst = max(float(np.max(np.abs(ref[n] - got[n]))) for n in ref.names)
            del os.environ["SHAD_BLOCKS_CACHE_DIR"]
        print(
            f"{d.name:28s} {i1:9.3f}s {i2:9.3f}s {c1:7.3f}s {c2:7.3f}s {c3:7.3f}s"
            f"   (max |compiled - interpreted| {worst:.1e})",
            flush=True,
        )


if __name__ == "__main__":
    main()
