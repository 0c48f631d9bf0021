"""Compiled execution: the whole run as one generated C loop (``simulate(mode="compiled")``).

The C model of the diagram comes from the same generator as the FMU export
(:func:`.model.build_model` with ``runtime=True``); this module adds the run
wrapper around it, builds it with the system C compiler into a shared
library, loads it with :mod:`ctypes` and runs it on the context that
``CompiledDiagram.create_context`` made.

Layout
------
* **One struct per batch member.** A batched run is an array of
  ``sb_model`` structs, one per member. The parameters ``m->P`` are filled
  per member from the resolved parameters (a :class:`~shad_blocks.core.block.Batch`
  gives one row per member), the run constants only Python computes
  (discretised matrices, tables, the simulated operator's subject) per member
  from ``ctx.consts`` (``GeneratedModel.run_consts``), and the C
  ``setup`` section derives the remaining constants from ``m->P`` with the
  blocks' own arithmetic. No parameter value is in the source, so a sweep,
  or any change of parameters, costs one compilation.
* **The loop.** ``sb_run_ticks`` runs, per tick: copy the exported inputs
  of the tick, the outputs (sources at their held tick, blocks in schedule
  order, multi-rate blocks when ``k % period == 0``), the log row when
  ``k % decimation == 0`` straight into the numpy buffers, then every
  state update. The buffers are member-major ``(N, T, *shape)`` (seen by
  :class:`~shad_blocks.core.results.Results` as ``(T, N, ...)`` views): each
  member writes one sequential stream. Members are independent, so each
  member runs a whole chunk of ticks at once and its struct stays in the
  cache (logging with the tick-major layout and short blocks of ticks cost
  0.9 of 2.4 CPU-seconds of the Table III study). A batch of 4 or more
  runs in lanes (:mod:`.lanes`, :data:`BATCH_LOOP`; by default only when
  every block of the model does): groups of 16 members
  as a struct of arrays, each block's statements a loop over the members
  that gcc vectorises; a block whose code cannot be rewritten (a helper
  on whole vectors, a check before a computed index) runs its own code on
  each member's struct within the lanes, and a failed check re-runs the
  tick member by member, so the first failure and its message are the
  member loop's. Otherwise 16 members go side by side, tick by tick
  (``SB_LANES``: their dependency chains overlap in the CPU). The blocks
  no batched parameter touches (sources, memoryless
  blocks fed only by them) are computed once per tick into a table the
  members copy (``m->sh``, :meth:`.GeneratedModel.shared_flags`). With exported inputs the
  chunk goes in blocks of ticks whose input rows of all members stay in
  the cache. A batch is split between threads (ctypes
  releases the GIL; :data:`THREADS`); a single run is one call, one loop.
* **Inputs.** Exported inputs are evaluated by the same providers as the
  interpreted path, chunk by chunk, and read by the loop from the table.
* **Errors.** A block's run-time error (the emitters' ``fail``: singular
  configuration of the exact pseudo-inverse, a time outside a table, ...)
  stops the run; the earliest failing tick over all members is reported as a
  :class:`~shad_blocks.core.errors.SimulationError` with the C message, which
  names the block and the tick.
* **Cache.** The library (:mod:`shad_blocks.cgen.build`) is keyed by the SHA-256 of the
  generated source, the compiler's identity and the flags; it is kept in
  memory and on disk in :func:`~shad_blocks.cgen.build.cache_dir`. The generated model of a
  (diagram, parameters, batch size) is memoised on the plan
  (``Plan.executor_cache["c"]``), keyed by the parameter values. A run of
  the defaults first compares :func:`~shad_blocks.core.param_values.change_count`
  with the count at which its entry was last found: equal, nothing was
  assigned since (stored values are read-only), so the entry is reused
  without reading a single value; that keeps a repeated run's cost
  independent of the block count.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core import interpreter
from ..core.block import Batch, shape_str
from ..core.errors import DiagramError, SimulationError
from ..core.executors import RunRequest, register_executor
from ..core.param_values import ParamArray, change_count
from ..core.plan import Plan, plan_of
from ..core.results import Results
from .build import CFLAGS as CFLAGS  # re-exported: the build of a run, as it was imported before
from .build import BuildInfo, Library, find_compiler, library, loaded, run_source
from .build import cache_dir as cache_dir
from .build import clear_cache as clear_cache
from .build import host_cflags as host_cflags
from .emitter import CodegenError, UnsupportedBlockError, emitter_for, no_emitter_reason
from .lanes import LANES
from .model import K_FIXED, K_TUNABLE, GeneratedModel, build_model, unsupported_message
from .source import SOLVER_STAGES

if TYPE_CHECKING:
    from ..core.context import Context

#: How the refusal of ``mode="compiled"`` names the way out.
FALLBACK_HINT = 'or pass fallback=True (or mode="auto") to run it interpreted'

#: Input tables are evaluated in chunks of at most this many doubles.
_INPUT_CHUNK_DOUBLES = 1 << 22

#: Threads of a batched run (members are split between them; None: ``$SHAD_BLOCKS_THREADS``, else
#: every CPU this process may use). The results do not depend on it.
THREADS: int | None = None

#: How a batched run loops over its members (the results do not depend on it): "lanes" (the members
#: as the inner loop of each block, :mod:`.lanes`, where the model allows it), "members" (member by
#: member, 16 interleaved) or "auto": lanes when every block of the model runs in lanes, else members
#: (the Table III study, two of whose blocks would run member by member within the lanes, runs no faster
#: in lanes and its lane code would take gcc 1.3 s more).
BATCH_LOOP = "auto"
#: Members below which a batch runs member by member (most lanes of a group would idle).
_LANE_MIN = 4

#: Member-ticks below which a batched run stays on one thread.
_MIN_THREAD_WORK = 50_000

#: A batched run goes through its ticks in blocks whose log and input rows take about this many bytes.
_BLOCK_BYTES = 256 * 1024


# -- the generated model of a run (memoised) ------------------------------------------
def check_compilable(cd: Any) -> None:
    """Raise :class:`UnsupportedBlockError` naming every block (path and type) without a C emitter."""
    cd = plan_of(cd)
    if cd.executor_cache.get("c-compilable"):  # a plan's blocks never change: checked once
        return
    bad = [(p, b) for p, b in cd.leaves.items() if emitter_for(b) is None]
    if not bad:
        cd.executor_cache["c-compilable"] = True
    else:
        raise UnsupportedBlockError(unsupported_message(cd, bad, 'run compiled (mode="compiled") the', FALLBACK_HINT))


def check_compiled_solver(solver: str, cd: Plan | None = None) -> str:
    """``solver`` if the generated C has it (a fixed-step one), else :class:`CodegenError` saying why.

    A variable-step solver (``"dopri5"``) runs interpreted: ``mode="auto"`` and ``fallback=True``
    fall back to the interpreter with this reason.

    Parameters
    ----------
    solver : str
        The run's solver.
    cd : Plan, optional
        The plan (its first continuous block is named in the message).
    """
    if solver in SOLVER_STAGES:
        return solver
    cont = [e for e in cd.entries if e.continuous] if cd is not None else []
    who = f" (block {cont[0].path!r} ({type(cont[0].block).__name__}) has continuous states)" if cont else ""
    raise CodegenError(
        f"solver={solver!r} is variable-step; the generated C integrates continuous states with a fixed-step "
        f'solver only, one of {sorted(SOLVER_STAGES)}{who}: run it interpreted (mode="interpreted" or "auto")'
    )


def unsupported_blocks(cd: Any) -> list[tuple[str, str]]:
    """(path, type) of the blocks without a C emitter."""
    cd = plan_of(cd)
    return [(p, type(b).__name__) for p, b in cd.leaves.items() if emitter_for(b) is None]


def _unsupported_reason(cd: Plan) -> str:
    """What ``mode="auto"`` says when blocks have no C emitter: each, and why when it is known."""
    parts = []
    for p, b in cd.leaves.items():
        if emitter_for(b) is None:
            why = no_emitter_reason(b)
            parts.append(f"block {p!r} ({type(b).__name__})" + (f": {why}" if why else ""))
    return "no C emitter for " + "; ".join(parts)


def _array_key(v: np.ndarray) -> Any:
    if v.dtype == object:
        return ("objects", v.shape, tuple(_value_key(x) for x in v.ravel()))
    return ("array", v.dtype.str, v.shape, v.tobytes())


def _float_key(v: float) -> Any:
    return v if v != 0.0 else repr(v)  # -0.0 and 0.0 compare equal as keys: their repr keeps them apart


def _object_key(v: Any) -> Any:
    return ("object", id(v))  # the memo entry keeps the object alive, so its id stays its own


def _slow_key(v: Any) -> Any:
    if isinstance(v, Batch):
        return ("batch", _value_key(v.values))
    if isinstance(v, np.ndarray):
        return _array_key(v)
    if isinstance(v, float):
        return ("float", repr(v))
    if isinstance(v, (bool, int, str, type(None))):
        return (type(v).__name__, v)
    if isinstance(v, (list, tuple)):
        return (type(v).__name__, tuple(_value_key(x) for x in v))
    _KEY_OF[type(v)] = _object_key  # none of the above: its type is keyed by identity from now on
    return _object_key(v)


def _plain_key(v: Any) -> Any:
    return (type(v), v)


#: the key of a value by its exact type (what a repeated run pays per parameter: one look-up, one call)
_KEY_OF: dict[type, Callable[[Any], Any]] = {
    float: _float_key,
    int: _plain_key,
    bool: _plain_key,
    str: _plain_key,
    type(None): _plain_key,
    np.ndarray: _array_key,
    ParamArray: _array_key,
}


def _value_key(v: Any) -> Any:
    """A hashable key equal for equal parameter values (objects other than numbers and arrays: by identity)."""
    return _KEY_OF.get(type(v), _slow_key)(v)


def _params_key(resolved: Mapping[str, Mapping[str, Any]], n_batch: int) -> tuple[Any, ...]:
    # the plan fixes the order of the blocks and of their parameters (overrides replace values in
    # place), so the key is built in that order, without sorting: one pass over the values
    key_of, slow = _KEY_OF.get, _slow_key
    return (n_batch, tuple(key_of(type(v), slow)(v) for vals in resolved.values() for v in vals.values()))


def _defaults_key(cd: Plan) -> tuple[Any, ...]:
    """The key of a run without parameter overrides, straight from the blocks (no resolution)."""
    key_of, slow = _KEY_OF.get, _slow_key
    return (
        "defaults",
        tuple(key_of(type(p.value), slow)(p.value) for p in cd.param_list),
    )


_MEMO_LOCK = threading.Lock()
#: parameter sets whose context and generated model a compiled diagram keeps
_MEMO_SIZE = 16


@dataclass
class _Prepared:
    ctx: Context  # its parameters, batch size and run constants (never its states: C sets those)
    gm: GeneratedModel
    source: str
    codegen_time_s: float
    # filled by the first run: the library per compiler, and the structs after setup (parameters, run
    # constants, C's constants and initial states), which a repeated run copies instead of refilling
    libs: dict[tuple[str | None, str | None], tuple[Library, BuildInfo]] = field(default_factory=dict)
    template: np.ndarray | None = None
    shared: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    #: the same run with the lane code (:func:`for_batch_loop`), built on the first batch that runs in lanes
    with_lanes: _Prepared | None = None


def for_batch_loop(cd: Plan, prep: _Prepared) -> _Prepared:
    """``prep`` (of :func:`prepared`), or, for a batch that runs in lanes (:data:`BATCH_LOOP`), its variant
    with the lane code (built once: a single run or a stepper never pays gcc's time for it)."""
    gm = prep.gm
    if _batch_loop() == "members" or gm.lane_blocker != "" or prep.ctx.n_batch < _LANE_MIN:
        return prep
    if BATCH_LOOP == "auto" and gm.lanes_per_member:
        return prep
    if prep.with_lanes is None:
        t0 = time.perf_counter()
        lanes = build_model(cd, prep.ctx, runtime=True, model_identifier="sb_run", lane_code=True)
        prep.with_lanes = _Prepared(prep.ctx, lanes, run_source(lanes), time.perf_counter() - t0)
    return prep.with_lanes


def prepared(cd: Any, params: Mapping[str, Any] | None, n_batch: int | None) -> tuple[_Prepared, bool]:
    """The context and generated model of a run, memoised per (parameters, batch size); (prepared, memo hit).

    The memo holds the blocks' run constants, which ``Block.setup`` computes
    from the parameters alone: a repeated run skips the setup (discretising
    an LTI block costs milliseconds) and the code generation. Parameter
    values are compared by value (numbers, arrays, strings) or, for other
    objects (a ``control.TransferFunction``), by identity: such objects are
    taken as immutable. The defaults' entry is found without reading the
    values while :func:`~shad_blocks.core.param_values.change_count` has not
    moved since it was last found.
    """
    cd = plan_of(cd)
    memo: OrderedDict[Any, _Prepared] = cd.executor_cache.setdefault("c", OrderedDict())
    fast = None
    now = change_count()  # read before any value: a change made while this runs makes the next call look again
    if not params and n_batch is None:  # the defaults (a repeated run's cost)
        # no parameter assigned anywhere since the defaults' entry was found: it is still theirs (stored
        # values are read-only, so an assignment is the only way to change one): one comparison
        last = cd.executor_cache.get("c-defaults")
        if last is not None and last[0] == now:
            return last[1], True
        fast = _defaults_key(cd)  # else keyed by value, without resolving them
        with _MEMO_LOCK:
            hit = memo.get(fast)
            if hit is not None:
                memo.move_to_end(fast)
                cd.executor_cache["c-defaults"] = (now, hit)
                return hit, True
    resolved, N, batched = cd.resolve(params, n_batch)
    key = (batched, _params_key(resolved, N))
    with _MEMO_LOCK:
        hit = memo.get(key)
        if hit is not None:
            memo.move_to_end(key)
            if fast is not None:
                memo[fast] = hit
                cd.executor_cache["c-defaults"] = (now, hit)
            return hit, True
    ctx = cd.context_from(resolved, N, batched)
    t0 = time.perf_counter()
    gm = build_model(cd, ctx, runtime=True, model_identifier="sb_run")
    prep = _Prepared(ctx, gm, run_source(gm), time.perf_counter() - t0)
    with _MEMO_LOCK:
        memo[key] = prep
        if fast is not None:
            memo[fast] = prep
            cd.executor_cache["c-defaults"] = (now, prep)
        while len(memo) > _MEMO_SIZE:
            memo.popitem(last=False)
    return prep, False


# -- running --------------------------------------------------------------------------
def _view(
    buf: np.ndarray, lay: dict[str, int], n: int, field_name: str, count: int, dtype: Any, item: int = 8
) -> np.ndarray:
    """The ``field_name`` array of every member's struct, as an (n, count) strided view."""
    return np.ndarray((n, count), dtype=dtype, buffer=buf, offset=lay[field_name], strides=(lay["size"], item))


def _fill_params(gm: GeneratedModel, ctx: Context, P: np.ndarray) -> None:
    n = ctx.n_batch
    for v in gm.variables:
        if v.kind not in (K_TUNABLE, K_FIXED):
            continue
        path, _, pname = v.name.rpartition(".")
        value = ctx.params[path][pname]
        if isinstance(value, Batch):
            arr = np.asarray(value.values, dtype=float).reshape(len(value), -1)
        else:
            arr = np.asarray(value, dtype=float).reshape(1, -1)
        if arr.shape[1] not in (1, v.size) or arr.shape[0] not in (1, n):  # one value: broadcast (runtime_shape)
            raise CodegenError(
                f"parameter {v.name!r}: {arr.shape[1]} values per member for a slot of {v.size} "
                f"(batch rows {arr.shape[0]}, N = {n})"
            )
        P[:, v.offset : v.offset + v.size] = arr


def _fill_run_consts(gm: GeneratedModel, ctx: Context, K: np.ndarray, U: np.ndarray) -> None:
    n = ctx.n_batch
    for rc in gm.run_consts:
        raw = np.asarray(rc.get(ctx.consts[rc.index]))
        arr = raw.reshape(raw.shape[0], -1) if raw.ndim else raw.reshape(1, 1)
        size = rc.slot.size
        if arr.shape[1] != size or arr.shape[0] not in (1, n):
            raise CodegenError(
                f"block {rc.path!r}: run constant of {arr.shape[1]} values per member "
                f"({arr.shape[0]} rows) for a slot of {size} (N = {n})"
            )
        dst = K if rc.kind == "double" else U
        dst[:, rc.slot.offset : rc.slot.offset + size] = arr.astype(np.float64 if rc.kind == "double" else np.uint64)


def _message(buf: np.ndarray, lay: dict[str, int], member: int) -> str:
    start = member * lay["size"] + lay["msg"]
    raw = bytes(buf[start : start + lay["msg_len"]])
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


@dataclass
class CompiledRun:
    """The structs of a (batched) compiled run and the library that steps them."""

    lib: Library
    gm: GeneratedModel
    n_batch: int
    buf: np.ndarray
    #: (offset, size) ranges of ``m->S`` computed once per tick for all members (:meth:`share`)
    shared: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))

    @classmethod
    def create(cls, lib: Library, gm: GeneratedModel, ctx: Context) -> CompiledRun:
        lay, n = lib.layout, ctx.n_batch
        if (lay["ns"], lay["nx"], lay["nxc"]) != (gm.n_signals, gm.n_states, gm.n_cstates):
            raise CodegenError("compiled mode: the library does not fit the generated model (stale cache?)")
        buf = np.zeros(n * lay["size"], dtype=np.uint8)
        run = cls(lib, gm, n, buf)
        lib.fn["sb_run_init"](buf.ctypes.data, n)
        run.fill(ctx)
        bad = lib.fn["sb_run_configure"](buf.ctypes.data, n)
        if bad >= 0:
            raise SimulationError(_member(_message(buf, lay, bad), bad, n) + " (setup, before tick 0)")
        return run

    @classmethod
    def from_template(
        cls, lib: Library, gm: GeneratedModel, template: np.ndarray, n_batch: int, shared: np.ndarray
    ) -> CompiledRun:
        """A run whose structs are a copy of ``template``, the ``buf`` of a run just created (set up, not run).

        Setup is a pure function of the parameters and run constants, so the
        copy equals a new :meth:`create` (with :meth:`share`: ``shared`` its
        ranges); its cost does not grow with the number of parameters and
        constants to fill.
        """
        return cls(lib, gm, n_batch, template.copy(), shared)

    def share(self, ctx: Context) -> None:
        """Flag in every member's ``m->sh`` the blocks that compute the same for all members (a batched run).

        ``sb_run_ticks`` then computes them once per tick; a per-tick stepper must not be flagged (its
        ``sb_outputs`` would skip them).
        """
        flags, ranges = self.gm.shared_flags(ctx)
        lay = self.lib.layout
        if ranges and lay["nsh"] == len(self.gm.shared_candidates):
            self.view("sh", len(flags), np.uint8)[:] = flags
            self.shared = np.array(ranges, dtype=np.int64).reshape(-1, 2)

    def fill(self, ctx: Context) -> None:
        """Write the context's parameters and the run constants Python derives into every member's struct."""
        lay = self.lib.layout
        _fill_params(self.gm, ctx, self.view("P", max(lay["np"], 1)))
        K, U = self.view("K", max(lay["nk"], 1)), self.view("U", max(lay["nu"], 1), np.uint64)
        _fill_run_consts(self.gm, ctx, K, U)

    def set_solver(self, solver: str) -> None:
        """Every member integrates its continuous states with fixed-step ``solver`` (``m->solver``)."""
        self.view("solver", 1, np.int32)[:, 0] = SOLVER_STAGES[check_compiled_solver(solver)]

    def message(self, member: int) -> str:
        """The error message a member's struct holds."""
        return _message(self.buf, self.lib.layout, member)

    def view(self, field_name: str, count: int, dtype: Any = np.float64) -> np.ndarray:
        return _view(self.buf, self.lib.layout, self.n_batch, field_name, count, dtype, np.dtype(dtype).itemsize)

    def states(self) -> np.ndarray:
        """Every member's state vector, shape (N, n_states) (a copy)."""
        return self.view("X", max(self.lib.layout["nx"], 1))[:, : self.gm.n_states].copy()

    def ticks(
        self,
        k0: int,
        k1: int,
        kup: int,
        dec: int,
        li: int,
        inputs: Sequence[tuple[int, int, np.ndarray]],
        logs: Sequence[tuple[int, int, np.ndarray]],
    ) -> int:
        """Run ticks k0..k1-1 and return the next log row.

        ``inputs``: (S offset, size, table (k1-k0, B, size)); ``logs``: (S offset, size, buffer (N, rows, size)).
        """
        n = self.n_batch
        in_desc = np.array([(off, size, tab.shape[1]) for off, size, tab in inputs] or [(0, 0, 1)], dtype=np.int64)
        in_ptr = np.array([tab.ctypes.data for _, _, tab in inputs] or [0], dtype=np.uintp)
        log_desc = np.array([(off, size, b.shape[1]) for off, size, b in logs] or [(0, 0, 0)], dtype=np.int64)
        log_ptr = np.array([b.ctypes.data for _, _, b in logs] or [0], dtype=np.uintp)
        # blocks of ticks whose input rows of all members take about _BLOCK_BYTES; without inputs a member
        # runs the whole chunk at once: its struct stays in the cache and it writes its log rows in sequence
        row = 8 * sum(size for _, size, _ in inputs)
        blk = max(16, int(_BLOCK_BYTES / (row * n))) if n > 1 and row else k1 - k0
        fn = self.lib.fn["sb_run_ticks"]
        args = (
            k0,
            k1,
            kup,
            dec,
            li,
            len(inputs),
            in_desc.ctypes.data,
            in_ptr.ctypes.data,
            len(logs),
            log_desc.ctypes.data,
            log_ptr.ctypes.data,
            blk,
            len(self.shared),
            self.shared.ctypes.data,
        )
        # a batch whose members run in lanes splits at whole lane groups
        lanes = uses_lanes(self.gm, n)
        unit = LANES if lanes else 1
        groups = -(-n // unit)
        n_threads = _threads(groups, k1 - k0, n)
        # more parts than threads: a thread on a busier core takes fewer of them
        n_parts = 1 if n_threads == 1 else min(groups, 4 * n_threads)
        bounds = [min(n, unit * (groups * t // n_parts)) for t in range(n_parts + 1)]
        fails = np.full((n_parts, 2), -1, dtype=np.int64)

        def part(t: int) -> int:  # ctypes releases the GIL: the parts run in parallel
            return int(fn(self.buf.ctypes.data, bounds[t], bounds[t + 1], n, *args, int(lanes), fails[t].ctypes.data))

        if n_parts == 1:
            outs = [part(0)]
        else:
            with ThreadPoolExecutor(n_threads) as pool:
                outs = list(pool.map(part, range(n_parts)))
        if min(outs) < 0:
            failed = [(int(f[1]), int(f[0])) for f in fails if f[0] >= 0]
            _, member = min(failed)  # the earliest tick (then the first member) fails the run
            raise SimulationError(_member(_message(self.buf, self.lib.layout, member), member, n))
        return outs[0]


def _batch_loop() -> str:
    if BATCH_LOOP not in ("auto", "lanes", "members"):
        raise ValueError(f"shad_blocks.cgen.run.BATCH_LOOP = {BATCH_LOOP!r}: use 'auto', 'lanes' or 'members'")
    return BATCH_LOOP


def uses_lanes(gm: GeneratedModel, n_batch: int) -> bool:
    """Whether a compiled batch of ``n_batch`` members of ``gm`` runs in lanes (:data:`BATCH_LOOP`)."""
    if _batch_loop() == "auto" and gm.lanes_per_member:
        return False
    return BATCH_LOOP != "members" and gm.has_lanes and n_batch >= _LANE_MIN


def _threads(n: int, ticks: int, members: int | None = None) -> int:
    """Threads for ``n`` parts of a batch of ``members`` (default ``n``) over ``ticks`` ticks."""
    want = THREADS if THREADS is not None else int(os.environ.get("SHAD_BLOCKS_THREADS", "0") or 0)
    if want <= 0:
        try:
            want = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            want = os.cpu_count() or 1
    if (n if members is None else members) * ticks < _MIN_THREAD_WORK:  # not worth a thread
        return 1
    return max(1, min(want, n))


def _loop_note(gm: GeneratedModel, n_batch: int) -> str:
    """Why a batch runs member by member, or which blocks run member by member within its lanes."""
    if gm.lane_blocker:
        return gm.lane_blocker
    if BATCH_LOOP == "members":
        return "shad_blocks.cgen.run.BATCH_LOOP is 'members'"
    if n_batch < _LANE_MIN:
        return f"fewer than {_LANE_MIN} members"
    if gm.lanes_per_member:
        within = "member by member within the lanes: " + ", ".join(gm.lanes_per_member)
        if BATCH_LOOP == "auto":
            return f"some blocks would run {within}; BATCH_LOOP = 'lanes' runs them so"
        return within
    return ""


def _member(msg: str, member: int, n: int) -> str:
    return f"{msg} [batch member {member}]" if n > 1 else msg


def simulate_compiled(cd: Plan, run: RunRequest, cc: str | None = None) -> Results:
    """Run ``run.n`` ticks from tick 0 as one C loop and return the :class:`Results`.

    What ``simulate(mode="compiled")`` runs: the same parameter, input and
    log checks as the interpreted path, then the compiled loop. Raises
    :class:`CodegenError` (before running anything) when the diagram cannot
    be compiled. With ``log_to`` the log rows of each chunk of ticks go to
    the chunk buffers and from there to the files of a
    :class:`~shad_blocks.core.results.LogWriter`.
    """
    t_all = time.perf_counter()
    check_compilable(cd)
    if cd.has_continuous:
        check_compiled_solver(run.solver, cd)
    n, decimation, log_to = run.n, run.decimation, run.log_to
    prep, memo_hit = prepared(cd, run.params, run.n_batch)
    prep = for_batch_loop(cd, prep)
    ctx, gm = prep.ctx, prep.gm
    N = ctx.n_batch
    providers = cd.input_providers(run.inputs, n)
    log_sig = cd.log_selection(run.log)
    n_log = n // decimation + 1
    if log_to is None:
        cd.check_log_size(n_log, N, log_sig, run.max_log_bytes)
    which = (cc, os.environ.get("CC"))
    cached = prep.libs.get(which)
    if cached is not None and loaded(cached[1].key) is cached[0]:
        lib, info = cached  # a memoised model's library, found without hashing its source again
    else:
        lib, info = library(prep.source, cc)
        prep.libs[which] = (lib, BuildInfo("hit", "memory", 0.0, info.key, info.path))
    if prep.template is not None and prep.template.size == N * lib.layout["size"]:
        crun = CompiledRun.from_template(lib, gm, prep.template, N, prep.shared)
    else:
        crun = CompiledRun.create(lib, gm, ctx)
        crun.share(ctx)
        prep.template, prep.shared = crun.buf.copy(), crun.shared
    crun.set_solver(run.solver if cd.has_continuous else "ode4")
    ext = list(cd.ext_sig.items())
    if cd.has_continuous:  # the interpreter's first-tick warnings, from the outputs of tick 0 in C
        from .checks import first_tick_warnings

        crun.ticks(
            0,
            1,
            0,
            1,
            0,
            [(gm.signal_offsets[j], *_input_table(cd, nm, j, providers[nm], 0, 1, N)) for nm, j in ext],
            [],
        )
        first_tick_warnings(cd, crun, ctx, run.solver)
    in_elems = sum(_size(cd.signals[j].shape) for _, j in ext)
    k_stop = n + 1  # the outputs at the final tick too, without an update
    chunk = k_stop
    if ext:
        chunk = max(1, min(k_stop, _INPUT_CHUNK_DOUBLES // max(1, in_elems * N)))
    bar = interpreter.progress_bar(run.progress, k_stop)
    if bar is not None:
        chunk = min(chunk, max(1, k_stop // 100))
    writer = None
    if log_to is not None:  # chunk buffers, reused: the rows of ticks k..k1-1 start at row 0
        writer = interpreter.log_writer(cd, log_to, log_sig, n_log, N, decimation)
        chunk = min(chunk, writer.chunk_rows() * decimation)
        rows = -(-chunk // decimation) + 1
    else:
        rows = n_log
    with writer if writer is not None else contextlib.nullcontext():
        # member-major (N, rows, ...) buffers; the Results and the writer see them as (rows, N, ...)
        member_major = [np.empty((N, rows, *cd.signals[j].shape)) for j in log_sig]
        buffers = [np.moveaxis(buf, 0, 1) for buf in member_major]
        logs = [(gm.signal_offsets[j], _size(cd.signals[j].shape), buf) for j, buf in zip(log_sig, member_major)]
        t_run = time.perf_counter()
        li, k = 0, 0
        while k < k_stop:
            k1 = min(k + chunk, k_stop)
            tables = [(gm.signal_offsets[j], *_input_table(cd, name, j, providers[name], k, k1, N)) for name, j in ext]
            if writer is None:
                li = crun.ticks(k, k1, n, decimation, li, tables, logs)
            else:
                written = crun.ticks(k, k1, n, decimation, 0, tables, logs)
                writer.write(buffers, written)
                li += written
            if bar is not None:
                bar.update(k1 - k)
            k = k1
        if bar is not None:
            bar.close()
        run_time = time.perf_counter() - t_run
        assert li == n_log, (li, n_log)
        meta = {
            "dt": cd.dt,
            "diagram": cd.name,
            "mode": "compiled",
            "compile_cache": info.cache,
            "compile_cache_where": info.where,
            "compile_time_s": info.compile_time_s,
            "codegen_time_s": 0.0 if memo_hit else prep.codegen_time_s,
            "run_time_s": run_time,
            "library": str(info.path),
        }
        if cd.has_continuous:
            meta["solver"] = run.solver
        if N > 1:  # a batch: how its members ran (lanes.py)
            meta["batch_loop"] = "lanes" if uses_lanes(gm, N) else "members"
            meta["batch_loop_note"] = _loop_note(gm, N)
        if writer is not None:
            meta["total_time_s"] = time.perf_counter() - t_all
            return writer.commit(ctx.batched, cd.aliases, cd.single_output, meta, cd.signal_units)
    t = np.arange(n_log) * decimation * cd.dt
    data = {cd.signals[j].name: buf for j, buf in zip(log_sig, buffers)}
    meta["total_time_s"] = time.perf_counter() - t_all
    return Results(t, data, ctx.batched, cd.aliases, cd.single_output, meta, cd.signal_units)


def _size(shape: tuple[int, ...]) -> int:
    return int(np.prod(shape)) if shape else 1


def _input_table(
    cd: Plan, name: str, j: int, provider: Callable[[np.ndarray], np.ndarray], k0: int, k1: int, N: int
) -> tuple[int, np.ndarray]:
    """The values of exported input ``name`` over ticks k0..k1-1: (size, table (k1-k0, B, size))."""

    sig = cd.signals[j]
    ticks = np.arange(k0, k1)
    arr = np.asarray(provider(ticks), dtype=float)
    if arr.shape == (len(ticks), *sig.shape):
        arr = arr[:, None]
    if (
        arr.ndim != len(sig.shape) + 2
        or arr.shape[0] != len(ticks)
        or arr.shape[2:] != sig.shape
        or arr.shape[1] not in (1, N)
    ):
        raise DiagramError(
            f"signal {sig.name!r}: got values of shape {arr.shape} for {len(ticks)} ticks; declared "
            f"{shape_str(sig.shape)}, so expected {(len(ticks), N, *sig.shape)} or {(len(ticks), 1, *sig.shape)}"
        )
    size = int(np.prod(sig.shape)) if sig.shape else 1
    return size, np.ascontiguousarray(arr.reshape(len(ticks), arr.shape[1], size))


class CExecutor:
    """The C generator as an executor, registered as ``"c"`` (``mode="compiled"``)."""

    name = "c"
    mode = "compiled"

    def unsupported(self, plan: Plan) -> str | None:
        """Why the plan cannot run compiled: blocks without a C emitter, or no C compiler (None: it can)."""
        # a plan's blocks never change: once all have an emitter, a repeated mode="auto" run skips the look
        if not plan.executor_cache.get("c-compilable"):
            if unsupported_blocks(plan):
                return _unsupported_reason(plan)
            plan.executor_cache["c-compilable"] = True
        try:
            find_compiler(None)
        except CodegenError as exc:
            return str(exc)
        return None

    def simulate(self, plan: Plan, run: RunRequest) -> Results:
        """Run ``run`` as one C loop (:func:`simulate_compiled`)."""
        return simulate_compiled(plan, run)

    def stepper(
        self, plan: Plan, params: Mapping[str, Any] | None, *, chunk: int, watch: Sequence[str], solver: str = "ode4"
    ) -> Any:
        """A :class:`~shad_blocks.cgen.stepper.CStepper`: the generated C one tick per call."""
        from .stepper import CStepper

        return CStepper(plan, params, watch=watch, solver=solver)


register_executor(CExecutor())
