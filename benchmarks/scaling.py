"""How cost grows: steps/s against diagram size and against batch size.

Chains (gain -> first-order lag -> gain -> ...) and binary trees of Sum
blocks of 10, 100 and 1,000 blocks, interpreted and compiled; then the
loop benchmark diagram at batch sizes 1 .. 10,000. Prints a table, writes a
log-log plot (``--plot FILE``). Figures only: nothing is asserted.

Run: python benchmarks/scaling.py [--plot scaling.png] [--quick]
"""

from __future__ import annotations

import argparse
import time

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", help="write a log-log plot to this PNG file")
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    args = ap.parse_args()
    t_end = 1.0 if args.quick else 5.0
    steps = int(round(t_end / 1e-3))
    rows = []
    print(f"{'diagram':>10} {'blocks':>7} {'interp steps/s':>15} {'us/block/step':>14} "
          f"{'compiled steps/s':>17} {'compile s':>10}")
    for kind, make in (("chain", chain), ("tree", tree)):
        for n in (10, 100, 1000):
            d = make(n)
            n_real = len(d.flatten().leaves)
            d.compile()
            ti = timed(lambda d=d: d.simulate(t_end, log=[]))
            tc_first = timed(lambda d=d: d.simulate(t_end, log=[], mode="compiled"))
            tc = timed(lambda d=d: d.simulate(t_end, log=[], mode="compiled"))
            rows.append((kind, n_real, steps / ti, steps / tc, tc_first - tc))
            print(f"{kind:>10} {n_real:>7} {steps / ti:>15,.0f} {ti / steps / n_real * 1e6:>14.2f} "
                  f"{steps / tc:>17,.0f} {tc_first - tc:>10.2f}")
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("lb", Path(__file__).with_name("loop_benchmark.py"))
    lb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lb)
    print(f"\n{'batch N':>8} {'interp member-steps/s':>22} {'compiled member-steps/s':>24}"
          f" {'log bytes/signal/step':>22}")
    brows = []
    for n in (1, 10, 100, 1000, 10000):
        d = lb.build(sb.Batch(np.linspace(1.0, 10.0, n)) if n > 1 else 5.0)
        ti = timed(lambda d=d: d.simulate(t_end, log=["x"]))
        d.simulate(t_end, log=["x"], mode="compiled")
        tc = timed(lambda d=d: d.simulate(t_end, log=["x"], mode="compiled"))
        brows.append((n, steps * n / ti, steps * n / tc))
        print(f"{n:>8} {steps * n / ti:>22,.0f} {steps * n / tc:>24,.0f} {8 * n:>22}")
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
