"""Generate the C model of a whole diagram (independent of how it is run).

The generated ``model.c`` holds one struct, :c:type:`sb_model`, with the
tick count, every state (``X``), every signal (``S``: block outputs and the
diagram's exported inputs), the parameters (``P``) and the run
constants derived from them (``K``, ``U``), plus dirty flags. Its functions
follow the Python run loop of ``shad_blocks.core.codegen``:

* ``sb_init``    -- defaults, constants, initial state, tick 0;
* ``sb_configure`` -- bring the constants and (before the first step) the
  initial state up to date after parameters changed; fails on a parameter
  value the blocks refuse;
* ``sb_prepare`` -- bring constants, initial state (before the first step)
  and the outputs at the current tick up to date (they are recomputed
  lazily after inputs or parameters change: the dirty flag);
* ``sb_advance`` -- ``n`` ticks with the inputs held: update every state from
  the old state, advance the tick, compute the outputs at the new tick.

A diagram with continuous states also gets ``m->XC`` (continuous states
beside ``X``), ``m->solver`` (stages of the fixed-step solver: 1, 2 or 4 for
ode1, ode2, ode4; ``SB_SOLVER`` at initialisation), ``sb_minor_outputs``
(the outputs of ``Plan.minor_entries`` only), ``sb_derivatives`` (the
emitters' ``derivative`` sections) and ``sb_integrate``, which the update
runs after the discrete updates: the Runge-Kutta stages of
``shad_blocks.core.continuous.integrate_step`` with the same arithmetic in
the same order (:func:`.source.integrator_c`).

A snapshot of the run is the struct itself: a wrapper (an FMU, the compiled
mode) copies it for snapshots and may serialise it as a flat byte blob.

:class:`GeneratedModel` also lists the interface a wrapper exposes: the
exported inputs and outputs, optionally every internal signal, and the
parameters, each with its slot in the struct (:class:`Variable`).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.block import ALL_INPUTS, Batch, Block
from ..core.continuous import SOLVERS
from ..core.diagram import Diagram
from ..core.plan import Plan, plan_of
from .emitter import (
    CBlock,
    CodegenError,
    RunConst,
    Slot,
    UnsupportedBlockError,
    cstr,
    emitter_for,
    no_emitter_reason,
    supported_types,
)
from .lanes import LaneSections
from .source import model_c, model_h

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
    #: the source holds the lane code (``sb_outputs_lanes``; see ``lane_code`` of :func:`build_model`)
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


class ModelBuilder:
    """Collects the parameters, constants, data and helpers that emitters allocate."""

    def __init__(self) -> None:
        self.params: list[Variable] = []
        self.p0: list[float] = []
        self.nk = 0
        self.nu = 0
        self.data: list[str] = []
        self.helpers: dict[str, str] = {}
        self.run_consts: list[RunConst] = []

    def add_run_const(self, rc: RunConst) -> None:
        self.run_consts.append(rc)

    def alloc_param(
        self, name: str, value: np.ndarray, variability: str, description: str, unit: str = "", dtype: str = "float"
    ) -> int:
        if variability not in ("tunable", "fixed"):
            raise ValueError(f"parameter variability must be 'tunable' or 'fixed', got {variability!r}")
        if any(p.name == name for p in self.params):
            raise CodegenError(f"parameter {name!r} exposed twice")
        off = len(self.p0)
        self.p0.extend(float(v) for v in np.asarray(value, dtype=float).ravel())
        self.params.append(
            Variable(
                name,
                "parameter",
                variability,
                K_TUNABLE if variability == "tunable" else K_FIXED,
                off,
                tuple(np.shape(value)),
                np.asarray(value, dtype=float),
                unit,
                description,
                dtype=dtype,
            )
        )
        return off

    def alloc_const(self, n: int, kind: str) -> int:
        if kind == "double":
            off, self.nk = self.nk, self.nk + n
        elif kind == "u64":
            off, self.nu = self.nu, self.nu + n
        else:
            raise ValueError(f"unknown constant kind {kind!r}")
        return off

    def add_data(self, ctype: str, items: list[str]) -> str:
        name = f"sb_data{len(self.data)}"
        rows = [", ".join(items[i : i + 6]) for i in range(0, len(items), 6)]
        self.data.append(
            f"static const {ctype} {name}[{max(len(items), 1)}] = {{\n    " + ",\n    ".join(rows) + "\n};"
        )
        return name

    def add_helper(self, name: str, code: str) -> None:
        if self.helpers.setdefault(name, code) != code:
            raise CodegenError(f"two different C helpers named {name!r}")


def c_identifier(name: str) -> str:
    """A C identifier made from a diagram name.

    Parameters
    ----------
    name : str
        The diagram's name (any characters).
    """
    ident = re.sub(r"\W", "_", name, flags=re.ASCII) or "model"
    return ident if not ident[0].isdigit() else "_" + ident


def _finite_check(b: CBlock) -> list[str]:
    """C lines after a block's derivative section: a non-finite value fails the run as the interpreter does.

    The first such block's message is kept and the other blocks' derivatives are still computed
    (``fail`` of ``sb_derivatives``), so a Model Exchange importer gets every entry of ``dx``.
    """
    assert b.dx is not None
    who = f"block '{b.path}' ({type(b.block).__name__})"
    msg = cstr(f"{who}: derivative() returned a non-finite value at t = ", fmt=True)
    return [
        f"for (int i_ = 0; i_ < {b.dx.size}; i_++) if (!isfinite({b.dx.at('i_')})) "
        f'{{ if (!fail) snprintf(m->msg, sizeof m->msg, {msg} "%g s", t); fail = 1; break; }}'
    ]


def unsupported_message(cd: Plan, bad: list[tuple[str, Block]], purpose: str = "generate C for", hint: str = "") -> str:
    """The message naming every block without an emitter; ``hint`` names the caller's fallback."""
    listed = "; ".join(
        f"block {p!r} ({type(b).__name__})" + (f" ({why})" if (why := no_emitter_reason(b)) else "") for p, b in bad
    )
    types = sorted({type(b).__name__ for _, b in bad})
    return (
        f"cannot {purpose} diagram {cd.diagram.name!r}: {listed} "
        f"{'has' if len(bad) == 1 else 'have'} no C emitter. Blocks with C emitters: "
        f"{', '.join(supported_types())}. Replace the block"
        + (", register" if hint else " or register")
        + f" an emitter for {' / '.join(types)} with shad_blocks.cgen.register(...)"
        + (f", {hint}" if hint else "")
        + "."
    )


def check_supported(cd: Any, purpose: str = "generate C for", hint: str = "") -> None:
    """Raise :class:`UnsupportedBlockError` naming every block without a C emitter."""
    cd = plan_of(cd)
    bad = [(p, b) for p, b in cd.leaves.items() if emitter_for(b) is None]
    if bad:
        raise UnsupportedBlockError(unsupported_message(cd, bad, purpose, hint))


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


def _lines(lines: list[str], indent: str) -> str:
    return "".join(f"{indent}{ln}\n" for ln in lines)


def generate_model(
    diagram: Diagram,
    params: Mapping[str, Any] | None = None,
    *,
    expose_signals: bool = False,
    model_identifier: str | None = None,
    purpose: str = "generate C for",
    unsupported_hint: str = "",
    solver: str = "ode4",
) -> GeneratedModel:
    """Generate the C model of ``diagram`` with parameter overrides ``params``.

    ``expose_signals`` also exposes every internal signal ``"path.port"`` as a
    read-only variable (causality ``local``), for debugging and tests.
    ``purpose`` and ``unsupported_hint`` word the :class:`UnsupportedBlockError`
    for the caller ("export ... as a C FMU", a fallback route).

    Parameters
    ----------
    diagram : Diagram
        The diagram.
    params : mapping, optional
        Parameter overrides ``{"block.param": value}`` (not batched).
    expose_signals : bool
        Also expose every internal signal ``"path.port"`` as a read-only variable.
    model_identifier : str, optional
        C identifier of the model (default: from the diagram's name).
    purpose : str
        What the caller does, for the error message ("export ... as a C FMU").
    unsupported_hint : str
        What to do instead, appended to the error message.
    solver : {"ode4", "ode2", "ode1"}
        Fixed-step solver of the continuous states (``SB_SOLVER``; ignored without continuous states).
    """
    cd = diagram.compile().plan
    check_supported(cd, purpose, unsupported_hint)
    for key, value in (params or {}).items():
        if isinstance(value, Batch):
            raise CodegenError(f"params: {key!r} is batched; generated C runs one member (pass a plain value)")
    ctx = cd.create_context(params)
    if ctx.batched or ctx.n_batch != 1:
        raise CodegenError("generated C runs one unbatched member: remove Batch(...) parameters")
    return build_model(cd, ctx, expose_signals=expose_signals, model_identifier=model_identifier, solver=solver)


def member_params(resolved: Mapping[str, Any]) -> dict[str, Any]:
    """Member 0 of a leaf's resolved parameters (a :class:`Batch` replaced by its first value)."""
    return {n: (v.values[0] if isinstance(v, Batch) else v) for n, v in resolved.items()}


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


def build_model(
    cd: Any,
    ctx: Any,
    *,
    expose_signals: bool = False,
    model_identifier: str | None = None,
    runtime: bool = False,
    solver: str = "ode4",
    lane_code: bool = False,
) -> GeneratedModel:
    """The C model of compiled diagram ``cd`` for the context ``ctx`` (made by ``cd.create_context``).

    ``runtime=False`` (an FMU): one unbatched member; parameter start values
    and the run constants Python computes are written into the C code.
    ``runtime=True`` (a compiled run, :mod:`.run`): ``ctx`` may be batched;
    the code is built from member 0 and holds no parameter value (the
    parameters and :attr:`GeneratedModel.run_consts` are filled per member
    at run time), so every parameter set of the same structure gives the
    same source. What an emitter builds into the code must then be equal for
    all members; :class:`CodegenError` names the block and the value otherwise.

    Parameters
    ----------
    cd : Plan or CompiledDiagram
        The compiled diagram (or its plan).
    ctx : Context
        A context of ``cd`` (``cd.create_context(params)``).
    expose_signals : bool
        Also expose every internal signal as a read-only variable.
    model_identifier : str, optional
        C identifier of the model (default: from the diagram's name).
    runtime : bool
        Build for a compiled run (values filled at run time) instead of an FMU.
    solver : {"ode4", "ode2", "ode1"}
        Fixed-step solver ``sb_init`` sets for the continuous states (``SB_SOLVER``).
    lane_code : bool
        A compiled run: include the lane code (:mod:`.lanes`) where the model allows it. A batch that
        runs in lanes asks for it (``run.for_batch_loop``); a single run and a stepper do not pay
        gcc's time for it (about twice the model's own on a model that vectorises). Either way the
        model says whether and how it could run in lanes (``lane_blocker``, ``lanes_per_member``).
    """
    cd = plan_of(cd)
    if solver not in SOLVERS:
        raise CodegenError(
            f"solver={solver!r}: generated C integrates continuous states with a fixed-step solver, "
            f"one of {sorted(SOLVERS)}"
        )
    nsched = len(cd.entries)

    # signals: every leaf output, then every exported input
    sig_off: list[int] = []
    ns = 0
    for s in cd.signals:
        sig_off.append(ns)
        ns += int(np.prod(s.shape)) if s.shape else 1

    def sig(j: int) -> Slot:
        return Slot("m->S", sig_off[j], cd.signals[j].shape)

    def _slots(idx: list[int]) -> tuple[tuple[int, int], ...]:
        return tuple((sig_off[j], _numel(cd.signals[j].shape)) for j in idx)

    builder = ModelBuilder()
    nx = nxc = 0
    x_off: list[int] = []
    xc_off: list[int] = []
    minor = {e.index for e in cd.minor_entries}
    sections: dict[str, list[str]] = {
        "setup": [],
        "init": [],
        "output": [],
        "shared": [],
        "update": [],
        "minor": [],
        "derivative": [],
    }
    # a batched run may compute once per tick what every member computes alike (run.c): the candidates are
    # sources and memoryless blocks fed only by candidates; which of them are shared is decided per run
    # (no batched parameter, no per-member run constant: SharedCandidate), so the source stays the same
    cands: list[SharedCandidate] = []
    cand_of_sig: dict[int, int] = {}
    # a batched compiled run may run the members as the inner loop of each block (lanes.py): whether and
    # how is worked out for every compiled run, the C only emitted with lane_code
    lanes = LaneSections() if runtime else None

    def emit(
        path: str,
        block: Block,
        b: CBlock,
        header: str,
        guard: str | None,
        src_period: int | None,
        in_minor: bool = False,
        cand: bool = False,
    ) -> int | None:
        fn = emitter_for(block)
        assert fn is not None
        n_rc = len(builder.run_consts)
        fn(b)
        if runtime and ctx.n_batch > 1:
            _check_uniform(b, ctx.params[path], ctx.n_batch)
        c = len(cands) if cand and runtime else None
        if c is not None:
            cands.append(SharedCandidate(path, tuple(range(n_rc, len(builder.run_consts))), (), ()))
        title = f"/* {header} */"
        who = f"{path!r} ({type(block).__name__})"
        lane_slots = [*b.u, *b.y, *([b.x] if b.x is not None and b.x.array == "m->X" else [])]
        for sec in ("setup", "init"):
            body = getattr(b, sec)
            if body:
                sections[sec].append(f"    {{ {title}\n{_lines(body, '        ')}    }}\n")
        if b.output:
            pre = []
            if src_period is not None:
                held = "k" if src_period == 1 else f"(k / {src_period}) * {src_period}"
                pre = [f"const int64_t kh = {held};", "const double th = (double)kh * SB_DT;", "(void)kh; (void)th;"]
            code = _lines(pre + b.output, "        ")
            if lanes is not None:
                lane_guard = " && ".join(g for g in (f"!m->sh[{c}]" if c is not None else "", guard or "") if g)
                lanes.add("output", who, title[3:-3], lane_guard or None, pre, b.output, lane_slots)
            if c is None:
                sections["output"].append(
                    f"    if ({guard}) {{ {title}\n{code}    }}\n" if guard else f"    {{ {title}\n{code}    }}\n"
                )
            else:  # computed by the member unless this run shares it (m->sh[c] = 1)
                g = f" && {guard}" if guard else ""
                sections["output"].append(f"    if (!m->sh[{c}]{g}) {{ {title}\n{code}    }}\n")
                sections["shared"].append(f"    if (m->sh[{c}]{g}) {{ {title}\n{code}    }}\n")
        if in_minor and b.output:  # the solver's minor steps re-run it (period 1: no guard)
            sections["minor"].append(f"    {{ {title}\n{_lines(b.output, '        ')}    }}\n")
        if b.continuous:
            if lanes is not None:
                lanes.block_out(who, "it has continuous states (their solver steps whole arrays)")
            if not b.derivative:
                raise b.error("its C emitter wrote no derivative section for its continuous states")
            sections["derivative"].append(
                f"    {{ {title}\n{_lines(b.derivative + _finite_check(b), '        ')}    }}\n"
            )
        if b.update and lanes is not None:
            lanes.add("update", who, title[3:-3], guard, [], b.update, lane_slots)
        if b.update:
            if guard:
                sections["update"].append(f"    if ({guard}) {{ {title}\n{_lines(b.update, '        ')}    }}\n")
            else:
                sections["update"].append(f"    {{ {title}\n{_lines(b.update, '        ')}    }}\n")
        return c

    def leaf_params(path: str) -> dict[str, Any]:
        return member_params(ctx.params[path]) if runtime else ctx.params[path]

    for si, path in enumerate(cd.sources):
        block = cd.leaves[path]
        per = cd.periods[path]
        outs = [sig(cd.sig_index[(path, p)]) for p in block.outputs]
        b = CBlock(
            builder,
            path,
            block,
            inputs=[],
            outputs=outs,
            state=None,
            consts=ctx.consts[nsched + si],
            params=leaf_params(path),
            dt=cd.dt,
            period=per,
            source=True,
            runtime=runtime,
            const_index=nsched + si,
        )
        c = emit(path, block, b, f"{path} ({type(block).__name__}, source, every {per} tick(s))", None, per, cand=True)
        if c is not None:
            outs_idx = [cd.sig_index[(path, p)] for p in block.outputs]
            cands[c] = SharedCandidate(path, cands[c].run_consts, (), _slots(outs_idx))
            cand_of_sig.update((j, c) for j in outs_idx)

    for e in cd.entries:
        state = dstate = None
        if e.continuous:
            state = Slot("m->XC", nxc, (e.block.num_cstates,))
            dstate = Slot("dx", nxc, (e.block.num_cstates,))
            xc_off.append(nxc)
            nxc += e.block.num_cstates
        else:
            xc_off.append(-1)
        if e.stateful:
            state = Slot("m->X", nx, (e.block.num_states,))
            x_off.append(nx)
            nx += e.block.num_states
        else:
            x_off.append(-1)
        b = CBlock(
            builder,
            e.path,
            e.block,
            inputs=[sig(j) for j in e.in_idx],
            outputs=[sig(j) for j in e.out_idx],
            state=state,
            consts=ctx.consts[e.index],
            params=leaf_params(e.path),
            dt=cd.dt,
            period=e.period,
            source=False,
            runtime=runtime,
            const_index=e.index,
            derivative=dstate,
        )
        guard = f"k % {e.period} == 0" if e.period > 1 else None
        # memoryless and fed only by candidates (it reads no state: a shared one may run before the others)
        candidate = (
            not e.stateful
            and not e.continuous
            and e.index not in minor
            and bool(e.in_idx)
            and all(j in cand_of_sig for j in e.in_idx)
        )
        c = emit(
            e.path,
            e.block,
            b,
            f"[{e.index}] {e.path} ({type(e.block).__name__}"
            + (f", every {e.period} ticks" if e.period > 1 else "")
            + (", shared by the batch when no member parameter touches it" if candidate else "")
            + ")",
            guard,
            None,
            e.index in minor,
            candidate,
        )
        if c is not None:
            feeds = tuple(sorted({cand_of_sig[j] for j in e.in_idx}))
            cands[c] = SharedCandidate(e.path, cands[c].run_consts, feeds, _slots(list(e.out_idx)))
            cand_of_sig.update((j, c) for j in e.out_idx)

    # -- interface ----------------------------------------------------------------------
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
    variables.extend(builder.params)
    names = [v.name for v in variables]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CodegenError(f"diagram {diagram.name!r}: variable names clash: {dup}")
    time_name = "time"
    while time_name in names:
        time_name = "_" + time_name

    ident = model_identifier or c_identifier(diagram.name)
    if not re.fullmatch(r"[A-Za-z_]\w*", ident, flags=re.ASCII):
        raise CodegenError(f"model_identifier {ident!r} is not a C identifier")

    np_ = len(builder.p0)
    with_lanes = lane_code and lanes is not None and not lanes.blocker
    lane_c = lanes if with_lanes else None
    body = model_c(cd, ns, nx, np_, builder, sections, embed_p0=not runtime, nxc=nxc, lanes=lane_c)
    digest = hashlib.sha256()
    digest.update(body.encode())
    for v in variables:
        digest.update(repr((v.name, v.causality, v.variability, v.kind, v.offset, v.shape, v.unit)).encode())
    h = digest.hexdigest()
    guid = "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"
    header = model_h(cd, ns, nx, np_, builder, guid, nxc=nxc, solver=solver, nsh=len(cands))
    return GeneratedModel(
        diagram.name,
        ident,
        cd.dt,
        guid,
        variables,
        time_name,
        {"model.h": header, "model.c": body},
        nx,
        ns,
        f"shad-blocks diagram {diagram.name!r} (dt = {cd.dt!r} s)",
        runtime,
        list(builder.run_consts),
        sig_off,
        x_off,
        nxc,
        xc_off,
        solver,
        cands,
        None if lanes is None else lanes.blocker,
        [] if lanes is None else list(dict.fromkeys(f"{who} ({why})" for who, why in lanes.per_member)),
        with_lanes,
    )


def _numel(shape: tuple[int, ...]) -> int:
    return int(np.prod(shape)) if shape else 1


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


def _check_uniform(b: CBlock, resolved: Mapping[str, Any], n: int) -> None:
    """Compiled batched run: what the emitter built into the code must not differ between members."""
    for name in sorted(b.param_reads):
        if name in resolved and not _uniform(resolved[name], n):
            raise CodegenError(
                f"block {b.path!r} ({type(b.block).__name__}): parameter {name!r} differs between the batch "
                "members, but its C emitter builds it into the code; run the members with different "
                f'{name!r} as separate runs or interpreted (mode="interpreted")'
            )
    for name in sorted(b.const_reads):
        if not _uniform(getattr(b._consts, name), n):
            raise CodegenError(
                f"block {b.path!r} ({type(b.block).__name__}): run constant {name!r} (from Block.setup) differs "
                "between the batch members, but its C emitter builds it into the code; run those members "
                'separately or interpreted (mode="interpreted")'
            )
