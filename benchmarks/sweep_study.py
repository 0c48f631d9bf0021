"""Sweep benchmark: the 80-run Table III admittance study through ``sb.sweep``.

The study of :mod:`shad_diagrams.admittance` (8 admittance terms x 10
simulated operators, 24 s at 1 kHz) expressed as ``cases=``: one case per
member setting the admittance, the operator's felt admittance and subject
parameters, and the two noise seeds. Prints the wall time of

* one batched run of all 80 members in this process,
* 2 chunks of 40 on 2 local worker processes (``processes=2``),
* 2 chunks of 40 on a Dask LocalCluster of 2 single-threaded worker processes,

(and, for scale, one chunk of 40 alone: the per-tick Python overhead does not
shrink with the batch, so on 2 cores 2 chunks cannot take half the time of
one batched run), whether the three tables are identical, and the per-term
means (Table III). Nothing is asserted.

Run: python benchmarks/sweep_study.py [--t-end 24] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np
from shad_diagrams.admittance import AdmittanceStudy
from shad_station.metrics import trial_effort, trial_mse

import shad_blocks as sb

LOGGED = ["robot.x_handle", "operator.x_target", "operator.f_human", "vc.D", "robot.limit"]
SUBJECT_KEYS = (
    "reaction_delay",
    "tau_n",
    "w_co",
    "lead_max",
    "move_time",
    "f_max",
    "b_hat_factor",
    "c_sd",
    "c_0",
    "seed",
)


def study_cases(study: AdmittanceStudy) -> list[dict[str, Any]]:
    """The study's 80 members as sweep cases (the values its own batched diagram is built with)."""
    m = study.members()
    cols: dict[str, np.ndarray] = {
        "adm.M": m["M"],
        "adm.B": m["B"],
        "operator.M_felt": m["M"],
        "operator.B_felt": m["B"],
        **{f"operator.{k}": m[k] for k in SUBJECT_KEYS},
        "robot/cmd_noise.seed": m["subject"],
        "robot/ft.seed": m["subject"] + 100,
    }
    n = len(m["M"])
    return [{k: v[i].item() for k, v in cols.items()} for i in range(n)]


def study_metrics(res: sb.Results) -> dict[str, np.ndarray]:
    """Per-member metrics of :func:`shad_diagrams.admittance.records`."""
    effort, effort_sum = trial_effort(res["operator.f_human"][..., 0], res.meta["dt"])
    return {
        "mse": trial_mse(res["robot.x_handle"][..., 0], res["operator.x_target"]),
        "effort": effort,
        "effort_sample_sum": effort_sum,
        "min_clearance_mm": res["vc.D"].min(axis=(1, 2)) * 1e3,
        "limit_hits": res["robot.limit"].max(axis=(1, 2)),
    }


def timed(label: str, fn: Any) -> Any:
    t0 = time.perf_counter()
    out = fn()
    print(f"{label:<58s} {time.perf_counter() - t0:7.1f} s", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=None, help="simulated time per run (default: the trial, 24 s)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    study = AdmittanceStudy()
    t_end = study.procedure.duration if args.t_end is None else args.t_end
    cases = study_cases(study)
    n, w = len(cases), args.workers
    kw: dict[str, Any] = dict(cases=cases, t_end=t_end, metrics=study_metrics, log=LOGGED, progress=False)
    print(f"Table III study: {n} members, {t_end:g} s at 1 kHz ({round(t_end / study.dt)} ticks)")

    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} (other work on the machine slows the rest)")

    single = timed(f"single process, one batched run (N={n})", lambda: sb.sweep(study.diagram, **kw))
    half = dict(kw, cases=cases[: n // w])
    timed(f"  for scale: one chunk of {n // w} alone, this process", lambda: sb.sweep(study.diagram, **half))
    procs = timed(f"processes={w}, {w} chunks of {n // w}", lambda: sb.sweep(study.diagram, processes=w, **kw))

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        print("dask: distributed not installed (pip install 'shad-blocks[distributed]'); skipped")
        dask = None
    else:
        cluster = timed(
            f"dask LocalCluster start ({w} worker processes x 1 thread)",
            lambda: LocalCluster(n_workers=w, threads_per_worker=1, dashboard_address=None),
        )
        with cluster, Client(cluster) as client:
            dask = timed(f"dask, {w} chunks of {n // w}", lambda: sb.sweep(study.diagram, scheduler=client, **kw))

    same = [single.equals(procs)] + ([single.equals(dask)] if dask is not None else [])
    print(f"tables identical to the single batched run: {same}")
    by = single.groupby(["adm.M", "adm.B"], sort=False)[["mse", "effort"]].mean()
    by["mse"] *= 1e4
    print("per term (mean over 10 subjects): mse [cm^2], effort [N s]")
    print(by.round(3).to_string())


if __name__ == "__main__":
    main()
