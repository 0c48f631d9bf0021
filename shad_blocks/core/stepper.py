"""One tick at a time with inputs held: the per-tick entry point of a compiled diagram (live loops, co-simulation).

``CompiledDiagram.advance(ctx, n, providers=...)`` is the general engine: per
call it validates the providers, builds chunk tables (``np.arange``, provider
calls, shape checks) and runs the generated loop. A live loop calls it once
per tick with values it has only just read, so that bookkeeping (~100 us per
call on this project's 2-vCPU VM) is most of its cost. :class:`TickStepper`
(also ``CompiledDiagram.stepper()``) keeps ``advance``'s semantics (outputs
at tick k from the inputs held at k, then every state update; the first tick
through the checking interpreter) but per tick only

* wraps each exported input value in a fresh ``(1, 1, *shape)`` array
  (fresh, never reused: a block may keep a reference to its input in its
  state, and overwriting it in place would change that state);
* slices the precomputed source tables (sources are pure functions of the
  tick, computed ``chunk`` ticks at a time);
* calls the diagram's generated loop for one tick.

Blocks fed only by exported inputs are not hoisted (hoisting evaluates them
over a whole chunk, which needs the inputs ahead of time).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from . import interpreter
from .context import Context
from .continuous import check_fixed_step
from .diagram import Diagram
from .plan import Plan

if TYPE_CHECKING:
    from .compile import CompiledDiagram

__all__ = ["TickStepper"]


class TickStepper:
    """Advance a diagram one tick at a time with inputs held over the tick.

    Parameters
    ----------
    diagram : Diagram, CompiledDiagram or Plan
        A diagram whose exported inputs are all provided every tick.
    params : mapping, optional
        Parameter overrides for ``create_context``.
    chunk : int
        Ticks of source values computed at once.
    watch : sequence of str
        Signals (besides the exported outputs, always watched) whose values
        must be current after every step, e.g. signals to log. The generated
        loop only keeps signals something reads; a source that only feeds an
        exported output would otherwise never be refreshed.
    solver : {"ode4", "ode2", "ode1"}
        Fixed-step solver of the continuous states; a variable-step one is refused (a stepper
        advances one base step per call, in real time for live runs).

    Attributes
    ----------
    ctx : Context
        The run's context (``ctx.tick`` is the next tick to run).
    plan : Plan
        The plan it runs.
    inputs : list of str
        Exported input names, in the order :meth:`step` expects them.
    """

    def __init__(
        self,
        diagram: Diagram | CompiledDiagram | Plan,
        params: Mapping[str, Any] | None = None,
        chunk: int = 1000,
        watch: Sequence[str] = (),
        solver: str = "ode4",
    ) -> None:
        if isinstance(diagram, Plan):
            cd = diagram
        elif isinstance(diagram, Diagram):
            cd = diagram.compile().plan
        else:
            cd = diagram.plan
        self.plan = self.cd = cd
        check_fixed_step(solver, cd)
        self.ctx: Context = cd.create_context(params)
        self.ctx.solver = solver
        if self.ctx.batched:
            raise ValueError("live runs take one member: the diagram has batched parameters")
        # Every block runs per tick: hoisting evaluates blocks fed only by inputs over a whole chunk,
        # which needs the inputs ahead of time - live inputs arrive one tick at a time.
        self.ctx.hoisted = ()
        self.inputs = list(cd.ext_sig)
        self.shapes = {n: cd.signals[cd.ext_sig[n]].shape for n in self.inputs}
        names = [*self.output_names(), *watch]
        self.watched = tuple(sorted({self.signal_index(n) for n in names}))
        self._runner, self._table_sigs = interpreter.loop_runner(cd, self.watched, False, ())
        # the loop "logs" the watched signals into one-row scratch buffers (that also keeps them current)
        self._scratch = [np.empty((1, 1, *cd.signals[j].shape)) for j in self.watched]
        slot = {cd.ext_sig[n]: i for i, n in enumerate(self.inputs)}
        self._slots = [slot.get(j, -1) for j in self._table_sigs]
        self._src: dict[int, np.ndarray] = {}
        self._src_k0 = 0
        self._src_k1 = 0
        self._src_version = self.ctx.param_version
        self.chunk = int(chunk)
        self._zero = {n: (lambda ticks, s=s: np.zeros((len(ticks), *s))) for n, s in self.shapes.items()}

    # -- signals ----------------------------------------------------------------------------------
    def signal_index(self, name: str) -> int:
        """Index into ``ctx.signals`` of a signal, an exported output or a single-output block."""
        return self.cd.signal_index(name)

    def signal(self, j: int) -> np.ndarray:
        """Current value of signal ``j`` (member 0)."""
        value: np.ndarray = self.ctx.signals[j][0]
        return value

    def output_names(self) -> list[str]:
        """Exported outputs of the diagram."""
        return list(self.cd.diagram.outputs)

    def warm_up(self, values: Sequence[Any] | None = None) -> None:
        """Run the checked first tick and one fast tick on a snapshot, then restore tick 0.

        Validates every block's returned shapes and warms the code paths
        before a real-time loop starts, so tick 0 of the run costs what any
        tick costs. ``values`` default to zeros.
        """
        vals = list(values) if values is not None else [np.zeros(self.shapes[n]) for n in self.inputs]
        snap = self.ctx.snapshot()
        self.step(vals)
        self.step(vals)
        self.ctx.restore(snap)
        self._src_k1 = self._src_k0 = 0

    # -- parameters and snapshots -----------------------------------------------------------------
    def set_param(self, key: str, value: Any) -> None:
        """Change a tunable parameter between ticks (its block's constants are recomputed once, here).

        Parameters
        ----------
        key : str
            ``"block path.parameter"``.
        value : Any
            The new value (same shape as the old one).
        """
        self.cd.set_parameter(self.ctx, key, value)

    def set_params(self, values: Mapping[str, Any]) -> None:
        """Change several tunable parameters between ticks (each block's constants recomputed once).

        Parameters
        ----------
        values : mapping
            ``{"block path.parameter": value}``.
        """
        self.cd.set_parameters(self.ctx, values)

    def get_param(self, key: str) -> Any:
        """The value of parameter ``key`` (``"block path.parameter"``) in this run.

        Parameters
        ----------
        key : str
            ``"block path.parameter"``.
        """
        return self.cd.get_parameter(self.ctx, key)

    def snapshot(self) -> Context:
        """A copy of the run (states, signals, tick, parameters)."""
        return self.ctx.snapshot()

    def restore(self, snap: Context) -> None:
        """Go back to a :meth:`snapshot`.

        Parameters
        ----------
        snap : Context
            From :meth:`snapshot` of this stepper.
        """
        self.ctx.restore(snap)

    # -- stepping ---------------------------------------------------------------------------------
    def _sources(self, k: int) -> None:
        if self._src_k0 <= k < self._src_k1 and self._src_version == self.ctx.param_version:
            return
        k1 = k + self.chunk
        filled = interpreter.fill_tables(self.cd, self.ctx, k, k1, self._zero)
        self._src = {j: filled[j] for j, s in zip(self._table_sigs, self._slots) if s < 0}
        self._src_k0, self._src_k1 = k, k1
        self._src_version = self.ctx.param_version

    def step(self, values: Sequence[Any]) -> None:
        """Run tick ``ctx.tick`` with ``values`` (one per ``inputs``) held: outputs, then state updates."""
        ctx = self.ctx
        k = ctx.tick
        if not ctx.checked or self.cd.has_continuous:  # continuous states: the solver's path, tick by tick
            held = {n: np.asarray(v, dtype=float).reshape(self.shapes[n]) for n, v in zip(self.inputs, values)}
            providers = {n: (lambda ticks, v=v: np.broadcast_to(v, (len(ticks), *v.shape))) for n, v in held.items()}
            interpreter.advance(self.cd, ctx, 1, providers=providers, final_outputs=False)
            return
        self._sources(k)
        i = k - self._src_k0
        tables = []
        for j, s in zip(self._table_sigs, self._slots):
            if s >= 0:
                tables.append(np.array(values[s], dtype=float).reshape(1, 1, *self.shapes[self.inputs[s]]))
            else:
                tables.append(self._src[j][i : i + 1])
        self._runner(k, k + 1, k + 1, self.cd.dt, ctx.signals, ctx.states, ctx.consts, tables, self._scratch, 0, 1)
        ctx.tick = k + 1
