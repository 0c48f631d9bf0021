"""Trial metrics of Sec. 4.2, shared by simulated and real trials (the simulated study and the station's report).

* accuracy: the mean square error of the handle's x against the centre of
  the current target (the one the subject is told to be at or go to);
* effort: the total applied force, both as the paper states it (the sum of
  ``|F|`` over the samples) and as the time integral of ``|F|`` (independent of the
  sampling rate).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def trial_mse(x: np.ndarray, x_target: np.ndarray) -> np.ndarray:
    """Mean square error over the last axis (time): ``mean((x - x_target)^2)`` in m^2.

    Parameters
    ----------
    x : array_like, shape (..., T)
        Handle position samples, m.
    x_target : array_like, same shape as ``x``
        Centre of the current target at each sample, m.
    """
    x = np.asarray(x, dtype=float)
    x_target = np.asarray(x_target, dtype=float)
    if x.shape != x_target.shape:
        raise ValueError(f"trial_mse: x has shape {x.shape} but x_target has shape {x_target.shape}")
    return np.mean((x - x_target) ** 2, axis=-1)


def trial_effort(force: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Effort of a trial from force samples (time on the last axis, N).

    Returns ``(integral, sample_sum)``: the trapezoidal integral of ``|F|`` over
    time in N s, and the paper's plain sum of ``|F|`` over the samples in N.

    Parameters
    ----------
    force : array_like, shape (..., T)
        Applied force samples, N.
    dt : float
        Sample period, s (> 0).
    """
    if not dt > 0:
        raise ValueError(f"trial_effort: dt must be > 0, got {dt!r}")
    f = np.abs(np.asarray(force, dtype=float))
    return np.trapezoid(f, dx=dt, axis=-1), f.sum(axis=-1)


def term_records(
    table: Any, experiment: Any, subject: Any, mse: Any, effort: Any, effort_sum: Any
) -> list[dict[str, Any]]:
    """Per-term aggregation of trial metrics, shared by the simulated study and the station's report.

    Parameters
    ----------
    table : sequence of (M, B)
        The terms; experiment ``e`` is ``table[e - 1]``.
    experiment, subject : array_like, shape (N,)
        Experiment number (1-based) and subject label of each trial.
    mse, effort, effort_sum : array_like, shape (N,)
        The trial metrics (:func:`trial_mse`, :func:`trial_effort`).

    Returns
    -------
    list of dict
        One per term: mean and sample standard deviation (None with fewer than two trials) and the trials.
    """
    experiment = np.asarray(experiment)
    subject = np.asarray(subject)
    mse, effort, effort_sum = (np.asarray(v, dtype=float) for v in (mse, effort, effort_sum))

    def std(v: np.ndarray) -> float | None:
        return float(v.std(ddof=1)) if len(v) > 1 else None

    def label(s: Any) -> Any:
        return int(s) if isinstance(s, (int, np.integer, float, np.floating)) else str(s)

    out = []
    for e, (M, B) in enumerate(table, start=1):
        sel = experiment == e
        out.append(
            {
                "experiment": e,
                "M": float(M),
                "B": float(B),
                "corner_frequency": float(B) / float(M),
                "mse_mean": float(mse[sel].mean()) if sel.any() else None,
                "mse_std": std(mse[sel]),
                "effort_mean": float(effort[sel].mean()) if sel.any() else None,
                "effort_std": std(effort[sel]),
                "effort_sample_sum_mean": float(effort_sum[sel].mean()) if sel.any() else None,
                "subjects": [
                    {"subject": label(s), "mse": float(a), "effort": float(b), "effort_sample_sum": float(c)}
                    for s, a, b, c in zip(subject[sel], mse[sel], effort[sel], effort_sum[sel])
                ],
            }
        )
    return out
