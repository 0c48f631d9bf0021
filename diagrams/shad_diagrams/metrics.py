"""Trial metrics of Sec. 4.2, shared by simulated and real trials.

* accuracy: the mean square error of the handle's x against the centre of
  the current target (the one the subject is told to be at or go to);
* effort: the total applied force, both as the paper states it (the sum of
  ``|F|`` over the samples) and as the time integral of ``|F|`` (independent of the
  sampling rate).
"""

from __future__ import annotations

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
