"""Why the Sec. 4.1 fit cannot meet every condition within the motion limits: ``fit_trajectory --explain``.

Two looks at a fit file: how the task motion and the null-space term each changed y_a's
exponent ``S`` over the run with avoidance (:func:`~shad_diagrams.obstacle_metrics.subtask_budget`),
and whether any avoidance gains keep the links off the operator within the limits for the chosen
task motion (:func:`gain_scan`).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def explain(path: Path) -> int:
    """Print, per stage of a fit file, the change of ``S`` (y_a = exp(-gamma S)) by the task motion and by
    the null-space term over the run with avoidance (:func:`~shad_diagrams.obstacle_metrics.subtask_budget`).

    Parameters
    ----------
    path : Path
        A file written by this command.
    """
    from .fit_objective import NAMES, limits_with, study_from
    from .fit_trajectory import _read_fit
    from .obstacle import run_tracking
    from .obstacle_metrics import subtask_budget

    try:
        data = _read_fit(path)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for name, stage in data["stages"].items():
        study = study_from(np.array([stage["params"][k] for k in NAMES]), data["mode"])
        budget = subtask_budget(run_tracking(study, avoidance=True), study.obstacle, study.mode, study.U)
        print(json.dumps({"stage": name, "kg": study.kg, "gamma": study.gamma, **budget}))
    x = np.array([data["params"][k] for k in NAMES])
    for gamma, best in gain_scan(x, data["mode"], limits_with()).items():
        print(json.dumps({"chosen_task_motion_gamma": gamma, "best_min_clearance_with_within_limits_mm": best}))
    return 0


#: log10 of the gammas of :func:`gain_scan`, the grid ``--explain`` prints: 1 ... 40 1/m
SCAN_LOG10_GAMMA = tuple(float(v) for v in np.linspace(0.0, 1.6, 9))
#: log10 of the kgs tried at each gamma: 1e-4 ... 1e4
SCAN_LOG10_KG = tuple(float(v) for v in np.linspace(-4.0, 4.0, 33))


def gain_scan(
    x: np.ndarray,
    mode: str,
    limits: dict[str, Any],
    log10_gammas: Sequence[float] = SCAN_LOG10_GAMMA,
    log10_kgs: Sequence[float] = SCAN_LOG10_KG,
) -> dict[float, float | None]:
    """For a task motion (``x``'s first 8 entries), per gamma: the largest smallest clearance with avoidance
    (mm) over the kg of the grid among the runs within ``limits``; None if no kg keeps the run within them.

    The without-avoidance figures do not depend on kg and gamma, so every run of the scan keeps the
    paper's numbers of ``x``: this asks whether the avoidance gains alone can keep the links off the
    operator within the limits. Each run is the study's tracking run with avoidance at
    ``kg = 10**log10_kg``, ``gamma = 10**log10_gamma``; its smallest clearance is the least logged
    ``vc.D`` over the links and the run, and it is within the limits when every ratio of
    :func:`~shad_diagrams.obstacle_metrics.limit_ratios` is at most 1.

    Parameters
    ----------
    x : ndarray, shape (10,)
        Parameters (see :data:`~shad_diagrams.fit_objective.NAMES`); kg and gamma are replaced.
    mode : {"segment", "paper"}
        Clearance model.
    limits : dict
        Motion limits (:func:`~shad_diagrams.fit_objective.limits_with`).
    log10_gammas : sequence of float
        log10 of the gammas (1/m), in the order of the result's keys (default :data:`SCAN_LOG10_GAMMA`).
    log10_kgs : sequence of float
        log10 of the kgs tried at each gamma (default :data:`SCAN_LOG10_KG`).

    Returns
    -------
    dict
        gamma rounded to 3 decimals (1/m) -> the largest smallest clearance within the limits (mm) or None.
    """
    from .fit_objective import study_from
    from .obstacle import run_tracking
    from .obstacle_metrics import limit_ratios, motion_extremes

    x, gammas, kgs = _scan_arguments(x, mode, limits, log10_gammas, log10_kgs)
    out: dict[float, float | None] = {}
    for lgamma in gammas:
        best = None
        for lkg in kgs:
            study = study_from(np.concatenate([x[:8], [lkg, lgamma]]), mode)
            res = run_tracking(study, avoidance=True)
            if max(limit_ratios(motion_extremes(res.t, res["q_abs"]), limits).values()) <= 1.0:
                d = float(res["vc.D"].min() * 1e3)
                best = d if best is None else max(best, d)
        out[round(float(10.0**lgamma), 3)] = best
    return out


def _scan_arguments(
    x: Any, mode: Any, limits: Any, log10_gammas: Any, log10_kgs: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`gain_scan`'s arguments checked before any run, each refusal naming the argument."""
    vector = _floats(x, "x")
    if vector.shape != (10,) or not np.all(np.isfinite(vector)):
        raise ValueError(f"gain_scan: argument 'x' must be 10 finite numbers (NAMES), got {x!r}")
    if mode not in ("segment", "paper"):
        raise ValueError(f"gain_scan: argument 'mode' must be 'segment' or 'paper', got {mode!r}")
    if not isinstance(limits, dict):
        raise ValueError(f"gain_scan: argument 'limits' must be a dict (see limits_with), got {type(limits).__name__}")
    missing = [k for k in ("joint_speed", "joint_acceleration", "link_point_speed_m_s") if k not in limits]
    if missing:
        raise ValueError(f"gain_scan: argument 'limits' lacks {missing} (see limits_with)")
    grids = []
    for name, values in (("log10_gammas", log10_gammas), ("log10_kgs", log10_kgs)):
        grid = _floats(values, name)
        # beyond 10**300 the gain overflows a float
        if grid.ndim != 1 or grid.size == 0 or not np.all(np.abs(grid) <= 300):
            raise ValueError(
                f"gain_scan: argument {name!r} must be a non-empty list of numbers in [-300, 300], got {values!r}"
            )
        grids.append(grid)
    keys = [round(float(10.0**g), 3) for g in grids[0]]
    if len(set(keys)) < len(keys):  # two gammas equal to 3 decimals would share one entry of the result
        raise ValueError(f"gain_scan: argument 'log10_gammas' gives gammas equal to 3 decimals: {keys}")
    return vector, grids[0], grids[1]


def _floats(values: Any, name: str) -> np.ndarray:
    """``values`` as a float array; a refusal naming the argument if they are not numbers."""
    try:
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"gain_scan: argument {name!r} must be numbers, got {values!r}") from None
