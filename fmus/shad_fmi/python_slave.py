"""The Python slave of a python-route FMU: runs a pickled ``shad_blocks`` diagram behind FMI 2.0.

:func:`shad_fmi.python_route.export_python_fmu` copies this file into the
FMU (``resources/<module>.py``, next to the pickled diagram and pythonfmu's
own Python files); pythonfmu's binary imports it inside the importer's
Python process and calls :class:`ShadDiagramSlave`. It needs only
``shad_blocks``, numpy and pythonfmu there, never ``shad_fmi``.

:func:`interface` lists the FMU variables; the export writes the
modelDescription from the same list, so names and value references agree:
value reference 0 is time, then every scalar of the exported inputs, the
exported outputs and the exposed parameters, in that order (the naming of
the native route: ``f[0]``, ``K.k[0,1]``).
"""

from __future__ import annotations

import json
import pickle
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from shad_blocks.cgen import K_FIXED, K_INPUT, K_OUTPUT, K_TUNABLE, Variable, feedthrough_inputs
from shad_blocks.core.block import Batch
from shad_blocks.core.compile import CompiledDiagram

#: the pickled bundle (diagram, parameter overrides, GUID) inside ``resources/``
BUNDLE_FILE = "shad_diagram.pkl"
#: user modules shipped as source (put first on ``sys.path`` before unpickling)
MODULES_DIR = "modules"
#: bumped when the bundle or the serialised FMU state changes layout
BUNDLE_FORMAT = 1
#: Tolerance, as a fraction of ``dt``, of the step size, communication point
#: and start time checks (the native FMUs' ``SBW_TICK_TOL``): a master that
#: accumulates ``t += h`` is a few ulps off ``k * dt``; such a value is rounded
#: to the nearest tick count and the FMU's time stays ``tick * dt``.
TICK_TOL = 1e-3
#: a numeric parameter with more elements (a lookup table, a waypoint list) stays embedded
MAX_PARAMETER_ELEMENTS = 64

_STATE_MAGIC = "shad_blocks python-route FMU state"


@dataclass(frozen=True)
class Binding:
    """What an FMU variable reads or writes in the run: an input, a signal or a parameter.

    Attributes
    ----------
    kind : int
        ``K_INPUT`` (an exported input), ``K_OUTPUT`` (an exported output),
        ``K_TUNABLE`` or ``K_FIXED`` (a tunable or fixed parameter), the
        constants of :mod:`shad_blocks.cgen.model`.
    key : str
        The exported input's or output's name, or ``"block path.param"`` for
        a parameter.
    signal : int
        Outputs only: the index of the output's signal in
        ``CompiledDiagram.signals`` (-1 for the other kinds).
    """

    kind: int  # K_INPUT, K_OUTPUT, K_TUNABLE or K_FIXED
    key: str  # exported input name, output name or "block path.param"
    signal: int = -1  # outputs: index into CompiledDiagram.signals


def exposed_parameters(cd: CompiledDiagram, resolved: dict[str, dict[str, Any]]) -> list[tuple[str, str, Any]]:
    """``(path, name, value)`` of every parameter the FMU exposes.

    Numeric, unbatched, finite and at most :data:`MAX_PARAMETER_ELEMENTS` elements;
    options (words) and large tables stay as pickled.

    Parameters
    ----------
    cd : shad_blocks.core.compile.CompiledDiagram
        The compiled diagram (its blocks by path, and their parameter specs).
    resolved : dict of str to dict
        The parameter values of the run, ``{block path: {param name: value}}``
        (as ``cd.create_context(overrides).params``).

    Returns
    -------
    list of tuple
        ``(block path, parameter name, value)``, in block then parameter order.
    """
    out = []
    for path, block in cd.leaves.items():
        for pname, spec in block.params.items():
            value = resolved[path][pname]
            if not spec.numeric or isinstance(value, Batch):
                continue
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                continue
            if 1 <= arr.size <= MAX_PARAMETER_ELEMENTS and np.all(np.isfinite(arr)):
                out.append((path, pname, value))
    return out


def interface(cd: CompiledDiagram, resolved: dict[str, dict[str, Any]]) -> list[tuple[Variable, Binding]]:
    """The FMU's variables (without time) and what each is bound to, in value-reference order.

    The exported inputs (start 0), then the exported outputs (with the
    inputs they depend on through direct feedthrough), then the parameters
    of :func:`exposed_parameters` (start: their resolved value).

    Parameters
    ----------
    cd : shad_blocks.core.compile.CompiledDiagram
        The compiled diagram.
    resolved : dict of str to dict
        The parameter values of the run, ``{block path: {param name: value}}``.

    Returns
    -------
    list of tuple of (shad_blocks.cgen.Variable, Binding)
        Each FMU variable (its ``offset`` unused: 0) and what it reads or writes.

    Raises
    ------
    ValueError
        Two variables have the same name (an exported port named like a
        ``"block path.param"``).
    """
    ft = feedthrough_inputs(cd)
    out: list[tuple[Variable, Binding]] = []
    for name in cd.ext_sig:
        port = cd.flat.ext_input_ports[name]
        var = Variable(
            name,
            "input",
            "discrete",
            K_INPUT,
            0,
            port.shape,
            np.zeros(port.shape),
            port.unit,
            port.description or f"exported input {name}",
        )
        out.append((var, Binding(K_INPUT, name)))
    for name, (leaf, pname) in cd.flat.ext_outputs.items():
        j = cd.sig_index[(leaf, pname)]
        oport = cd.diagram.outputs[name]
        deps = tuple(n for n in cd.ext_sig if n in ft[j])
        var = Variable(
            name,
            "output",
            "discrete",
            K_OUTPUT,
            0,
            oport.shape,
            None,
            oport.unit,
            oport.description or f"exported output {name} ({leaf}.{pname})",
            deps,
        )
        out.append((var, Binding(K_OUTPUT, name, j)))
    for path, pname, value in exposed_parameters(cd, resolved):
        block = cd.leaves[path]
        spec = block.params[pname]
        kind = K_TUNABLE if spec.tunable else K_FIXED
        arr = np.asarray(value, dtype=float)
        key = f"{path}.{pname}"
        doc = spec.doc or f"parameter {pname} of block {path} ({type(block).__name__})"
        var = Variable(
            key, "parameter", "tunable" if spec.tunable else "fixed", kind, 0, arr.shape, arr.copy(), "", doc
        )
        out.append((var, Binding(kind, key)))
    names = [v.name for v, _ in out]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"diagram {cd.diagram.name!r}: FMU variable names clash: {clash}; rename the ports")
    return out


def _typed(original: Any, values: np.ndarray) -> Any:
    """FMI reals back into the parameter's own type (bool, int, float or an array of its shape)."""
    if isinstance(original, (bool, np.bool_)):
        return bool(values.reshape(())) if values.size == 1 else values.astype(bool)
    if values.shape == ():
        v = float(values)
        if isinstance(original, (int, np.integer)) and v.is_integer():
            return int(v)
        return v
    return values.copy()


class ShadDiagramSlave(Fmi2Slave):
    """FMI 2.0 co-simulation of a pickled diagram, stepped with ``CompiledDiagram.advance``.

    Semantics are those of the native FMUs: ``doStep(t, h)`` runs ``h / dt``
    ticks (``h`` a non-negative multiple of the diagram's ``dt``) with the
    inputs held and computes the outputs at the new tick; after an input or
    a parameter is set, reading an output recomputes the outputs at the
    current tick. A parameter set before the first step rebuilds the run
    (constants and initial state); a tunable one set later re-runs the
    blocks' ``setup`` and keeps the state; a fixed one is refused then.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        resources = Path(self.resources)
        modules = resources / MODULES_DIR
        if modules.is_dir() and str(modules) not in sys.path:
            sys.path.insert(0, str(modules))  # the user's own modules, shipped as source
        with open(resources / BUNDLE_FILE, "rb") as fh:
            bundle = pickle.load(fh)
        if bundle.get("format") != BUNDLE_FORMAT:
            raise RuntimeError(
                f"{BUNDLE_FILE}: bundle format {bundle.get('format')!r}, this slave reads "
                f"{BUNDLE_FORMAT}; export the FMU again"
            )
        self.guid = bundle["guid"]
        self.modelName = bundle["identifier"]
        self.cd: CompiledDiagram = bundle["diagram"].compile()
        self.dt = self.cd.dt
        self._overrides: dict[str, Any] = dict(bundle["params"])
        resolved = self.cd.create_context(self._overrides).params
        variables = interface(self.cd, resolved)
        self._vars = [v for v, _ in variables]
        self._bindings = [b for _, b in variables]
        # value reference -> (binding, flat element); vr 0 is time
        self._refs: list[tuple[Binding | None, int]] = [(None, 0)]
        for var, binding in zip(self._vars, self._bindings):
            self._refs.extend((binding, e) for e in range(var.size))
        self._inputs = {name: np.zeros(self.cd.signals[j].shape) for name, j in self.cd.ext_sig.items()}
        self._params = {v.name: np.array(v.start, dtype=float) for v in self._vars if v.causality == "parameter"}
        self._originals = {f"{p}.{n}": resolved[p][n] for p in resolved for n in resolved[p]}
        self._start_tick = 0
        self._ctx: Any = None
        self._params_changed = False
        self._outputs_stale = True
        self._stepped = False
        self._failed: str | None = None

    # -- the run ---------------------------------------------------------------------
    def _param_values(self) -> dict[str, Any]:
        values = dict(self._overrides)
        for key, arr in self._params.items():
            values[key] = _typed(self._originals[key], arr)
        return values

    def _providers(self) -> dict[str, Any]:
        def held(u: np.ndarray) -> Any:
            return lambda ticks: np.broadcast_to(u, (len(ticks), *u.shape))

        return {name: held(u.copy()) for name, u in self._inputs.items()}

    def _context(self) -> Any:
        """The run's context, rebuilt when parameters changed (keeping the state once stepped)."""
        if self._ctx is None or (self._params_changed and not self._stepped):
            self._ctx = self.cd.create_context(self._param_values())
            self._ctx.tick = self._start_tick
            self._outputs_stale = True
        elif self._params_changed:
            new = self.cd.create_context(self._param_values())
            new.restore(self._ctx)
            new.checked = self._ctx.checked
            self._ctx = new
            self._outputs_stale = True
        self._params_changed = False
        return self._ctx

    def _outputs(self) -> Any:
        ctx = self._context()
        if self._outputs_stale and self._failed is None:
            self.cd.advance(ctx, 0, providers=self._providers(), final_outputs=True)
            self._outputs_stale = False
        return ctx

    def _error(self, message: str) -> bool:
        self.log(f"{self.modelName}: {message}", Fmi2Status.error)
        return False

    # -- FMI -------------------------------------------------------------------------
    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        """``fmi2SetupExperiment``: start the run at ``start_time``.

        Parameters
        ----------
        start_time : float
            Start time, s: a non-negative multiple of the diagram's ``dt``
            (the run starts at tick ``start_time / dt``).
        stop_time : float, optional
            Stop time, s (ignored: the run has no end).
        tolerance : float, optional
            Tolerance (ignored: the diagram is stepped at its fixed ``dt``).

        Raises
        ------
        ValueError
            ``start_time`` is negative or not a multiple of ``dt`` (also
            logged as an FMI error).
        """
        k = round(start_time / self.dt)
        if not abs(k * self.dt - start_time) <= TICK_TOL * self.dt or k < 0:
            self._error(
                f"start time {start_time!r} s is not a non-negative multiple of the diagram step dt = {self.dt!r} s"
            )
            raise ValueError(f"start time {start_time!r} s is not a multiple of dt = {self.dt!r} s")
        self._start_tick = int(k)
        self._ctx = None

    def exit_initialization_mode(self) -> None:
        """``fmi2ExitInitializationMode``: build the run with the parameters set so far.

        Raises
        ------
        Exception
            Whatever a block raises for a parameter value it refuses (also
            logged as an FMI error naming it).
        """
        try:
            self._context()  # a parameter value a block refuses fails here, naming the block
        except Exception as exc:
            self._error(f"exitInitializationMode: {exc}")
            raise

    def do_step(self, current_time: float, step_size: float) -> bool:
        """``fmi2DoStep``: run ``step_size / dt`` ticks with the inputs held.

        Parameters
        ----------
        current_time : float
            Time of the start of the step, s: must be the FMU's current
            time (its tick times ``dt``, to within ``TICK_TOL * dt``).
        step_size : float
            Length of the step, s: a non-negative integer multiple of the
            diagram's ``dt`` to within ``TICK_TOL * dt``, rounded to the
            nearest tick count (0 recomputes the outputs only).

        Returns
        -------
        bool
            True when the step is done (the outputs are those of the new
            tick); False, with an FMI error logged, for a bad time or step
            size, a block that fails (the FMU then refuses every later
            step), or after an earlier failure.
        """
        if self._failed is not None:
            return self._error(f"doStep refused after an earlier failure: {self._failed}")
        n = round(step_size / self.dt)
        if n < 0 or not abs(n * self.dt - step_size) <= TICK_TOL * self.dt:
            return self._error(
                f"doStep(t = {current_time!r}, h = {step_size!r}): h is not a non-negative "
                f"integer multiple of the diagram step dt = {self.dt!r} s"
            )
        ctx = self._context()
        if not abs(current_time - ctx.tick * self.dt) <= TICK_TOL * self.dt:
            return self._error(
                f"doStep(t = {current_time!r}, h = {step_size!r}): the FMU is at "
                f"t = {ctx.tick * self.dt!r} s (tick {ctx.tick})"
            )
        try:
            self.cd.advance(ctx, int(n), providers=self._providers(), final_outputs=True)
        except Exception as exc:  # a block failed: the run is no longer consistent
            self._failed = f"{type(exc).__name__}: {exc}"
            return self._error(f"doStep(t = {current_time!r}, h = {step_size!r}) failed: {self._failed}")
        self._stepped = True
        self._outputs_stale = False
        return True

    def get_real(self, vrs: list[int]) -> list[float]:
        """``fmi2GetReal``: the values of the variables ``vrs``.

        Outputs are recomputed at the current tick first when an input or a
        parameter was set since they were last computed.

        Parameters
        ----------
        vrs : list of int
            Value references: 0 is time, then every scalar of the inputs,
            outputs and parameters in :func:`interface` order.

        Returns
        -------
        list of float
            The values, in the order of ``vrs`` (time in s).
        """
        needs_outputs = any(self._refs[vr][0] is not None and self._refs[vr][0].kind == K_OUTPUT for vr in vrs)
        ctx = self._outputs() if needs_outputs else self._context()
        out = []
        for vr in vrs:
            binding, e = self._refs[vr]
            if binding is None:
                out.append(float(ctx.tick * self.dt))
            elif binding.kind == K_INPUT:
                out.append(float(self._inputs[binding.key].flat[e]))
            elif binding.kind == K_OUTPUT:
                out.append(float(ctx.signals[binding.signal][0].flat[e]))
            else:
                out.append(float(self._params[binding.key].flat[e]))
        return out

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """``fmi2SetReal``: set inputs and parameters.

        An input is held over the following steps; a parameter set before
        the first step rebuilds the run, a tunable one set later re-runs the
        blocks' ``setup`` and keeps the state.

        Parameters
        ----------
        vrs : list of int
            Value references of inputs or parameters (see :meth:`get_real`).
        values : list of float
            The new values, one per value reference.

        Raises
        ------
        ValueError
            A value reference of time or of an output, or a fixed parameter
            set after the first step (also logged as an FMI error).
        """
        for vr, value in zip(vrs, values):
            binding, e = self._refs[vr]
            if binding is None or binding.kind == K_OUTPUT:
                name = "time" if binding is None else binding.key
                self._error(f"setReal: {name!r} (value reference {vr}) is not an input or a parameter")
                raise ValueError(f"{name!r} cannot be set")
            if binding.kind == K_INPUT:
                self._inputs[binding.key].flat[e] = value
                self._outputs_stale = True
                continue
            if binding.kind == K_FIXED and self._stepped:
                self._error(
                    f"setReal: parameter {binding.key!r} is fixed (the block declares it not tunable); "
                    "set it before the first doStep"
                )
                raise ValueError(f"fixed parameter {binding.key!r} set after the first doStep")
            self._params[binding.key].flat[e] = value
            self._params_changed = True
            self._outputs_stale = True

    def terminate(self) -> None:
        """``fmi2Terminate``: release the run's context (its states and signals)."""
        self._ctx = None

    # -- FMU state: a snapshot of the run's context (tick, states, signals) and the FMU's values
    def _get_fmu_state(self) -> dict[str, Any]:
        ctx = self._outputs() if self._failed is None else self._context()
        snap = ctx.snapshot()
        return {
            "magic": _STATE_MAGIC,
            "guid": str(self.guid),
            "tick": snap.tick,
            "states": snap.states,
            "signals": snap.signals,
            "checked": snap.checked,
            "inputs": {k: v.copy() for k, v in self._inputs.items()},
            "params": {k: v.copy() for k, v in self._params.items()},
            "start_tick": self._start_tick,
            "stepped": self._stepped,
            "failed": self._failed,
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if not isinstance(state, dict) or state.get("magic") != _STATE_MAGIC or state.get("guid") != str(self.guid):
            self._error("setFMUstate: the state does not come from this FMU")
            raise ValueError("FMU state of another FMU")
        self._inputs = {k: v.copy() for k, v in state["inputs"].items()}
        self._params = {k: v.copy() for k, v in state["params"].items()}
        self._start_tick = state["start_tick"]
        self._ctx = self.cd.create_context(self._param_values())
        self._ctx.tick = state["tick"]
        self._ctx.states = [s.copy() for s in state["states"]]
        self._ctx.signals = [np.array(s, copy=True) for s in state["signals"]]
        self._ctx.checked = state["checked"]
        self._stepped = state["stepped"]
        self._failed = state["failed"]
        self._params_changed = False
        self._outputs_stale = False

    # serialised as JSON, not pickle, so restoring a blob cannot run code; repr-exact floats round-trip
    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        def arr(a: np.ndarray) -> dict[str, Any]:
            return {"shape": list(a.shape), "data": np.asarray(a, dtype=float).ravel().tolist()}

        doc = dict(state)
        doc["states"] = [arr(a) for a in state["states"]]
        doc["signals"] = [arr(a) for a in state["signals"]]
        doc["inputs"] = {k: arr(v) for k, v in state["inputs"].items()}
        doc["params"] = {k: arr(v) for k, v in state["params"].items()}
        return json.dumps(doc).encode()

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        def arr(d: dict[str, Any]) -> np.ndarray:
            return np.array(d["data"], dtype=float).reshape(d["shape"])

        doc = json.loads(bytes(state).decode())
        doc["states"] = [arr(a) for a in doc["states"]]
        doc["signals"] = [arr(a) for a in doc["signals"]]
        doc["inputs"] = {k: arr(v) for k, v in doc["inputs"].items()}
        doc["params"] = {k: arr(v) for k, v in doc["params"].items()}
        return doc
