"""Instructions per member and tick of the Table III study's generated C loop, under callgrind.

Instruction counts do not depend on the machine's load, so they compare
versions of the generator on a shared machine where wall times cannot. The
script builds the study's compiled run as ``simulate(mode="compiled")``
does (the same source, flags, member structs after set-up and shared-output
table), writes a small C driver that replays one ``sb_run_ticks`` call over
all members (one thread, the study's logged signals), and runs it under
``valgrind --tool=callgrind --toggle-collect=sb_run_ticks``. Prints the
instructions per member and tick and the top functions by inclusive cost
(``--annotate``), and the driver's CPU time when run natively (one thread).

Run: python benchmarks/loop_callgrind.py [--seconds S] [--operator adapted|learning] [--loop-benchmark N]
     [--annotate] [--keep DIR] [--repeats R] [--native-only] [--batch-loop auto|lanes|members]
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import resource
import shutil
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from shad_diagrams.admittance import LOGGED, LOGGED_LEARNING, AdmittanceStudy

import shad_blocks as sb
from shad_blocks.cgen import build
from shad_blocks.cgen import run as crun
from shad_blocks.core.plan import plan_of

DRIVER = r"""
#include <stdio.h>
/* replay one sb_run_ticks call: members' structs after set-up from a file, logs into fresh buffers */
int main(int argc, char **argv) {
    (void)argc;
    const int64_t n = atoll(argv[2]), ticks = atoll(argv[3]), n_log = atoll(argv[4]), n_sh = atoll(argv[5]);
    const int64_t lanes = atoll(argv[6]);
    FILE *f = fopen(argv[1], "rb");
    if (!f) return 2;
    sb_model *ms = malloc((size_t)n * sizeof(sb_model));
    int64_t desc[3 * 64], sh[2 * 256];
    if (fread(ms, sizeof(sb_model), (size_t)n, f) != (size_t)n) return 3;
    if (fread(desc, sizeof(int64_t), (size_t)(3 * n_log), f) != (size_t)(3 * n_log)) return 3;
    if (n_sh && fread(sh, sizeof(int64_t), (size_t)(2 * n_sh), f) != (size_t)(2 * n_sh)) return 3;
    fclose(f);
    double *logs[64];
    for (int64_t l = 0; l < n_log; l++) logs[l] = calloc((size_t)(n * desc[3 * l + 2] * desc[3 * l + 1]), 8);
    int64_t fail[2], in_desc[3] = {0, 0, 1};
    const double *in_ptr[1] = {0};
    int64_t r = sb_run_ticks(ms, 0, n, n, 0, ticks, ticks, 1, 0, 0, in_desc, in_ptr, n_log, desc,
                             (double *const *)logs, ticks, n_sh, sh, lanes, fail);
    printf("rows %lld fail %lld\n", (long long)r, (long long)fail[0]);
    return r < 0;
}
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated seconds (1,000 ticks each)")
    ap.add_argument("--operator", default="adapted", choices=["adapted", "learning"], help="the operator model")
    ap.add_argument("--annotate", action="store_true", help="also print callgrind_annotate's top functions")
    ap.add_argument("--loop-benchmark", type=int, metavar="N", help="the loop benchmark at batch N instead")
    ap.add_argument("--repeats", type=int, default=3, help="native runs (the best CPU time is printed; 0: none)")
    ap.add_argument("--native-only", action="store_true", help="only the native CPU time, no callgrind")
    ap.add_argument(
        "--batch-loop",
        choices=("auto", "lanes", "members"),
        default=crun.BATCH_LOOP,
        help="the members as the inner loop of each block, or one by one (shad_blocks.cgen.run.BATCH_LOOP)",
    )
    ap.add_argument("--keep", metavar="FOLDER", help="copy the driver, its source and callgrind.out there")
    args = ap.parse_args()
    if shutil.which("valgrind") is None and not args.native_only:
        sys.exit("loop_callgrind: valgrind not found: apt-get install valgrind")
    if args.loop_benchmark:  # the batch table's diagram (benchmarks/scaling.py --only batch), logging x
        spec = importlib.util.spec_from_file_location("lb", Path(__file__).with_name("loop_benchmark.py"))
        lb = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(lb)
        n_lb = args.loop_benchmark
        cd = plan_of(lb.build(sb.Batch(np.linspace(1.0, 10.0, n_lb)) if n_lb > 1 else 5.0).compile())
        log, what = ["x"], f"loop benchmark, batch {n_lb}"
    else:
        study = replace(AdmittanceStudy(), operator=args.operator)
        cd = plan_of(study.diagram().compile())
        log = LOGGED + (LOGGED_LEARNING if args.operator == "learning" else [])
        what = f"Table III study ({args.operator} operator)"
    crun.BATCH_LOOP = args.batch_loop
    prep = crun.for_batch_loop(cd, crun.prepared(cd, None, None)[0])
    lib, _ = crun.library(prep.source)
    run = crun.CompiledRun.create(lib, prep.gm, prep.ctx)
    run.share(prep.ctx)
    n, ticks = prep.ctx.n_batch, int(round(args.seconds / cd.dt))
    sig = cd.log_selection(log)
    desc = np.array([(prep.gm.signal_offsets[j], crun._size(cd.signals[j].shape), ticks) for j in sig], np.int64)
    with tempfile.TemporaryDirectory(prefix="sb_callgrind-") as tmp:
        folder = Path(tmp)
        (folder / "loop.c").write_text(prep.source + DRIVER)
        with open(folder / "state.bin", "wb") as fh:
            fh.write(run.buf.tobytes() + desc.tobytes() + run.shared.astype(np.int64).tobytes())
        flags = [f for f in (*build.CFLAGS, *build.host_cflags()) if f not in ("-shared", "-fPIC")]
        subprocess.run(["gcc", *flags, "-g", "-o", str(folder / "loop"), str(folder / "loop.c"), "-lm"], check=True)
        driver = [str(folder / "loop"), str(folder / "state.bin"), str(n), str(ticks), str(len(sig))]
        driver += [str(len(run.shared)), str(int(crun.uses_lanes(prep.gm, n)))]
        cpu = []
        for _ in range(args.repeats):  # natively, the CPU time of the child (one thread)
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run(driver, capture_output=True, check=True)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
        print(f"{what}, {n} members x {ticks} ticks, one thread, batch loop {args.batch_loop!r}:")
        if cpu:
            print(f"  native: {min(cpu):.3f} s CPU (best of {len(cpu)}, with the driver's start and log allocation)")
        if args.native_only:
            if args.keep:
                shutil.copytree(folder, args.keep, dirs_exist_ok=True)
            return
        out = folder / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", "--toggle-collect=sb_run_ticks", f"--callgrind-out-file={out}"]
        cmd += driver
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        total = int(re.search(r"Collected : (\d+)", proc.stderr).group(1))
        print(f"  callgrind: {total:,} instructions in sb_run_ticks = {total / (n * ticks):,.0f} per member and tick")
        if args.annotate:
            ann = subprocess.run(["callgrind_annotate", "--inclusive=no", str(out)], capture_output=True, text=True)
            print("\n".join(ann.stdout.splitlines()[:40]))
        if args.keep:
            shutil.copytree(folder, args.keep, dirs_exist_ok=True)


if __name__ == "__main__":
    main()
