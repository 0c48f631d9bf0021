"""The generated C one tick per call: the C executor's stepper (``stepper(executor="c")``).

Same interface and semantics as :class:`~shad_blocks.core.stepper.TickStepper`:
:meth:`CStepper.step` runs tick k with the inputs held (the outputs at k,
then every state update) and leaves the outputs of tick k readable. The
run lives in one ``sb_model`` struct (states, signals, parameters and the
constants derived from them); a step is one ctypes call, which releases the
GIL, so the threads of a live run (telemetry, display feed) run while C
computes. Per step Python only writes the inputs into the struct and makes
that call; :meth:`CStepper.signal` returns views into the struct.

Parameters live in the struct (``m->P``) and in the Python context beside
it: :meth:`CStepper.set_param` validates the change on the plan
(:meth:`~shad_blocks.core.plan.Plan.set_parameter`: structural parameters
refused), writes the values and the run constants Python derives into the
struct, and lets C recompute its constants once (``sb_run_retune``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..core.context import Context
from ..core.continuous import check_fixed_step
from ..core.errors import SimulationError
from ..core.plan import plan_of
from .build import library, run_source
from .model import build_model
from .run import CompiledRun, check_compilable

__all__ = ["CStepper"]


class CStepper:
    """Advance a diagram one tick at a time in generated C (see the module docstring).

    Parameters
    ----------
    diagram : Plan, CompiledDiagram or Diagram
        A diagram whose blocks all have C emitters.
    params : mapping, optional
        Parameter overrides (one member: batched values are refused).
    watch : sequence of str
        Accepted for the interface of :class:`~shad_blocks.core.stepper.TickStepper`: every signal of
        the struct is current after a step.
    cc : str, optional
        C compiler (default ``$CC`` or gcc).
    solver : {"ode4", "ode2", "ode1"}
        Fixed-step solver of the continuous states (``m->solver``); a variable-step one is refused.

    Attributes
    ----------
    plan : Plan
        The plan it runs (also ``cd``).
    ctx : Context
        The parameters of the run (``ctx.params``) and its tick; the states live in the struct.
    inputs : list of str
        Exported input names, in the order :meth:`step` expects them.
    shapes : dict
        Exported input name -> shape.
    """

    executor = "c"

    def __init__(
        self,
        diagram: Any,
        params: Mapping[str, Any] | None = None,
        watch: Sequence[str] = (),
        cc: str | None = None,
        solver: str = "ode4",
    ) -> None:
        plan = plan_of(diagram)
        check_fixed_step(solver, plan)
        check_compilable(plan)
        self.plan = self.cd = plan
        self.ctx: Context = plan.create_context(params)
        self.ctx.solver = solver
        if self.ctx.batched:
            raise ValueError("live runs take one member: the diagram has batched parameters")
        self.gm = build_model(plan, self.ctx, runtime=True, model_identifier="sb_run")
        self.lib, self.build = library(run_source(self.gm), cc)
        self._run = CompiledRun.create(self.lib, self.gm, self.ctx)
        self._run.set_solver(solver)
        self._buf = self._run.buf
        self._ptr = int(self._buf.ctypes.data)
        self._step = self.lib.fn["sb_run_step"]
        self._retune = self.lib.fn["sb_run_retune"]
        lay = self.lib.layout
        S = np.ndarray((max(lay["ns"], 1),), dtype=np.float64, buffer=self._buf, offset=lay["S"])
        self._tick = np.ndarray((1,), dtype=np.int64, buffer=self._buf, offset=lay["tick"])
        self.inputs = list(plan.ext_sig)
        self.shapes = {n: plan.signals[plan.ext_sig[n]].shape for n in self.inputs}
        self._views = []
        for sig, off in zip(plan.signals, self.gm.signal_offsets):
            size = int(np.prod(sig.shape)) if sig.shape else 1
            self._views.append(S[off : off + size].reshape(sig.shape))
        self._in_views = [self._views[plan.ext_sig[n]] for n in self.inputs]
        X = np.ndarray((max(lay["nx"], 1),), dtype=np.float64, buffer=self._buf, offset=lay["X"])
        self._x_views: list[np.ndarray | None] = [
            X[off : off + e.block.num_states] if off >= 0 and e.block.num_states else None
            for e, off in zip(plan.entries, self.gm.state_offsets)
        ]
        for name in watch:  # the same errors as the Python stepper for an unknown name
            plan.signal_index(name)

    # -- signals ----------------------------------------------------------------------------------
    def signal_index(self, name: str) -> int:
        """Index of a signal, an exported output or a single-output block."""
        return self.plan.signal_index(name)

    def signal(self, j: int) -> np.ndarray:
        """Current value of signal ``j``: a view into the run, valid until the next step (copy to keep)."""
        view: np.ndarray = self._views[j]
        return view

    def output_names(self) -> list[str]:
        """Exported outputs of the diagram."""
        return list(self.plan.diagram.outputs)

    # -- parameters and snapshots -----------------------------------------------------------------
    def set_param(self, key: str, value: Any) -> None:
        """Change a tunable parameter between ticks; the constants derived from it are recomputed once.

        Parameters
        ----------
        key : str
            ``"block path.parameter"``.
        value : Any
            The new value (same shape as the old one).
        """
        self.set_params({key: value})

    def set_params(self, values: Mapping[str, Any]) -> None:
        """Change several tunable parameters between ticks (each block's constants recomputed once).

        Parameters
        ----------
        values : mapping
            ``{"block path.parameter": value}``.
        """
        views = {}
        for key in values:
            path, _ = self.plan.split_key(key, where="set_param")
            i = self.plan.const_index[path]
            x = self._x_views[i] if i < len(self._x_views) else None
            if x is not None:  # the block's state lives in the struct: retune_state sees it there
                self.ctx.states[i] = x.reshape(1, -1).copy()
                views[i] = x
        self.plan.set_parameters(self.ctx, values)  # validates, refuses structural ones, Python constants
        for i, x in views.items():
            x[...] = self.ctx.states[i].reshape(-1)
        self._run.fill(self.ctx)
        if int(self._retune(self._ptr, 1)) >= 0:
            raise SimulationError(f"set_params({sorted(values)}): {self._run.message(0)}")

    def get_param(self, key: str) -> Any:
        """The value of parameter ``key`` in this run.

        Parameters
        ----------
        key : str
            ``"block path.parameter"``.
        """
        return self.plan.get_parameter(self.ctx, key)

    def snapshot(self) -> tuple[np.ndarray, Context]:
        """A copy of the run: the struct and the parameters."""
        return self._buf.copy(), self.ctx.snapshot()

    def restore(self, snap: tuple[np.ndarray, Context]) -> None:
        """Go back to a :meth:`snapshot`.

        Parameters
        ----------
        snap : tuple
            From :meth:`snapshot` of this stepper.
        """
        buf, ctx = snap
        self._buf[:] = buf
        self.ctx.restore(ctx)

    def warm_up(self, values: Sequence[Any] | None = None) -> None:
        """Run two ticks on a snapshot, then restore tick 0 (checks the run and warms the caches).

        Parameters
        ----------
        values : sequence, optional
            Input values (default zeros).
        """
        vals = list(values) if values is not None else [np.zeros(self.shapes[n]) for n in self.inputs]
        snap = self.snapshot()
        self.step(vals)
        self.step(vals)
        self.restore(snap)

    # -- stepping ---------------------------------------------------------------------------------
    def step(self, values: Sequence[Any]) -> None:
        """Run tick ``ctx.tick`` with ``values`` (one per ``inputs``) held: outputs, then state updates.

        Parameters
        ----------
        values : sequence
            One value per exported input, of its shape.
        """
        for view, v in zip(self._in_views, values):
            view[...] = v
        if self._step(self._ptr) < 0:
            raise SimulationError(self._run.message(0))
        self.ctx.tick += 1
