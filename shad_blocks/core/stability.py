"""The stability check of fixed-step runs: each continuous block's eigenvalues against the solver's region.

At the first tick of a fixed-step run (after the major step, so the inputs are known) the Jacobian
of each continuous block's ``derivative`` with respect to its own continuous states is taken by
central differences at ``t = 0`` (exact for a linear block such as a continuous ``StateSpace``). An
eigenvalue ``lambda`` with ``Re lambda <= 0`` (the block itself does not grow) whose
``|R(lambda dt)| > 1``, ``R`` the solver's stability polynomial, would make the numerical solution
grow: the run gets a :class:`StabilityWarning` naming the block. The check sees each block alone:
stiffness that only a feedback loop through several blocks creates is not seen.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .context import Context

if TYPE_CHECKING:
    from .graph import Entry
    from .plan import Plan

#: the stability polynomial R(z) = sum c_i z^i of each fixed-step solver (an explicit RK method of order p <= 4)
POLYNOMIALS = {"ode1": (1.0, 1.0), "ode2": (1.0, 1.0, 0.5), "ode4": (1.0, 1.0, 0.5, 1 / 6, 1 / 24)}
#: where the stability region of each solver ends on the negative real axis
REAL_LIMITS = {"ode1": -2.0, "ode2": -2.0, "ode4": -2.785}


class StabilityWarning(UserWarning):
    """A fixed-step run's step lies outside its solver's stability region for a block's eigenvalues."""


def amplification(solver: str, z: np.ndarray) -> np.ndarray:
    """``|R(z)|``: how much ``solver`` multiplies a mode ``exp(lambda t)`` per step, ``z = lambda dt``.

    Parameters
    ----------
    solver : str
        ``"ode1"``, ``"ode2"`` or ``"ode4"``.
    z : numpy.ndarray
        ``lambda dt`` (complex).
    """
    out: np.ndarray = np.abs(sum(c * z**i for i, c in enumerate(POLYNOMIALS[solver])))
    return out


def block_jacobian(derivative: Callable[[np.ndarray], np.ndarray], x: np.ndarray, n_c: int) -> np.ndarray:
    """``d derivative / d x_c`` per member, ``(B, n_c, n_c)``, by central differences.

    Parameters
    ----------
    derivative : callable
        ``derivative(x) -> (B, n_c)`` with the time and inputs fixed.
    x : numpy.ndarray
        The block's ``x``, ``(B, n_d + n_c)``: the continuous states are its last ``n_c`` columns.
    n_c : int
        Number of continuous states.
    """
    B, n = x.shape
    J = np.zeros((B, n_c, n_c))
    for i in range(n_c):
        col = n - n_c + i
        h = 1e-6 * np.maximum(1.0, np.abs(x[:, col]))
        xp, xm = x.copy(), x.copy()
        xp[:, col] += h
        xm[:, col] -= h
        dp = np.broadcast_to(np.asarray(derivative(xp), dtype=float), (B, n_c))
        dm = np.broadcast_to(np.asarray(derivative(xm), dtype=float), (B, n_c))
        J[:, :, i] = (dp - dm) / (2 * h[:, None])
    return J


def check(plan: Plan, ctx: Context, t: float, x_of: Callable[..., np.ndarray | None]) -> None:
    """Warn about every continuous block whose eigenvalues at ``t`` lie outside ``ctx.solver``'s region.

    Parameters
    ----------
    plan : Plan
        The run's plan.
    ctx : Context
        The run's context, its signals at the major step of ``t``.
    t : float
        The time of the check (the first tick).
    x_of : callable
        ``x_of(entry, states, cstates)``: what the block's functions receive as ``x``.
    """
    solver, dt = ctx.solver, plan.dt
    S, C = ctx.signals, ctx.consts
    for e in plan.entries:
        if not e.continuous:
            continue
        u = tuple(S[j] for j in e.in_idx)
        x = x_of(e, ctx.states, ctx.cstates)
        assert x is not None
        x = np.array(np.broadcast_to(x, (ctx.n_batch, x.shape[1])), dtype=float)

        def f(xx: np.ndarray, e: Entry = e, u: tuple[np.ndarray, ...] = u) -> np.ndarray:
            return e.block.derivative(t, xx, u, C[e.index])

        try:
            J = block_jacobian(f, x, e.block.num_cstates)
            lam = np.linalg.eigvals(J)
        except Exception:  # noqa: BLE001 - the run itself reports a failing derivative, with its time
            continue
        amp = amplification(solver, lam * dt)
        bad = (lam.real <= 0) & (amp > 1 + 1e-9)
        if not bad.any():
            continue
        worst = np.unravel_index(int(np.argmax(np.where(bad, amp, 0.0))), amp.shape)
        lw = complex(lam[worst])
        lam_s = f"{lw.real:.4g}" if lw.imag == 0 else f"{lw.real:.4g}{lw.imag:+.4g}j"
        warnings.warn(
            f"block {e.path!r} ({type(e.block).__name__}): eigenvalue {lam_s} 1/s of its Jacobian at t = {t:g} s "
            f"times dt = {dt:g} s lies outside the stability region of solver {solver!r} (|R(lambda dt)| = "
            f"{amp[worst]:.3g} > 1; on the real axis the region ends at lambda dt = {REAL_LIMITS[solver]}): the "
            "run may diverge; reduce dt or use solver='dopri5'",
            StabilityWarning,
            stacklevel=6,
        )
