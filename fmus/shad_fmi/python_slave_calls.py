"""The FMI calls of a python-route slave, written once for FMI 2.0 and FMI 3.0.

Shipped in the FMU with the slave (:mod:`shad_fmi.python_slave`); needs only
the standard library and the slave's own modules, never pythonfmu.

pythonfmu's and pythonfmu3's binaries call a slave's methods by name
(``get_real``, ``set_float64``, ``do_step``, ...). Each version's slave
(:mod:`shad_fmi.python_slave_fmi2`, :mod:`shad_fmi.python_slave_fmi3`) is
:class:`DiagramSlave` with its runtime's class and its version as data::

    class ShadDiagramSlave(DiagramSlave, Fmi2Slave, fmi_version=2, error_status=Fmi2Status.error):

:class:`DiagramSlave` holds what both versions do the same way (the run,
initialisation, terminate, FMU state); the typed getters and setters are made
from the version's FMI type names (:data:`shad_fmi.python_slave.FMI_TYPES`:
FMI 2 ``Real`` / ``Integer`` / ``Boolean``, FMI 3 ``Float64`` / ``Int32`` /
``UInt64`` / ``Boolean``), each named as the binary calls it
(``get_<type>``, ``set_<type>``) and refusing as ``fmi<v>Get<Type>``. What
is left to the version's file is what really differs: ``do_step`` (pythonfmu
reads a bool, pythonfmu3 a step result) and FMI 2's ``setup_experiment``.

The runtime's class stays in the class statement because the binaries find
the slave class by it: pythonfmu by ``Fmi2Slave`` in the class's MRO,
pythonfmu3 by a regular expression on the ``class`` line of the slave file.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any

from .python_slave import FMI_TYPES, DiagramRun, state_from_bytes, state_to_bytes
from .python_slave_refs import CALLS, guard_slave, state_from_bytes_or_refusal

#: getters whose values the binary reads as something other than a Python number: the converter and its name
TO_BINARY: dict[tuple[int, str], tuple[Callable[[Any], Any], str]] = {
    (3, "UInt64"): (ctypes.c_uint64, "ctypes.c_uint64"),  # pythonfmu3's fmi3GetUInt64 reads c_uint64 objects
}
#: what the variables of each ``Variable.dtype`` are, for the typed calls' docstrings
_CARRIES = {"float": "inputs, outputs and parameters", "int": "counts", "uint": "seeds", "bool": "on/off parameters"}
#: the same where a setter's differs (outputs cannot be set)
_SET_CARRIES = {"float": "inputs and parameters"}
#: the Python type of each ``Variable.dtype``'s values
_PYTHON_TYPES = {"float": "float", "int": "int", "uint": "int", "bool": "bool"}


def typed_calls(fmi_version: int) -> dict[str, Callable[..., Any]]:
    """The typed getters and setters of a version's slave, by the method names its binary calls.

    Parameters
    ----------
    fmi_version : {2, 3}
        The FMI version.

    Returns
    -------
    dict of str to callable
        ``{"get_real": ..., "set_real": ..., ...}`` (FMI 3: ``get_float64``,
        ``get_int32``, ``get_uint64``, ``get_boolean`` and their setters),
        each handing the call to the slave's :class:`~shad_fmi.python_slave.DiagramRun`.
    """
    dtypes: dict[str, list[str]] = {}  # FMI type -> the dtypes it carries (FMI 2 Integer: int and uint)
    for dtype, fmi_type in FMI_TYPES[fmi_version].items():
        dtypes.setdefault(fmi_type, []).append(dtype)
    calls: dict[str, Callable[..., Any]] = {}
    for fmi_type, kinds in dtypes.items():
        gets = ", ".join(_CARRIES[k] for k in kinds)
        sets = ", ".join(_SET_CARRIES.get(k, _CARRIES[k]) for k in kinds)
        python_type = _PYTHON_TYPES[kinds[0]]
        suffix = fmi_type.lower()
        calls[f"get_{suffix}"] = _getter(fmi_version, fmi_type, gets, python_type)
        calls[f"set_{suffix}"] = _setter(fmi_version, fmi_type, sets, python_type)
    return calls


def _array_note(fmi_version: int) -> str:
    return ", every element of an array in row-major order" if fmi_version == 3 else ""


def _getter(fmi_version: int, fmi_type: str, carries: str, python_type: str) -> Callable[..., Any]:
    fn = f"fmi{fmi_version}Get{fmi_type}"
    to_binary, returned = TO_BINARY.get((fmi_version, fmi_type), (None, python_type))

    def get(self: DiagramSlave, vrs: list[int]) -> list[Any]:
        values = self.run.get(vrs, fmi_type, fn)
        return values if to_binary is None else [to_binary(v) for v in values]

    time_note = " (0 is time)" if python_type == "float" else ""
    get.__doc__ = (
        f"``{fn}``: {carries}.\n\nParameters\n----------\nvrs : list of int\n    Value references{time_note}.\n\n"
        f"Returns\n-------\nlist of {returned}\n    The values{_array_note(fmi_version)}"
        + (" (what the binary reads)." if to_binary is not None else ".")
    )
    return get


def _setter(fmi_version: int, fmi_type: str, carries: str, python_type: str) -> Callable[..., Any]:
    fn = f"fmi{fmi_version}Set{fmi_type}"

    def set_(self: DiagramSlave, vrs: list[int], values: list[Any]) -> None:
        self.run.set(vrs, values, fmi_type, fn)

    set_.__doc__ = (
        f"``{fn}``: {carries}.\n\nParameters\n----------\nvrs : list of int\n"
        f"    Value references.\nvalues : list of {python_type}\n    One value per element of the variables "
        f"``vrs``{_array_note(fmi_version)}."
    )
    return set_


class DiagramSlave:
    """The python-route slave of either FMI version: the FMI calls handed to :class:`~shad_fmi.python_slave.DiagramRun`.

    A version's slave subclasses it together with its runtime's class,
    naming the version and the runtime's error status as class keywords
    (see the module docstring). Subclassing adds the version's typed
    getters and setters (:func:`typed_calls`; a method the subclass writes
    itself is kept) and guards every method the version's binary calls
    (:func:`shad_fmi.python_slave_refs.guard_slave`).

    Parameters
    ----------
    **kwargs
        The FMU runtime's instance arguments (``instance_name``,
        ``resources``, ``logger``, ``visible``), for the runtime's slave class.
    """

    #: the FMI version of the subclass (2 or 3)
    fmi_version: int = 0
    #: the status a refused call is logged with (the runtime's ``Fmi2Status.error`` / ``Fmi3Status.error``)
    error_status: Any = None
    # given by the runtime's class (pythonfmu's Fmi2Slave, pythonfmu3's Fmi3Slave)
    resources: str
    log: Callable[..., None]

    def __init_subclass__(cls, fmi_version: int = 0, error_status: Any = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        fmi_version = fmi_version or cls.fmi_version  # a subclass of a version's slave keeps its version
        error_status = cls.error_status if error_status is None else error_status
        if fmi_version not in CALLS:
            raise TypeError(f"{cls.__name__}: class keyword fmi_version must be 2 or 3, got {fmi_version!r}")
        cls.fmi_version = fmi_version
        cls.error_status = error_status
        for name, call in typed_calls(fmi_version).items():
            if name not in vars(cls):  # a method the slave writes itself wins
                call.__name__ = name
                call.__qualname__ = f"{cls.__qualname__}.{name}"
                call.__module__ = cls.__module__
                setattr(cls, name, call)
        guard_slave(CALLS[fmi_version])(cls)  # an exception into the binary must not free the instance

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.run = DiagramRun(self.resources, lambda msg: self.log(msg, self.error_status))
        self.guid = self.run.guid
        self.modelName = self.run.identifier

    def exit_initialization_mode(self) -> None:
        """``fmi2ExitInitializationMode`` / ``fmi3ExitInitializationMode``: build the run with the parameters set."""
        self.run.exit_initialization()

    def terminate(self) -> None:
        """``fmi2Terminate`` / ``fmi3Terminate``: release the run's context."""
        self.run.terminate()

    def _get_fmu_state(self) -> dict[str, Any]:
        return self.run.get_state()

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self.run.set_state(state)

    # the binaries call these on the class
    _fmu_state_to_bytes = staticmethod(state_to_bytes)
    _fmu_state_from_bytes = staticmethod(state_from_bytes_or_refusal(state_from_bytes))
