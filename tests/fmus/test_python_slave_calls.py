"""The one slave definition of both FMI versions (``shad_fmi.python_slave_calls``): what each version's class gets.

The binaries call the slave's methods by name, so each version's class must
have exactly its version's typed calls (FMI 2.0 and FMI 3.0 name their types
differently), every one guarded against the binary's double release
(``shad_fmi.python_slave_refs``). The FMUs' behaviour itself is tested
through fmpy in ``test_python_route.py`` and ``test_python_route_types.py``.
"""

from __future__ import annotations

import inspect
import types

import pytest
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status
from shad_fmi.python_slave_calls import DiagramSlave
from shad_fmi.python_slave_fmi2 import ShadDiagramSlave
from shad_fmi.python_slave_fmi3 import ShadDiagramSlave3
from shad_fmi.python_slave_refs import FMI2_CALLS, FMI3_CALLS

#: the typed get/set calls of each version's binary (pythonfmu 0.7, pythonfmu3 0.3), from the FMI standards' type names
TYPED = {
    2: {f"{op}_{t}" for op in ("get", "set") for t in ("real", "integer", "boolean")},
    3: {f"{op}_{t}" for op in ("get", "set") for t in ("float64", "int32", "uint64", "boolean")},
}


def own_typed_calls(cls: type) -> set[str]:
    """The get_/set_ methods defined for ``cls`` (not the runtime's own, which the guard wraps on it too)."""
    return {
        n
        for n, f in vars(cls).items()
        if n.startswith(("get_", "set_")) and inspect.unwrap(f).__module__ == cls.__module__
    }


VERSIONS = [(ShadDiagramSlave, 2, FMI2_CALLS), (ShadDiagramSlave3, 3, FMI3_CALLS)]


@pytest.mark.parametrize(("cls", "version", "calls"), VERSIONS)
def test_each_version_gets_its_typed_calls_all_guarded(cls: type, version: int, calls: tuple[str, ...]) -> None:
    assert cls.fmi_version == version  # type: ignore[attr-defined]
    assert own_typed_calls(cls) == TYPED[version]
    assert TYPED[version] <= set(calls)  # the guard's list names them: the binary calls them
    for name in calls:
        method = getattr(cls, name, None)
        assert method is None or getattr(method, "__shad_guarded__", False), name
    fn = {"get_real": "fmi2GetReal", "get_uint64": "fmi3GetUInt64"}
    for name, doc in fn.items():
        if name in TYPED[version]:
            assert getattr(cls, name).__doc__.startswith(f"``{doc}``")
    # the shared methods keep their own documentation; only the runtime's undocumented ones get the guard's note
    assert "build the run" in cls.exit_initialization_mode.__doc__  # type: ignore[attr-defined]
    assert cls.get_string.__doc__.startswith("The runtime's own ``get_string``")  # type: ignore[attr-defined]


def test_a_method_the_slave_writes_itself_is_kept() -> None:
    class Custom(DiagramSlave, Fmi2Slave, fmi_version=2, error_status=Fmi2Status.error):
        def get_integer(self, vrs: list[int]) -> list[int]:
            return [7 for _ in vrs]

    assert Custom.get_integer(types.SimpleNamespace(), [1, 2]) == [7, 7]  # type: ignore[arg-type]
    assert own_typed_calls(Custom) == TYPED[2]
    assert Custom.get_integer.__shad_guarded__  # type: ignore[attr-defined]


def test_a_version_other_than_2_or_3_is_refused_naming_the_class() -> None:
    with pytest.raises(TypeError, match=r"^Fmi4Slave: class keyword fmi_version must be 2 or 3, got 4$"):

        class Fmi4Slave(DiagramSlave, Fmi2Slave, fmi_version=4):
            pass
