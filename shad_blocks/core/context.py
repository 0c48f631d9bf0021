"""Run state kept outside the blocks.

A :class:`Context` is everything that changes while a diagram runs: the tick
count, each leaf block's state, the current signal values (multi-rate blocks
hold theirs between samples) and the per-run constants made from the
parameters. Copying a context is a snapshot; restoring it replays the run
bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Context:
    """State of one (possibly batched) run of a compiled diagram."""

    #: base steps taken so far; time is ``tick * dt`` (never accumulated)
    tick: int
    #: the diagram's base step, s
    dt: float
    #: batch size B (1 for an unbatched run)
    n_batch: int
    #: whether any parameter or input is batched
    batched: bool
    #: state arrays of shape (n_batch, num_states), one per scheduled block
    states: list[np.ndarray]
    #: current value of every signal, shape ``(B, *port shape)``
    signals: list[np.ndarray]
    #: per-block run constants from Block.setup
    consts: list[Any]
    #: resolved parameter values, {leaf path: {name: value}}
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: handles to external resources (FMU instances, devices); not copied
    resources: dict[str, Any] = field(default_factory=dict)
    #: whether the first tick ran through the checking interpreter
    checked: bool = False
    #: scheduled blocks evaluated per chunk instead of per tick (see Plan.hoist)
    hoisted: tuple[int, ...] = ()
    #: counts parameter changes (Plan.set_parameter): executors that cache derived values compare it
    param_version: int = 0
    #: continuous state arrays of shape (n_batch, num_cstates), one per scheduled block ((n_batch, 0) if none)
    cstates: list[np.ndarray] = field(default_factory=list)
    #: fixed-step solver of the continuous states ("ode1", "ode2", "ode4")
    solver: str = "ode4"

    @property
    def time(self) -> float:
        """Current time ``tick * dt`` in seconds."""
        return self.tick * self.dt

    def snapshot(self) -> Context:
        """A deep copy of the changing parts (state, signals, tick)."""
        return Context(
            tick=self.tick,
            dt=self.dt,
            n_batch=self.n_batch,
            batched=self.batched,
            states=[s.copy() for s in self.states],
            signals=[np.array(s, copy=True) for s in self.signals],
            consts=list(self.consts),  # the constants themselves are never mutated: sharing them is safe
            params={path: dict(values) for path, values in self.params.items()},
            resources=self.resources,
            checked=self.checked,
            hoisted=self.hoisted,
            param_version=self.param_version,
            cstates=[s.copy() for s in self.cstates],
            solver=self.solver,
        )

    def restore(self, snap: Context) -> None:
        """Overwrite tick, states, signals and parameters with those of ``snap``."""
        self.tick = snap.tick
        self.states = [s.copy() for s in snap.states]
        self.signals = [np.array(s, copy=True) for s in snap.signals]
        self.cstates = [s.copy() for s in snap.cstates]
        self.params = {path: dict(values) for path, values in snap.params.items()}
        self.consts = list(snap.consts)
        # a restore may bring other parameters back: a change for caches keyed on the version
        self.param_version = max(self.param_version, snap.param_version) + 1

    def state_vector(self) -> np.ndarray:
        """All states concatenated, shape (n_batch, total states)."""
        if not self.states:
            return np.zeros((self.n_batch, 0))
        return np.concatenate([np.broadcast_to(s, (self.n_batch, s.shape[1])) for s in self.states], axis=1)
