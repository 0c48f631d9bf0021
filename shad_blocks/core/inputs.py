"""Exported-input values of a run: a constant, an array over ticks or a function of t."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import DiagramError


def input_provider(
    name: str, spec: Any, shape: tuple[int, ...], n: int, dt: float
) -> Callable[[np.ndarray], np.ndarray]:
    """Turn a user's input value into ``f(ticks) -> (len, [B,] *shape)``.

    Parameters
    ----------
    name : str
        The exported input (for messages).
    spec : Any
        A constant of ``shape``, an array of ``n + 1`` samples (optionally with a batch axis second) or a
        function of t vectorised over t.
    shape : tuple of int
        The input's shape.
    n : int
        Ticks of the run.
    dt : float
        Base step, s.
    """
    if callable(spec):

        def from_fn(ticks: np.ndarray) -> np.ndarray:
            v = np.asarray(spec(ticks * dt), dtype=float)
            if v.shape == shape and len(ticks) != 1:
                raise DiagramError(f"input {name!r}: the function must be vectorised over t (got shape {v.shape})")
            return v.reshape(len(ticks), *v.shape[1:]) if v.ndim else np.full((len(ticks), *shape), float(v))

        return from_fn
    arr = np.asarray(spec, dtype=float)
    if arr.shape == shape:
        return lambda ticks: np.broadcast_to(arr, (len(ticks), *shape))
    per_tick = arr.ndim >= 1 and arr.shape[0] == n + 1
    if per_tick and (arr.shape[1:] == shape or (arr.ndim == len(shape) + 2 and arr.shape[2:] == shape)):
        return lambda ticks: arr[ticks]
    raise DiagramError(
        f"input {name!r}: expected a constant of shape {shape} or an array of {n + 1} samples "
        f"(one per tick), got shape {arr.shape}"
    )
