"""``shad-blocks study report``: the Fig. 10-style figure and the table over any mix of sessions.

Every completed trial of every session folder (live, or simulated by
:func:`shad_station.study.simulate_subject`) is read back from its telemetry
log and measured by the functions the simulated study uses
(:func:`shad_station.metrics.trial_mse`, :func:`~shad_station.metrics.trial_effort`),
then aggregated per term by :func:`shad_station.metrics.term_records`:

* handle x: forward kinematics of ``th_i + q_enc`` (what a real robot measures);
* target: the centre of the current target of the procedure at ``t`` since the trial start;
* force: the measured ``f_meas`` along x (``|F|``: the sensor's sign does not matter).

Outputs (each written to a temporary file and renamed into place):
``fig10_study.png``, ``study_table.csv``, ``study_table.md``,
``study_trials.csv`` and ``study_report.json``.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shad_blocks.core.files import atomic_write
from shad_blocks.shad.human import TrialProcedure

from .metrics import term_records, trial_effort, trial_mse
from .study import session_info

__all__ = ["report", "trial_metrics"]


def trial_metrics(folder: str | Path) -> list[dict[str, Any]]:
    """MSE and effort of every completed trial of one session folder (see the module docstring).

    Parameters
    ----------
    folder : str or pathlib.Path
        A session folder (``session.json`` and its ``segment_NN/`` logs),
        live or simulated.

    Returns
    -------
    list of dict
        One record per completed trial, in ``session.json`` order:
        ``subject``, ``kind``, ``position``, ``experiment``, ``M`` (kg),
        ``B`` (N s/m), ``attempt``, ``mse`` (m^2), ``effort`` (integral of
        ``|F_x|``, N s), ``effort_sample_sum`` (sum of ``|F_x|`` over the
        samples, N), ``segment``, ``start_tick`` and ``n_ticks``.

    Raises
    ------
    ValueError
        The folder is not a session, a trial's segment folder is missing,
        or its log lacks some of the trial's rows.
    """
    from shad_hw.telemetry import read_log

    from shad_blocks.shad.kinematics import forward_kinematics

    folder = Path(folder)
    info = session_info(folder)
    p = info["procedure"]
    proc = TrialProcedure(
        hold=p["hold_s"], move=p["move_s"], distance=p["distance_m"], target_diameter=p["target_diameter_m"]
    )
    th_i = np.asarray(info["th_i"], dtype=float)
    logs: dict[int, Any] = {}
    out = []
    for tr in info["trials"]:
        if tr["status"] != "completed":
            continue
        seg = int(tr["segment"])
        if seg not in logs:
            seg_dir = folder / f"segment_{seg:02d}"
            if not seg_dir.is_dir():
                raise ValueError(f"{folder}: trial {tr['position']} is stored in {seg_dir.name}, which is missing")
            logs[seg] = read_log(seg_dir)
        log = logs[seg]
        dt = float(log.meta["dt"])
        ticks = np.rint(log["tick"]).astype(np.int64)
        start, n = int(tr["start_tick"]), int(tr["n_ticks"])
        sel = (ticks >= start) & (ticks < start + n)
        if sel.sum() != n:
            raise ValueError(
                f"{folder}: trial {tr['position']} (experiment {tr['experiment']}) needs {n} rows "
                f"from tick {start} in {seg_dir.name}, the log has {int(sel.sum())}"
            )
        q = log["q_enc"][sel]
        x = forward_kinematics(th_i + q)[..., 0]
        target = proc.target_x((ticks[sel] - start) * dt, info["x_lower_m"])
        mse = float(trial_mse(x, target))
        effort, effort_sum = trial_effort(log["f_meas"][sel][:, 0], dt)
        out.append(
            {
                "subject": info["subject"],
                "kind": info["kind"],
                "position": tr["position"],
                "experiment": tr["experiment"],
                "M": tr["M"],
                "B": tr["B"],
                "attempt": tr["attempt"],
                "mse": mse,
                "effort": float(effort),
                "effort_sample_sum": float(effort_sum),
                "segment": seg,
                "start_tick": start,
                "n_ticks": n,
            }
        )
    return out


def _atomic_bytes(path: Path, data: bytes) -> None:
    atomic_write(path, lambda f: f.write(data), binary=True, fsync=True)


def _csv(rows: list[dict[str, Any]], keys: list[str]) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return buf.getvalue().encode()


def _fmt(v: Any, scale: float = 1.0, digits: int = 1) -> str:
    return "" if v is None else f"{v * scale:.{digits}f}"


def report(folders: Sequence[str | Path], out: str | Path) -> dict[str, Any]:
    """Measure every completed trial of ``folders`` and write the figure and tables into ``out``.

    Parameters
    ----------
    folders : sequence of path
        Session folders (``shad-blocks study run`` or ``study simulate``).
    out : path
        Output folder (created).

    Returns
    -------
    dict
        ``terms`` (the per-term records), ``trials`` and ``files``.
    """
    if not folders:
        raise ValueError("study report: no session folders given")
    trials: list[dict[str, Any]] = []
    table = None
    seen: dict[str, str] = {}
    for f in folders:
        info = session_info(f)
        t = [(r["M"], r["B"]) for r in info["table"]]
        if table is None:
            table = t
        elif t != table:
            raise ValueError(f"{f}: its admittance table {t} differs from the first session's {table}")
        subject = str(info["subject"])
        if subject in seen:
            raise ValueError(f"{f}: subject {subject!r} is also in {seen[subject]}; give each subject once")
        seen[subject] = str(f)
        trials += trial_metrics(f)
    assert table is not None
    if not trials:
        raise ValueError("study report: the sessions hold no completed trial")
    terms = term_records(
        table,
        [t["experiment"] for t in trials],
        [t["subject"] for t in trials],
        [t["mse"] for t in trials],
        [t["effort"] for t in trials],
        [t["effort_sample_sum"] for t in trials],
    )
    for rec in terms:
        rec["n"] = len(rec["subjects"])
        kinds = {(t["subject"]): t["kind"] for t in trials}
        for s in rec["subjects"]:
            s["kind"] = kinds[s["subject"]]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keys = [
        "experiment",
        "M",
        "B",
        "corner_frequency",
        "n",
        "mse_mean",
        "mse_std",
        "effort_mean",
        "effort_std",
        "effort_sample_sum_mean",
    ]
    _atomic_bytes(out / "study_table.csv", _csv(terms, keys))
    trial_keys = [
        "subject",
        "kind",
        "position",
        "experiment",
        "M",
        "B",
        "attempt",
        "mse",
        "effort",
        "effort_sample_sum",
        "segment",
        "start_tick",
        "n_ticks",
    ]
    _atomic_bytes(out / "study_trials.csv", _csv(trials, trial_keys))
    lines = [
        "| exp | M kg | B Ns/m | w_c rad/s | n | MSE cm^2 (mean ± sd) | effort N s (mean ± sd) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in terms:
        sd_m = f" ± {_fmt(r['mse_std'], 1e4)}" if r["mse_std"] is not None else ""
        sd_e = f" ± {_fmt(r['effort_std'])}" if r["effort_std"] is not None else ""
        lines.append(
            f"| {r['experiment']} | {r['M']:.0f} | {r['B']:.0f} | {r['corner_frequency']:.2f} | {r['n']} | "
            f"{_fmt(r['mse_mean'], 1e4)}{sd_m} | {_fmt(r['effort_mean'])}{sd_e} |"
        )
    subjects = ", ".join(f"{s} ({next(t['kind'] for t in trials if t['subject'] == s)})" for s in seen)
    md = "\n".join(["# Admittance study: MSE and effort per term", "", f"Subjects: {subjects}.", "", *lines, ""])
    _atomic_bytes(out / "study_table.md", md.encode())
    _figure(out / "fig10_study.png", terms)
    files = ["fig10_study.png", "study_table.csv", "study_table.md", "study_trials.csv", "study_report.json"]
    summary = {"terms": terms, "trials": trials, "files": files}
    _atomic_bytes(out / "study_report.json", json.dumps(summary, indent=2).encode())
    return summary


def _figure(path: Path, terms: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    markers = {"live": ("o", "tab:green"), "simulated": ("x", "tab:gray")}
    for ax, key, scale, label in (
        (axes[0], "mse", 1e4, "MSE [cm^2]"),
        (axes[1], "effort", 1.0, "total effort, integral |F| dt [N s]"),
    ):
        shown = set()
        for r in terms:
            e = r["experiment"]
            for j, s in enumerate(r["subjects"]):
                m, col = markers.get(s["kind"], ("s", "tab:blue"))
                jitter = 0.08 * (j - (len(r["subjects"]) - 1) / 2)
                ax.plot(e + jitter, s[key] * scale, m, color=col, label=None if s["kind"] in shown else s["kind"])
                shown.add(s["kind"])
            if r[f"{key}_mean"] is not None:
                ax.hlines(
                    r[f"{key}_mean"] * scale,
                    e - 0.3,
                    e + 0.3,
                    color="k",
                    lw=2,
                    label=None if "mean" in shown else "mean",
                )
                shown.add("mean")
        ax.set_ylabel(label)
        ax.set_xlabel("experiment (Table III)")
        ax.set_xticks(
            [r["experiment"] for r in terms],
            [f"{r['experiment']}\nM{r['M']:.0f}\nB{r['B']:.0f}" for r in terms],
            fontsize="small",
        )
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle("Fig. 10-style: per admittance term, subjects as points, mean as bar")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    _atomic_bytes(path, buf.getvalue())
