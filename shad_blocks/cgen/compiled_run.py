"""The structs of a compiled run and the library that steps them (:class:`CompiledRun`).

A run is an array of ``sb_model`` structs, one per batch member, in one numpy
buffer: :meth:`CompiledRun.create` initialises them in C, writes each
member's parameters and the run constants Python derives (``m->P``,
``m->K``, ``m->U``) and lets C set up the rest; :meth:`CompiledRun.ticks`
runs a chunk of ticks over every member, split between threads at whole lane
groups. How a batch loops and how many threads it takes is the caller's
choice (:mod:`.run` reads its settings and passes both).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.block import Batch
from ..core.errors import SimulationError
from .build import Library
from .emitter import CodegenError
from .interface import K_FIXED, K_TUNABLE, GeneratedModel
from .lanes import LANES
from .source import SOLVER_STAGES
from .support import check_compiled_solver

if TYPE_CHECKING:
    from ..core.context import Context

#: A batched run goes through its ticks in blocks whose log and input rows take about this many bytes.
_BLOCK_BYTES = 256 * 1024


def lane_groups(n_batch: int, lanes: bool) -> int:
    """The parts a batch of ``n_batch`` members splits into at most: lane groups, or members.

    Parameters
    ----------
    n_batch : int
        Members of the batch.
    lanes : bool
        The members run in lanes (groups of :data:`.lanes.LANES`).
    """
    return -(-n_batch // (LANES if lanes else 1))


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


def _member(msg: str, member: int, n: int) -> str:
    return f"{msg} [batch member {member}]" if n > 1 else msg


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
        *,
        lanes: bool,
        n_threads: int,
    ) -> int:
        """Run ticks k0..k1-1 and return the next log row.

        ``inputs``: (S offset, size, table (k1-k0, B, size)); ``logs``: (S offset, size, buffer (N, rows, size)).
        ``lanes``: the members run in lanes (the model has the lane code); ``n_threads``: threads for the
        parts of the batch (at most :func:`lane_groups` parts). The results depend on neither.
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
        unit = LANES if lanes else 1
        groups = lane_groups(n, lanes)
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
