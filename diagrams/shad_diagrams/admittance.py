"""The admittance study of Sec. 4.2: Table III with ten simulated operators.

All 8 admittance terms x 10 subjects run as ONE batched simulation (80
members) of the full loop: simulated operator -> F/T sensor -> admittance
``1/(M s + B)`` -> velocity command with null-space obstacle avoidance -> P
noise compensation -> speed-mode drives with analog command noise ->
encoders. One operator model and one seeded population serve every
experiment (see :mod:`shad_blocks.shad.human`); nothing is tuned per
experiment.

Metrics per run (:mod:`shad_station.metrics`): MSE of the handle's x
against the current target centre, and effort as the integral of ``|F|`` (and
the plain sample sum, as the paper states it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from shad_station.metrics import term_records, trial_effort, trial_mse

import shad_blocks as sb
from shad_blocks.shad import params as P
from shad_blocks.shad.human import SimulatedOperator, TrialProcedure, operator_population
from shad_blocks.shad.robot import simulated_robot

from . import progress
from ._io import write_json
from .factories import admittance_loop, start_position


@dataclass
class AdmittanceStudy:
    """Configuration of the Sec. 4.2 study.

    Parameters
    ----------
    table : tuple of (M, B)
        The admittance terms (Table III by default).
    n_subjects : int
        Simulated operators per term (10 in the paper).
    population_seed : int
        Seed of the operator population.
    th_i : tuple of float
        Start joint vector (handle on the lower target).
    dt : float
        Base step (1 kHz).
    decimation : int
        Log every n-th tick (metrics use every tick).
    """

    table: tuple[tuple[float, float], ...] = P.TABLE_III
    n_subjects: int = 10
    population_seed: int = 20230610
    th_i: tuple[float, ...] = P.TH_I
    dt: float = 1e-3
    decimation: int = 1

    @property
    def procedure(self) -> TrialProcedure:
        """The trial of Sec. 4.2."""
        return TrialProcedure()

    def members(self) -> dict[str, np.ndarray]:
        """Per-member (experiment-major) M, B, experiment index and subject parameters."""
        pop = operator_population(self.n_subjects, self.population_seed)
        n_exp = len(self.table)
        out = {k: np.tile(v, n_exp) for k, v in pop.items()}
        out["M"] = np.repeat([float(m) for m, _ in self.table], self.n_subjects)
        out["B"] = np.repeat([float(b) for _, b in self.table], self.n_subjects)
        out["experiment"] = np.repeat(np.arange(1, n_exp + 1), self.n_subjects)
        out["subject"] = np.tile(np.arange(1, self.n_subjects + 1), n_exp)
        return out

    def diagram(self) -> sb.Diagram:
        """The batched study diagram (N = terms x subjects)."""
        m = self.members()
        x0 = start_position(self.th_i)
        subject_keys = (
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
        operator = SimulatedOperator(
            B_felt=sb.Batch(m["B"]),
            M_felt=sb.Batch(m["M"]),
            x_lower=float(x0[0]),
            dt=self.dt,
            procedure=self.procedure,
            **{k: sb.Batch(m[k]) for k in subject_keys},
        )
        robot = simulated_robot(
            th_i=self.th_i,
            plant="drive",
            command_noise={"seed": sb.Batch(m["subject"])},
            sensor={"seed": sb.Batch(m["subject"] + 100)},
        )
        d = admittance_loop(
            robot, M=sb.Batch(m["M"]), B=sb.Batch(m["B"]), th_i=self.th_i, operator=operator, dt=self.dt
        )
        # the x components the metrics read, as signals of their own: the study logs 10 values per member
        # and tick instead of 14 (the y and z of the handle and of the force are never read)
        for name, signal in (("x_handle_x", "robot.x_handle"), ("f_human_x", "operator.f_human")):
            d.add(name, sb.Demux([1, 2]))
            d.connect(signal, f"{name}.u")
        return d


#: what the study's metrics (:func:`records`) read, and nothing else
LOGGED = ["x_handle_x.y1", "operator.x_target", "f_human_x.y1", "vc.D", "robot.limit"]


def simulate_study(study: AdmittanceStudy, progress: bool | None = None, mode: str = "interpreted") -> sb.Results:
    """Run all members at once; returns the batched results.

    Parameters
    ----------
    study : AdmittanceStudy
        The terms, the operator population and the procedure.
    progress : bool, optional
        Show a progress bar (default: on a terminal only).
    mode : {"interpreted", "compiled", "auto"}
        How ``simulate`` runs the diagram.

    Notes
    -----
    ``mode="compiled"`` runs the study as one generated C loop (``benchmarks/shad_compiled.py``
    times it); its signals equal the interpreted run's to rounding, amplified by the closed loop
    (about 1e-10 over the 24 s).
    """
    return study.diagram().simulate(study.procedure.duration, log=LOGGED, progress=progress, mode=mode)


def records(study: AdmittanceStudy, res: sb.Results) -> list[dict[str, Any]]:
    """One record per admittance term with per-subject metrics and their mean and spread.

    Parameters
    ----------
    study : AdmittanceStudy
        The study that was simulated.
    res : Results
        Its batched results (:func:`simulate_study`).
    """
    m = study.members()
    mse = trial_mse(res["x_handle_x.y1"], res["operator.x_target"])
    effort, effort_sum = trial_effort(res["f_human_x.y1"], study.dt * study.decimation)
    out = term_records(study.table, m["experiment"], m["subject"], mse, effort, effort_sum)
    for e, rec in enumerate(out, start=1):
        sel = m["experiment"] == e
        subjects = rec.pop("subjects")  # keep the key order of the records: clearance and limits before subjects
        rec["min_clearance_mm"] = float(res["vc.D"][sel].min() * 1e3)
        rec["limit_hits"] = int(res["robot.limit"][sel].max())
        rec["subjects"] = subjects
        with_units(rec)
    return out


#: SI key of a record -> (its unit-suffixed copy in the units the README shows, factor from SI)
UNIT_KEYS = {
    "M": ("M_kg", 1.0),
    "B": ("B_Ns_per_m", 1.0),
    "corner_frequency": ("corner_frequency_rad_s", 1.0),
    "mse_mean": ("mse_mean_cm2", 1e4),
    "mse_std": ("mse_std_cm2", 1e4),
    "effort_mean": ("effort_mean_Ns", 1.0),
    "effort_std": ("effort_std_Ns", 1.0),
    "effort_sample_sum_mean": ("effort_sample_sum_mean_N", 1.0),
}


def with_units(rec: dict[str, Any]) -> dict[str, Any]:
    """Add to ``rec`` a unit-suffixed copy of each SI metric, in the README's units (MSE in cm^2).

    The unsuffixed SI keys (``mse_mean`` in m^2, ``effort_mean`` in N s, ...)
    stay for the readers that use them; docs/guide/studies.md lists every field.

    Parameters
    ----------
    rec : dict
        One record of :func:`records` (changed in place).

    Returns
    -------
    dict
        ``rec``.
    """
    for key, (suffixed, factor) in UNIT_KEYS.items():
        if key in rec:
            rec[suffixed] = None if rec[key] is None else rec[key] * factor
    return rec


def findings(recs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The paper's four findings, checked on the records (True/False with the numbers).

    Parameters
    ----------
    recs : list of dict
        The per-term records of :func:`records`.
    """
    by = {(r["M"], r["B"]): r for r in recs}
    Ms = sorted({r["M"] for r in recs})
    Bs = sorted({r["B"] for r in recs})

    def mono(values: list[float]) -> bool:
        return all(b > a for a, b in zip(values, values[1:]))

    def along_M(key: str) -> dict[float, list[float]]:  # at fixed B, in order of M (terms present only)
        return {B: [by[(M, B)][key] for M in Ms if (M, B) in by] for B in Bs}

    def along_B(key: str) -> dict[float, list[float]]:
        return {M: [by[(M, B)][key] for B in Bs if (M, B) in by] for M in Ms}

    mse_vs_M, mse_vs_B = along_M("mse_mean"), along_B("mse_mean")
    eff_vs_M, eff_vs_B = along_M("effort_mean"), along_B("effort_mean")
    pairs = []
    for r in recs:
        for s in recs:
            if r["experiment"] < s["experiment"] and abs(r["corner_frequency"] - s["corner_frequency"]) < 1e-9:
                rel = abs(r["mse_mean"] - s["mse_mean"]) / max(r["mse_mean"], s["mse_mean"])
                pairs.append({"pair": [r["experiment"], s["experiment"]], "relative_mse_difference": rel})
    return {
        "a_mse_grows_with_M_at_fixed_B": {
            "holds": all(mono(v) for v in mse_vs_M.values()),
            "mse_by_B": {str(k): v for k, v in mse_vs_M.items()},
        },
        "b_mse_falls_with_B_at_fixed_M": {
            "holds": all(mono(v[::-1]) for v in mse_vs_B.values()),
            "mse_by_M": {str(k): v for k, v in mse_vs_B.items()},
        },
        "c_equal_corner_frequency_equal_mse": {
            "holds": all(p["relative_mse_difference"] < 0.15 for p in pairs),
            "pairs": pairs,
            "tolerance": 0.15,
        },
        "d_effort_grows_with_M_and_B": {
            "holds": all(mono(v) for v in eff_vs_M.values()) and all(mono(v) for v in eff_vs_B.values()),
            "effort_by_B": {str(k): v for k, v in eff_vs_M.items()},
            "effort_by_M": {str(k): v for k, v in eff_vs_B.items()},
        },
    }


def run(out: Path, study: AdmittanceStudy | None = None) -> dict[str, Any]:
    """Run the study; write ``admittance_study.json``, ``admittance_findings.json`` and Fig. 10.

    Parameters
    ----------
    out : Path
        Output folder.
    study : AdmittanceStudy, optional
        The study's settings (default: the paper's Table III with the embedded defaults).
    """
    study = study or AdmittanceStudy()
    res = simulate_study(study, progress=progress.simulation())  # one bar over the simulated ticks, all members
    recs = records(study, res)
    found = findings(recs)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "admittance_study.json", recs)
    write_json(out / "admittance_findings.json", found)
    _figure(out, recs)
    return {
        "experiments": [
            {
                k: r[k]
                for k in ("experiment", "M_kg", "B_Ns_per_m", "corner_frequency_rad_s")
                + ("mse_mean_cm2", "effort_mean_Ns")
            }
            for r in recs
        ],
        "findings": {k: v["holds"] for k, v in found.items()},
    }


def _figure(out: Path, recs: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e = [r["experiment"] for r in recs]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    a1.bar(e, [r["mse_mean"] * 1e4 for r in recs], yerr=[r["mse_std"] * 1e4 for r in recs], capsize=3, color="tab:blue")
    a1.set_ylabel("mean MSE [cm^2]")
    a2.bar(e, [r["effort_mean"] for r in recs], yerr=[r["effort_std"] for r in recs], capsize=3, color="tab:orange")
    a2.set_ylabel("mean total effort, integral |F| dt [N s]")
    for ax in (a1, a2):
        ax.set_xlabel("experiment (Table III)")
        ax.set_xticks(e, [f"{r['experiment']}\nM{r['M']:.0f}\nB{r['B']:.0f}" for r in recs], fontsize="small")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Fig. 10 (reproduced in simulation): 10 simulated operators per admittance term, mean +- std")
    fig.tight_layout()
    fig.savefig(out / "fig10_admittance_study.png", dpi=110)
    plt.close(fig)
