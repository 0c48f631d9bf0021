"""Compiled execution: the whole run as one generated C loop (``simulate(mode="compiled")``).

The C model of the diagram comes from the same generator as the FMU export
(:func:`.model.build_model` with ``runtime=True``); this module adds the run
wrapper around it, builds it with the system C compiler into a shared
library, loads it with :mod:`ctypes` and runs it on the context that
``CompiledDiagram.create_context`` made.

This module holds the loop driver (:func:`simulate_compiled`, the executor
:class:`CExecutor`) and the settings a user may change between runs
(:data:`THREADS`, :data:`BATCH_LOOP`), with every function that reads them;
the structs and their ctypes calls are in :mod:`.compiled_run`, the memo in
:mod:`.memo`, the refusals in :mod:`.support`, all importable from here too.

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
  (diagram, parameters, batch size) is memoised on the plan (:mod:`.memo`),
  found for a repeated run of the defaults in one comparison, whatever the
  block count.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..core import interpreter
from ..core.block import shape_str
from ..core.errors import DiagramError
from ..core.executors import RunRequest, register_executor
from ..core.plan import Plan
from ..core.results import Results
from .build import CFLAGS as CFLAGS  # re-exported: the build of a run, as it was imported before
from .build import BuildInfo, find_compiler, loaded
from .build import cache_dir as cache_dir
from .build import clear_cache as clear_cache
from .build import host_cflags as host_cflags
from .build import library as library
from .build import run_source as run_source
from .compiled_run import CompiledRun as CompiledRun
from .compiled_run import lane_groups
from .emitter import CodegenError
from .lanes import LANES as LANES
from .memo import _Prepared, lane_variant
from .memo import prepared as prepared
from .model import GeneratedModel as GeneratedModel
from .model import build_model as build_model
from .support import FALLBACK_HINT as FALLBACK_HINT
from .support import _unsupported_reason
from .support import check_compilable as check_compilable
from .support import check_compiled_solver as check_compiled_solver
from .support import unsupported_blocks as unsupported_blocks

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


# -- how a batch loops (the settings above, read at call time) ------------------------
def for_batch_loop(cd: Plan, prep: _Prepared) -> _Prepared:
    """``prep`` (of :func:`.memo.prepared`), or, for a batch that runs in lanes (:data:`BATCH_LOOP`), its
    variant with the lane code (:func:`.memo.lane_variant`: built once, so a single run or a stepper never
    pays gcc's time for it)."""
    return lane_variant(cd, prep) if _wants_lanes(prep.gm, prep.ctx.n_batch) else prep


def _batch_loop() -> str:
    if BATCH_LOOP not in ("auto", "lanes", "members"):
        raise ValueError(f"shad_blocks.cgen.run.BATCH_LOOP = {BATCH_LOOP!r}: use 'auto', 'lanes' or 'members'")
    return BATCH_LOOP


def _wants_lanes(gm: GeneratedModel, n_batch: int) -> bool:
    """Whether :data:`BATCH_LOOP` runs a batch of ``n_batch`` members of ``gm`` in lanes (with the lane code)."""
    loop = _batch_loop()
    if loop == "members" or gm.lane_blocker != "" or n_batch < _LANE_MIN:
        return False
    return not (loop == "auto" and gm.lanes_per_member)


def uses_lanes(gm: GeneratedModel, n_batch: int) -> bool:
    """Whether a compiled batch of ``n_batch`` members of ``gm`` runs in lanes (:data:`BATCH_LOOP`)."""
    return _wants_lanes(gm, n_batch) and gm.has_lanes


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


def _ticks_threads(gm: GeneratedModel, n_batch: int, ticks: int) -> int:
    """Threads for ``ticks`` ticks of a batch of ``n_batch`` members (split at whole lane groups in lanes)."""
    return _threads(lane_groups(n_batch, uses_lanes(gm, n_batch)), ticks, n_batch)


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
            lanes=uses_lanes(gm, N),
            n_threads=_ticks_threads(gm, N, 1),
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
            lanes, n_threads = uses_lanes(gm, N), _ticks_threads(gm, N, k1 - k)
            if writer is None:
                li = crun.ticks(k, k1, n, decimation, li, tables, logs, lanes=lanes, n_threads=n_threads)
            else:
                written = crun.ticks(k, k1, n, decimation, 0, tables, logs, lanes=lanes, n_threads=n_threads)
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
