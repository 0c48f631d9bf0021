"""The variables of a python-route FMU: what the FMU exposes of a diagram and what each is bound to.

:func:`interface` lists them in value-reference order (time, value
reference 0, is not in the list); the export writes the modelDescription
from the same list as the slave reads and writes by, so names, types and
value references agree. Shipped in the FMU with the slave
(:mod:`shad_fmi.python_slave`); needs only ``shad_blocks`` and numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shad_blocks.cgen import K_FIXED, K_INPUT, K_OUTPUT, K_TUNABLE, Variable, feedthrough_inputs
from shad_blocks.core.block import Batch
from shad_blocks.core.compile import CompiledDiagram

#: a numeric parameter with more elements (a lookup table, a waypoint list) stays embedded
MAX_PARAMETER_ELEMENTS = 64


@dataclass(frozen=True)
class Binding:
    """What an FMU variable reads or writes in the run: an input, a signal or a parameter.

    Attributes
    ----------
    kind : int
        ``K_INPUT`` (an exported input), ``K_OUTPUT`` (an exported output),
        ``K_TUNABLE`` or ``K_FIXED`` (a tunable or fixed parameter), the
        constants of :mod:`shad_blocks.cgen.interface` (re-exported by :mod:`shad_blocks.cgen.model`).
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
    of :func:`exposed_parameters` (start: their resolved value), each with
    its unit and, for parameters, the ``kind`` its block declares
    (``"int"``, ``"uint"``, ``"bool"``: FMI 2 ``Integer`` / ``Boolean``, FMI 3
    ``Int32`` / ``UInt64`` / ``Boolean``, as on the native route).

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
        doc = port.description or f"exported input {name}"
        var = Variable(name, "input", "discrete", K_INPUT, 0, port.shape, np.zeros(port.shape), port.unit, doc)
        out.append((var, Binding(K_INPUT, name)))
    for name, (leaf, pname) in cd.flat.ext_outputs.items():
        j = cd.sig_index[(leaf, pname)]
        oport = cd.diagram.outputs[name]
        deps = tuple(n for n in cd.ext_sig if n in ft[j])
        doc = oport.description or f"exported output {name} ({leaf}.{pname})"
        var = Variable(name, "output", "discrete", K_OUTPUT, 0, oport.shape, None, oport.unit, doc, deps)
        out.append((var, Binding(K_OUTPUT, name, j)))
    for path, pname, value in exposed_parameters(cd, resolved):
        block = cd.leaves[path]
        spec = block.params[pname]
        kind = K_TUNABLE if spec.tunable else K_FIXED
        arr = np.asarray(value, dtype=float)
        key = f"{path}.{pname}"
        doc = spec.doc or f"parameter {pname} of block {path} ({type(block).__name__})"
        variability = "tunable" if spec.tunable else "fixed"
        var = Variable(key, "parameter", variability, kind, 0, arr.shape, arr.copy(), spec.unit, doc, dtype=spec.kind)
        out.append((var, Binding(kind, key)))
    names = [v.name for v, _ in out]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"diagram {cd.diagram.name!r}: FMU variable names clash: {clash}; rename the ports")
    return out


def typed_value(original: Any, values: np.ndarray) -> Any:
    """FMI values back into the parameter's own type (bool, int, float or an array of its shape).

    Parameters
    ----------
    original : object
        The parameter's value as the diagram has it (its type is kept).
    values : numpy.ndarray
        The FMU's values of the parameter (doubles, in its shape).

    Returns
    -------
    object
        ``values`` as a bool, an int, a float or an array.
    """
    if isinstance(original, (bool, np.bool_)):
        return bool(values.reshape(())) if values.size == 1 else values.astype(bool)
    if values.shape == ():
        v = float(values)
        if isinstance(original, (int, np.integer)) and v.is_integer():
            return int(v)
        return v
    return values.copy()
