"""Design the lost Fig. 5 trajectory of Sec. 4.1 as an optimisation; write its parameters.

``python -m shad_diagrams.fit_trajectory [--mode segment|paper] [--out FILE]``

The paper gives, for its reference trajectory (start (1300, 0) mm, 15 s):
without avoidance D2 = -56.65 mm at 9.7 s and D3 = -106 mm at 10.4 s, a
nominal end-effector speed of 18.7 / 20.4 mm/s (two runs of one task motion)
and a maximum of 46.6 mm/s; with avoidance every D_i > 0 and y_a "decreased
exponentially". The trajectory here is a start hold, two rest-to-rest
minimum-jerk moves and an end hold; the optimiser (scipy's Nelder-Mead, a
few restarts) varies the redundant start angle th4, the start hold, each
move's length, direction and duration, and the avoidance gain kg (the paper
does not give it), and minimises the squared misses of those figures in mm and
mm/s (stage 1), then adds penalties for a clearance below 5 mm or any rise
of y_a with avoidance (stage 2). The study runs stage 1's result; stage 2's
is kept in the file to show the trade-off. Every evaluation runs the study's own diagram (the compiled
tracking loop), so the fitted figures are the study's figures.

"Nominal" speed is the mean end-effector speed over the 15 s run (path length
/ 15 s): the paper does not define it, and the mean is the only figure that
two runs of one task motion could report differently only by rounding.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

#: the committed result of ``python -m shad_diagrams.fit_trajectory`` (read by ``ObstacleStudy``)
PARAMS_FILE = Path(__file__).with_name("data") / "obstacle_trajectory.json"

#: the paper's figures (Sec. 4.1)
TARGETS = {
    "D2_at_9.7s_mm": -56.65,
    "D3_at_10.4s_mm": -106.0,
    "nominal_speed_mm_s": (18.7, 20.4),
    "max_speed_mm_s": 46.6,
}
DURATION = 15.0
NAMES = ("th4_start", "hold", "L1", "dir1", "T1", "L2", "dir2", "T2", "log10_kg")


def study_from(x: np.ndarray, mode: str) -> Any:
    """The :class:`~shad_diagrams.obstacle.ObstacleStudy` of a parameter vector (see ``NAMES``).

    Parameters
    ----------
    x : ndarray, shape (9,)
        th4_start rad, start hold s, move 1 (length m, direction deg, duration s), move 2, log10 kg.
    mode : {"segment", "paper"}
        Clearance model of the run.
    """
    from .obstacle import ObstacleStudy

    th4, hold, L1, d1, T1, L2, d2, T2, lkg = (float(v) for v in x)
    return ObstacleStudy(
        th4_start=th4,
        hold=hold,
        moves=[(L1, d1, T1), (L2, d2, T2)],
        end_hold=DURATION - hold - T1 - T2,
        kg=10.0**lkg,
        mode=mode,
    )


def figures(study: Any, fit: bool = True) -> dict[str, Any]:
    """The figures the paper gives, from the two runs (without and with avoidance) of ``study``.

    Parameters
    ----------
    study : ObstacleStudy
        The settings to run.
    fit : bool
        Also fit an exponential to y_a.
    """
    from .obstacle import paper_figures, run_tracking

    runs = {a: run_tracking(study, avoidance=a) for a in (False, True)}
    return paper_figures(runs[False], runs[True], fit=fit)


def _cost(x: np.ndarray, mode: str, avoidance_weight: float = 1.0) -> float:
    th4, hold, L1, d1, T1, L2, d2, T2, lkg = x
    end = DURATION - hold - T1 - T2
    bounds = [hold >= 0.2, end >= 0.2, T1 >= 1.0, T2 >= 1.0, L1 >= 0.01, L2 >= 0.01, -1.0 <= lkg <= 3.0]
    if not all(bounds):
        return 1e9
    try:
        study = study_from(x, mode)
        study.validate()
        f = figures(study, fit=False)
    except Exception:  # an out-of-reach or singular candidate: reject it, keep searching
        return 1e9
    lo, hi = TARGETS["nominal_speed_mm_s"]
    nominal = f["nominal_speed_mm_s"]
    cost = (f["D2_at_9.7s_mm"] - TARGETS["D2_at_9.7s_mm"]) ** 2 + (f["D3_at_10.4s_mm"] - TARGETS["D3_at_10.4s_mm"]) ** 2
    cost += (
        100 * (max(0.0, lo - nominal, nominal - hi)) ** 2 + 100 * (f["max_speed_mm_s"] - TARGETS["max_speed_mm_s"]) ** 2
    )
    # with avoidance: a clearance below 5 mm, any rise of y_a (0.01 of rise costs as much as 10 mm of miss)
    cost += avoidance_weight * (10 * max(0.0, 5.0 - f["min_clearance_with_mm"]) ** 2 + 1e6 * f["ya_total_rise"] ** 2)
    return float(cost)


def start_vector() -> np.ndarray:
    """The hand design this project used before the fit (the optimiser's first start)."""
    return np.array([-0.2, 1.5, 0.15, 210.0, 6.0, 0.15, 230.0, 6.0, math.log10(5.0)])


def fit(mode: str = "segment", restarts: int = 2, seed: int = 0, maxfev: int = 700) -> dict[str, Any]:
    """Run the optimisation; return the best parameters and their figures.

    Parameters
    ----------
    mode : {"segment", "paper"}
        Clearance model (the segment distance, or eq. 8 as printed).
    restarts : int
        Nelder-Mead runs: the hand design, then perturbed copies of the best so far.
    seed : int
        Seed of the perturbations.
    maxfev : int
        Evaluations per Nelder-Mead run.
    """
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    scale = np.array([0.3, 0.5, 0.03, 20.0, 1.0, 0.03, 20.0, 1.0, 0.3])
    best = start_vector()
    stages = {}
    # stage 1: the without-avoidance figures alone (can this clearance model reach them at all?);
    # stage 2: from there, add the with-avoidance conditions
    for stage, weight in (("without_only", 0.0), ("all", 1.0)):
        best_cost = _cost(best, mode, weight)
        for k in range(restarts):
            x0 = best if k == 0 else best + scale * rng.normal(size=best.size) * 0.5
            opts = {"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-4}
            r = minimize(_cost, x0, args=(mode, weight), method="Nelder-Mead", options=opts)
            if r.fun < best_cost:
                best, best_cost = r.x, float(r.fun)
        stages[stage] = {
            "cost": best_cost,
            "params": dict(zip(NAMES, (float(v) for v in best))),
            "figures": figures(study_from(best, mode)),
        }
    # the study runs stage 1's trajectory: it meets the paper's figures; stage 2 shows the trade-off
    # against y_a (no candidate found keeps y_a falling while the links still enter the operator)
    chosen = stages["without_only"]
    best = np.array([chosen["params"][k] for k in NAMES])
    study = study_from(best, mode)
    return {
        "mode": mode,
        "chosen_stage": "without_only",
        "cost": chosen["cost"],
        "params": chosen["params"],
        "stages": stages,
        "study": {
            "th4_start": study.th4_start,
            "hold": study.hold,
            "moves": [list(m) for m in study.moves],
            "end_hold": study.end_hold,
            "kg": study.kg,
        },
        "figures": chosen["figures"],
        "targets": TARGETS,
    }


def main(argv: list[str] | None = None) -> int:
    """Command line: fit and write the parameters (JSON).

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).
    """
    p = argparse.ArgumentParser(prog="python -m shad_diagrams.fit_trajectory", description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("segment", "paper"), default="segment", help="clearance model")
    p.add_argument("--restarts", type=int, default=2, help="Nelder-Mead runs")
    p.add_argument("--maxfev", type=int, default=700, help="evaluations per Nelder-Mead run")
    p.add_argument("--out", type=Path, default=PARAMS_FILE, help="where to write the parameters (JSON)")
    a = p.parse_args(argv)
    result = fit(a.mode, restarts=a.restarts, maxfev=a.maxfev)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["stages"], indent=2))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
