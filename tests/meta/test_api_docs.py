"""Meta-tests of the public API's documentation and keyword handling.

Modelled on python-control's ``docstrings_test.py`` and ``kwargs_test.py``:

* every public function and class has a numpydoc docstring whose Parameters
  section documents every argument (parsed with numpydoc's own parser);
* every public block's Ports section lists exactly the ports it declares;
* every public function or method taking ``**kwargs`` either refuses an
  unknown keyword with a TypeError or is on an explicit allow-list saying
  where it forwards them.

"Public" means: listed in a module's ``__all__``, or, in a module without
``__all__``, defined in that module under a name without a leading underscore.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import re
import warnings
from collections.abc import Callable, Iterator
from types import ModuleType
from typing import Any

import control
import pytest
from numpydoc.docscrape import FunctionDoc, NumpyDocString
from sphinx.pycode import ModuleAnalyzer

import shad_blocks as sb

# packages whose every public module is checked, and single modules checked by their __all__ only
PACKAGES = ["shad_diagrams", "shad_fmi", "shad_hw", "shad_station"]
MODULES = ["shad_blocks", "shad_blocks.shad", "shad_blocks.analysis", "shad_blocks.cgen"]


def _modules() -> list[ModuleType]:
    mods = [importlib.import_module(name) for name in MODULES]
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        mods.append(pkg)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg_name + "."):
            if any(part.startswith("_") for part in info.name.split(".")):
                continue
            mods.append(importlib.import_module(info.name))
    return mods


def _public(mod: ModuleType) -> Iterator[tuple[str, Any]]:
    if hasattr(mod, "__all__"):
        for name in mod.__all__:
            yield name, getattr(mod, name)
        return
    for name, obj in vars(mod).items():
        if not name.startswith("_") and getattr(obj, "__module__", None) == mod.__name__:
            yield name, obj


def _public_api() -> dict[str, Any]:
    """``{qualified name: object}`` of every public function and class, each object once."""
    found: dict[str, Any] = {}
    seen: set[int] = set()
    for mod in _modules():
        for _name, obj in _public(mod):
            if not (inspect.isfunction(obj) or inspect.isclass(obj)) or id(obj) in seen:
                continue
            seen.add(id(obj))
            found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return found


PUBLIC_API = _public_api()
PUBLIC_CLASSES = {k: v for k, v in PUBLIC_API.items() if inspect.isclass(v)}
PUBLIC_BLOCKS = {
    k: v
    for k, v in PUBLIC_CLASSES.items()
    if issubclass(v, sb.Block) and v is not sb.Block and not issubclass(v, sb.Diagram)
}


def _public_methods() -> dict[str, Callable[..., Any]]:
    """Public methods and static/class methods that the public classes define themselves."""
    found: dict[str, Callable[..., Any]] = {}
    for qualname, cls in PUBLIC_CLASSES.items():
        for name, attr in vars(cls).items():
            if name.startswith("_"):
                continue
            func = attr.__func__ if isinstance(attr, (staticmethod, classmethod)) else attr
            if inspect.isfunction(func):
                found[f"{qualname}.{name}"] = func
    return found


PUBLIC_METHODS = _public_methods()


class _Doc(NumpyDocString):
    """numpydoc's parser, also knowing the project's ``Ports`` section (kept as raw lines)."""

    sections = {**NumpyDocString.sections, "Ports": []}


class _FunctionDoc(FunctionDoc):
    """numpydoc's function parser, knowing ``Ports`` (functions that build a diagram list its ports)."""

    sections = {**FunctionDoc.sections, "Ports": []}


def _parse(obj: Any) -> NumpyDocString:
    doc = inspect.getdoc(obj) or ""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a malformed section is an error here, as it is in the docs build
        return _Doc(doc)


def _documented(doc: NumpyDocString, *sections: str) -> set[str]:
    names: set[str] = set()
    for section in sections:
        for param in doc[section]:
            # "a, b : float" documents both; "*args" / "**kwargs" are documented with their stars
            names.update(n.strip().lstrip("*") for n in param.name.split(","))
    return names


def _arguments(func: Callable[..., Any], skip_first: bool) -> list[str]:
    params = list(inspect.signature(func).parameters.values())
    if skip_first and params:
        params = params[1:]
    return [p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _doc_comments(cls: type) -> set[str]:
    """Attributes of ``cls`` documented by a ``#:`` comment (as Sphinx reads them)."""
    analyzer = ModuleAnalyzer.for_module(cls.__module__)
    return {attr for (owner, attr) in analyzer.find_attr_docs() if owner == cls.__qualname__}


def _own_init(cls: type) -> Callable[..., Any] | None:
    """The class's ``__init__`` when some class of the project defines it (not object / Exception)."""
    for klass in cls.__mro__:
        if "__init__" in vars(klass):
            init = vars(klass)["__init__"]
            project = klass.__module__.split(".")[0] in {"shad_blocks", *PACKAGES}
            return init if project and inspect.isfunction(init) else None
    return None


# Public objects whose docstrings do not yet document every argument. Each is an expected failure that
# must fail (strict): once its docstring is complete the test passes and asks for its removal from here.
KNOWN_UNDOCUMENTED: set[str] = set()


def _params(names: Iterator[str] | list[str]) -> list[Any]:
    reason = "docstring incomplete: listed in KNOWN_UNDOCUMENTED"
    return [
        pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=reason)) if n in KNOWN_UNDOCUMENTED else n
        for n in sorted(names)
    ]


# -- every public function and class documents its arguments ------------------------------------------


def test_the_api_is_collected() -> None:
    assert KNOWN_UNDOCUMENTED <= set(PUBLIC_API) | set(PUBLIC_METHODS), "KNOWN_UNDOCUMENTED names a missing object"
    # the collection is the test's premise: an import or __all__ change must not silently empty it
    names = set(PUBLIC_API)
    for expected in (
        "shad_blocks.core.diagram.Diagram",
        "shad_blocks.analysis.sweep.sweep",
        "shad_fmi.build.export_fmu",
    ):
        assert expected in names
    assert len(PUBLIC_BLOCKS) >= 30


@pytest.mark.parametrize("name", _params([n for n, o in PUBLIC_API.items() if inspect.isfunction(o)]))
def test_function_documents_every_argument(name: str) -> None:
    func = PUBLIC_API[name]
    assert inspect.getdoc(func), f"{name} has no docstring"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        doc = _FunctionDoc(func)
    missing = [
        a for a in _arguments(func, skip_first=False) if a not in _documented(doc, "Parameters", "Other Parameters")
    ]
    assert not missing, f"{name}: arguments not documented under 'Parameters': {missing}"


@pytest.mark.parametrize("name", _params(list(PUBLIC_CLASSES)))
def test_class_documents_every_constructor_argument(name: str) -> None:
    cls = PUBLIC_CLASSES[name]
    assert inspect.getdoc(cls), f"{name} has no docstring"
    init = _own_init(cls)
    if init is None:
        return  # nothing to document beyond the class docstring itself
    doc = _parse(cls)
    documented = _documented(doc, "Parameters", "Other Parameters")
    if dataclasses.is_dataclass(cls):
        # a dataclass's fields are its arguments: documented under Attributes or by a "#:" comment
        documented |= _documented(doc, "Attributes") | _doc_comments(cls)
    if init.__doc__:
        documented |= _documented(_parse(init), "Parameters", "Other Parameters")
    missing = [a for a in _arguments(init, skip_first=True) if a not in documented]
    assert not missing, f"{name}: constructor arguments not documented under 'Parameters': {missing}"


@pytest.mark.parametrize("name", _params(list(PUBLIC_METHODS)))
def test_method_documents_every_argument(name: str) -> None:
    func = PUBLIC_METHODS[name]
    if not func.__doc__:
        # an override of a documented base-class method inherits its documentation
        cls = PUBLIC_API[name.rsplit(".", 1)[0]]
        assert inspect.getdoc(getattr(cls, func.__name__)), f"{name} has no docstring"
        return
    doc = _parse(func)
    if not (doc["Parameters"] or doc["Other Parameters"]):
        return  # a one-line docstring: the signature speaks for itself (checked for functions, not methods)
    missing = [
        a for a in _arguments(func, skip_first=True) if a not in _documented(doc, "Parameters", "Other Parameters")
    ]
    assert not missing, f"{name}: arguments not documented under 'Parameters': {missing}"


# -- every public block's Ports section lists exactly its declared ports ----------------------------

# blocks that need constructor arguments to exist: the smallest meaningful ones
BLOCK_ARGS: dict[str, Callable[[], sb.Block]] = {
    "FromArray": lambda: sb.FromArray([0.0, 1.0], [0.0, 1.0]),
    "TransferFunction": lambda: sb.TransferFunction(control.tf([1.0], [1.0, 1.0])),
    "StateSpace": lambda: sb.StateSpace(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])),
    "ZeroOrderHold": lambda: sb.ZeroOrderHold(sample_period=0.1),
}
# blocks whose ports are whatever the user declares (their Ports section says so in prose)
PORTS_FROM_ARGUMENTS = {
    "Function": "ports are the `inputs` and `outputs` arguments",
    "ODE": "ports are the `inputs` and `outputs` arguments",
    "FMU": "ports are the variables of the FMU file",
}


def _make(cls: type) -> sb.Block:
    if cls.__name__ in BLOCK_ARGS:
        return BLOCK_ARGS[cls.__name__]()
    return cls()


def _port_entries(lines: list[str]) -> list[str]:
    """Port names of a Ports section: numpydoc-style ``name : ...`` entries or an RST simple table."""
    borders = [i for i, line in enumerate(lines) if re.fullmatch(r"=+(\s+=+)*", line.strip())]
    if borders:
        # table: header row, border, data rows until the closing border; continuation rows start blank
        body = lines[borders[1] + 1 : borders[2]] if len(borders) >= 3 else lines[borders[-1] + 1 :]
        header = lines[borders[0] + 1].split()
        assert header[0] == "name", f"the first column of a Ports table is the port name, got {header[0]!r}"
        return [row.split()[0] for row in body if row.strip() and not row[0].isspace()]
    entries = []
    for line in lines:
        if line.strip() and not line[0].isspace():
            entries.extend(n.strip() for n in line.split(":", 1)[0].split(","))
    return entries


def _matches(entry: str, port: str) -> bool:
    family = re.fullmatch(r"([a-z_]+)1 \.\. \1n", entry)  # "u1 .. un": u1, u2, ...
    if family:
        return re.fullmatch(rf"{family.group(1)}\d+", port) is not None
    return entry == port


@pytest.mark.parametrize("name", sorted(PUBLIC_BLOCKS))
def test_block_ports_section_lists_exactly_its_ports(name: str) -> None:
    cls = PUBLIC_BLOCKS[name]
    lines = _parse(cls)["Ports"]
    assert any(line.strip() for line in lines), f"{name} docstring has no 'Ports' section"
    if cls.__name__ in PORTS_FROM_ARGUMENTS:
        return
    block = _make(cls)
    declared = [*block.inputs, *block.outputs]
    entries = _port_entries(lines)
    undocumented = [p for p in declared if not any(_matches(e, p) for e in entries)]
    stale = [e for e in entries if not any(_matches(e, p) for p in declared)]
    assert not undocumented, f"{name}: ports declared but not in the Ports section: {undocumented}"
    assert not stale, f"{name}: the Ports section lists ports the block does not declare: {stale}"


def test_port_sections_are_read_as_written() -> None:
    # the parser behind the test above, on both layouts the project uses
    table = [
        "=====  =====",
        "name   shape",
        "=====  =====",
        "q      (4,)",
        "       more",
        "x_d    (3,)",
        "=====  =====",
    ]
    assert _port_entries(table) == ["q", "x_d"]
    assert _port_entries(["u1 .. un : in, shape", "y : out;", "    feeds through"]) == ["u1 .. un", "y"]
    assert _matches("u1 .. un", "u12") and not _matches("u1 .. un", "y1") and not _matches("u", "u1")


# -- **kwargs: refused when unknown, or forwarded on purpose ----------------------------------------

# functions and methods whose **kwargs are forwarded elsewhere, which checks them (or which take any name)
KWARGS_FORWARDED = {
    # pythonfmu instantiates the slave with the FMU runtime's arguments and they go on to Fmi2Slave
    "shad_fmi.python_slave_fmi2.ShadDiagramSlave": "the FMU runtime's instance arguments, for pythonfmu.Fmi2Slave",
    "shad_fmi.python_slave_fmi3.ShadDiagramSlave3": "the FMU runtime's instance arguments, for pythonfmu3.Fmi3Slave",
    "shad_fmi.python_slave_calls.DiagramSlave": "the FMU runtime's instance arguments, for the version's runtime class",
    # fault(kind, **kw): the parameters of the fault kind, sent to the emulator process, which refuses unknown ones
    "shad_hw.emulator.EmulatorBackend.fault": "per-kind fault parameters, checked by the emulator process",
    # event(kind, **fields): the fields of a free-form event record in the run's events log
    "shad_hw.telemetry.TelemetryWriter.event": "free-form fields of the logged event",
}


def _diagram() -> sb.Diagram:
    d = sb.Diagram("d", dt=0.1)
    d.add("c", sb.Constant(1.0))
    return d


# how to call each **kwargs function with a bogus keyword (and valid everything else)
def _station_feed() -> Any:
    from shad_diagrams.factories import admittance_loop
    from shad_station.feed import FrameHub, SimulatedTrialFeed

    return SimulatedTrialFeed(FrameHub(), loop=admittance_loop, bogus_operator_option=1.0)


KWARGS_CALLS: dict[str, Callable[[], Any]] = {
    "shad_blocks.shad.plant.ContinuousDrivePlant": lambda: importlib.import_module(
        "shad_blocks.shad"
    ).ContinuousDrivePlant(bogus_option=1.0),
    "shad_blocks.core.diagram.Diagram.simulate": lambda: _diagram().simulate(1.0, tend=2.0),
    "shad_diagrams.controllers.admittance_controller": lambda: importlib.import_module(
        "shad_diagrams.controllers"
    ).admittance_controller(bogus_velocity_option=1.0),
    "shad_diagrams.controllers.admittance_controller_noavoid": lambda: importlib.import_module(
        "shad_diagrams.controllers"
    ).admittance_controller_noavoid(bogus_velocity_option=1.0),
    "shad_hw.backends.make_backend": lambda: importlib.import_module("shad_hw").make_backend(
        "emulator", bogus_option=1.0
    ),
    "shad_hw.runner.run_live": lambda: importlib.import_module("shad_hw.runner").run_live(
        _diagram(), None, 1.0, "unused", bogus_option=1.0
    ),
    "shad_station.feed.SimulatedTrialFeed": _station_feed,
    "shad_station.remote.DisplayProcess": lambda: importlib.import_module("shad_station.remote").DisplayProcess(
        bogus_server_option=1
    ),
}


def _kwargs_functions() -> list[str]:
    found = []
    for name, func in {**PUBLIC_API, **PUBLIC_METHODS}.items():
        target = _own_init(func) if inspect.isclass(func) else func
        if target is None:
            continue  # exceptions, enums, ...: the constructor of a standard base class
        if any(p.kind is p.VAR_KEYWORD for p in inspect.signature(target).parameters.values()):
            found.append(name)
    return sorted(found)


@pytest.mark.parametrize("name", _kwargs_functions())
def test_kwargs_refuse_unknown_keywords(name: str) -> None:
    forwarded = [reason for prefix, reason in KWARGS_FORWARDED.items() if name.startswith(prefix)]
    if forwarded:
        return
    assert name in KWARGS_CALLS, (
        f"{name} takes **kwargs: add a call with a bogus keyword to KWARGS_CALLS (it must raise TypeError), "
        "or list it in KWARGS_FORWARDED with where the keywords go"
    )
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        KWARGS_CALLS[name]()


def test_kwargs_lists_are_not_stale() -> None:
    kwargs_functions = _kwargs_functions()
    assert set(KWARGS_CALLS) <= set(kwargs_functions), "KWARGS_CALLS names a function without **kwargs"
    for prefix in KWARGS_FORWARDED:
        assert any(n.startswith(prefix) for n in kwargs_functions), f"KWARGS_FORWARDED entry {prefix!r} matches nothing"


def test_a_block_docstring_without_ports_is_caught() -> None:
    # the Ports check itself can fail: a block whose docstring forgets a port
    class Forgetful(sb.Block):
        """A block.

        Ports
        -----
        u : in, scalar
        """

        def __init__(self) -> None:
            super().__init__()
            self.declare_input("u")
            self.declare_output("y")

    entries = _port_entries(_parse(Forgetful)["Ports"])
    block = Forgetful()
    assert [p for p in [*block.inputs, *block.outputs] if not any(_matches(e, p) for e in entries)] == ["y"]
