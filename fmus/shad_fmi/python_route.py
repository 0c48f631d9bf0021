"""The python route: any diagram as a pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) co-simulation FMU run in Python.

The fallback for diagrams the native route cannot export (user
:class:`shad_blocks.Function` blocks, blocks without a C emitter). The FMU
carries

* the diagram, pickled with the standard :mod:`pickle` (with the parameter
  overrides, the GUID and the FMI version) in ``resources/shad_diagram.pkl``;
* the source of the user's own modules the pickle refers to (modules that no
  installed distribution provides), in ``resources/modules/``;
* the slave: a copy of :mod:`shad_fmi.python_slave_fmi2` (or
  :mod:`~shad_fmi.python_slave_fmi3`) as ``resources/shad_blocks_slave_<hash>.py``
  (named in ``slavemodule.txt``: pythonfmu's binary imports it and finds the
  slave class in it), and the version-free run :mod:`shad_fmi.python_slave`
  with its helpers in the package ``resources/shad_blocks_slave_<hash>_core/``;
* pythonfmu's (pythonfmu3's) Python files and binary
  (``binaries/linux64/<id>.so``, FMI 3 ``binaries/x86_64-linux/<id>.so``),
  which runs the slave in the importer's Python process;
* ``documentation/index.html`` (and ``README.md``): what the importer needs.

**The importer needs Python and this project**: a Python process that loads
the FMU's binary in-process (fmpy does; a C host needs libpython preloaded),
with ``shad-blocks`` and every other distribution listed in the FMU's
README installed. The modelDescription ``description`` says so too.

The variables are the native route's: the same names, causality,
variability, types (FMI 2 ``Integer`` / ``Boolean``, FMI 3 ``Int32`` /
``UInt64`` / ``Boolean`` for the parameters declared so) and units; FMI 3
arrays are whole variables.

Pickle stores a function by reference (``module.name``): a
:class:`~shad_blocks.Function`'s callable must be a module-level ``def`` in
an importable module. A lambda, a nested function or a function defined in
a notebook or script (``__main__``) is refused, naming the block.
"""

from __future__ import annotations

import hashlib
import html
import importlib
import importlib.metadata
import io
import os
import pickle
import platform
import shutil
import sys
import tempfile
import types
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import shad_blocks as sb
from shad_blocks.cgen import GeneratedModel, c_identifier
from shad_blocks.core.block import Batch
from shad_blocks.core.compile import CompiledDiagram

from . import __version__
from .archive import output_path, write_fmu_zip
from .errors import ExportError
from .model_description import model_description

#: per FMI version: the package whose binary runs the slave, and the slave's module (the one the binary imports)
RUNTIMES = {2: ("pythonfmu", "python_slave_fmi2"), 3: ("pythonfmu3", "python_slave_fmi3")}
#: the rest of the slave: the modules of the package ``<slave module>_core`` shipped beside it
SLAVE_MODULES = ("python_slave_calls", "python_slave", "python_slave_vars", "python_slave_exit", "python_slave_refs")

_SUGGESTION = (
    "a Function's callable must be a module-level function (a def at the top level of an importable .py "
    "module), not a lambda, a nested function or one defined in a notebook or script: move it into a "
    "module and import it from there"
)


class _RecordingPickler(pickle.Pickler):
    """A pickler that notes the modules of the functions and classes it stores by reference.

    Compiled diagrams (caches holding generated code) are left out: the slave compiles again.
    """

    def __init__(self, file: io.BytesIO) -> None:
        super().__init__(file, protocol=4)
        self.modules: set[str] = set()

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, (types.FunctionType, type)):
            self.modules.add(getattr(obj, "__module__", None) or "__main__")
        return NotImplemented

    def persistent_id(self, obj: Any) -> str | None:
        return "compiled diagram" if isinstance(obj, CompiledDiagram) else None


def _pickle(obj: Any) -> tuple[bytes, set[str]]:
    buf = io.BytesIO()
    pickler = _RecordingPickler(buf)
    pickler.dump(obj)
    return buf.getvalue(), pickler.modules


class _Unpickler(pickle.Unpickler):
    def persistent_load(self, pid: Any) -> Any:
        return None  # a compiled-diagram cache: compiled again on use


def pickle_diagram(cd: CompiledDiagram) -> tuple[bytes, set[str]]:
    """Pickle the diagram of ``cd``; return the bytes and the modules it refers to.

    Each block is tried first so a failure names it: a lambda, a nested or a
    ``__main__`` function raise :class:`~shad_fmi.ExportError` with the block path.

    Parameters
    ----------
    cd : shad_blocks.core.compile.CompiledDiagram
        The compiled diagram; its ``diagram`` is pickled, each of its
        ``leaves`` (the blocks, by path) checked first.

    Returns
    -------
    data : bytes
        The pickle of ``cd.diagram``, read back by :func:`load_diagram`.
    modules : set of str
        The modules whose functions and classes the pickle refers to by
        name (they must be importable where the FMU runs).

    Raises
    ------
    ExportError
        A block cannot be pickled, or refers to something defined in
        ``__main__``.
    """
    for path, block in cd.leaves.items():
        try:
            _, modules = _pickle(block)
        except Exception as exc:  # noqa: BLE001 - PicklingError, AttributeError, TypeError: all mean "cannot ship"
            raise ExportError(
                f"cannot export diagram {cd.diagram.name!r} through the python route: block {path!r} "
                f"({type(block).__name__}) cannot be pickled ({type(exc).__name__}: {exc}); {_SUGGESTION}"
            ) from exc
        if "__main__" in modules:
            raise ExportError(
                f"cannot export diagram {cd.diagram.name!r} through the python route: block {path!r} "
                f"({type(block).__name__}) refers to a function or class defined in __main__ (a script or "
                f"notebook), which the FMU's Python cannot import; {_SUGGESTION}"
            )
    data, modules = _pickle(cd.diagram)
    return data, modules


def load_diagram(data: bytes) -> sb.Diagram:
    """The diagram :func:`pickle_diagram` pickled.

    Parameters
    ----------
    data : bytes
        The pickle written by :func:`pickle_diagram`.

    Returns
    -------
    shad_blocks.Diagram
        The unpickled diagram.
    """
    return _Unpickler(io.BytesIO(data)).load()


def _split_modules(modules: set[str]) -> tuple[dict[str, str], dict[str, Path]]:
    """Top-level modules: installed ones ``{name: distribution}`` and the user's own ``{name: source path}``."""
    dists = importlib.metadata.packages_distributions()
    installed: dict[str, str] = {}
    shipped: dict[str, Path] = {}
    for top in sorted({m.partition(".")[0] for m in modules}):
        if top in sys.stdlib_module_names or top == "builtins":
            continue
        if top in dists:
            installed[top] = dists[top][0]
            continue
        mod = sys.modules.get(top)
        origin = getattr(mod, "__file__", None)
        if mod is None or origin is None or not origin.endswith(".py"):
            raise ExportError(
                f"the diagram refers to module {top!r}, which no installed distribution provides "
                "and whose Python source cannot be found to ship in the FMU"
            )
        shipped[top] = Path(origin).parent if hasattr(mod, "__path__") else Path(origin)
    return installed, shipped


def _requirements(installed: Mapping[str, str]) -> list[str]:
    names = {"shad-blocks", "numpy", *installed.values()}
    out = []
    for name in sorted(names, key=str.lower):
        try:
            out.append(f"{name}=={importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(name)
    return out


def _readme(gm: GeneratedModel, fmi_version: int, requirements: list[str], shipped: Mapping[str, Path]) -> str:
    py = f"{sys.version_info.major}.{sys.version_info.minor}"
    runtime = RUNTIMES[fmi_version][0]
    arrays = (
        "array ports are one variable per element, f[0], f[1], K[0,1] (C order)"
        if fmi_version == 2
        else "array ports are one array variable each (nValues = its size, row-major)"
    )
    lines = [
        f"# {gm.diagram_name}: a python-route FMU (FMI {fmi_version}.0 co-simulation) made by shad_fmi {__version__}",
        "",
        "THIS FMU NEEDS PYTHON AND THE shad-blocks PROJECT AT THE IMPORTER'S SIDE.",
        "",
        f"It runs the shad-blocks diagram in Python: its binary ({runtime}'s) loads",
        "resources/" + "<slave module>.py inside the importing process's Python, which",
        "unpickles resources/shad_diagram.pkl and steps it with shad_blocks.",
        "",
        "Requirements:",
        "",
        f"* an importer that runs inside a Python {py} process and loads the FMU in-process (fmpy does);",
        "  a C host must preload libpython, or the binary fails with undefined Python symbols;",
        "* these distributions installed in that Python (the versions the FMU was exported with):",
        *[f"  * {r}" for r in requirements],
    ]
    if shipped:
        lines += [
            "* shipped as source in resources/modules/ (put first on sys.path): " + ", ".join(sorted(shipped)) + "."
        ]
    lines += [
        "",
        "Behaviour (as the native shad_fmi FMUs):",
        "",
        f"* fixed step dt = {gm.dt!r} s; doStep(t, h) runs h/dt ticks, h a non-negative multiple of dt",
        "  (anything else: an error status, the state unchanged);",
        "* inputs are held over a step; outputs after setting inputs or parameters are recomputed at the",
        f"  current tick; {arrays};",
        "* parameters: a change before the first doStep rebuilds the initial state; a tunable one changed",
        "  later re-runs the blocks' setup and keeps the state; fixed ones are refused after the first step;",
        "* get/set and serialise FMU state are supported (a snapshot of the diagram's run context).",
    ]
    if fmi_version == 3:
        lines += ["* the run starts at the first doStep's time (pythonfmu3 does not pass the start time on)."]
    lines += ["", "Pickle files execute code when loaded: open only FMUs from people you trust."]
    return "\n".join(lines) + "\n"


def _model_description(gm: GeneratedModel, fmi_version: int) -> str:
    root = ET.fromstring(model_description(gm, fmi_version, []))
    root.set("generationTool", f"shad_fmi {__version__} (python route, {RUNTIMES[fmi_version][0]})")
    cs = root.find("CoSimulation")
    assert cs is not None
    files = cs.find("SourceFiles")
    if files is not None:  # there is no C source: the binary is pythonfmu's
        cs.remove(files)
    cs.set("needsExecutionTool", "true")  # a Python with shad-blocks
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _runtime(fmi_version: int) -> tuple[types.ModuleType, str, str]:
    """pythonfmu (FMI 2) or pythonfmu3 (FMI 3): the package, its binary's platform folder and file extension."""
    name = RUNTIMES[fmi_version][0]
    try:
        package = importlib.import_module(name)
        osutil = importlib.import_module(f"{name}.osutil")
    except ImportError as exc:
        raise ExportError(
            f"the python route needs {name} for FMI {fmi_version}.0: pip install 'shad-blocks[pythonfmu]'"
        ) from exc
    return package, osutil.get_platform(), osutil.get_lib_extension()


def export_python_fmu(
    diagram: sb.Diagram,
    path: str | os.PathLike[str],
    params: Mapping[str, Any] | None = None,
    *,
    fmi_version: int = 2,
    model_identifier: str | None = None,
) -> Path:
    """Export ``diagram`` as a python-route FMI 2.0 or 3.0 co-simulation FMU at ``path`` (see the module docstring).

    Parameters
    ----------
    diagram : shad_blocks.Diagram
        Any diagram with a ``dt``; its blocks must be picklable.
    path : path-like
        The ``.fmu`` to write, atomically.
    params : mapping, optional
        ``{"block.param": value}`` overrides: the FMU parameters' start values.
    fmi_version : {2, 3}
        2: a pythonfmu FMU; 3: a pythonfmu3 FMU (arrays as whole variables).
    model_identifier : str, optional
        The binary's name (default: from the diagram name).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from .python_slave import BUNDLE_FILE, BUNDLE_FORMAT, MODULES_DIR
    from .python_slave_vars import interface

    if fmi_version not in RUNTIMES:
        raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    runtime, plat, ext = _runtime(fmi_version)
    for key, value in (params or {}).items():
        if isinstance(value, Batch):
            raise ExportError(f"params: {key!r} is batched; an FMU runs one member (pass a plain value)")
    out = output_path(path)
    cd = diagram.compile()
    ctx = cd.create_context(params)  # checks the overrides, naming the block
    if ctx.batched or ctx.n_batch != 1:
        raise ExportError("an FMU runs one unbatched member: remove Batch(...) parameters")
    ident = model_identifier or c_identifier(diagram.name)
    if not ident.isidentifier():
        raise ExportError(f"model_identifier {ident!r} is not an identifier")
    data, modules = pickle_diagram(cd)
    installed, shipped = _split_modules(modules)

    here = Path(__file__).parent
    slave_source = (here / f"{RUNTIMES[fmi_version][1]}.py").read_text()
    sources = {m: (here / f"{m}.py").read_text() for m in SLAVE_MODULES}
    # one module name per slave version, so FMUs of different exports can share one Python process
    tag = hashlib.sha256((slave_source + "".join(sources.values())).encode()).hexdigest()[:12]
    slave_module = f"shad_blocks_slave_{tag}"
    variables = [v for v, _ in interface(cd, ctx.params)]
    digest = hashlib.sha256(data + tag.encode())
    for v in variables:
        digest.update(repr((v.name, v.causality, v.variability, v.shape, v.dtype, fmi_version)).encode())
    h = digest.hexdigest()
    guid = "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"
    time_name = "time"
    while time_name in {v.name for v in variables}:
        time_name = "_" + time_name
    requirements = _requirements(installed)
    description = (
        f"shad-blocks diagram {diagram.name!r} (dt = {cd.dt!r} s), python route: runs the diagram "
        f"in Python; NEEDS PYTHON {sys.version_info.major}.{sys.version_info.minor} WITH "
        f"{', '.join(requirements)} INSTALLED at the importer, which must load the FMU in-process "
        "(see documentation/index.html)"
    )
    gm = GeneratedModel(diagram.name, ident, cd.dt, guid, variables, time_name, description=description)
    bundle = {
        "format": BUNDLE_FORMAT,
        "diagram": load_diagram(data),
        "params": dict(params or {}),
        "guid": guid,
        "identifier": ident,
        "fmi_version": fmi_version,
    }
    lib = Path(runtime.__file__).parent / "resources" / "binaries" / plat / f"libpythonfmu-export.{ext}"
    if not lib.is_file():
        raise ExportError(f"{runtime.__name__} has no binary for this platform ({plat}, {platform.machine()}): {lib}")
    model_xml = _model_description(gm, fmi_version)  # before any file: a unit warning comes once, here
    with tempfile.TemporaryDirectory(prefix="shad_fmi-py-") as tmp:
        root = Path(tmp) / "fmu"
        res = root / "resources"
        (res / runtime.__name__).mkdir(parents=True)
        (res / "slavemodule.txt").write_text(slave_module)  # the binary imports it and finds the class in it
        (res / f"{slave_module}.py").write_text(slave_source)
        core = res / f"{slave_module}_core"
        core.mkdir()
        (core / "__init__.py").write_text(f'"""The rest of {slave_module}: the run of the diagram."""\n')
        for name, text in sources.items():
            (core / f"{name}.py").write_text(text)
        with open(res / BUNDLE_FILE, "wb") as fh:  # the slave loads it with plain pickle
            pickle.dump(bundle, fh, protocol=4)
        for f in Path(runtime.__file__).parent.glob("*.py"):
            shutil.copyfile(f, res / runtime.__name__ / f.name)
        for name, src in shipped.items():
            if src.is_dir():
                shutil.copytree(src, res / MODULES_DIR / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            else:
                (res / MODULES_DIR).mkdir(exist_ok=True)
                shutil.copyfile(src, res / MODULES_DIR / src.name)
        (root / "binaries" / plat).mkdir(parents=True)
        shutil.copyfile(lib, root / "binaries" / plat / f"{ident}.{ext}")
        readme = _readme(gm, fmi_version, requirements, shipped)
        doc = root / "documentation"
        doc.mkdir()
        (doc / "README.md").write_text(readme)
        (doc / "index.html").write_text(
            f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>'
            f"{html.escape(gm.diagram_name)}</title></head>\n<body><pre>"
            f"{html.escape(readme)}</pre></body></html>\n"
        )
        (root / "modelDescription.xml").write_text(model_xml)
        write_fmu_zip(root, out)
    return out
