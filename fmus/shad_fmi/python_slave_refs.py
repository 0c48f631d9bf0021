"""Make up for the references pythonfmu's binaries release twice after a slave method raises.

Shipped in the FMU with the slave (:mod:`shad_fmi.python_slave`); needs only
the standard library.

pythonfmu (FMI 2, 0.7) and pythonfmu3 (FMI 3, 0.3) turn an exception leaving
a slave method into a fatal FMI status in ``handle_py_exception``, which first
releases the slave instance, its class and its log queue (``cleanPyObject``)
but keeps the pointers; ``fmi2FreeInstance`` / ``fmi3FreeInstance`` then
release the three a second time. The instance sits in a reference cycle (its
run's error logger refers back to it), so it is freed while the cycle still
points at it, and a later garbage collection walks freed memory: a segfault,
or a corrupt heap, any number of tests after the refused call (in one
process, the python-route type tests after a process-pool sweep).
:func:`guard_slave` takes the one reference the binary will release too many,
at the moment the exception leaves the method.
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable
from typing import Any, TypeVar

#: The slave methods pythonfmu's binary calls on an instance (the names its ``PyObject_CallMethod`` uses)
FMI2_CALLS = (
    "setup_experiment",
    "enter_initialization_mode",
    "exit_initialization_mode",
    "do_step",
    "terminate",
    "get_real",
    "get_integer",
    "get_boolean",
    "get_string",
    "set_real",
    "set_integer",
    "set_boolean",
    "set_string",
    "_get_fmu_state",
    "_set_fmu_state",
)
#: The same for pythonfmu3's binary (co-simulation and model exchange calls)
FMI3_CALLS = (
    "enter_initialization_mode",
    "exit_initialization_mode",
    "do_step",
    "terminate",
    "get_float64",
    "get_int32",
    "get_int64",
    "get_uint64",
    "get_boolean",
    "get_string",
    "set_float64",
    "set_int32",
    "set_int64",
    "set_uint64",
    "set_boolean",
    "set_string",
    "set_time",
    "get_continuous_states",
    "set_continuous_states",
    "get_continuous_state_derivatives",
    "get_nominals_of_continuous_states",
    "get_event_indicators",
    "get_number_of_continuous_states",
    "get_number_of_event_indicators",
    "update_discrete_states",
    "_get_fmu_state",
    "_set_fmu_state",
)
#: the calls of each FMI version's binary
CALLS = {2: FMI2_CALLS, 3: FMI3_CALLS}
#: the packages of the runtimes' slave classes (their methods are documented here when wrapped)
RUNTIME_PACKAGES = ("pythonfmu", "pythonfmu3")

_Cls = TypeVar("_Cls", bound=type)
#: instance attribute: how deep in guarded calls the instance is
_DEPTH = "_shad_guarded_depth"


def _take_reference(obj: object) -> None:
    """One more reference to ``obj`` that no Python name holds: the one the binary releases too many."""
    incref = ctypes.pythonapi.Py_IncRef
    incref.argtypes = [ctypes.py_object]
    incref.restype = None
    incref(obj)


def _guarded(method: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(method)
    def call(self: Any, *args: Any) -> Any:
        depth = self.__dict__.get(_DEPTH, 0)  # only the outermost call returns to the binary
        self.__dict__[_DEPTH] = depth + 1
        try:
            return method(self, *args)
        except BaseException:
            if depth == 0:  # what handle_py_exception releases once before fmiXFreeInstance releases it again
                for obj in (self, type(self), self._get_log_queue()):
                    _take_reference(obj)
            raise
        finally:
            self.__dict__[_DEPTH] = depth

    call.__shad_guarded__ = True  # type: ignore[attr-defined]
    return call


def state_from_bytes_or_refusal(from_bytes: Callable[[bytes], dict[str, Any]]) -> Callable[[bytes], dict[str, Any]]:
    """``from_bytes`` that never raises: a blob it cannot read gives a state ``setFMUstate`` refuses.

    The binary calls the deserialiser on the class, where no instance is at
    hand to take the reference it would release too many on an exception; the
    refusal comes at ``setFMUstate`` instead, from the instance, naming why.

    Parameters
    ----------
    from_bytes : callable
        The deserialiser (:func:`shad_fmi.python_slave.state_from_bytes`).

    Returns
    -------
    callable
        ``from_bytes`` returning ``{"refused": reason}`` where it would raise.
    """

    @functools.wraps(from_bytes)
    def read(state: bytes) -> dict[str, Any]:
        try:
            return from_bytes(state)
        except Exception as exc:  # any blob this FMU did not write
            return {"refused": f"not a serialised state of this FMU ({type(exc).__name__}: {exc})"}

    return read


def guard_slave(calls: tuple[str, ...]) -> Callable[[_Cls], _Cls]:
    """Class decorator: every method the binary calls takes, when it raises, the reference the binary over-releases.

    Inherited methods (pythonfmu's own ``get_string``, ``set_string``, ...,
    and those of :class:`shad_fmi.python_slave_calls.DiagramSlave`) are
    wrapped too, on the decorated class. Only the outermost guarded call
    of an instance takes the reference: a method calling another of the list
    raises into the binary once.

    Parameters
    ----------
    calls : tuple of str
        The method names the version's binary calls (:data:`FMI2_CALLS`, :data:`FMI3_CALLS`).

    Returns
    -------
    callable
        The decorator.
    """

    def decorate(cls: _Cls) -> _Cls:
        for name in calls:
            method = getattr(cls, name, None)
            if method is not None and not getattr(method, "__shad_guarded__", False):
                guarded = _guarded(method)
                owner = next(k for k in cls.__mro__ if name in vars(k))
                if owner.__module__.partition(".")[0] in RUNTIME_PACKAGES:  # pythonfmu documents none of them
                    guarded.__doc__ = f"The runtime's own ``{name}``; if it raises, the instance stays alive."
                setattr(cls, name, guarded)
        return cls

    return decorate
