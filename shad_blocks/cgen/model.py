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

:func:`build_model` returns a :class:`~.interface.GeneratedModel`: the two
files and the interface a wrapper exposes (the exported inputs and outputs,
optionally every internal signal, and the parameters, each with its slot in
the struct), defined in :mod:`.interface`; :mod:`.support` says which
diagrams have a C model. Both modules' names are importable from here too.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..core.block import Batch, Block
from ..core.continuous import SOLVERS
from ..core.diagram import Diagram
from ..core.plan import plan_of
from .emitter import CBlock, CodegenError, RunConst, Slot, cstr, emitter_for
from .interface import K_FIXED as K_FIXED
from .interface import K_INPUT as K_INPUT
from .interface import K_OUTPUT as K_OUTPUT
from .interface import K_TIME as K_TIME
from .interface import K_TUNABLE as K_TUNABLE
from .interface import GeneratedModel as GeneratedModel
from .interface import ScalarVariable as ScalarVariable
from .interface import SharedCandidate as SharedCandidate
from .interface import Variable as Variable
from .interface import _uniform, interface_variables
from .interface import element_names as element_names
from .interface import feedthrough_inputs as feedthrough_inputs
from .interface import scalarize as scalarize
from .lanes import LaneSections
from .source import model_c, model_h
from .support import check_supported as check_supported
from .support import unsupported_message as unsupported_message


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
    parameters and :attr:`.GeneratedModel.run_consts` are filled per member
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
    variables, time_name = interface_variables(cd, sig_off, builder.params, expose_signals)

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
