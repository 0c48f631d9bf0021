"""The graph part of compilation: signals, drivers, sample periods, the feedthrough sort, loops.

:func:`build_schedule` turns a flattened :class:`~shad_blocks.core.diagram.Diagram`
into the data every executor runs from: one :class:`Signal` per leaf output
and exported input, one :class:`Entry` per scheduled (non-source) leaf in
feedthrough order, the chunk tables (sources and exported inputs) and the
blocks that can be evaluated over a chunk at once. Nothing here depends on
parameter values: one schedule serves every run of a structure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .block import Block, is_integer_multiple, shape_str
from .diagram import Diagram, Endpoint, FlatDiagram
from .errors import AlgebraicLoopError, DiagramError, SampleTimeError, WiringError


@dataclass
class Entry:
    """One scheduled (non-source) leaf block.

    Attributes
    ----------
    index : int
        Its position in the schedule (and in ``Context.states`` / ``Context.consts``).
    path : str
        Leaf path in the flattened diagram.
    block : Block
        The block.
    in_idx : tuple of int
        Signal index driving each input port, in port order.
    out_idx : tuple of int
        Signal index of each output port, in port order.
    period : int
        Sample period in base steps.
    stateful : bool
        Whether it has discrete states.
    continuous : bool
        Whether it has continuous states.
    """

    index: int
    path: str
    block: Block
    in_idx: tuple[int, ...]
    out_idx: tuple[int, ...]
    period: int
    stateful: bool
    continuous: bool = False


@dataclass
class Signal:
    """One signal: a leaf output port or an exported input of the diagram.

    Attributes
    ----------
    name : str
        ``"leaf path.port"`` or the exported input's name.
    shape : tuple of int
        Shape without the batch axis.
    unit : str
        Unit (``""``: unchecked).
    """

    name: str
    shape: tuple[int, ...]
    unit: str


@dataclass
class Schedule:
    """The structure of a compiled diagram (see the module docstring).

    Attributes
    ----------
    name : str
        The diagram's name (for messages).
    dt : float
        Base step, s.
    flat : FlatDiagram
        The flattened diagram.
    leaves : dict
        Leaf path -> block.
    signals : list of Signal
        Every leaf output, then every exported input.
    sig_index : dict
        (leaf path, output port) -> signal index.
    ext_sig : dict
        Exported input name -> signal index.
    periods : dict
        Leaf path -> sample period in base steps.
    sources : list of str
        Source leaves (evaluated vectorised over chunks of ticks).
    entries : list of Entry
        The other leaves, in feedthrough order.
    tables : list of (str, int)
        Signals filled per chunk: (source path or ``"input:NAME"``, signal index).
    hoistable : list of Entry
        Stateless, time-invariant blocks fed only by tables (may be evaluated per chunk).
    single_output : dict
        Leaf path -> its signal name, for blocks with one output.
    aliases : dict
        Exported outputs and subsystem ports -> leaf signal names.
    """

    name: str
    dt: float
    flat: FlatDiagram
    leaves: dict[str, Block]
    signals: list[Signal]
    sig_index: dict[Endpoint, int]
    ext_sig: dict[str, int]
    periods: dict[str, int]
    sources: list[str]
    entries: list[Entry]
    tables: list[tuple[str, int]]
    hoistable: list[Entry]
    single_output: dict[str, str]
    aliases: dict[str, str]


def build_schedule(diagram: Diagram) -> Schedule:
    """Flatten, check the wiring and sample periods, sort by feedthrough (refusing algebraic loops).

    Parameters
    ----------
    diagram : Diagram
        A top-level diagram with ``dt`` set.

    Returns
    -------
    Schedule
        Its structure.
    """
    if diagram.dt is None:
        raise DiagramError(f"Diagram {diagram.name!r}: set dt (the base step) to simulate it")
    dt = float(diagram.dt)
    flat = diagram.flatten()
    for name in flat.ext_inputs:
        if name in flat.leaves:
            raise WiringError(f"Diagram {diagram.name!r}: exported input {name!r} has the name of a block; rename one")

    # signals: every leaf output, then every exported input
    signals: list[Signal] = []
    sig_index: dict[Endpoint, int] = {}
    for path, block in flat.leaves.items():
        for pname, port in block.outputs.items():
            sig_index[(path, pname)] = len(signals)
            signals.append(Signal(f"{path}.{pname}", port.shape, port.unit))
    ext_sig: dict[str, int] = {}
    for name, in_port in flat.ext_input_ports.items():
        ext_sig[name] = len(signals)
        signals.append(Signal(name, in_port.shape, in_port.unit))

    driver = _drivers(diagram.name, flat, signals, sig_index, ext_sig)
    periods = {path: _period(path, b, dt) for path, b in flat.leaves.items()}
    sources = [p for p, b in flat.leaves.items() if b.is_source]
    order = _sort(diagram.name, flat, signals, sig_index, sources, driver)
    entries = [
        Entry(
            index=i,
            path=path,
            block=flat.leaves[path],
            in_idx=tuple(driver[(path, p)] for p in flat.leaves[path].inputs),
            out_idx=tuple(sig_index[(path, p)] for p in flat.leaves[path].outputs),
            period=periods[path],
            stateful=flat.leaves[path].num_states > 0,
            continuous=flat.leaves[path].num_cstates > 0,
        )
        for i, path in enumerate(order)
    ]
    tables: list[tuple[str, int]] = []
    for path in sources:
        for pname in flat.leaves[path].outputs:
            tables.append((path, sig_index[(path, pname)]))
    for name, j in ext_sig.items():
        tables.append(("input:" + name, j))
    # stateless, time-invariant blocks fed only by tables can be evaluated over a whole chunk at once
    # (the time axis folded into the batch axis)
    table_sigs = {j for _, j in tables}
    hoistable: list[Entry] = []
    for e in entries:
        if (
            not e.stateful
            and not e.continuous
            and e.period == 1
            and getattr(e.block, "time_invariant", False)
            and all(j in table_sigs for j in e.in_idx)
        ):
            hoistable.append(e)
            table_sigs.update(e.out_idx)
    single_output = {p: f"{p}.{next(iter(b.outputs))}" for p, b in flat.leaves.items() if len(b.outputs) == 1}
    aliases = dict(flat.aliases)
    for name, (leaf, port_name) in flat.ext_outputs.items():
        aliases.setdefault(name, f"{leaf}.{port_name}")
    return Schedule(
        diagram.name,
        dt,
        flat,
        flat.leaves,
        signals,
        sig_index,
        ext_sig,
        periods,
        sources,
        entries,
        tables,
        hoistable,
        single_output,
        aliases,
    )


def _drivers(
    name: str, flat: FlatDiagram, signals: list[Signal], sig_index: dict[Endpoint, int], ext_sig: dict[str, int]
) -> dict[Endpoint, int]:
    driver: dict[Endpoint, int] = {}
    for dst, src in flat.connections.items():
        driver[dst] = sig_index[src]
    for ext, targets in flat.ext_inputs.items():
        for dst in targets:
            driver[dst] = ext_sig[ext]
    for path, block in flat.leaves.items():
        for pname, port in block.inputs.items():
            if (path, pname) not in driver:
                candidates = [s.name for s in signals if s.shape == port.shape and not s.name.startswith(path + ".")]
                hint = (
                    " Candidate outputs of that shape: " + ", ".join(candidates[:8])
                    if candidates
                    else " No output in the diagram has that shape."
                )
                raise WiringError(
                    f"Diagram {name!r}: input port {path}.{pname} "
                    f"({type(block).__name__}, {shape_str(port.shape)}) is not connected." + hint
                )
    return driver


def _period(path: str, block: Block, dt: float) -> int:
    if block.sample_period is None:
        return 1
    sp = block.sample_period
    if not (isinstance(sp, (int, float)) and math.isfinite(sp) and sp > 0):
        raise SampleTimeError(f"block {path!r}: sample_period must be a positive time, got {sp!r}")
    n = is_integer_multiple(float(sp), dt)
    if n is None:
        raise SampleTimeError(
            f"block {path!r}: sample_period {sp!r} s is not an integer multiple of the diagram step dt = {dt!r} s"
        )
    return n


def _sort(
    name: str,
    flat: FlatDiagram,
    signals: list[Signal],
    sig_index: dict[Endpoint, int],
    sources: list[str],
    driver: dict[Endpoint, int],
) -> list[str]:
    """Order non-source leaves so every feedthrough input is computed first."""
    owner = {j: path for (path, _), j in sig_index.items()}
    nodes = [p for p in flat.leaves if p not in sources]
    deps: dict[str, dict[str, tuple[str, str]]] = {p: {} for p in nodes}
    for path in nodes:
        block = flat.leaves[path]
        for pname in block.feedthrough_inputs():
            j = driver[(path, pname)]
            up = owner.get(j)
            if up is not None and up in deps:
                deps[path].setdefault(up, (signals[j].name, f"{path}.{pname}"))
    order: list[str] = []
    done: set[str] = set()
    remaining = list(nodes)
    while remaining:
        progressed = False
        rest = []
        for p in remaining:
            if all(u in done for u in deps[p]):
                order.append(p)
                done.add(p)
                progressed = True
            else:
                rest.append(p)
        remaining = rest
        if not progressed:
            raise AlgebraicLoopError(_loop_message(name, remaining, deps))
    return order


def _loop_message(name: str, remaining: list[str], deps: dict[str, dict[str, tuple[str, str]]]) -> str:
    # walk upstream until a node repeats: that is a cycle
    start = remaining[0]
    path = [start]
    seen = {start: 0}
    node = start
    left = set(remaining)
    while True:
        node = next(u for u in deps[node] if u in left)
        if node in seen:
            cycle = path[seen[node] :] + [node]
            break
        seen[node] = len(path)
        path.append(node)
    cycle.reverse()  # upstream walk -> signal flow order
    hops = []
    for a, b in zip(cycle, cycle[1:]):
        out_name, in_name = deps[b][a]
        hops.append(f"{out_name} -> {in_name}")
    return (
        f"Diagram {name!r}: algebraic loop through direct-feedthrough ports: "
        + ", ".join(hops)
        + ". Insert a UnitDelay (or a block without direct feedthrough) in the loop."
    )
