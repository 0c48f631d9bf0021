"""The run behind a python-route FMU, the same for FMI 2.0 and 3.0: a pickled diagram stepped in Python.

:func:`shad_fmi.python_route.export_python_fmu` copies this file into the
FMU's package ``resources/<slave module>_core/`` (with :mod:`shad_fmi.python_slave_calls`,
:mod:`shad_fmi.python_slave_vars` and :mod:`shad_fmi.python_slave_exit`), beside the version's slave
(:mod:`shad_fmi.python_slave_fmi2` for pythonfmu, :mod:`shad_fmi.python_slave_fmi3`
for pythonfmu3), whose FMI calls (:class:`~shad_fmi.python_slave_calls.DiagramSlave`)
are handed to :class:`DiagramRun`. It needs only ``shad_blocks`` and numpy, never
``shad_fmi`` or pythonfmu.

:func:`~shad_fmi.python_slave_vars.interface` lists the FMU variables; the export writes the
modelDescription from the same list, so names, types and value references
agree: value reference 0 is time, then the exported inputs, the exported
outputs and the exposed parameters, in that order. FMI 2 splits each into
scalars (the naming of the native route: ``f[0]``, ``K.k[0,1]``), FMI 3
keeps arrays whole (``f`` with ``<Dimension>``), as the native FMI 3 route does.
"""

from __future__ import annotations

import json
import pickle
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shad_blocks.cgen import K_FIXED, K_INPUT, K_OUTPUT, Variable, element_names
from shad_blocks.core.compile import CompiledDiagram

from .python_slave_exit import finalize_python_early
from .python_slave_vars import Binding, interface, typed_value

#: the pickled bundle (diagram, parameter overrides, GUID, FMI version) inside ``resources/``
BUNDLE_FILE = "shad_diagram.pkl"
#: user modules shipped as source (put first on ``sys.path`` before unpickling)
MODULES_DIR = "modules"
#: bumped when the bundle or the serialised FMU state changes layout (2: the FMI version and typed variables)
BUNDLE_FORMAT = 2
#: Tolerance, as a fraction of ``dt``, of the step size, communication point
#: and start time checks (the native FMUs' ``SBW_TICK_TOL``): a master that
#: accumulates ``t += h`` is a few ulps off ``k * dt``; such a value is rounded
#: to the nearest tick count and the FMU's time stays ``tick * dt``.
TICK_TOL = 1e-3
_STATE_MAGIC = "shad_blocks python-route FMU state"


#: FMI type names of a variable's ``dtype`` (``Variable.dtype``), per FMI version, as the native route has them
FMI_TYPES = {
    2: {"float": "Real", "int": "Integer", "uint": "Integer", "bool": "Boolean"},
    3: {"float": "Float64", "int": "Int32", "uint": "UInt64", "bool": "Boolean"},
}


class SlaveError(ValueError):
    """A call the FMU refuses (a wrong type, time or step size; a fixed parameter set too late).

    The message is what the FMU logs; the slave turns it into the FMI status
    of its version (pythonfmu treats an exception as fatal).
    """


@dataclass(frozen=True)
class _Ref:
    """One value reference: what it binds, which flat elements, its variable and FMI type."""

    binding: Binding | None  # None: time
    elements: range
    var: Variable | None
    fmi_type: str


class DiagramRun:
    """The run of a python-route FMU: values by value reference, steps, parameters and FMU state.

    Semantics are those of the native FMUs: ``step(t, h)`` runs ``h / dt``
    ticks (``h`` a non-negative multiple of the diagram's ``dt``) with the
    inputs held and computes the outputs at the new tick; after an input or
    a parameter is set, reading an output recomputes the outputs at the
    current tick. A parameter set before the first step rebuilds the run
    (constants and initial state); a tunable one set later re-runs the
    blocks' ``setup`` and keeps the state; a fixed one is refused then.

    Parameters
    ----------
    resources : path-like
        The FMU's ``resources/`` folder (the bundle, the shipped modules).
    log_error : callable
        ``log_error(message)`` logs a refused call as an FMI error (the
        slave's own logger with its version's status).
    """

    def __init__(self, resources: str | Path, log_error: Callable[[str], None]) -> None:
        resources = Path(resources)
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
        self._log_error = log_error
        self._resources = resources
        self.guid: str = bundle["guid"]
        self.identifier: str = bundle["identifier"]
        self.fmi_version: int = bundle["fmi_version"]
        self.cd: CompiledDiagram = bundle["diagram"].compile()
        self.dt = self.cd.dt
        self._overrides: dict[str, Any] = dict(bundle["params"])
        resolved = self.cd.create_context(self._overrides).params
        types = FMI_TYPES[self.fmi_version]
        # value reference -> what it reads or writes; vr 0 is time. FMI 2: one scalar each; FMI 3: whole arrays
        self._refs: list[_Ref] = [_Ref(None, range(1), None, types["float"])]
        for var, binding in interface(self.cd, resolved):
            if self.fmi_version == 2:
                self._refs.extend(_Ref(binding, range(e, e + 1), var, types[var.dtype]) for e in range(var.size))
            else:
                self._refs.append(_Ref(binding, range(var.size), var, types[var.dtype]))
        self._inputs = {name: np.zeros(self.cd.signals[j].shape) for name, j in self.cd.ext_sig.items()}
        self._params = {
            r.binding.key: np.array(r.var.start, dtype=float)
            for r in self._refs
            if r.binding is not None and r.var is not None and r.var.causality == "parameter"
        }
        self._originals = {f"{p}.{n}": resolved[p][n] for p in resolved for n in resolved[p]}
        self._start_tick = 0
        self._start_set = False
        self._ctx: Any = None
        self._params_changed = False
        self._outputs_stale = True
        self._stepped = False
        self._failed: str | None = None

    # -- the run ---------------------------------------------------------------------
    def _param_values(self) -> dict[str, Any]:
        values = dict(self._overrides)
        for key, arr in self._params.items():
            values[key] = typed_value(self._originals[key], arr)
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

    def _advance(self, ctx: Any, n: int) -> None:
        """Run ``n`` ticks and compute the outputs at the new tick (into ``ctx.signals``, where ``get`` reads them)."""
        self.cd.advance(ctx, n, providers=self._providers(), final_outputs=True)

    def _outputs(self) -> Any:
        ctx = self._context()
        if self._outputs_stale and self._failed is None:
            self._advance(ctx, 0)
            self._outputs_stale = False
        return ctx

    def refuse(self, message: str) -> SlaveError:
        """Log ``message`` as an FMI error (prefixed by the model identifier) and return it as an exception.

        Parameters
        ----------
        message : str
            What was refused and why.

        Returns
        -------
        SlaveError
            The exception to raise (or whose failure status to return).
        """
        self._log_error(f"{self.identifier}: {message}")
        return SlaveError(message)

    def _tick_of(self, t: float, what: str) -> int:
        k = round(t / self.dt)
        if k < 0 or not abs(k * self.dt - t) <= TICK_TOL * self.dt:
            raise self.refuse(f"{what} {t!r} s is not a non-negative multiple of the diagram step dt = {self.dt!r} s")
        return int(k)

    # -- the FMI calls, version-free -------------------------------------------------
    def start(self, start_time: float) -> None:
        """Start the run at ``start_time`` (FMI 2 ``setupExperiment``).

        Parameters
        ----------
        start_time : float
            Start time, s: a non-negative multiple of ``dt`` (the run starts at
            tick ``start_time / dt``).

        Raises
        ------
        SlaveError
            ``start_time`` is negative or not a multiple of ``dt``.
        """
        self._start_tick = self._tick_of(start_time, "start time")
        self._start_set = True
        self._ctx = None

    def exit_initialization(self) -> None:
        """Build the run with the parameters set so far (``exitInitializationMode``).

        Raises
        ------
        Exception
            Whatever a block raises for a parameter value it refuses (also
            logged as an FMI error naming it).
        """
        try:
            self._context()  # a parameter value a block refuses fails here, naming the block
        except Exception as exc:
            self._log_error(f"{self.identifier}: exitInitializationMode: {exc}")
            raise

    def step(self, current_time: float, step_size: float) -> bool:
        """``doStep``: run ``step_size / dt`` ticks with the inputs held.

        FMI 3 (pythonfmu3 does not hand the start time of
        ``fmi3EnterInitializationMode`` to Python): the first step's
        ``current_time`` is the start time, so the run starts at that tick.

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
        where = f"doStep(t = {current_time!r}, h = {step_size!r})"
        if self._failed is not None:
            self.refuse(f"doStep refused after an earlier failure: {self._failed}")
            return False
        n = round(step_size / self.dt)
        if n < 0 or not abs(n * self.dt - step_size) <= TICK_TOL * self.dt:
            self.refuse(f"{where}: h is not a non-negative integer multiple of the diagram step dt = {self.dt!r} s")
            return False
        if not self._stepped and not self._start_set:  # FMI 3: the start time arrives with the first step
            k = round(current_time / self.dt)
            if k >= 0 and abs(k * self.dt - current_time) <= TICK_TOL * self.dt and k != self._start_tick:
                self._start_tick = int(k)
                self._ctx = None
        ctx = self._context()
        if not abs(current_time - ctx.tick * self.dt) <= TICK_TOL * self.dt:
            self.refuse(f"{where}: the FMU is at t = {ctx.tick * self.dt!r} s (tick {ctx.tick})")
            return False
        try:
            self._advance(ctx, int(n))
        except Exception as exc:  # a block failed: the run is no longer consistent
            self._failed = f"{type(exc).__name__}: {exc}"
            self.refuse(f"{where} failed: {self._failed}")
            return False
        self._stepped = True
        self._outputs_stale = False
        return True

    def _ref(self, vr: int, fn: str, fmi_type: str) -> _Ref:
        if not 0 <= vr < len(self._refs):
            raise self.refuse(f"{fn}: no variable has value reference {vr}")
        ref = self._refs[vr]
        if ref.fmi_type != fmi_type:
            name = "time" if ref.var is None else (ref.var.name if self.fmi_version == 3 else self._name(vr))
            article = "an" if ref.fmi_type[0] == "I" else "a"
            raise self.refuse(f"{fn}: {name} is {article} {ref.fmi_type} variable, not {fmi_type}")
        return ref

    def _name(self, vr: int) -> str:
        """The FMI 2 name of value reference ``vr`` (``f[0]`` for an element of a vector)."""
        ref = self._refs[vr]
        assert ref.var is not None
        if not ref.var.shape:
            return ref.var.name
        return element_names(ref.var.name, ref.var.shape)[ref.elements.start]

    def get(self, vrs: list[int], fmi_type: str, fn: str) -> list[Any]:
        """The values of the variables ``vrs``, all of type ``fmi_type``, flat in order.

        Outputs are recomputed at the current tick first when an input or a
        parameter was set since they were last computed.

        Parameters
        ----------
        vrs : list of int
            Value references: 0 is time, then the inputs, outputs and
            parameters in :func:`~shad_fmi.python_slave_vars.interface` order (FMI 2: every scalar;
            FMI 3: every variable, an array whole).
        fmi_type : str
            The type the caller reads (``"Real"``, ``"Float64"``, ``"Integer"``,
            ``"Int32"``, ``"UInt64"``, ``"Boolean"``); each variable must be of it.
        fn : str
            The FMI function, for the messages (``"fmi2GetReal"``).

        Returns
        -------
        list
            The values: float, int or bool as ``fmi_type`` says (time in s).

        Raises
        ------
        SlaveError
            A value reference of another type, or of no variable.
        """
        refs = [self._ref(vr, fn, fmi_type) for vr in vrs]
        needs_outputs = any(r.binding is not None and r.binding.kind == K_OUTPUT for r in refs)
        ctx = self._outputs() if needs_outputs else self._context()
        convert: Callable[[Any], Any] = bool if fmi_type == "Boolean" else float if fmi_type[0] in "RF" else round
        out: list[Any] = []
        for r in refs:
            if r.binding is None:
                out.append(float(ctx.tick * self.dt))
                continue
            if r.binding.kind == K_INPUT:
                flat = self._inputs[r.binding.key].reshape(-1)
            elif r.binding.kind == K_OUTPUT:
                flat = np.asarray(ctx.signals[r.binding.signal][0]).reshape(-1)
            else:
                flat = self._params[r.binding.key].reshape(-1)
            out.extend(convert(flat[e]) for e in r.elements)
        return out

    def set(self, vrs: list[int], values: list[Any], fmi_type: str, fn: str) -> None:
        """Set inputs and parameters of type ``fmi_type`` (``values`` flat, an FMI 3 array's elements in order).

        An input is held over the following steps; a parameter set before
        the first step rebuilds the run, a tunable one set later re-runs the
        blocks' ``setup`` and keeps the state.

        Parameters
        ----------
        vrs : list of int
            Value references of inputs or parameters (see :meth:`get`).
        values : list
            The new values, as many as the variables ``vrs`` have elements.
        fmi_type : str
            The type the caller writes (see :meth:`get`).
        fn : str
            The FMI function, for the messages (``"fmi2SetReal"``).

        Raises
        ------
        SlaveError
            A value reference of another type, of time or of an output, a
            fixed parameter set after the first step, or too few values.
        """
        refs = [self._ref(vr, fn, fmi_type) for vr in vrs]
        if sum(len(r.elements) for r in refs) != len(values):
            raise self.refuse(f"{fn}: {len(values)} values for {sum(len(r.elements) for r in refs)} elements")
        i = 0
        for vr, r in zip(vrs, refs):
            if r.binding is None or r.binding.kind == K_OUTPUT:
                name = "time" if r.var is None else r.var.name
                raise self.refuse(f"{fn}: {name!r} (value reference {vr}) is not an input or a parameter")
            if r.binding.kind == K_FIXED and self._stepped:
                raise self.refuse(
                    f"{fn}: parameter {r.binding.key!r} is fixed (the block declares it not tunable); "
                    "set it before the first doStep"
                )
            target = self._inputs[r.binding.key] if r.binding.kind == K_INPUT else self._params[r.binding.key]
            flat = target.reshape(-1)  # a view: the arrays are contiguous
            for e in r.elements:
                flat[e] = float(values[i])
                i += 1
            if r.binding.kind != K_INPUT:
                self._params_changed = True
            self._outputs_stale = True

    def terminate(self) -> None:
        """Release the run's context (its states and signals): ``terminate``.

        Also registers :func:`finalize_python_early` (here, after every import the run made).
        """
        self._ctx = None
        finalize_python_early(self._resources, self.identifier)

    # -- FMU state: a snapshot of the run's context (tick, states, signals) and the FMU's values
    def get_state(self) -> dict[str, Any]:
        """The FMU state: the context's snapshot plus the inputs, parameters and flags.

        Returns
        -------
        dict
            What :meth:`set_state` restores and :func:`state_to_bytes` serialises.
        """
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
            "start_set": self._start_set,
            "stepped": self._stepped,
            "failed": self._failed,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore an FMU state of :meth:`get_state` (or :func:`state_from_bytes`).

        Parameters
        ----------
        state : dict
            The state; it must come from this FMU (its magic and GUID).

        Raises
        ------
        SlaveError
            The state comes from another FMU (or from a blob that is no
            serialised state: ``{"refused": reason}``).
        """
        if isinstance(state, dict) and "refused" in state:  # a blob the deserialiser could not read
            raise self.refuse(f"setFMUstate: {state['refused']}")
        if not isinstance(state, dict) or state.get("magic") != _STATE_MAGIC or state.get("guid") != str(self.guid):
            raise self.refuse("setFMUstate: the state does not come from this FMU")
        self._inputs = {k: v.copy() for k, v in state["inputs"].items()}
        self._params = {k: v.copy() for k, v in state["params"].items()}
        self._start_tick = state["start_tick"]
        self._start_set = state["start_set"]
        self._ctx = self.cd.create_context(self._param_values())
        self._ctx.tick = state["tick"]
        self._ctx.states = [s.copy() for s in state["states"]]
        self._ctx.signals = [np.array(s, copy=True) for s in state["signals"]]
        self._ctx.checked = state["checked"]
        self._stepped = state["stepped"]
        self._failed = state["failed"]
        self._params_changed = False
        self._outputs_stale = True  # recomputed at the restored tick when read: outputs are pure in (t, x, u)


# serialised as JSON, not pickle, so restoring a blob cannot run code; repr-exact floats round-trip
def state_to_bytes(state: dict[str, Any]) -> bytes:
    """Serialise an FMU state of :meth:`DiagramRun.get_state` as JSON.

    Parameters
    ----------
    state : dict
        The state.

    Returns
    -------
    bytes
        UTF-8 JSON; the arrays as ``{"shape", "data"}``, floats exact.
    """

    def arr(a: np.ndarray) -> dict[str, Any]:
        return {"shape": list(a.shape), "data": np.asarray(a, dtype=float).ravel().tolist()}

    doc = dict(state)
    doc["states"] = [arr(a) for a in state["states"]]
    doc["signals"] = [arr(a) for a in state["signals"]]
    doc["inputs"] = {k: arr(v) for k, v in state["inputs"].items()}
    doc["params"] = {k: arr(v) for k, v in state["params"].items()}
    return json.dumps(doc).encode()


def state_from_bytes(state: bytes) -> dict[str, Any]:
    """The FMU state :func:`state_to_bytes` serialised.

    Parameters
    ----------
    state : bytes
        The JSON blob.

    Returns
    -------
    dict
        The state, for :meth:`DiagramRun.set_state`.
    """

    def arr(d: dict[str, Any]) -> np.ndarray:
        return np.array(d["data"], dtype=float).reshape(d["shape"])

    doc = json.loads(bytes(state).decode())
    doc["states"] = [arr(a) for a in doc["states"]]
    doc["signals"] = [arr(a) for a in doc["signals"]]
    doc["inputs"] = {k: arr(v) for k, v in doc["inputs"].items()}
    doc["params"] = {k: arr(v) for k, v in doc["params"].items()}
    return doc
