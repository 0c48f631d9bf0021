"""The first-tick checks of a compiled run with continuous states (the interpreter's, on C's signals).

A fixed-step run warns about continuous blocks whose eigenvalues at the first
tick lie outside the solver's stability region (:mod:`shad_blocks.core.stability`)
and about zero crossings with resets that a fixed-step solver does not apply
(:mod:`shad_blocks.core.events`). A compiled run computes the outputs of tick 0
in C; this module hands them, with the states of the struct, to those checks.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..core import events, stability

if TYPE_CHECKING:
    from ..core.context import Context
    from ..core.graph import Entry
    from ..core.plan import Plan
    from .run import CompiledRun


def _x_of(e: Entry, X: list[np.ndarray], XC: list[np.ndarray]) -> np.ndarray | None:
    # a compiled continuous block has no discrete states (emitter_for): its x is its continuous state
    return XC[e.index] if e.continuous else (X[e.index] if e.stateful else None)


def first_tick_warnings(cd: Plan, crun: CompiledRun, ctx: Context, solver: str) -> None:
    """Warn as the interpreter does at tick 0; ``crun`` holds the outputs of tick 0 (not yet updated).

    Parameters
    ----------
    cd : Plan
        The run's plan.
    crun : CompiledRun
        The run's structs after the outputs of tick 0.
    ctx : Context
        The run's context (parameters, run constants).
    solver : str
        The fixed-step solver.
    """
    gm, lay, n = crun.gm, crun.lib.layout, crun.n_batch
    S = crun.view("S", max(lay["ns"], 1))
    XC = crun.view("XC", max(lay["nxc"], 1))
    X = crun.view("X", max(lay["nx"], 1))
    signals = []
    for sig, off in zip(cd.signals, gm.signal_offsets):
        size = int(np.prod(sig.shape)) if sig.shape else 1
        signals.append(S[:, off : off + size].reshape(n, *sig.shape).copy())
    cstates = [
        XC[:, off : off + e.block.num_cstates].copy() if off >= 0 else np.zeros((n, 0))
        for e, off in zip(cd.entries, gm.cstate_offsets)
    ]
    states = [
        X[:, off : off + e.block.num_states].copy() if off >= 0 else np.zeros((n, 0))
        for e, off in zip(cd.entries, gm.state_offsets)
    ]
    view = replace(ctx, signals=signals, cstates=cstates, states=states, solver=solver)
    stability.check(cd, view, 0.0, _x_of)
    events.warn_fixed_step(cd, solver)
