"""Import FMI 2.0 / 3.0 co-simulation FMUs as blocks (fmpy underneath).

``sb.FMU("plant.fmu")`` is a block whose ports are the FMU's ``Real``
(FMI 2) / ``Float64`` (FMI 3) inputs and outputs, and whose parameters are
the FMU's parameters. A diagram that mixes native blocks and FMU blocks runs
as one fixed-step co-simulation: every FMU advances with one ``doStep`` per
communication step, its block's ``sample_period``.

Timing convention (the one-step delay)
--------------------------------------
An FMU block runs at the communication points ``t_k = k h`` (``h`` its
sample period, a multiple of the diagram step). At each of them, in the
diagram's usual order (all outputs first, then all updates):

1. **output(t_k)** returns what the FMU reported at the end of its previous
   ``doStep(t_k - h, h)``: values computed with the inputs *held at their
   values of t_k - h*. At t = 0 they are the values after initialisation,
   computed with the inputs at their ``start`` values.
2. **update(t_k)** sets the inputs to their values at t_k, calls
   ``doStep(t_k, h)`` and reads the outputs at t_k + h for the next tick.

So the FMU's *state* follows its inputs exactly like a native block
(``x[k+1] = f(x[k], u[k])``), but its outputs see the inputs one
communication step late on **direct-feedthrough paths**:
``y[k] = g(x[k], u[k-1])`` instead of ``g(x[k], u[k])``. The outputs are
therefore declared *without* feedthrough, which is what lets FMUs be wired
in loops. An FMU whose outputs depend on its inputs only through its state
(no dependencies in its ``ModelStructure``) is reproduced exactly.
Between communication points the outputs are held and the inputs are
sampled only at the points (zero-order hold on both sides).

``feedthrough=True`` removes the delay for FMUs whose ``ModelStructure``
declares input -> output dependencies: output(t_k) first sets the inputs of
t_k and then reads the outputs (FMI allows get-after-set at the same
communication point). Those outputs are then declared to feed through from
the inputs they depend on, so they are sorted like any direct-feedthrough
block (and a loop of them is an algebraic loop).

Names
-----
Ports and parameters are named after the FMU's variables. A name that is not
a valid port name (letters, digits, ``_``, not starting with a digit) is
mapped by replacing every other character by ``_`` and prefixing ``_`` when
it starts with a digit: ``"kp.k" -> "kp_k"``, ``"plant/ss.x0" ->
"plant_ss_x0"``, ``"der(x)" -> "der_x_"``. A clash gets ``_2``, ``_3``, ...
(in modelDescription order). :attr:`FMU.variables` keeps the table
(port/parameter name -> original FMI names and value references), and
``params=`` accepts either name.

With ``group_vectors=True`` (the default) scalar variables named like
``f[0], f[1], f[2]`` (or ``K[0,0] .. K[2,2]``, 0- or 1-based, a complete
rectangular grid, same causality and type) become one port or parameter
``f`` of shape (3,) (``K``: (3, 3)), elements in row-major index order: the
FMI 2 form of the vector ports of FMUs exported by ``shad_fmi``. FMI 3 array
variables (``<Dimension>``) are vector ports anyway.

State, batching, snapshots
--------------------------
The FMU instances of a run live in the run's constants (what
:meth:`FMU.setup` returns, kept in ``Context.consts``): each context has
its own instances, created when the context is created and freed (``fmi*
Terminate``/``FreeInstance``) when it is garbage-collected or when the
block is closed. A batched context (N members) gets one instance per member,
all loaded from one library; FMUs declaring
``canBeInstantiatedOnlyOncePerProcess`` refuse batching and a second live
context. The block's one state is a step counter, so a context restored with
the plain ``Context.restore`` (which cannot rewind an FMU) is detected; use
:meth:`FMU.snapshot` / :meth:`FMU.restore`, which add the FMU states
(``fmi2GetFMUstate`` / ``fmi3GetFMUState``; an FMU without
``canGetAndSetFMUstate`` gets a clear error).

Files
-----
The FMU is checked (a zip archive, a ``modelDescription.xml``, no member that
would escape the extraction folder, co-simulation, a binary for this
platform) and extracted into a private temporary folder that is removed when
the block is garbage-collected, at interpreter exit, or by :meth:`FMU.close`
/ the ``with`` statement, also when a run failed.
"""

from __future__ import annotations

import collections
import ctypes
import os
import re
import shutil
import stat
import tempfile
import weakref
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from ..core.block import Batch, Block, ParamView
from ..core.context import Context
from ..core.errors import BatchSizeError, DiagramError, ParameterError, SampleTimeError, SimulationError, suggest

__all__ = ["FMU", "FMUError", "FMUSimulationError", "FMUSnapshot", "FMUVariable", "port_name"]

#: refuse archives that would unpack to more than this many bytes
MAX_UNPACKED_BYTES = 4 * 2**30

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_ELEMENT = re.compile(r"^(.*)\[\s*(\d+(?:\s*,\s*\d+)*)\s*\]$")
_INVALID = re.compile(r"[^A-Za-z0-9_]")
_INT_TYPES = {"Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"}
_FLOAT_TYPES = {"Real", "Float64", "Float32"}


class FMUError(DiagramError):
    """An FMU cannot be loaded, instantiated or used as asked (names the file and the reason)."""


class FMUSimulationError(SimulationError):
    """An FMI call failed during a run; names the FMU, the block, the call and the time."""


def port_name(fmi_name: str) -> str:
    """The port/parameter name for an FMI variable name (see the module docstring).

    >>> port_name("kp.k"), port_name("plant/ss.x0"), port_name("der(x)"), port_name("2x")
    ('kp_k', 'plant_ss_x0', 'der_x_', '_2x')
    """
    name = _INVALID.sub("_", fmi_name) or "_"
    return "_" + name if name[0].isdigit() else name


@dataclass(frozen=True)
class FMUVariable:
    """One port or parameter of an :class:`FMU` block and the FMI variables behind it."""

    #: port or parameter name on the block
    name: str
    #: "input", "output" or "parameter"
    kind: str
    #: the FMI name: the variable's name, or the common base name of grouped scalars (``"f"`` for ``f[0]``..)
    fmi_name: str
    #: FMI type ("Real", "Float64", "Integer", "Boolean", ...)
    type: str
    shape: tuple[int, ...]
    #: the FMI variables, one per element (row-major); a single entry for a scalar or an FMI 3 array
    elements: tuple[str, ...]
    #: value references in the same order as ``elements``
    value_references: tuple[int, ...]
    #: the start value, shape ``shape`` (parameters; inputs)
    start: np.ndarray | None = None
    variability: str = ""
    description: str = ""
    unit: str = ""

    @property
    def size(self) -> int:
        """Number of scalar values."""
        return int(np.prod(self.shape)) if self.shape else 1


# -- reading and checking the archive ---------------------------------------------------
def _check_members(path: Path, zf: zipfile.ZipFile) -> None:
    """Refuse members that would land outside the extraction folder (before extracting anything)."""
    total = 0
    for info in zf.infolist():
        name = info.filename
        parts = PurePosixPath(name.replace("\\", "/")).parts
        mode = (info.external_attr >> 16) & 0o170000
        if (
            name.startswith(("/", "\\"))
            or re.match(r"^[A-Za-z]:", name)
            or ".." in parts
            or "\0" in name
            or mode == stat.S_IFLNK
        ):
            what = "a symbolic link" if mode == stat.S_IFLNK else "a path outside the extraction folder"
            raise FMUError(
                f"FMU {str(path)!r}: unsafe archive member {name!r} ({what}); refusing to extract "
                "anything from this file"
            )
        total += info.file_size
    if total > MAX_UNPACKED_BYTES:
        raise FMUError(f"FMU {str(path)!r}: unpacks to {total / 2**30:.1f} GiB; refusing to extract it")


class _Unpacked:
    """A private extraction folder, removed when this object goes (or on :meth:`cleanup`)."""

    def __init__(self, path: Path, zf: zipfile.ZipFile) -> None:
        self.dir = tempfile.mkdtemp(prefix="shad_fmu_")  # mode 0700
        self._finalizer = weakref.finalize(self, shutil.rmtree, self.dir, True)
        try:
            root = os.path.realpath(self.dir)
            for info in zf.infolist():
                target = os.path.realpath(os.path.join(root, info.filename))
                if os.path.commonpath([root, target]) != root:  # belt and braces after _check_members
                    raise FMUError(f"FMU {str(path)!r}: archive member {info.filename!r} escapes the folder")
                zf.extract(info, root)
        except BaseException:
            self.cleanup()
            raise

    def cleanup(self) -> None:
        self._finalizer()

    @property
    def alive(self) -> bool:
        return self._finalizer.alive


def _parse_start(v: Any, shape: tuple[int, ...], typ: str) -> np.ndarray | None:
    s = v.start
    if s is None:
        return None
    items = str(s).split() if shape else [str(s)]
    vals = []
    for it in items:
        low = it.lower()
        if typ == "Boolean":
            vals.append(1.0 if low in ("true", "1") else 0.0)
        else:
            vals.append(float(it))
    arr = np.asarray(vals, dtype=float)
    if shape:
        if arr.size == 1:
            arr = np.full(shape, arr[0])
        elif arr.size != int(np.prod(shape)):
            return None
        return arr.reshape(shape)
    return arr.reshape(())


def _var_shape(v: Any) -> tuple[int, ...] | None:
    dims = getattr(v, "dimensions", None) or []
    out = []
    for d in dims:
        n = d.start
        if n is None and d.variable is not None and d.variable.start is not None:
            n = d.variable.start
        if n is None:
            return None
        out.append(int(n))
    return tuple(out)


def _group(cands: list[tuple[Any, tuple[int, ...]]], enabled: bool) -> list[tuple[str, list[Any], tuple[int, ...]]]:
    """Group scalar variables ``a[i,j]`` into arrays; returns (fmi name, variables row-major, shape)."""
    out: list[tuple[int, str, list[Any], tuple[int, ...]]] = []  # (position, name, vars, shape)
    pending: dict[tuple[str, str, str], list[tuple[int, tuple[int, ...], Any]]] = {}
    plain_names = {v.name for v, shape in cands}
    for pos, (v, shape) in enumerate(cands):
        m = _ELEMENT.match(v.name) if enabled and shape == () else None
        if m is None:
            out.append((pos, v.name, [v], shape))
            continue
        idx = tuple(int(i) for i in m.group(2).split(","))
        pending.setdefault((m.group(1), v.causality, v.type), []).append((pos, idx, v))
    for (base, _, _), items in pending.items():
        grid = _grid_shape(base, [i for _, i, _ in items], plain_names)
        if grid is not None:
            order = sorted(items, key=lambda it: it[1])
            out.append((min(p for p, _, _ in items), base, [v for _, _, v in order], grid))
        else:
            for pos, _, v in items:
                out.append((pos, v.name, [v], ()))
    out.sort(key=lambda r: r[0])
    return [(name, vs, shape) for _, name, vs, shape in out]


def _grid_shape(base: str, indices: list[tuple[int, ...]], plain_names: set[str]) -> tuple[int, ...] | None:
    """The array shape when ``indices`` form a complete 0- or 1-based grid, else None."""
    ndims = {len(i) for i in indices}
    if not base or base in plain_names or len(ndims) != 1 or len(set(indices)) != len(indices):
        return None
    shape = []
    for d in range(ndims.pop()):
        vals = sorted({i[d] for i in indices})
        if vals[0] not in (0, 1) or vals != list(range(vals[0], vals[0] + len(vals))):
            return None
        shape.append(len(vals))
    return tuple(shape) if len(indices) == int(np.prod(shape)) else None


def _unique(name: str, taken: set[str]) -> str:
    if name not in taken:
        taken.add(name)
        return name
    i = 2
    while f"{name}_{i}" in taken:
        i += 1
    taken.add(f"{name}_{i}")
    return f"{name}_{i}"


def _param_check(shape: tuple[int, ...], typ: str) -> Any:
    """Check rule of an FMU parameter: a scalar or the variable's shape (with a batch axis), its type's values."""

    def check(arr: np.ndarray) -> str | None:
        fits = arr.ndim == 0 or arr.shape == shape or arr.shape[1:] == shape or (shape == () and arr.ndim == 1)
        if not fits:
            return f"must be a scalar or have shape {shape}"
        if typ in _INT_TYPES and not np.all(arr == np.round(arr)):
            return f"must be whole numbers ({typ})"
        if typ == "Boolean" and not np.all((arr == 0) | (arr == 1)):
            return "must be 0/1 or False/True (Boolean)"
        return None

    return check


# -- the block ---------------------------------------------------------------------------
class FMU(Block):
    """An FMI 2.0 or 3.0 co-simulation FMU as a block (through fmpy).

    The FMU advances with one ``doStep(t, h)`` per communication step ``h``
    (the block's ``sample_period``). Its outputs at ``t`` are those of the
    end of the previous ``doStep``, so they do **not** feed through from the
    inputs: on a direct-feedthrough path of the FMU the outputs see the
    inputs one communication step late (see the module docstring for the
    exact timing; ``feedthrough=True`` removes the delay when the FMU's
    ModelStructure declares the dependencies).

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file (FMI 2.0 or 3.0, with a co-simulation interface
        and a binary for this platform).
    params : mapping, optional
        Parameter values set before initialisation, keyed by the parameter's
        block name or its FMI name (also an element name such as
        ``"K.k[0,1]"`` of a grouped array). Each becomes the default of a
        block parameter, so the diagram's ``params={"block.name": value}``
        (also a :class:`~shad_blocks.Batch`) overrides it per run.
    sample_period : float, optional
        Communication step in seconds, a multiple of the diagram step.
        Default: the FMU's ``DefaultExperiment stepSize`` when it has one,
        else the diagram step.
    feedthrough : bool
        ``False`` (default): outputs without feedthrough (one-step delay on
        the FMU's feedthrough paths). ``True``: set the inputs and read the
        outputs at the same communication point; outputs feed through from
        the inputs their ModelStructure lists.
    group_vectors : bool
        Group scalars ``f[0], f[1], ...`` into one vector port/parameter
        ``f`` (default True).
    calls : str
        ``"direct"`` (default): the per-step calls go straight to the C
        functions fmpy loaded, with preallocated ctypes arguments, and the
        status is checked here. ``"fmpy"``: through fmpy's low-level
        wrappers (``fmi2DoStep(...)`` etc., a little slower).
    validate : bool
        Validate the modelDescription against the FMI schema (fmpy).
    name : str, optional
        Label used in messages and instance names (default: the file name).

    Ports
    -----
    One input port per ``Real``/``Float64`` input and one output port per
    ``Real``/``Float64`` output of the FMU, named after the variable (see
    :attr:`variables`; shape () for scalars, the array shape for FMI 3
    arrays and grouped scalars). Outputs feed through only with
    ``feedthrough=True`` and only from the inputs their ModelStructure
    lists. Variables of other types are not ports (:attr:`ignored`).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        params: Mapping[str, Any] | None = None,
        sample_period: float | None = None,
        feedthrough: bool = False,
        group_vectors: bool = True,
        calls: str = "direct",
        validate: bool = True,
        name: str | None = None,
    ) -> None:
        super().__init__()
        if calls not in ("direct", "fmpy"):
            raise ParameterError(f"FMU: calls must be 'direct' or 'fmpy', got {calls!r}")
        if not isinstance(feedthrough, bool):
            raise ParameterError(f"FMU: feedthrough must be True or False, got {feedthrough!r}")
        self.path = Path(path)
        self.label = name or self.path.name
        self.calls = calls
        self.feedthrough = feedthrough
        self._live: weakref.WeakSet[_Run] = weakref.WeakSet()
        #: block-side name -> FMUVariable, for inputs, outputs and parameters
        self.variables: dict[str, FMUVariable] = {}
        #: FMI variables that are not ports or parameters: (name, reason)
        self.ignored: list[tuple[str, str]] = []
        self._unpacked = self._open(validate)
        try:
            self._read_variables(group_vectors)
            if sample_period is None and self.default_step is not None:
                sample_period = self.default_step
            self.sample_period = sample_period
            for key, value in (params or {}).items():
                self._set_initial(key, value)
        except BaseException:
            self._unpacked.cleanup()
            raise

    # -- loading -------------------------------------------------------------------
    def _open(self, validate: bool) -> _Unpacked:
        import fmpy
        from fmpy import read_model_description

        path = self.path
        if not path.is_file():
            raise FMUError(f"FMU {str(path)!r}: no such file")
        if not zipfile.is_zipfile(path):
            raise FMUError(f"FMU {str(path)!r}: not a zip archive (an FMU is a zip file with a modelDescription.xml)")
        try:
            with zipfile.ZipFile(path) as zf:
                _check_members(path, zf)
                names = set(zf.namelist())
                if "modelDescription.xml" not in names:
                    raise FMUError(f"FMU {str(path)!r}: the archive has no modelDescription.xml at its root")
                unpacked = _Unpacked(path, zf)
        except zipfile.BadZipFile as exc:
            raise FMUError(f"FMU {str(path)!r}: damaged zip archive: {exc}") from None
        try:
            try:
                md = read_model_description(unpacked.dir, validate=validate)
            except Exception as exc:
                raise FMUError(f"FMU {str(path)!r}: invalid modelDescription.xml: {exc}") from None
            self.md = md
            version = str(md.fmiVersion)
            if version == "2.0":
                self.fmi_version = 2
            elif version.startswith("3."):
                self.fmi_version = 3
            else:
                raise FMUError(f"FMU {str(path)!r}: FMI version {version} is not supported (FMI 2.0 and 3.0 are)")
            if md.coSimulation is None:
                kinds = [
                    k
                    for k, a in (
                        ("model exchange", md.modelExchange),
                        ("scheduled execution", getattr(md, "scheduledExecution", None)),
                    )
                    if a
                ]
                raise FMUError(
                    f"FMU {str(path)!r} offers only {' and '.join(kinds) or 'no interface'}, no co-simulation "
                    "interface: sb.FMU imports co-simulation FMUs only (export it for co-simulation, or wrap it "
                    "with a solver, e.g. fmpy.simulate_fmu)"
                )
            cs = md.coSimulation
            self.model_identifier = cs.modelIdentifier
            plat = fmpy.platform if self.fmi_version == 2 else fmpy.platform_tuple
            lib = Path(unpacked.dir, "binaries", plat, cs.modelIdentifier + fmpy.sharedLibraryExtension)
            if not lib.is_file():
                bdir = Path(unpacked.dir, "binaries")
                have = sorted(p.name for p in bdir.iterdir() if p.is_dir()) if bdir.is_dir() else []
                raise FMUError(
                    f"FMU {str(path)!r} has no binary for this platform: expected "
                    f"binaries/{plat}/{lib.name}; platforms in the archive: {have or 'none'}"
                    + (" (it ships sources: try `fmpy compile`)" if Path(unpacked.dir, "sources").is_dir() else "")
                )
            self.library = lib
            self.guid = md.guid
            self.can_get_set_state = bool(cs.canGetAndSetFMUstate)
            self.once_per_process = bool(cs.canBeInstantiatedOnlyOncePerProcess)
            de = md.defaultExperiment
            self.default_step = float(de.stepSize) if de is not None and de.stepSize is not None else None
            fixed = getattr(cs, "fixedInternalStepSize", None)
            self.fixed_internal_step = float(fixed) if fixed is not None and self.fmi_version == 3 else None
        except BaseException:
            unpacked.cleanup()
            raise
        return unpacked

    def _read_variables(self, group_vectors: bool) -> None:
        md = self.md
        by_kind: dict[str, list[tuple[Any, tuple[int, ...]]]] = {"input": [], "output": [], "parameter": []}
        for v in md.modelVariables:
            c = v.causality
            if c not in by_kind:
                continue
            if c == "parameter" and v.variability not in ("fixed", "tunable"):
                self.ignored.append((v.name, f"parameter of variability {v.variability!r}"))
                continue
            ok_types = ("Real", "Float64") if c != "parameter" else (*_FLOAT_TYPES, *_INT_TYPES, "Boolean")
            if v.type not in ok_types:
                self.ignored.append((v.name, f"{c} of type {v.type} (not supported)"))
                continue
            shape = _var_shape(v)
            if shape is None:
                self.ignored.append((v.name, "array with a dimension without a start value"))
                continue
            by_kind[c].append((v, shape))
        # ModelStructure: output variable -> the variables it depends on (None: on every known)
        deps = {id(u.variable): u.dependencies for u in md.outputs or []}
        vr_port: dict[int, str] = {}  # id(fmpy input variable) -> input port name
        for kind in ("input", "output", "parameter"):  # inputs first: outputs' feedthrough names them
            taken: set[str] = set()
            for fmi_name, vs, shape in _group(by_kind[kind], group_vectors):
                name = _unique(port_name(fmi_name), taken)
                v0 = vs[0]
                if len(vs) > 1:
                    parts = [_parse_start(v, (), v.type) for v in vs]
                    start = None if any(x is None for x in parts) else np.array([float(x) for x in parts])  # type: ignore[arg-type]
                    start = None if start is None else start.reshape(shape)
                else:
                    start = _parse_start(v0, shape, v0.type)
                var = FMUVariable(
                    name=name,
                    kind=kind,
                    fmi_name=fmi_name,
                    type=v0.type,
                    shape=shape,
                    elements=tuple(v.name for v in vs),
                    value_references=tuple(int(v.valueReference) for v in vs),
                    start=start,
                    variability=v0.variability or "",
                    description=v0.description or "",
                    unit=getattr(v0, "unit", None) or "",
                )
                self.variables[f"{kind}:{name}"] = var
                desc = var.description or f"FMU {kind} {fmi_name}"
                if kind == "input":
                    self.declare_input(name, shape, description=desc)
                    vr_port.update((id(v), name) for v in vs)
                elif kind == "output":
                    ft: tuple[str, ...] = ()
                    if self.feedthrough:
                        names: set[str] = set()
                        for v in vs:
                            dl = deps.get(id(v))
                            if dl is None:
                                names.update(self._inputs)
                            else:
                                names.update(vr_port[id(d)] for d in dl if id(d) in vr_port)
                        ft = tuple(n for n in self._inputs if n in names)
                    self.declare_output(name, shape, description=desc, feedthrough=ft)
                else:
                    default = start if start is not None else np.zeros(shape)
                    self.declare_parameter(
                        name,
                        default if shape else float(default),
                        check=_param_check(shape, v0.type),
                        doc=f"FMU parameter {fmi_name}",
                        tunable=False,
                    )
        self.declare_state(1)  # the step counter (see _Run.resync)

    def _validate_param(self, param: Any, value: Any, where: str) -> None:
        super()._validate_param(param, value, where)
        var = self.variables.get(f"parameter:{param.name}")
        if var is not None and not isinstance(value, Batch):  # without a batch axis the shape is exact
            shape = np.shape(value)
            if shape not in ((), var.shape):
                raise ParameterError(
                    f"FMU {self.label!r}: parameter {param.name!r} ({var.fmi_name}) must be a scalar or have shape "
                    f"{var.shape}, got shape {shape}"
                )

    def _variable(self, kind: str, name: str) -> FMUVariable:
        return self.variables[f"{kind}:{name}"]

    @property
    def parameter_names(self) -> dict[str, str]:
        """Block parameter name -> FMI name."""
        return {v.name: v.fmi_name for v in self.variables.values() if v.kind == "parameter"}

    def _set_initial(self, key: str, value: Any) -> None:
        """``params=`` at construction: by block name, FMI name or FMI element name."""
        params = [v for v in self.variables.values() if v.kind == "parameter"]
        for v in params:
            if key in (v.name, v.fmi_name) or (len(v.elements) == 1 and key == v.elements[0]):
                self.set_param(v.name, value)
                return
        for v in params:
            if key in v.elements:
                arr = np.array(self.get_param(v.name), dtype=float).reshape(v.shape)
                arr.flat[v.elements.index(key)] = float(value)
                self.set_param(v.name, arr)
                return
        known = [v.name for v in params] + [v.fmi_name for v in params]
        raise ParameterError(f"FMU {self.label!r} has no parameter {key!r}." + suggest(key, known))

    def table(self) -> list[tuple[str, str, str, tuple[int, ...]]]:
        """The name table: (kind, block name, FMI name(s), shape) per port and parameter."""
        rows = []
        for v in self.variables.values():
            fmi = v.fmi_name if len(v.elements) == 1 else f"{v.elements[0]} .. {v.elements[-1]}"
            rows.append((v.kind, v.name, fmi, v.shape))
        return rows

    def __repr__(self) -> str:
        return (
            f"FMU({self.label!r}, FMI {self.fmi_version}, inputs={list(self._inputs)}, "
            f"outputs={list(self._outputs)}, parameters={list(self._params)})"
        )

    # -- lifetime --------------------------------------------------------------------
    def close(self) -> None:
        """Free every live instance of this block and remove the extraction folder.

        Contexts created before stay valid objects, but running them raises
        :class:`FMUError`; creating a new one does too.
        """
        for run in list(self._live):
            run.free()
        self._unpacked.cleanup()

    def __enter__(self) -> FMU:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def extraction_dir(self) -> str | None:
        """The private folder the FMU was extracted to (None once removed)."""
        return self._unpacked.dir if self._unpacked.alive else None

    # -- the block API -------------------------------------------------------------
    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        if not self._unpacked.alive:
            raise FMUError(f"FMU {self.label!r} was closed")
        values: dict[str, np.ndarray] = {}
        batched = False
        for name in self._params:
            var = self._variable("parameter", name)
            arr = np.asarray(getattr(p, name), dtype=float)
            rows = arr.shape[0]
            if arr.ndim == 1 and var.shape:  # a scalar for an array parameter
                arr = arr.reshape(rows, *(1,) * len(var.shape))
            try:
                arr = np.broadcast_to(arr, (rows, *var.shape)).copy()
            except ValueError:
                raise ParameterError(
                    f"parameter {name!r} of shape {arr.shape[1:]} does not fit the FMU variable "
                    f"{var.fmi_name!r} of shape {var.shape}"
                ) from None
            values[name] = arr
            batched = batched or p.is_batched(name)
        B = n_batch if n_batch > 1 and (self._inputs or batched) else 1
        if B > 1 and self.once_per_process:
            raise BatchSizeError(
                f"FMU {self.label!r} declares canBeInstantiatedOnlyOncePerProcess: a batched run needs one "
                f"instance per member ({B}); run the members one after another"
            )
        if self.once_per_process and len(self._live):
            raise FMUError(
                f"FMU {self.label!r} declares canBeInstantiatedOnlyOncePerProcess and another context still "
                "holds an instance: drop that context (or call .close()) first"
            )
        if self.fixed_internal_step is not None:
            n = dt / self.fixed_internal_step
            if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
                raise SampleTimeError(
                    f"FMU {self.label!r}: communication step {dt!r} s is not a multiple of the FMU's "
                    f"fixedInternalStepSize {self.fixed_internal_step!r} s (set sample_period=)"
                )
        run = _Run(self, p.path, B, n_batch, dt, values)
        self._live.add(run)
        return run

    def initial_state(self, c: Any, n_batch: int) -> np.ndarray:
        return np.zeros((1, 1))

    def output(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        if self.feedthrough:
            return c.output_now(t, x, u)
        if x is not c.x_last:
            c.resync(x)
        return c.y

    def update(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...], c: Any) -> np.ndarray:
        return c.step(t, x, u)

    # -- snapshots ---------------------------------------------------------------------
    @staticmethod
    def snapshot(ctx: Context) -> FMUSnapshot:
        """Snapshot a context including the internal state of every FMU instance in it.

        Raises :class:`FMUError` when an FMU in the context cannot get and
        set its state (``canGetAndSetFMUstate`` false).
        """
        runs = [c for c in ctx.consts if isinstance(c, _Run)]
        for r in runs:
            if not r.block.can_get_set_state:
                raise FMUError(
                    f"FMU {r.block.label!r} (block {r.path!r}) does not support getting and setting its state "
                    "(canGetAndSetFMUstate is false): a context holding it cannot be snapshotted"
                )
        return FMUSnapshot(ctx.snapshot(), [r.get_state() for r in runs])

    @staticmethod
    def restore(ctx: Context, snap: FMUSnapshot) -> None:
        """Restore a context and its FMU instances from :meth:`snapshot` (same context only)."""
        runs = [c for c in ctx.consts if isinstance(c, _Run)]
        if [s.run for s in snap.states] != runs:
            raise FMUError("FMU.restore: the snapshot was taken from another context (FMU instances differ)")
        for s in snap.states:
            s.run.set_state(s)
        ctx.restore(snap.context)

    @staticmethod
    def instances(ctx: Context) -> dict[str, Any]:
        """The FMU runs of a context by block path (``run.components``: the FMI instance pointers, one per member)."""
        return {c.path: c for c in ctx.consts if isinstance(c, _Run)}


# -- one run: the FMI instances of one context ------------------------------------------
@dataclass
class _RunState:
    run: _Run
    count: int
    y: tuple[np.ndarray, ...]
    states: list[Any]


class FMUSnapshot:
    """A context snapshot plus the FMU states of its FMU blocks (from :meth:`FMU.snapshot`)."""

    def __init__(self, context: Context, states: list[_RunState]) -> None:
        self.context = context
        self.states = states
        self._finalizer = weakref.finalize(self, _free_states, states)

    def free(self) -> None:
        """Release the FMU states now (otherwise when the snapshot is garbage-collected)."""
        self._finalizer()


def _free_states(states: list[_RunState]) -> None:
    for s in states:
        s.run.free_states(s.states)


def _fmpy_call_error(exc: Exception) -> tuple[str, int]:
    return getattr(exc, "function", "?"), int(getattr(exc, "status", 3))


class _Run:
    """The FMI instances (one per batch member) of one context, with preallocated call arguments."""

    def __init__(self, block: FMU, path: str, B: int, N: int, h: float, values: dict[str, np.ndarray]) -> None:
        self.block = block
        self.path = path
        self.label = f"FMU {block.label!r} (block {path!r})"
        self.v3 = block.fmi_version == 3
        self.B, self.N, self.h = B, N, h
        self.count = 0
        self.inputs_at: float | None = None
        self.log: collections.deque[str] = collections.deque(maxlen=30)
        self.unpacked = block._unpacked  # keep the folder while the instances live
        self.x_last: np.ndarray | None = None
        self.xbufs = (np.zeros((N, 1)), np.zeros((N, 1)))
        self._res: dict[str, Any] = {"lib": None, "comps": [], "ok": [], "keep": []}
        self._finalizer = weakref.finalize(self, _free_run, self._res)
        try:
            self._load()
            self._instantiate(values)
            self._prepare_calls()
            if not block.feedthrough:
                self._get_all(0.0, "after initialisation")
                self.y = self._split()
            else:
                self.y = ()
        except BaseException:
            self.free()
            raise

    # -- setting up --------------------------------------------------------------------
    def _load(self) -> None:
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        b = self.block
        cls = FMU3Slave if self.v3 else FMU2Slave
        try:
            self._res["lib"] = cls(
                guid=b.guid, unzipDirectory=b._unpacked.dir, modelIdentifier=b.model_identifier, instanceName=self.path
            )
        except Exception as exc:
            raise FMUError(f"{self.label}: cannot load {b.library.name}: {exc}") from None
        self.lib = self._res["lib"]

    def _messages(self) -> str:
        msgs = [m for m in self.log if not m.startswith("[OK]")][-5:]
        return (" FMU log: " + " | ".join(msgs)) if msgs else " (the FMU logged nothing)"

    def _instantiate(self, values: dict[str, np.ndarray]) -> None:
        from fmpy.fmi1 import FMICallException

        lib, b = self.lib, self.block
        keep = self._res["keep"]
        ud = b._unpacked.dir
        if self.v3:
            from fmpy.fmi3 import fmi3IntermediateUpdateCallback, fmi3LogMessageCallback, fmi3ValueReference

            cb = fmi3LogMessageCallback(_logger3(self.log))
            iu = fmi3IntermediateUpdateCallback()
            req = (fmi3ValueReference * 0)()
            keep += [cb, iu, req]
            resource = (os.path.join(ud, "resources") + os.path.sep).encode()
        else:
            from fmpy import calloc, free
            from fmpy.fmi2 import (
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )
            from fmpy.logging import addLoggerProxy

            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(_logger2(self.log))
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(ctypes.byref(callbacks))
            keep.append(callbacks)
            resource = Path(ud, "resources").as_uri().encode()
        params = [(b._variable("parameter", n), v) for n, v in values.items()]
        for m in range(self.B):
            name = (self.path if self.B == 1 else f"{self.path}#{m}").encode()
            call = "fmi3InstantiateCoSimulation" if self.v3 else "fmi2Instantiate"
            try:
                if self.v3:
                    comp = lib.fmi3InstantiateCoSimulation(
                        name, b.guid.encode(), resource, False, False, False, False, req, 0, None, cb, iu
                    )
                else:
                    comp = lib.fmi2Instantiate(name, 1, b.guid.encode(), resource, ctypes.byref(callbacks), 0, 0)
            except FMICallException as exc:
                comp = None
                self.log.append(str(exc))
            if not comp:
                raise FMUError(f"{self.label}: {call} failed." + self._messages())
            self._res["comps"].append(comp)
            self._res["ok"].append(False)
            comp_p = ctypes.c_void_p(comp)
            call = "?"
            try:
                if not self.v3:
                    call = "fmi2SetupExperiment"
                    lib.fmi2SetupExperiment(comp_p, 0, 0.0, 0.0, 0, 0.0)
                for var, arr in params:
                    row = arr[m if arr.shape[0] > 1 else 0]
                    if var.start is not None and arr.shape[0] == 1 and np.array_equal(row, var.start):
                        continue  # unchanged: leave the FMU's own start value
                    call = self._set_param(comp_p, var, row)
                if self.v3:
                    call = "fmi3EnterInitializationMode"
                    lib.fmi3EnterInitializationMode(comp_p, False, 0.0, 0.0, False, 0.0)
                    call = "fmi3ExitInitializationMode"
                    lib.fmi3ExitInitializationMode(comp_p)
                else:
                    call = "fmi2EnterInitializationMode"
                    lib.fmi2EnterInitializationMode(comp_p)
                    call = "fmi2ExitInitializationMode"
                    lib.fmi2ExitInitializationMode(comp_p)
            except FMICallException as exc:
                fn, st = _fmpy_call_error(exc)
                raise FMUError(
                    f"{self.label}: {fn} returned {_STATUS.get(st, st)} while initialising." + self._messages()
                ) from None
            self._res["ok"][-1] = True

    def _set_param(self, comp: ctypes.c_void_p, var: FMUVariable, row: np.ndarray) -> str:
        lib = self.lib
        n = len(var.value_references)
        vr = (ctypes.c_uint * n)(*var.value_references)
        flat = np.asarray(row, dtype=float).ravel()
        typ = var.type
        if self.v3:
            ctype = {
                "Float64": ctypes.c_double,
                "Float32": ctypes.c_float,
                "Int8": ctypes.c_int8,
                "UInt8": ctypes.c_uint8,
                "Int16": ctypes.c_int16,
                "UInt16": ctypes.c_uint16,
                "Int32": ctypes.c_int32,
                "UInt32": ctypes.c_uint32,
                "Int64": ctypes.c_int64,
                "UInt64": ctypes.c_uint64,
                "Enumeration": ctypes.c_int64,
                "Boolean": ctypes.c_bool,
            }[typ]
            fn = "fmi3Set" + ("Int64" if typ == "Enumeration" else typ)
            conv = float if ctype in (ctypes.c_double, ctypes.c_float) else (bool if typ == "Boolean" else int)
            vals = (ctype * flat.size)(*[conv(x) for x in flat])  # type: ignore[operator]
            getattr(lib, fn)(comp, vr, n, vals, flat.size)
        else:
            if typ == "Real":
                fn, vals = "fmi2SetReal", (ctypes.c_double * n)(*flat)
            elif typ == "Boolean":
                fn, vals = "fmi2SetBoolean", (ctypes.c_int * n)(*[int(bool(x)) for x in flat])
            else:
                fn, vals = "fmi2SetInteger", (ctypes.c_int * n)(*[int(x) for x in flat])
            getattr(lib, fn)(comp, vr, n, vals)
        return fn

    def _prepare_calls(self) -> None:
        """Preallocate every argument of the per-step calls (value references, buffers, pointers)."""
        b, lib, B = self.block, self.lib, self.B
        ins = [b._variable("input", n) for n in b._inputs]
        outs = [b._variable("output", n) for n in b._outputs]

        def layout(vs: list[FMUVariable]) -> tuple[list[int], int, list[tuple[int, int, tuple[int, ...]]]]:
            vrs: list[int] = []
            sl, a = [], 0
            for v in vs:
                vrs.extend(v.value_references)
                sl.append((a, a + v.size, v.shape))
                a += v.size
            return vrs, a, sl

        vr_in, n_in, self.in_slices = layout(ins)
        vr_out, n_out, self.out_slices = layout(outs)
        self.n_in, self.n_out = n_in, n_out
        self.vin_c = (ctypes.c_double * max(1, B * n_in))()
        self.vout_c = (ctypes.c_double * max(1, B * n_out))()
        self.vin = np.ctypeslib.as_array(self.vin_c)[: B * n_in].reshape(B, n_in)
        self.vout = np.ctypeslib.as_array(self.vout_c)[: B * n_out].reshape(B, n_out)
        vr_in_c = (ctypes.c_uint * max(1, len(vr_in)))(*vr_in)
        vr_out_c = (ctypes.c_uint * max(1, len(vr_out)))(*vr_out)
        dp = ctypes.POINTER(ctypes.c_double)
        self.tc = ctypes.c_double(0.0)
        self.hc = ctypes.c_double(self.h)
        size = ctypes.c_size_t
        # noSetFMUStatePriorToCurrentPoint: False when snapshots may rewind the FMU
        no_rewind = not b.can_get_set_state
        if self.v3:
            self.flags = [ctypes.c_bool() for _ in range(3)]
            self.last_time = ctypes.c_double()
            fl = ctypes.c_bool(no_rewind)
            extra = tuple(ctypes.pointer(f) for f in self.flags) + (ctypes.pointer(self.last_time),)
        else:
            fl = ctypes.c_int(int(no_rewind))  # type: ignore[assignment]
            extra = ()
        self.members: list[tuple[Any, Any, Any]] = []
        for m, comp in enumerate(self._res["comps"]):
            cp = ctypes.c_void_p(comp)
            pin = ctypes.cast(ctypes.addressof(self.vin_c) + 8 * m * n_in, dp)
            pout = ctypes.cast(ctypes.addressof(self.vout_c) + 8 * m * n_out, dp)
            if self.v3:
                sa: Any = (cp, vr_in_c, size(len(vr_in)), pin, size(n_in)) if n_in else None
                ga: Any = (cp, vr_out_c, size(len(vr_out)), pout, size(n_out)) if n_out else None
            else:
                sa = (cp, vr_in_c, size(len(vr_in)), pin) if n_in else None
                ga = (cp, vr_out_c, size(len(vr_out)), pout) if n_out else None
            da = (cp, self.tc, self.hc, fl, *extra)
            self.members.append((sa, da, ga))
        self._keep_args = (vr_in_c, vr_out_c)
        names = (
            ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64")
            if self.v3
            else ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
        )
        self.call_names = names
        if b.calls == "fmpy":
            self.SET, self.STEP, self.GET = (getattr(lib, n) for n in names)
        else:
            proto = ctypes.CFUNCTYPE(ctypes.c_int)
            self.SET, self.STEP, self.GET = (
                proto(ctypes.cast(getattr(lib.dll, n), ctypes.c_void_p).value or 0) for n in names
            )
        # the output split: one copy of the buffer, then views into that copy
        parts = []
        for a, e, shape in self.out_slices:
            if shape == ():
                parts.append(f"yb[:, {a}]")
            elif len(shape) == 1:
                parts.append(f"yb[:, {a}:{e}]")
            else:
                parts.append(f"yb[:, {a}:{e}].reshape({B}, {', '.join(map(str, shape))})")
        self._split_fn = eval("lambda yb: (" + "".join(p + ", " for p in parts) + ")")  # noqa: S307
        loads = []
        for j, (a, e, shape) in enumerate(self.in_slices):
            if shape == ():
                loads.append(f"    v[:, {a}] = u[{j}]")
            else:
                loads.append(f"    v[:, {a}:{e}] = u[{j}].reshape(u[{j}].shape[0], {e - a})")
        env: dict[str, Any] = {}
        exec("def load(u, v):\n" + ("\n".join(loads) or "    pass") + "\n", env)  # noqa: S102
        self._load_fn = env["load"]
        if B == 1 and not b.feedthrough:
            self.step = self._fast_step()  # type: ignore[method-assign]

    def _fast_step(self) -> Any:
        """:meth:`step` for one instance without feedthrough, with everything bound to locals."""
        SET, STEP, GET = self.SET, self.STEP, self.GET
        sa, da, ga = self.members[0]
        load, vin, vout, split, tc = self._load_fn, self.vin, self.vout, self._split_fn, self.tc
        xbufs, term = self.xbufs, (self.flags[1] if self.v3 else None)
        set_name, step_name, get_name = self.call_names
        run = self

        def step(t: float, x: np.ndarray, u: tuple[np.ndarray, ...]) -> np.ndarray:
            if x is not run.x_last:
                run.resync(x)
            tc.value = t
            try:
                if sa is not None:
                    load(u, vin)
                    st = SET(*sa)
                    if st > 1:
                        run._fail(set_name, st, t, 0)
                st = STEP(*da)
                if st > 1:
                    run._fail(step_name, st, t, 0)
                if term is not None and term.value:
                    run._fail(step_name, 0, t, 0, "the FMU asked to terminate the simulation")
                if ga is not None:
                    st = GET(*ga)
                    if st > 1:
                        run._fail(get_name, st, t, 0)
            except FMUSimulationError:
                raise
            except Exception as exc:  # fmpy's FMICallException (calls="fmpy")
                run._fail(*_fmpy_call_error(exc), t, 0)
            run.y = split(vout.copy())
            n = run.count + 1
            run.count = n
            xn = xbufs[n & 1]
            xn.fill(n)
            run.x_last = xn
            return xn

        return step

    @property
    def components(self) -> list[int]:
        """The FMI instance pointers (``fmi2Component`` / ``fmi3Instance``), one per batch member."""
        return list(self._res["comps"])

    # -- per step --------------------------------------------------------------------
    def _split(self) -> tuple[np.ndarray, ...]:
        return self._split_fn(self.vout.copy())

    def resync(self, x: np.ndarray) -> None:
        """Called when the state array is not the one returned last: check the step counter."""
        if not self._res["comps"]:
            raise FMUError(f"{self.label}: the FMU instances were freed (the block was closed)")
        c = float(x[0, 0])
        if c != self.count:
            raise FMUSimulationError(
                f"{self.label}: the context is at FMU step {c:.0f} but the FMU instance is at step "
                f"{self.count}: the context was restored with Context.restore (which cannot rewind an FMU) "
                "or two contexts share one FMU run. Use sb.FMU.snapshot(ctx) / sb.FMU.restore(ctx, snap)."
            )
        self.x_last = x

    def _fail(self, call: str, status: int, t: float, m: int, what: str = "") -> None:
        member = f" (batch member {m})" if self.B > 1 else ""
        args = f"t = {t!r} s, h = {self.h!r} s" if "DoStep" in call else f"t = {t!r} s"
        self._res["ok"][m] = False
        outcome = f"returned {_STATUS.get(status, status)}" if status > 1 else "failed"
        raise FMUSimulationError(
            f"{self.label}{member}: {call} {outcome} at {args}"
            + (f" ({what})" if what else "")
            + "."
            + self._messages()
        )

    def _set_all(self, u: tuple[np.ndarray, ...], t: float) -> None:
        self._load_fn(u, self.vin)
        SET = self.SET
        m = 0
        try:
            for m, (sa, _, _) in enumerate(self.members):
                if sa is not None:
                    st = SET(*sa)
                    if st > 1:
                        self._fail(self.call_names[0], st, t, m)
        except FMUSimulationError:
            raise
        except Exception as exc:  # fmpy's FMICallException (calls="fmpy")
            self._fail(*_fmpy_call_error(exc), t, m)

    def _get_all(self, t: float, what: str = "") -> None:
        GET = self.GET
        m = 0
        try:
            for m, (_, _, ga) in enumerate(self.members):
                if ga is not None:
                    st = GET(*ga)
                    if st > 1:
                        self._fail(self.call_names[2], st, t, m, what)
        except FMUSimulationError:
            raise
        except Exception as exc:
            self._fail(*_fmpy_call_error(exc), t, m, what)

    def step(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...]) -> np.ndarray:
        """update(): set the inputs of t, doStep(t, h), read the outputs of t + h."""
        if x is not self.x_last:
            self.resync(x)
        ft = self.block.feedthrough
        need_set = not ft or self.inputs_at != t
        if need_set:
            self._load_fn(u, self.vin)
        self.tc.value = t
        SET, STEP, GET = self.SET, self.STEP, self.GET
        m = 0
        try:
            for m, (sa, da, ga) in enumerate(self.members):
                if sa is not None and need_set:
                    st = SET(*sa)
                    if st > 1:
                        self._fail(self.call_names[0], st, t, m)
                st = STEP(*da)
                if st > 1:
                    self._fail(self.call_names[1], st, t, m)
                if self.v3 and self.flags[1].value:
                    self._fail("fmi3DoStep", 0, t, m, "the FMU asked to terminate the simulation")
                if ga is not None and not ft:
                    st = GET(*ga)
                    if st > 1:
                        self._fail(self.call_names[2], st, t, m)
        except FMUSimulationError:
            raise
        except Exception as exc:
            self._fail(*_fmpy_call_error(exc), t, m)
        self.inputs_at = None
        if not ft:
            self.y = self._split_fn(self.vout.copy())
        self.count += 1
        xn = self.xbufs[self.count & 1]
        xn.fill(self.count)
        self.x_last = xn
        return xn

    def output_now(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        """output() with feedthrough: set the inputs of t, read the outputs of t."""
        if x is not self.x_last:
            self.resync(x)
        self._set_all(u, t)
        self.inputs_at = t
        self._get_all(t)
        return self._split_fn(self.vout.copy())

    # -- state --------------------------------------------------------------------------
    def get_state(self) -> _RunState:
        from fmpy.fmi1 import FMICallException

        if not self._res["comps"]:
            raise FMUError(f"{self.label}: the FMU instances were freed (the block was closed)")
        fn = "fmi3GetFMUState" if self.v3 else "fmi2GetFMUstate"
        states = []
        try:
            for comp in self._res["comps"]:
                s = ctypes.c_void_p()
                getattr(self.lib, fn)(ctypes.c_void_p(comp), ctypes.byref(s))
                states.append(s)
        except FMICallException as exc:
            self.free_states(states)
            raise FMUError(f"{self.label}: {fn} failed: {exc}." + self._messages()) from None
        return _RunState(self, self.count, self.y, states)

    def set_state(self, s: _RunState) -> None:
        from fmpy.fmi1 import FMICallException

        fn = "fmi3SetFMUState" if self.v3 else "fmi2SetFMUstate"
        if not self._res["comps"]:
            raise FMUError(f"{self.label}: the FMU instances were freed (the block was closed)")
        try:
            for comp, st in zip(self._res["comps"], s.states):
                getattr(self.lib, fn)(ctypes.c_void_p(comp), st)
        except FMICallException as exc:
            raise FMUError(f"{self.label}: {fn} failed: {exc}." + self._messages()) from None
        self.count = s.count
        self.y = s.y
        self.inputs_at = None
        self.x_last = None

    def free_states(self, states: list[Any]) -> None:
        if not self._res["comps"] or self._res["lib"] is None:
            return
        fn = "fmi3FreeFMUState" if self.v3 else "fmi2FreeFMUstate"
        for comp, st in zip(self._res["comps"], states):
            if st:
                try:
                    getattr(self.lib, fn)(ctypes.c_void_p(comp), ctypes.byref(st))
                except Exception:  # noqa: BLE001 - best effort while freeing
                    pass
        states.clear()

    def free(self) -> None:
        """Terminate and free the instances now (otherwise when the context is garbage-collected)."""
        self.x_last = None
        self._finalizer()
        self.block._live.discard(self)


def _logger2(log: collections.deque[str]) -> Any:
    """An fmi2 logger appending to ``log`` (a closure: the callbacks must not reference the run)."""

    def logger(env: Any, inst: Any, status: int, cat: Any, msg: Any) -> None:
        log.append(f"[{_STATUS.get(status, status)}] {_dec(inst)}: {_dec(msg)}")

    return logger


def _logger3(log: collections.deque[str]) -> Any:
    def logger(env: Any, status: int, cat: Any, msg: Any) -> None:
        log.append(f"[{_STATUS.get(status, status)}] {_dec(msg)}")

    return logger


def _dec(b: Any) -> str:
    if isinstance(b, bytes):
        return b.decode("utf-8", "replace")
    return "" if b is None else str(b)


def _free_run(res: dict[str, Any]) -> None:
    """Terminate and free every instance, then unload the library (a weakref.finalize callback)."""
    lib = res["lib"]
    comps, ok = res["comps"], res["ok"]
    if lib is not None:
        v3 = type(lib).__name__.startswith("FMU3")
        for comp, good in zip(comps, ok):
            try:
                if good:
                    (lib.fmi3Terminate if v3 else lib.fmi2Terminate)(ctypes.c_void_p(comp))
            except Exception:  # noqa: BLE001 - an FMU in error state may refuse; free it anyway
                pass
            try:
                (lib.fmi3FreeInstance if v3 else lib.fmi2FreeInstance)(ctypes.c_void_p(comp))
            except Exception:  # noqa: BLE001
                pass
        try:
            lib.freeLibrary()
        except Exception:  # noqa: BLE001
            pass
    comps.clear()
    ok.clear()
    res["lib"] = None
    res["keep"] = []
