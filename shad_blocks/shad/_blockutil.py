"""Helpers shared by the SHAD blocks: parameter shapes, option checks, units."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.block import Batch, ParamView
from ..core.errors import ParameterError

#: Unit label of a joint-position vector [s1 (m), th2, th3, th4 (rad)].
JOINT_POS = "m,rad"
#: Unit label of a joint-speed vector [ds1 (m/s), dth2..dth4 (rad/s)].
JOINT_VEL = "m/s,rad/s"


def check_vector(who: str, name: str, value: Any, n: int) -> None:
    """Refuse a parameter that is neither a scalar nor a vector of ``n`` per member.

    ``value`` may be a :class:`Batch`, whose first axis is the batch axis.
    Called from constructors so a wrong shape fails where it is written.
    """
    member = np.shape(value.values)[1:] if isinstance(value, Batch) else np.shape(value)
    if member not in ((), (1,), (n,)):
        raise ParameterError(
            f"{who}: parameter {name!r} must be a scalar or have shape ({n},) per member, got shape {member}"
        )


def member_vector(p: ParamView, name: str, n: int) -> np.ndarray:
    """Parameter ``name`` as a ``(B, n)`` array (a scalar is repeated ``n`` times).

    Raises :class:`ParameterError` naming the parameter for any other shape
    (setup re-checks, because ``simulate(params=...)`` bypasses constructors).
    """
    arr = getattr(p, name)
    rows = arr.shape[0]
    flat = arr.reshape(rows, -1)
    if flat.shape[1] == 1:
        return np.repeat(flat, n, axis=1)
    if flat.shape[1] != n or arr.ndim != 2:
        raise ParameterError(
            f"parameter {name!r} must be a scalar or have shape ({n},) per member, got shape {arr.shape[1:]}"
        )
    return flat


def member_number(p: ParamView, name: str) -> np.ndarray:
    """Scalar parameter ``name`` as a ``(B,)`` array (error for any other shape)."""
    arr = getattr(p, name)
    if arr.ndim != 1:
        raise ParameterError(f"parameter {name!r} must be a scalar per member, got shape {arr.shape[1:]}")
    return arr


def check_choice(who: str, name: str, value: Any, allowed: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise naming the parameter."""
    if value not in allowed:
        raise ParameterError(f"{who}: parameter {name!r} must be one of {list(allowed)}, got {value!r}")
    return str(value)


def is_flag(v: np.ndarray) -> str | None:
    """Check rule for boolean parameters stored as numbers: every element 0 or 1."""
    return None if np.all((v == 0) | (v == 1)) else "must be True/False (0 or 1)"


def is_sign(v: np.ndarray) -> str | None:
    """Check rule: every element is +1 or -1."""
    return None if np.all(np.abs(v) == 1) else "must be +1 or -1"


def tick_of(t: float, dt: float) -> int:
    """Sample number of time ``t`` on a clock of period ``dt`` (``t`` is k*dt exactly)."""
    return int(round(t / dt))
