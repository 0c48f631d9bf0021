"""What a candidate of the Sec. 4.1 trajectory fit costs: its parameters, its figures, penalties and conditions.

The objective that :func:`shad_diagrams.fit_trajectory.fit` minimises, apart from the search: a
parameter vector (:data:`NAMES`) becomes an :class:`~shad_diagrams.obstacle.ObstacleStudy`
(:func:`study_from`), its two runs give the paper's figures (:func:`figures`), and the cost adds
the squared misses of the without-avoidance figures (:func:`misses`) to the penalties of the
with-avoidance conditions (:func:`ya_penalty`) and of the motion limits (:func:`limit_penalty`);
:func:`meets` says which of the issue's conditions a result meets within :data:`TOLERANCES`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: the paper's figures (Sec. 4.1)
TARGETS = {
    "D2_at_9.7s_mm": -56.65,
    "D3_at_10.4s_mm": -106.0,
    "nominal_speed_mm_s": (18.7, 20.4),
    "max_speed_mm_s": 46.6,
}
#: length of the reference trajectory (s)
DURATION = 15.0
#: the entries of a parameter vector, in order (the avoidance gains as log10)
NAMES = ("th4_start", "hold", "L1", "dir1", "T1", "L2", "dir2", "T2", "log10_kg", "log10_gamma")


def study_from(x: np.ndarray, mode: str) -> Any:
    """The :class:`~shad_diagrams.obstacle.ObstacleStudy` of a parameter vector (see ``NAMES``).

    Parameters
    ----------
    x : ndarray, shape (10,)
        th4_start rad, start hold s, move 1 (length m, direction deg, duration s), move 2, log10 kg,
        log10 gamma (gamma in 1/m).
    mode : {"segment", "paper"}
        Clearance model of the run.
    """
    from .obstacle import ObstacleStudy

    th4, hold, L1, d1, T1, L2, d2, T2, lkg, lgamma = (float(v) for v in x)
    return ObstacleStudy(
        th4_start=th4,
        hold=hold,
        moves=[(L1, d1, T1), (L2, d2, T2)],
        end_hold=DURATION - hold - T1 - T2,
        kg=10.0**lkg,
        gamma=10.0**lgamma,
        mode=mode,
    )


def figures(study: Any, fit: bool = True, limits: dict[str, Any] | None = None) -> dict[str, Any]:
    """The figures the paper gives, from the two runs (without and with avoidance) of ``study``.

    Parameters
    ----------
    study : ObstacleStudy
        The settings to run.
    fit : bool
        Also fit an exponential to y_a.
    limits : dict, optional
        Motion limits the run with avoidance is measured against (default: the committed file).
    """
    from .obstacle import run_tracking
    from .obstacle_metrics import paper_figures

    runs = {a: run_tracking(study, avoidance=a) for a in (False, True)}
    return paper_figures(runs[False], runs[True], fit=fit, limits=limits)


def limits_with(joint_acceleration: float | None = None) -> dict[str, Any]:
    """The committed motion limits, optionally with another revolute-joint acceleration limit (the scan).

    Parameters
    ----------
    joint_acceleration : float, optional
        Acceleration limit of th2, th3, th4 (rad/s^2) instead of the file's.
    """
    from .obstacle_metrics import motion_limits

    limits = motion_limits()
    if joint_acceleration is not None:
        if not joint_acceleration > 0:
            raise ValueError(f"option --joint-acceleration must be > 0 rad/s^2, got {joint_acceleration!r}")
        limits["joint_acceleration"] = np.array([limits["joint_acceleration"][0], *[joint_acceleration] * 3])
    return limits


#: tolerances of the issue's "must be true" (mm, mm/s): the fit counts a stage as meeting the paper within them
TOLERANCES = {"D_mm": 1.0, "speed_mm_s": 0.5}


def misses(f: dict[str, Any]) -> float:
    """Sum of squared misses of the paper's without-avoidance figures (mm^2; speeds weighted 100).

    Parameters
    ----------
    f : dict
        Output of :func:`figures`.
    """
    lo, hi = TARGETS["nominal_speed_mm_s"]
    nominal = f["nominal_speed_mm_s"]
    cost = (f["D2_at_9.7s_mm"] - TARGETS["D2_at_9.7s_mm"]) ** 2 + (f["D3_at_10.4s_mm"] - TARGETS["D3_at_10.4s_mm"]) ** 2
    return float(
        cost
        + 100 * (max(0.0, lo - nominal, nominal - hi)) ** 2
        + 100 * (f["max_speed_mm_s"] - TARGETS["max_speed_mm_s"]) ** 2
    )


def ya_penalty(f: dict[str, Any]) -> float:
    """Penalty of the with-avoidance conditions, zero when they hold with a margin.

    Scale-free in y_a (gamma changes its size): a clearance below 5 mm; a largest
    rebound above 0.8 :data:`~shad_diagrams.obstacle_metrics.YA_MAX_REBOUND` of the
    drop; an end above 0.9 of the start; an exponential fit that does not decay or
    whose relative RMS residual exceeds 0.8
    :data:`~shad_diagrams.obstacle_metrics.YA_MAX_RELATIVE_RESIDUAL`.

    Parameters
    ----------
    f : dict
        Output of :func:`figures` with the y_a fit.
    """
    from .obstacle_metrics import YA_MAX_REBOUND, YA_MAX_RELATIVE_RESIDUAL

    y0, y1 = f["ya_start_end"]
    e = f["ya_exponential_fit"]
    decays = e["a"] > 0 and 0 < e["tau_s"] < f["duration_s"]  # False for NaN (no convergence)
    residual = e["relative_rms_residual"] if np.isfinite(e["relative_rms_residual"]) else 1.0
    # 0.01 of excess in any ratio costs as much as 1 mm of miss
    return float(
        10 * max(0.0, 5.0 - f["min_clearance_with_mm"]) ** 2
        + 1e4 * max(0.0, min(f["ya_rebound_over_drop"], 10.0) - 0.8 * YA_MAX_REBOUND) ** 2
        + 1e4 * max(0.0, y1 / y0 - 0.9) ** 2
        + 1e4 * max(0.0, residual - 0.8 * YA_MAX_RELATIVE_RESIDUAL) ** 2
        + (0.0 if decays else 10.0)
    )


#: the penalty counts a limit as reached at this fraction of it, so that the optimum keeps a margin
LIMIT_MARGIN = 0.95


def limit_penalty(f: dict[str, Any]) -> float:
    """Penalty of the run with avoidance exceeding the motion limits (zero within :data:`LIMIT_MARGIN` of each).

    On the logarithm of each ratio to its limit, so that a start 400 times over the acceleration limit
    still leaves the search a slope (10 % over costs as much as 1.5 mm of miss).

    Parameters
    ----------
    f : dict
        Output of :func:`figures`.
    """
    return float(1e3 * sum(max(0.0, math.log(r / LIMIT_MARGIN)) ** 2 for r in f["motion_limit_ratios_with"].values()))


def cost(x: np.ndarray, mode: str, avoidance_weight: float = 1.0, limits: dict[str, Any] | None = None) -> float:
    """The optimiser's objective: :func:`misses` plus ``avoidance_weight`` times the two penalties.

    A candidate outside the search box (holds and moves too short, kg or gamma out of range) or one
    the study refuses or cannot run (out of reach, singular) costs 1e9, so the search turns back.

    Parameters
    ----------
    x : ndarray, shape (10,)
        Parameters (see :data:`NAMES`).
    mode : {"segment", "paper"}
        Clearance model of the run.
    avoidance_weight : float
        Weight of :func:`ya_penalty` and :func:`limit_penalty` (0: the without-avoidance figures alone,
        and no exponential fit of y_a).
    limits : dict, optional
        Motion limits (default: the committed file).
    """
    th4, hold, L1, d1, T1, L2, d2, T2, lkg, lgamma = x
    end = DURATION - hold - T1 - T2
    bounds = [hold >= 0.2, end >= 0.2, T1 >= 1.0, T2 >= 1.0, L1 >= 0.01, L2 >= 0.01, -1.0 <= lkg <= 4.0]
    if not all(bounds) or not -1.0 <= lgamma <= 1.5:
        return 1e9
    try:
        study = study_from(x, mode)
        study.validate()
        f = figures(study, fit=avoidance_weight > 0, limits=limits)
    except Exception:  # an out-of-reach or singular candidate: reject it, keep searching
        return 1e9
    return misses(f) + (avoidance_weight * (ya_penalty(f) + limit_penalty(f)) if avoidance_weight else 0.0)


def meets(f: dict[str, Any]) -> dict[str, bool]:
    """Which of the issue's conditions the figures of a stage meet (with their tolerances).

    Parameters
    ----------
    f : dict
        Output of :func:`figures` with the y_a fit.
    """
    lo, hi = TARGETS["nominal_speed_mm_s"]
    tol_d, tol_v = TOLERANCES["D_mm"], TOLERANCES["speed_mm_s"]
    return {
        "D2_at_9.7s": abs(f["D2_at_9.7s_mm"] - TARGETS["D2_at_9.7s_mm"]) <= tol_d,
        "D3_at_10.4s": abs(f["D3_at_10.4s_mm"] - TARGETS["D3_at_10.4s_mm"]) <= tol_d,
        "nominal_speed": lo - tol_v <= f["nominal_speed_mm_s"] <= hi + tol_v,
        "max_speed": abs(f["max_speed_mm_s"] - TARGETS["max_speed_mm_s"]) <= tol_v,
        "every_D_positive_with_avoidance": f["min_clearance_with_mm"] > 0,
        "ya_decreases": bool(f["ya_decreases"]),
        "within_motion_limits": all(r <= 1.0 for r in f["motion_limit_ratios_with"].values()),
    }
