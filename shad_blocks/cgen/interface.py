"""The interface of a generated C model: its variables and what a wrapper needs to know of it.

:class:`GeneratedModel` is what :func:`.model.build_model` returns: the C
files and the interface a wrapper (an FMU, a compiled run, the C stepper)
exposes: the exported inputs and outputs, optionally every internal signal,
and the parameters, each with its slot in the struct (:class:`Variable`;
:func:`scalarize` splits them into the scalars FMI 2 sees). A compiled run
also finds here which blocks a batch may compute once per tick for every
member (:class:`SharedCandidate`, :meth:`GeneratedModel.shared_flags`).
:func:`interface_variables` lists the variables of a plan.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.block import ALL_INPUTS, Batch
from ..core.plan import Plan, plan_of
from .emitter import CodegenError, RunConst

# kinds of model variables (shared with the C wrappers)
K_TIME, K_INPUT, K_OUTPUT, K_TUNABLE, K_FIXED = range(5)


@dataclass
class Variable:
    """One model variable: an exported port, an internal signal or a parameter (maybe an array).

    ``causality`` and ``variability`` use the FMI vocabulary, which fits any wrapper.

    Attributes
    ----------
    name : str
        Variable name (an exported port, ``"path.port"`` or ``"block.param"``).
    causality : {"input", "output", "local", "parameter"}
        Its role.
    variability : {"discrete", "tunable", "fixed"}
        When it may change.
    kind : int
        ``K_INPUT``, ``K_OUTPUT`` (outputs and locals), ``K_TUNABLE`` or ``K_FIXED``.
    offset : int
        Index into ``m->S`` (ports, signals) or ``m->P`` (parameters).
    shape : tuple of int
        Shape (``()`` for a scalar).
    start : ndarray, optional
        Start value.
    unit : str
        Unit (``""``: none).
    description : str
        What it is.
    depends_on : tuple of str
        Outputs: the inputs they depend on through direct feedthrough.
    dtype : {"float", "int", "uint", "bool"}
        What the values are (a parameter's declared ``kind``); the model stores
        every value as a double either way.
    """

    name: str
    causality: str  # "input" | "output" | "local" | "parameter"
    variability: str  # "discrete" | "tunable" | "fixed"
    kind: int  # K_INPUT, K_OUTPUT (outputs and locals), K_TUNABLE, K_FIXED
    offset: int  # into m->S (ports, signals) or m->P (parameters)
    shape: tuple[int, ...]
    start: np.ndarray | None = None
    unit: str = ""
    description: str = ""
    #: outputs: names of the inputs they depend on through direct feedthrough
    depends_on: tuple[str, ...] = ()
    dtype: str = "float"

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1


@dataclass
class ScalarVariable:
    """One element of a :class:`Variable` (what FMI 2 sees).

    Attributes
    ----------
    name : str
        Scalar name (``f[0]``, ``K[0,1]``; see :func:`element_names`).
    var : Variable
        The variable it belongs to.
    element : int
        Flat (C-order) index into the variable.
    """

    name: str
    var: Variable
    element: int  # flat (C-order) index into the variable

    @property
    def offset(self) -> int:
        return self.var.offset + self.element


def element_names(name: str, shape: tuple[int, ...]) -> list[str]:
    """Scalar names of an array variable: ``f[0], f[1]``; ``K[0,1]`` for 2-D (C order).

    Parameters
    ----------
    name : str
        Variable name.
    shape : tuple of int
        Its shape (``()``: the name itself).
    """
    if shape == ():
        return [name]
    return [f"{name}[{','.join(str(i) for i in idx)}]" for idx in np.ndindex(*shape)]


def scalarize(variables: list[Variable]) -> list[ScalarVariable]:
    """Every variable split into scalars named as :func:`element_names`.

    Parameters
    ----------
    variables : list of Variable
        The model's variables.
    """
    out = []
    for v in variables:
        for e, n in enumerate(element_names(v.name, v.shape)):
            out.append(ScalarVariable(n, v, e))
    return out


@dataclass(frozen=True)
class SharedCandidate:
    """A block whose outputs a batched compiled run may compute once per tick for every member.

    Attributes
    ----------
    path : str
        The block's path.
    run_consts : tuple of int
        Its entries in :attr:`GeneratedModel.run_consts`.
    feeds : tuple of int
        The candidates whose outputs it reads.
    outputs : tuple of (int, int)
        The (offset, size) slots of ``m->S`` it writes.
    """

    path: str
    run_consts: tuple[int, ...]
    feeds: tuple[int, ...]
    outputs: tuple[tuple[int, int], ...]


@dataclass
class GeneratedModel:
    """The C model of a diagram and the interface a wrapper exposes.

    Attributes
    ----------
    diagram_name : str
        Name of the diagram.
    identifier : str
        C identifier of the model (the FMI modelIdentifier of an FMU).
    dt : float
        Base step, s.
    guid : str
        Identity of the generated source (FMI guid / instantiation token).
    variables : list of Variable
        The interface: exported ports, exposed signals, parameters.
    time_name : str
        Name of the time variable.
    files : dict of str to str
        ``{file name: text}`` (``model.h``, ``model.c``).
    n_states, n_signals : int
        Sizes of the state and signal arrays.
    description : str
        One-line description of the model.
    runtime : bool
        A compiled run's model (values filled per member at run time).
    run_consts : list of RunConst
        Run constants filled from ``ctx.consts`` (compiled runs).
    signal_offsets, state_offsets : list of int
        Offsets into ``m->S`` by signal index and into ``m->X`` by schedule index (-1: none).
    n_cstates : int
        Size of ``m->XC`` (continuous states).
    cstate_offsets : list of int
        Offsets into ``m->XC`` by schedule index (-1: none).
    solver : str
        The fixed-step solver ``sb_init`` sets (``SB_SOLVER``).
    shared_candidates : list of SharedCandidate
        Blocks a batched compiled run may compute once per tick for all members.
    lane_blocker : str or None
        A compiled run: '' when a batch's members run in lanes (:mod:`.lanes`), else why not;
        None for an FMU.
    lanes_per_member : list of str
        The blocks that run their own code member by member within the lanes, each with why.
    has_lanes : bool
        The source holds the lane code.
    """

    diagram_name: str
    identifier: str  # C identifier (the FMI modelIdentifier of an FMU)
    dt: float
    guid: str
    variables: list[Variable]
    time_name: str
    files: dict[str, str] = field(default_factory=dict)  # file name -> text (model.h, model.c)
    n_states: int = 0
    n_signals: int = 0
    description: str = ""
    #: a compiled run's model (``runtime=True``): the parameters and :attr:`run_consts` are
    #: filled per batch member at run time and no value is written into the source
    runtime: bool = False
    #: run constants filled from ``ctx.consts`` (compiled runs; empty for an FMU)
    run_consts: list[RunConst] = field(default_factory=list)
    #: signal offsets into ``m->S``, by signal index of the compiled diagram
    signal_offsets: list[int] = field(default_factory=list)
    #: state offsets into ``m->X``, by schedule index (-1: no state)
    state_offsets: list[int] = field(default_factory=list)
    #: size of ``m->XC`` (continuous states) and offsets into it, by schedule index (-1: none)
    n_cstates: int = 0
    cstate_offsets: list[int] = field(default_factory=list)
    #: the fixed-step solver ``sb_init`` sets (``SB_SOLVER``; a compiled run sets ``m->solver`` per run)
    solver: str = "ode4"
    #: blocks a batched compiled run may compute once per tick for all members (``m->sh``)
    shared_candidates: list[SharedCandidate] = field(default_factory=list)
    #: a compiled run's lanes (:mod:`.lanes`): '' when a batch's members run as the inner loop of
    #: the blocks, else why they run one by one; None for an FMU
    lane_blocker: str | None = None
    #: the blocks that run their own code member by member within the lanes (each with why)
    lanes_per_member: list[str] = field(default_factory=list)
    #: the source holds the lane code (``sb_outputs_lanes``; see ``lane_code`` of :func:`.model.build_model`)
    has_lanes: bool = False

    def shared_flags(self, ctx: Any) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """The ``m->sh`` flags of a run with context ``ctx`` and the (offset, size) ranges of ``m->S`` they share.

        A candidate is shared when no parameter of its block is batched, its
        run constants are the same for every member and every candidate that
        feeds it is shared; nothing is shared in an unbatched run.
        """
        flags = np.zeros(max(len(self.shared_candidates), 1), dtype=np.uint8)
        if ctx.n_batch > 1:
            for c, cand in enumerate(self.shared_candidates):
                flags[c] = all(flags[f] for f in cand.feeds) and _member_free(
                    ctx, cand.path, [self.run_consts[r] for r in cand.run_consts]
                )
        slots = sorted(s for c, cand in enumerate(self.shared_candidates) if flags[c] for s in cand.outputs)
        return flags, _ranges(slots)

    def by_name(self, name: str) -> Variable:
        """The variable called ``name`` (KeyError if there is none)."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)


def feedthrough_inputs(cd: Any) -> dict[int, set[str]]:
    """For every signal, the exported inputs it depends on through direct feedthrough.

    Parameters
    ----------
    cd : Plan or CompiledDiagram
        The compiled diagram (or its plan).
    """
    cd = plan_of(cd)
    ext_by_sig = {j: name for name, j in cd.ext_sig.items()}
    producer: dict[int, tuple[Any, str]] = {}
    for e in cd.entries:
        for pname, j in zip(e.block.outputs, e.out_idx):
            producer[j] = (e, pname)
    memo: dict[int, set[str]] = {}

    def deps(j: int) -> set[str]:
        if j in memo:
            return memo[j]
        if j in ext_by_sig:
            out = {ext_by_sig[j]}
        elif j not in producer:  # a source
            out = set()
        else:
            e, pname = producer[j]
            names = list(e.block.inputs)
            ft = e.block.outputs[pname].feedthrough
            through = names if ALL_INPUTS in ft else [n for n in ft if n in names]
            out = set()
            for n in through:
                out |= deps(e.in_idx[names.index(n)])
        memo[j] = out
        return out

    return {j: deps(j) for j in range(len(cd.signals))}


def interface_variables(
    cd: Plan, sig_off: Sequence[int], params: Sequence[Variable], expose_signals: bool
) -> tuple[list[Variable], str]:
    """The variables of plan ``cd``'s model and the name of its time variable (one no variable has).

    The exported inputs, then the exported outputs (each with the inputs it
    depends on through direct feedthrough), then, with ``expose_signals``,
    every other signal, then the parameters. Raises :class:`.CodegenError`
    when two variables have the same name.

    Parameters
    ----------
    cd : Plan
        The plan.
    sig_off : sequence of int
        Offset of each signal into ``m->S``, by signal index.
    params : sequence of Variable
        The parameters the emitters exposed (``ModelBuilder.params``).
    expose_signals : bool
        Also list every internal signal as a read-only variable (causality ``local``).
    """
    diagram = cd.diagram
    ft = feedthrough_inputs(cd)
    variables: list[Variable] = []
    for name, j in cd.ext_sig.items():
        port = cd.flat.ext_input_ports[name]
        variables.append(
            Variable(
                name,
                "input",
                "discrete",
                K_INPUT,
                sig_off[j],
                port.shape,
                np.zeros(port.shape),
                port.unit,
                port.description or f"exported input {name}",
            )
        )
    for name, (leaf, pname) in cd.flat.ext_outputs.items():
        j = cd.sig_index[(leaf, pname)]
        oport = diagram.outputs[name]
        deps = tuple(n for n in cd.ext_sig if n in ft[j])
        variables.append(
            Variable(
                name,
                "output",
                "discrete",
                K_OUTPUT,
                sig_off[j],
                oport.shape,
                None,
                oport.unit,
                oport.description or f"exported output {name} ({leaf}.{pname})",
                deps,
            )
        )
    if expose_signals:
        ext = set(cd.ext_sig.values())
        for j, s in enumerate(cd.signals):
            if j not in ext:
                variables.append(
                    Variable(
                        s.name, "local", "discrete", K_OUTPUT, sig_off[j], s.shape, None, s.unit, f"signal {s.name}"
                    )
                )
    variables.extend(params)
    names = [v.name for v in variables]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CodegenError(f"diagram {diagram.name!r}: variable names clash: {dup}")
    time_name = "time"
    while time_name in names:
        time_name = "_" + time_name
    return variables, time_name


def _ranges(slots: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """(offset, size) slots of ``m->S``, sorted, merged where they touch."""
    out: list[tuple[int, int]] = []
    for off, size in slots:
        if out and out[-1][0] + out[-1][1] == off:
            out[-1] = (out[-1][0], out[-1][1] + size)
        else:
            out.append((off, size))
    return out


def _member_free(ctx: Any, path: str, run_consts: Sequence[RunConst]) -> bool:
    """Whether block ``path`` computes the same for every batch member: no batched parameter, no run
    constant that differs between members (setup is a pure function of the parameters)."""
    if any(isinstance(v, Batch) for v in ctx.params[path].values()):
        return False
    return all(_uniform(np.asarray(rc.get(ctx.consts[rc.index])), ctx.n_batch) for rc in run_consts)


def _uniform(value: Any, n: int) -> bool:
    """Whether a value an emitter read is the same for every one of ``n`` batch members.

    A :class:`Batch` (a parameter) or an array / list whose first axis has
    length ``n`` (a run constant) is checked member by member; anything else
    is one value for all members.
    """
    if isinstance(value, Batch):
        value = value.values
    elif not (isinstance(value, (np.ndarray, list)) and n > 1 and len(value) == n):
        return True
    if isinstance(value, np.ndarray) and value.dtype != object:
        return bool(np.array_equal(value, np.broadcast_to(value[:1], value.shape), equal_nan=value.dtype.kind in "fc"))
    first = value[0]
    return all(v is first or _same(v, first) for v in value[1:])


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(np.all(a == b))
    except Exception:  # noqa: BLE001 - objects without a usable ==
        return False
