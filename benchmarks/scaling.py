"""How cost grows: steps/s against diagram size and against batch size.

Chains (gain -> first-order lag -> gain -> ...) and binary trees of Sum
blocks of 10, 100 and 1,000 blocks, interpreted and compiled; then the
loop benchmark diagram at batch sizes 1 .. 10,000. Prints a table, writes a
log-log plot (``--plot FILE``); then the peak resident memory of a long
logged run, in memory against streamed to disk (``log_to``), each in a fresh
process. Figures only: nothing is asserted.

Run: python benchmarks/scaling.py [--plot scaling.png] [--quick] [--only blocks|batch|memory|overhead]
     [--batch-loop auto|lanes|members]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import control
import numpy as np

import shad_blocks as sb


def chain(n_blocks: int) -> sb.Diagram:
    """A chain of n blocks alternating first-order lags and gains, fed by a sine."""
    d = sb.Diagram(f"chain{n_blocks}", dt=1e-3)
    d.add("src", sb.Sine(amplitude=1.0, frequency=1.0))
    prev = "src"
    lag = control.tf([1.0], [0.01, 1.0])
    for i in range(n_blocks - 1):
        name = f"b{i}"
        d.add(name, sb.TransferFunction(lag) if i % 2 == 0 else sb.Gain(0.999))
        d.connect(prev, name)
        prev = name
    return d


def tree(n_blocks: int) -> sb.Diagram:
    """Integrators as leaves summed pairwise by Sum blocks (about n blocks in all)."""
    d = sb.Diagram(f"tree{n_blocks}", dt=1e-3)
    d.add("src", sb.Constant(1.0))
    n_leaves = max(2, (n_blocks + 1) // 2)
    level = []
    for i in range(n_leaves):
        d.add(f"i{i}", sb.Integrator())
        d.connect("src", f"i{i}")
        level.append(f"i{i}")
    k = 0
    while len(level) > 1:
        nxt = []
        for a, b in zip(level[0::2], level[1::2]):
            d.add(f"s{k}", sb.Sum("++"))
            d.connect(a, f"s{k}.u1")
            d.connect(b, f"s{k}.u2")
            nxt.append(f"s{k}")
            k += 1
        if len(level) % 2:
            nxt.append(level[-1])
        level = nxt
    return d


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def warm_best(fn, repeats: int = 3) -> float:
    """The best of ``repeats`` timed calls after one untimed warm-up call (caches, compilation, memo)."""
    fn()
    return min(timed(fn) for _ in range(repeats))


def _loop_benchmark():
    import importlib.util

    spec = importlib.util.spec_from_file_location("lb", Path(__file__).with_name("loop_benchmark.py"))
    lb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lb)
    return lb


def memory_child(how: str, mode: str, n_batch: int, t_end: float, folder: str) -> None:
    """One long logged run of the loop benchmark (in a fresh process); prints its peak RSS in MiB."""
    lb = _loop_benchmark()
    d = lb.build(sb.Batch(np.linspace(1.0, 10.0, n_batch)))
    t0 = time.perf_counter()
    kw = {"log_to": Path(folder) / "log"} if how == "streamed" else {}
    res = d.simulate(t_end, log=["x", "v", "adm"], mode=mode, **kw)
    wall = time.perf_counter() - t0
    last = float(res["x"][-1, -1])  # read back (from the files when streamed)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{peak:.0f} {wall:.2f} {last!r}")


def memory_table(quick: bool) -> None:
    n_batch, t_end = (100, 100.0) if quick else (100, 400.0)
    ticks = int(round(t_end / 1e-3)) + 1
    log_mib = 8 * n_batch * 3 * ticks / 2**20
    print(
        f"\npeak RSS of a logged run: loop benchmark, batch {n_batch}, {t_end:g} s at 1 kHz, 3 signals logged "
        f"(8 B x {n_batch} x 3 x {ticks} ticks = {log_mib:,.0f} MiB of log); each run in a fresh process"
    )
    print(f"{'mode':>12} {'log':>9} {'peak RSS MiB':>13} {'wall s':>7}  x[-1] of the last member")
    for mode in ("interpreted", "compiled"):
        for how in ("memory", "streamed"):
            with tempfile.TemporaryDirectory(prefix="sb_rss-") as folder:
                out = subprocess.run(
                    [sys.executable, __file__, "--rss-child", how, mode, str(n_batch), str(t_end), folder],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout.split()
            print(f"{mode:>12} {how:>9} {float(out[0]):>13,.0f} {float(out[1]):>7.2f}  {out[2]}")


def overhead_table() -> None:
    """Per-call cost of a repeated simulate() of the same diagram object (compile cache hit) against the block count.

    Nothing changes between the calls, so the C executor finds its memoised model and set-up structs
    by one comparison (``shad_blocks.core.param_values.change_count``). mode="auto" adds the choice of
    executor. Median and min of 31 calls after 3 warm-up calls; the load average is printed with it.
    The last column: a call after a parameter of another block was assigned (the count moved, so the
    defaults are keyed by value once more: what the first run after any change pays).
    """
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"\nper-call overhead: repeated simulate(0.01 s, log=[]) of the same diagram object (load average {load})")
    print(f"{'blocks':>7} {'compiled min ms':>16} {'median ms':>10} {'auto median ms':>15} {'after a change ms':>18}")
    base: dict[str, float] = {}
    elsewhere = sb.Gain(1.0)
    for n in (10, 100, 1000):
        d = chain(n)
        med = {}
        for mode in ("compiled", "auto"):
            for _ in range(3):  # compile (or load), memoise the model and the set-up structs
                d.simulate(0.01, log=[], mode=mode)
            ts = sorted(timed(lambda d=d, mode=mode: d.simulate(0.01, log=[], mode=mode)) for _ in range(31))
            med[mode] = ts[15]
            med[mode + " min"] = ts[0]
            base.setdefault(mode, ts[15])
        changed = []
        for i in range(31):
            elsewhere.set_param("k", float(i))
            changed.append(timed(lambda d=d: d.simulate(0.01, log=[], mode="compiled")))
        print(
            f"{n:>7} {med['compiled min'] * 1e3:>16.3f} {med['compiled'] * 1e3:>10.3f} {med['auto'] * 1e3:>15.3f}"
            f" {sorted(changed)[15] * 1e3:>18.3f}"
            f"   (+{(med['compiled'] - base['compiled']) * 1e3:.3f} / +{(med['auto'] - base['auto']) * 1e3:.3f} ms"
            " over 10 blocks)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", help="write a log-log plot to this PNG file")
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--only", choices=("blocks", "batch", "memory", "overhead"), help="run one of the three tables")
    ap.add_argument("--rss-child", nargs=5, help=argparse.SUPPRESS)
    ap.add_argument(
        "--batch-loop",
        choices=("auto", "lanes", "members"),
        default="auto",
        help="how a compiled batch loops over its members (shad_blocks.cgen.run.BATCH_LOOP)",
    )
    args = ap.parse_args()
    from shad_blocks.cgen import run as crun

    crun.BATCH_LOOP = args.batch_loop
    if args.rss_child:
        how, mode, n_batch, t_end, folder = args.rss_child
        memory_child(how, mode, int(n_batch), float(t_end), folder)
        return
    if args.only == "memory":
        memory_table(args.quick)
        return
    if args.only == "overhead":
        overhead_table()
        return
    t_end = 1.0 if args.quick else 5.0
    steps = int(round(t_end / 1e-3))
    rows = []
    brows: list[tuple[int, float, float]] = []
    if args.only in (None, "blocks"):
        print(
            f"{'diagram':>10} {'blocks':>7} {'interp steps/s':>15} {'us/block/step':>14} "
            f"{'compiled steps/s':>17} {'compile s':>10} {'gcc s':>6} {'gcc ms/block':>12}"
        )
        for kind, make in (("chain", chain), ("tree", tree)):
            for n in (10, 100, 1000):
                d = make(n)
                n_real = len(d.flatten().leaves)
                d.compile()
                ti = timed(lambda d=d: d.simulate(t_end, log=[], mode="interpreted"))
                t0 = time.perf_counter()
                first = d.simulate(t_end, log=[], mode="compiled")
                tc_first = time.perf_counter() - t0
                tc = timed(lambda d=d: d.simulate(t_end, log=[], mode="compiled"))
                gcc = first.meta["compile_time_s"]
                rows.append((kind, n_real, steps / ti, steps / tc, tc_first - tc))
                print(
                    f"{kind:>10} {n_real:>7} {steps / ti:>15,.0f} {ti / steps / n_real * 1e6:>14.2f} "
                    f"{steps / tc:>17,.0f} {tc_first - tc:>10.2f} {gcc:>6.2f} {gcc / n_real * 1e3:>12.2f}"
                )
    if args.only in (None, "batch"):
        lb = _loop_benchmark()
        print(
            f"\n{'batch N':>8} {'interp member-steps/s':>22} {'compiled member-steps/s':>24}"
            f" {'log bytes/signal/step':>22}  compiled loop"
        )
        for n in (1, 10, 100, 1000, 10000):
            d = lb.build(sb.Batch(np.linspace(1.0, 10.0, n)) if n > 1 else 5.0)
            # both modes measured the same way: one warm-up call, then the best of three
            ti = warm_best(lambda d=d: d.simulate(t_end, log=["x"], mode="interpreted"))
            tc = warm_best(lambda d=d: d.simulate(t_end, log=["x"], mode="compiled"))
            loop = d.simulate(0.01, log=["x"], mode="compiled").meta.get("batch_loop", "one member")
            brows.append((n, steps * n / ti, steps * n / tc))
            print(f"{n:>8} {steps * n / ti:>22,.0f} {steps * n / tc:>24,.0f} {8 * n:>22}  {loop}")
    if args.only is None:
        memory_table(args.quick)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
        for kind in ("chain", "tree"):
            r = [x for x in rows if x[0] == kind]
            a1.loglog([x[1] for x in r], [x[2] for x in r], "o-", label=f"{kind}, interpreted")
            a1.loglog([x[1] for x in r], [x[3] for x in r], "s--", label=f"{kind}, compiled")
        a1.set_xlabel("blocks")
        a1.set_ylabel("steps/s")
        a1.legend(fontsize="small")
        a2.loglog([b[0] for b in brows], [b[1] for b in brows], "o-", label="interpreted")
        a2.loglog([b[0] for b in brows], [b[2] for b in brows], "s--", label="compiled")
        a2.set_xlabel("batch size N")
        a2.set_ylabel("member-steps/s")
        a2.legend(fontsize="small")
        for ax in (a1, a2):
            ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
