"""Compile a diagram: flatten, validate, sort by feedthrough, schedule, run.

The schedule is data (block order, signal indices, periods), turned into one
generated Python function per diagram structure (``codegen.py``): a loop
with a local variable per signal and no dict look-ups, which is also the
shape of the C code the FMU export and the compiled mode generate.
"""

from __future__ import annotations

import math
import os
import warnings
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .block import Batch, Block, ParamView, is_integer_multiple, shape_str, validate_param_value
from .context import Context
from .diagram import Diagram, Endpoint
from .errors import (
    AlgebraicLoopError,
    BatchSizeError,
    DiagramError,
    ParameterError,
    SampleTimeError,
    SimulationError,
    WiringError,
    suggest,
)
from .results import LogWriter, Results, iter_names
from .stepper import TickStepper

#: Default ceiling on the memory a run's log may take; raise it with ``max_log_bytes``.
DEFAULT_MAX_LOG_BYTES = 4 * 2**30


class CompiledFallbackWarning(UserWarning):
    """``simulate(mode="compiled", fallback=True)`` (or ``"auto"``) ran interpreted instead."""


@dataclass
class Entry:
    """One scheduled (non-source) leaf block."""

    index: int
    path: str
    block: Block
    in_idx: tuple[int, ...]
    out_idx: tuple[int, ...]
    period: int
    stateful: bool


@dataclass
class Signal:
    """One signal: a leaf output port or an exported input of the diagram."""

    name: str
    shape: tuple[int, ...]
    unit: str


class CompiledDiagram:
    """A validated, sorted diagram ready to run (see :meth:`CompiledDiagram.simulate`).

    Parameters
    ----------
    diagram : Diagram
        The diagram to compile (``Diagram.compile()`` makes and caches one).
    """

    def __init__(self, diagram: Diagram) -> None:
        if diagram.dt is None:
            raise DiagramError(f"Diagram {diagram.name!r}: set dt (the base step) to simulate it")
        self.diagram = diagram
        self.dt = float(diagram.dt)
        self._key = diagram.structure_key()
        flat = diagram.flatten()
        self.flat = flat
        self.leaves = flat.leaves

        for name in flat.ext_inputs:
            if name in flat.leaves:
                raise WiringError(
                    f"Diagram {diagram.name!r}: exported input {name!r} has the name of a block; rename one"
                )

        # signals: every leaf output, then every exported input
        self.signals: list[Signal] = []
        self.sig_index: dict[Endpoint, int] = {}
        for path, block in flat.leaves.items():
            for pname, port in block.outputs.items():
                self.sig_index[(path, pname)] = len(self.signals)
                self.signals.append(Signal(f"{path}.{pname}", port.shape, port.unit))
        self.ext_sig: dict[str, int] = {}
        for name, in_port in flat.ext_input_ports.items():
            self.ext_sig[name] = len(self.signals)
            self.signals.append(Signal(name, in_port.shape, in_port.unit))

        driver = self._drivers()
        self.periods = {path: self._period(path, b) for path, b in flat.leaves.items()}
        self.sources = [p for p, b in flat.leaves.items() if b.is_source]
        order = self._sort(driver)
        self.entries: list[Entry] = []
        for i, path in enumerate(order):
            block = flat.leaves[path]
            self.entries.append(
                Entry(
                    index=i,
                    path=path,
                    block=block,
                    in_idx=tuple(driver[(path, p)] for p in block.inputs),
                    out_idx=tuple(self.sig_index[(path, p)] for p in block.outputs),
                    period=self.periods[path],
                    stateful=block.num_states > 0,
                )
            )
        # tables: signals filled per chunk from sources and exported inputs
        self.tables: list[tuple[str, int]] = []  # (source path or "input:NAME", signal index)
        for path in self.sources:
            for pname in flat.leaves[path].outputs:
                self.tables.append((path, self.sig_index[(path, pname)]))
        for name, j in self.ext_sig.items():
            self.tables.append(("input:" + name, j))
        # stateless, time-invariant blocks fed only by tables can be evaluated
        # over a whole chunk at once (the time axis folded into the batch axis)
        table_sigs = {j for _, j in self.tables}
        self.hoistable: list[Entry] = []
        for e in self.entries:
            if (
                not e.stateful
                and e.period == 1
                and getattr(e.block, "time_invariant", False)
                and all(j in table_sigs for j in e.in_idx)
            ):
                self.hoistable.append(e)
                table_sigs.update(e.out_idx)
        self.single_output = {p: f"{p}.{next(iter(b.outputs))}" for p, b in flat.leaves.items() if len(b.outputs) == 1}
        self.aliases = dict(flat.aliases)
        for name, (leaf, port_name) in flat.ext_outputs.items():
            self.aliases.setdefault(name, f"{leaf}.{port_name}")
        self._runners: dict[tuple[Any, ...], tuple[Callable[..., int], list[int]]] = {}
        #: compiled mode: generated models and run constants per parameter set (shad_blocks.cgen.run)
        self._compiled_models: OrderedDict[Any, Any] = OrderedDict()

    # -- structure -------------------------------------------------------------
    def is_stale(self) -> bool:
        """True when the diagram's structure changed since compilation."""
        return self.diagram.structure_key() != self._key

    def _drivers(self) -> dict[Endpoint, int]:
        flat = self.flat
        driver: dict[Endpoint, int] = {}
        for dst, src in flat.connections.items():
            driver[dst] = self.sig_index[src]
        for name, targets in flat.ext_inputs.items():
            for dst in targets:
                driver[dst] = self.ext_sig[name]
        for path, block in flat.leaves.items():
            for pname, port in block.inputs.items():
                if (path, pname) not in driver:
                    candidates = [
                        s.name for s in self.signals if s.shape == port.shape and not s.name.startswith(path + ".")
                    ]
                    hint = (
                        " Candidate outputs of that shape: " + ", ".join(candidates[:8])
                        if candidates
                        else " No output in the diagram has that shape."
                    )
                    raise WiringError(
                        f"Diagram {self.diagram.name!r}: input port {path}.{pname} "
                        f"({type(block).__name__}, {shape_str(port.shape)}) is not connected." + hint
                    )
        return driver

    def _period(self, path: str, block: Block) -> int:
        if block.sample_period is None:
            return 1
        sp = block.sample_period
        if not (isinstance(sp, (int, float)) and math.isfinite(sp) and sp > 0):
            raise SampleTimeError(f"block {path!r}: sample_period must be a positive time, got {sp!r}")
        n = is_integer_multiple(float(sp), self.dt)
        if n is None:
            raise SampleTimeError(
                f"block {path!r}: sample_period {sp!r} s is not an integer multiple of the "
                f"diagram step dt = {self.dt!r} s"
            )
        return n

    def _sort(self, driver: dict[Endpoint, int]) -> list[str]:
        """Order non-source leaves so every feedthrough input is computed first."""
        flat = self.flat
        owner = {j: path for (path, _), j in self.sig_index.items()}
        nodes = [p for p in flat.leaves if p not in self.sources]
        deps: dict[str, dict[str, tuple[str, str]]] = {p: {} for p in nodes}
        for path in nodes:
            block = flat.leaves[path]
            for pname in block.feedthrough_inputs():
                j = driver[(path, pname)]
                up = owner.get(j)
                if up is not None and up in deps:
                    deps[path].setdefault(up, (self.signals[j].name, f"{path}.{pname}"))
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
                raise AlgebraicLoopError(self._loop_message(remaining, deps))
        return order

    def _loop_message(self, remaining: list[str], deps: dict[str, dict[str, tuple[str, str]]]) -> str:
        # walk upstream until a node repeats: that is a cycle
        start = remaining[0]
        path = [start]
        seen = {start: 0}
        node = start
        while True:
            node = next(u for u in deps[node] if u in set(remaining))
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
            f"Diagram {self.diagram.name!r}: algebraic loop through direct-feedthrough ports: "
            + ", ".join(hops)
            + ". Insert a UnitDelay (or a block without direct feedthrough) in the loop."
        )

    # -- contexts ----------------------------------------------------------------
    def create_context(self, params: Mapping[str, Any] | None = None, n_batch: int | None = None) -> Context:
        """Resolve parameters (defaults + ``params`` overrides) and set up a run.

        ``params`` maps ``"block path.parameter"`` to a value (a
        :class:`~shad_blocks.core.block.Batch` for a batched one).
        """
        resolved, N, batched = self._resolve(params, n_batch)
        return self._context(resolved, N, batched)

    def _resolve(
        self, params: Mapping[str, Any] | None, n_batch: int | None
    ) -> tuple[dict[str, dict[str, Any]], int, bool]:
        """Resolved parameters ``{path: {name: value}}``, batch size and whether the run is batched."""
        resolved = {path: {n: p.value for n, p in b.params.items()} for path, b in self.leaves.items()}
        for key, value in (params or {}).items():
            path, _, pname = key.rpartition(".")
            if path not in self.leaves:
                raise ParameterError(f"params: no block {path!r} for {key!r}." + suggest(path, self.leaves))
            block = self.leaves[path]
            if pname not in block.params:
                raise ParameterError(
                    f"params: block {path!r} ({type(block).__name__}) has no parameter {pname!r}."
                    + suggest(pname, block.params)
                )
            validate_param_value(block.params[pname], value, where=f"block {path!r}")
            resolved[path][pname] = value

        sizes = {
            f"{path}.{n}": len(v) for path, vals in resolved.items() for n, v in vals.items() if isinstance(v, Batch)
        }
        batched = bool(sizes) or n_batch is not None
        distinct = set(sizes.values()) | ({n_batch} if n_batch is not None else set())
        if len(distinct) > 1:
            listed = ", ".join(f"{k} (N={v})" for k, v in sizes.items())
            extra = f", n_batch={n_batch}" if n_batch is not None else ""
            raise BatchSizeError(f"batched parameters disagree on the batch size: {listed}{extra}")
        return resolved, (distinct.pop() if distinct else 1), batched

    def _context(self, resolved: dict[str, dict[str, Any]], N: int, batched: bool) -> Context:
        """Run every block's setup and initial state for resolved parameters (see :meth:`create_context`)."""
        consts: dict[str, Any] = {}
        for path, block in self.leaves.items():
            vals: dict[str, Any] = {}
            bset: set[str] = set()
            for name, value in resolved[path].items():
                spec = block.params[name]
                if isinstance(value, Batch):
                    bset.add(name)
                    vals[name] = value.values.astype(float) if spec.numeric else list(value.values)
                elif spec.numeric:
                    vals[name] = np.asarray(value, dtype=float)[None]
                else:
                    vals[name] = [value]
            try:
                consts[path] = block.setup(ParamView(vals, bset, path, self.dt), N, self.dt * self.periods[path])
            except (ValueError, DiagramError) as exc:
                raise _named(exc, f"block {path!r} ({type(block).__name__}): {exc}") from exc

        states = []
        for e in self.entries:
            if e.stateful:
                try:
                    x0 = np.asarray(e.block.initial_state(consts[e.path], N), dtype=float)
                except (ValueError, DiagramError) as exc:
                    msg = f"block {e.path!r} ({type(e.block).__name__}): initial state: {exc}"
                    raise _named(exc, msg) from exc
                if x0.ndim != 2 or x0.shape[1] != e.block.num_states or x0.shape[0] not in (1, N):
                    raise DiagramError(
                        f"block {e.path!r}: initial_state returned shape {x0.shape}, expected "
                        f"({N}, {e.block.num_states}) or (1, {e.block.num_states})"
                    )
                states.append(np.broadcast_to(x0, (N, e.block.num_states)).copy())
            else:
                states.append(np.zeros((N, 0)))
        signals = [np.zeros((1, *s.shape)) for s in self.signals]
        return Context(
            tick=0,
            dt=self.dt,
            n_batch=N,
            batched=batched,
            states=states,
            signals=signals,
            consts=[consts[e.path] for e in self.entries] + [consts[p] for p in self.sources],
            params=resolved,
            hoisted=self._hoist(resolved),
        )

    def _hoist(self, resolved: dict[str, dict[str, Any]]) -> tuple[int, ...]:
        """Hoistable blocks whose parameters are not batched (and whose feeders are hoisted)."""
        out: list[int] = []
        avail = {j for _, j in self.tables}
        for e in self.hoistable:
            if any(isinstance(v, Batch) for v in resolved[e.path].values()):
                continue
            if all(j in avail for j in e.in_idx):
                out.append(e.index)
                avail.update(e.out_idx)
        return tuple(out)

    def _plan(self, hoisted: tuple[int, ...], log_sig: tuple[int, ...]) -> tuple[list[Entry], list[int]]:
        """Blocks run in the step loop, and the table signals the loop reads per tick."""
        hset = set(hoisted)
        loop = [e for e in self.entries if e.index not in hset]
        needed = {j for e in loop for j in e.in_idx} | set(log_sig)
        avail = [j for _, j in self.tables] + [j for e in self.entries if e.index in hset for j in e.out_idx]
        return loop, [j for j in avail if j in needed]

    # -- running -----------------------------------------------------------------
    def simulate(
        self,
        t_end: float,
        *,
        params: Mapping[str, Any] | None = None,
        inputs: Mapping[str, Any] | None = None,
        log: Sequence[str] | str | None = None,
        decimation: int = 1,
        n_batch: int | None = None,
        progress: bool | None = None,
        max_log_bytes: int = DEFAULT_MAX_LOG_BYTES,
        mode: str = "interpreted",
        fallback: bool = False,
        log_to: str | os.PathLike[str] | None = None,
    ) -> Results:
        """Run from t = 0 to ``t_end`` and return the logged signals.

        Parameters
        ----------
        t_end : float
            End time; must be a multiple of dt. Outputs are computed at
            ticks 0..n (n = t_end/dt), states updated n times.
        params : mapping, optional
            ``{"block.param": value}`` overrides (``Batch`` for batched values).
        inputs : mapping, optional
            Values for the diagram's exported inputs: a constant, an array over
            ticks (length n+1) or a callable ``f(t) -> value`` vectorised over t.
        log : str or sequence of str, optional
            Signals to log (``"block"``, ``"block.port"``); default every signal.
        decimation : int
            Log every ``decimation``-th tick.
        n_batch : int, optional
            Force a batched run of this size (every member identical unless
            parameters are batched).
        progress : bool, optional
            Show a progress bar; default: only for long runs on a terminal.
        max_log_bytes : int
            Refuse runs whose in-memory log would exceed this many bytes. A
            log takes 8 bytes x N (batch) x the product of the signal's shape
            per logged signal per logged tick (``n // decimation + 1`` ticks),
            plus 8 bytes per logged tick for ``t``.
        mode : {"interpreted", "compiled", "auto"}
            ``"interpreted"`` (default): the generated Python loop.
            ``"compiled"``: the whole run as one generated C loop (the C code
            generator of the FMU export, built with the system C compiler and
            cached; see :mod:`shad_blocks.cgen.run`); every block needs a C
            emitter. ``"auto"``: compiled when every block has a C emitter,
            else interpreted.
        fallback : bool
            With ``mode="compiled"``: run interpreted, with a warning, when
            the diagram cannot be compiled (instead of raising
            :class:`~shad_blocks.cgen.CodegenError`).
        log_to : path-like, optional
            Stream the log to disk instead of memory: a new (or empty)
            folder that receives one ``.npy`` file per logged signal, of shape
            ``(T, N, *shape)``, plus ``t.npy`` and ``index.json``. Rows are
            written chunk by chunk (resident memory about
            :data:`~shad_blocks.core.results.LOG_CHUNK_BYTES`, whatever the
            run's length; ``max_log_bytes`` does not apply, the free disk
            space is checked instead). The folder is built under a hidden
            name and renamed on success only: an error or an interrupt leaves
            nothing at ``log_to``. The returned results are read-only memory
            maps of the files; :func:`~shad_blocks.core.results.load_log`
            (``Results.load``) opens them again in another process.

        With ``mode="compiled"`` the result's ``meta`` also holds
        ``compile_cache`` (``"hit"`` / ``"miss"``), ``compile_time_s``,
        ``codegen_time_s`` and ``run_time_s``.
        """
        if mode not in ("interpreted", "compiled", "auto"):
            raise ParameterError(f"mode must be 'interpreted', 'compiled' or 'auto', got {mode!r}")
        n = _ticks(t_end, self.dt)
        if n_batch is None:
            n_batch = self._batch_of_inputs(inputs or {}, n)
        if not (isinstance(decimation, (int, np.integer)) and decimation >= 1):
            raise ParameterError(f"decimation must be a positive integer, got {decimation!r}")
        fallback_reason = None
        if mode != "interpreted":
            from ..cgen import CodegenError
            from ..cgen import run as crun

            bad = crun.unsupported_blocks(self)
            if bad and mode == "auto":  # documented: auto runs such diagrams interpreted, silently
                fallback_reason = "no C emitter for " + ", ".join(f"block {p!r} ({t})" for p, t in bad)
            else:
                try:
                    return crun.simulate_compiled(
                        self,
                        params,
                        n_batch,
                        n,
                        inputs or {},
                        log,
                        decimation,
                        progress,
                        max_log_bytes,
                        log_to=log_to,
                    )
                except CodegenError as exc:  # no C emitter, a batch differing in a built-in value, no compiler
                    if mode == "compiled" and not fallback:
                        raise
                    fallback_reason = str(exc)
                    how = "mode='compiled', fallback=True" if mode == "compiled" else "mode='auto'"
                    warnings.warn(f"simulate({how}): running interpreted: {exc}", CompiledFallbackWarning, stacklevel=3)
        ctx = self.create_context(params, n_batch)
        providers = self._input_providers(inputs or {}, n, ctx.n_batch)
        log_sig = self._log_selection(log)
        n_log = n // decimation + 1
        meta: dict[str, Any] = {"dt": self.dt, "diagram": self.diagram.name}
        if fallback_reason is not None:
            meta["mode"] = "interpreted"
            meta["fallback_reason"] = fallback_reason
        if log_to is not None:
            writer = self.log_writer(log_to, log_sig, n_log, ctx.n_batch, decimation)
            with writer:
                self._advance_streamed(ctx, n, providers, log_sig, decimation, writer, progress)
                return writer.commit(ctx.batched, self.aliases, self.single_output, meta)
        self._check_log_size(n_log, ctx.n_batch, log_sig, max_log_bytes)
        buffers = [np.empty((n_log, ctx.n_batch, *self.signals[j].shape)) for j in log_sig]
        li = self.advance(
            ctx, n, providers=providers, log=(log_sig, buffers, decimation), progress=progress, final_outputs=True
        )
        assert li == n_log or not log_sig, (li, n_log)
        t = np.arange(n_log) * decimation * self.dt
        data = {self.signals[j].name: buf for j, buf in zip(log_sig, buffers)}
        return Results(t, data, ctx.batched, self.aliases, self.single_output, meta)

    def log_writer(
        self, path: str | os.PathLike[str], log_sig: Sequence[int], n_log: int, n_batch: int, decimation: int
    ) -> LogWriter:
        """The :class:`~shad_blocks.core.results.LogWriter` of a run streaming ``log_sig`` to ``path``."""
        signals = [(self.signals[j].name, self.signals[j].shape) for j in log_sig]
        return LogWriter(path, signals, n_log, n_batch, (decimation, self.dt))

    def _advance_streamed(
        self,
        ctx: Context,
        n: int,
        providers: Mapping[str, Callable[[np.ndarray], np.ndarray]],
        log_sig: list[int],
        dec: int,
        writer: LogWriter,
        progress: bool | None,
    ) -> None:
        """Run ticks 0..n in pieces whose log rows fit the writer's chunk, writing each piece's rows."""
        rows = writer.chunk_rows()
        buffers = [np.empty((rows + 1, ctx.n_batch, *self.signals[j].shape)) for j in log_sig]
        piece = rows * dec  # a multiple of dec: every piece starts on a logged tick
        bar = _progress(progress, n + 1)
        done = 0
        while True:
            step = min(piece, n - done)
            last = done + step == n
            li = self.advance(
                ctx, step, providers=providers, log=(log_sig, buffers, dec), progress=False, final_outputs=last
            )
            k_end = done + step + (1 if last else 0)
            logged = -(-k_end // dec) - (-(-done // dec))  # ticks k in [done, k_end) with k % dec == 0
            assert li == logged or not log_sig, (li, logged)
            writer.write(buffers, logged)
            if bar is not None:
                bar.update(k_end - done)
            done += step
            if last:
                break
        if bar is not None:
            bar.close()

    def _check_log_size(self, n_log: int, n_batch: int, log_sig: Sequence[int], max_log_bytes: int) -> None:
        nbytes = n_log * n_batch * sum(8 * int(np.prod(self.signals[j].shape)) for j in log_sig)
        if nbytes > max_log_bytes:
            raise DiagramError(
                f"the log would take {nbytes / 2**30:.2f} GiB (limit {max_log_bytes / 2**30:.2f} GiB): "
                "log fewer signals (log=[...]), decimate (decimation=...), stream it to disk "
                "(log_to=FOLDER: one .npy per signal, memory bounded by the chunk size), or raise max_log_bytes"
            )

    def stepper(
        self, params: Mapping[str, Any] | None = None, chunk: int = 1000, watch: Sequence[str] = ()
    ) -> TickStepper:
        """A :class:`~shad_blocks.core.stepper.TickStepper`: this diagram one tick at a time, inputs held.

        The per-tick entry point for loops that get their inputs as they go
        (the live runner, an emulated plant, a co-simulation master).

        Parameters
        ----------
        params : mapping, optional
            Parameter overrides (one member: batched values are refused).
        chunk : int
            Ticks of source values computed at once.
        watch : sequence of str
            Signals to keep current after every step besides the exported outputs.

        Returns
        -------
        TickStepper
            With a fresh context at tick 0.
        """
        return TickStepper(self, params, chunk=chunk, watch=watch)

    def advance(
        self,
        ctx: Context,
        n_ticks: int,
        *,
        providers: Mapping[str, Callable[[np.ndarray], np.ndarray]] | None = None,
        log: tuple[list[int], list[np.ndarray], int] | None = None,
        progress: bool | None = None,
        final_outputs: bool = True,
        chunk: int | None = None,
    ) -> int:
        """Advance ``ctx`` by ``n_ticks`` base steps (the engine under every mode).

        Each tick computes outputs in schedule order, logs, then updates every
        state from the old one. With ``final_outputs`` the outputs at the new
        tick are computed too (what an FMU reports after doStep). Returns the
        number of logged rows.
        """
        providers = dict(providers or {})
        missing = [name for name in self.ext_sig if name not in providers]
        if missing:
            raise WiringError(
                f"Diagram {self.diagram.name!r}: no value for exported input(s) {missing}: "
                "pass inputs={name: value} (a constant, an array over ticks or a function of t)"
            )
        log_sig, buffers, dec = log if log is not None else ([], [], 1)
        runner, table_sigs = self._runner(tuple(log_sig), dec != 1, ctx.hoisted)
        k_start = ctx.tick
        k_stop = k_start + n_ticks + (1 if final_outputs else 0)
        k_up = k_start + n_ticks  # no update at the final-output tick
        tab_elems = sum(int(np.prod(self.signals[j].shape)) for _, j in self.tables) or 1
        if chunk is None:
            chunk = int(max(1, min(4096, 4_000_000 // (tab_elems * ctx.n_batch))))
        li = 0
        k = k_start
        bar = _progress(progress, k_stop - k_start)
        first = not ctx.checked
        while k < k_stop:
            k1 = min(k + chunk, k_stop)
            filled = self._fill_tables(ctx, k, k1, providers)
            tables = [filled[j] for j in table_sigs]
            if first:
                li = self._checked_tick(ctx, k, k_up, filled, log_sig, buffers, dec, li)
                ctx.checked = True
                first = False
                if k1 > k + 1:
                    li = runner(
                        k + 1,
                        k1,
                        k_up,
                        self.dt,
                        ctx.signals,
                        ctx.states,
                        ctx.consts,
                        [tb[1:] for tb in tables],
                        buffers,
                        li,
                        dec,
                    )
            else:
                li = runner(k, k1, k_up, self.dt, ctx.signals, ctx.states, ctx.consts, tables, buffers, li, dec)
            if bar is not None:
                bar.update(k1 - k)
            k = k1
        if bar is not None:
            bar.close()
        ctx.tick = k_up
        return li

    # -- pieces of a run -----------------------------------------------------------
    def _fill_tables(
        self, ctx: Context, k0: int, k1: int, providers: Mapping[str, Callable[[np.ndarray], np.ndarray]]
    ) -> dict[int, np.ndarray]:
        """Values over ticks k0..k1-1 of sources, exported inputs and hoisted blocks."""
        ticks = np.arange(k0, k1)
        out: dict[int, np.ndarray] = {}
        nsched = len(self.entries)
        cache: dict[str, tuple[np.ndarray, ...]] = {}
        for src, j in self.tables:
            sig = self.signals[j]
            if src.startswith("input:"):
                name = src[6:]
                arr = np.asarray(providers[name](ticks), dtype=float)
                want = (len(ticks), *sig.shape)
                if arr.shape == want:
                    arr = arr[:, None]
            else:
                if src not in cache:
                    block = self.leaves[src]
                    per = self.periods[src]
                    held = ticks if per == 1 else (ticks // per) * per
                    c = ctx.consts[nsched + self.sources.index(src)]
                    try:
                        vals = block.source_output(held, self.dt, c)
                    except Exception as exc:
                        raise SimulationError(
                            f"block {src!r} ({type(block).__name__}) raised {type(exc).__name__}: {exc} "
                            f"while computing ticks {k0}..{k1 - 1} (t = {k0 * self.dt:g} s..)"
                        ) from exc
                    if not isinstance(vals, tuple):
                        raise DiagramError(f"block {src!r}: source_output must return a tuple of arrays")
                    cache[src] = vals
                port_i = list(self.leaves[src].outputs).index(sig.name.rpartition(".")[2])
                arr = np.asarray(cache[src][port_i], dtype=float)
            if (
                arr.ndim != len(sig.shape) + 2
                or arr.shape[0] != len(ticks)
                or arr.shape[2:] != sig.shape
                or arr.shape[1] not in (1, ctx.n_batch)
            ):
                raise DiagramError(
                    f"signal {sig.name!r}: got values of shape {arr.shape} for {len(ticks)} ticks; declared "
                    f"{shape_str(sig.shape)}, so expected {(len(ticks), ctx.n_batch, *sig.shape)} "
                    f"or {(len(ticks), 1, *sig.shape)}"
                )
            out[j] = arr
        for i in ctx.hoisted:
            e = self.entries[i]
            ins = [out[j] for j in e.in_idx]
            B = max(a.shape[1] for a in ins)
            folded = tuple(np.broadcast_to(a, (a.shape[0], B, *a.shape[2:])).reshape(-1, *a.shape[2:]) for a in ins)
            try:
                vals = e.block.output(k0 * self.dt, None, folded, ctx.consts[i])
            except Exception as exc:
                raise _failure(self, e, k0, exc) from exc
            for j, v in zip(e.out_idx, vals):
                v = np.asarray(v, dtype=float)
                out[j] = np.broadcast_to(v, (len(ticks) * B, *self.signals[j].shape)).reshape(
                    len(ticks), B, *self.signals[j].shape
                )
        return out

    def _checked_tick(
        self,
        ctx: Context,
        k: int,
        k_up: int,
        filled: dict[int, np.ndarray],
        log_sig: list[int],
        buffers: list[np.ndarray],
        dec: int,
        li: int,
    ) -> int:
        """Run one tick through the plain interpreter, checking every block's returns."""
        S, X, C = ctx.signals, ctx.states, ctx.consts
        t = k * self.dt
        for _, j in self.tables:
            S[j] = filled[j][0]
        for e in self.entries:
            if k % e.period:
                continue
            u = tuple(S[j] for j in e.in_idx)
            if not e.out_idx:
                continue
            try:
                outs = e.block.output(t, X[e.index] if e.stateful else None, u, C[e.index])
            except Exception as exc:
                raise _failure(self, e, k, exc) from exc
            if not isinstance(outs, tuple) or len(outs) != len(e.out_idx):
                raise DiagramError(
                    f"block {e.path!r} ({type(e.block).__name__}): output() must return a tuple of "
                    f"{len(e.out_idx)} arrays, got {type(outs).__name__}"
                )
            for j, v in zip(e.out_idx, outs):
                v = np.asarray(v, dtype=float)
                sig = self.signals[j]
                if v.shape[1:] != sig.shape or v.shape[:1] not in ((1,), (ctx.n_batch,)):
                    raise DiagramError(
                        f"block {e.path!r}: output {sig.name!r} returned shape {v.shape}; declared "
                        f"{shape_str(sig.shape)}, so expected {(ctx.n_batch, *sig.shape)} or {(1, *sig.shape)}"
                    )
                S[j] = v
        if log_sig and k % dec == 0:
            for j, buf in zip(log_sig, buffers):
                buf[li] = S[j]
            li += 1
        if k < k_up:
            for e in self.entries:
                if e.stateful and k % e.period == 0:
                    u = tuple(S[j] for j in e.in_idx)
                    try:
                        xn = e.block.update(t, X[e.index], u, C[e.index])
                    except Exception as exc:
                        raise _failure(self, e, k, exc) from exc
                    xn = np.asarray(xn, dtype=float)
                    if xn.shape != (ctx.n_batch, e.block.num_states):
                        raise DiagramError(
                            f"block {e.path!r}: update() returned shape {xn.shape}, expected "
                            f"({ctx.n_batch}, {e.block.num_states})"
                        )
                    X[e.index] = xn
        return li

    def _runner(
        self, log_sig: tuple[int, ...], decimated: bool, hoisted: tuple[int, ...]
    ) -> tuple[Callable[..., int], list[int]]:
        """The generated loop for this log selection and hoisting (cached)."""
        key = (log_sig, decimated, hoisted)
        if key not in self._runners:
            from .codegen import make_runner

            loop, table_sigs = self._plan(hoisted, log_sig)
            self._runners[key] = (make_runner(self, loop, table_sigs, list(log_sig), decimated), table_sigs)
        return self._runners[key]

    def _log_selection(self, log: Sequence[str] | str | None) -> list[int]:
        if log is None:
            return list(range(len(self.signals)))
        by_name = {s.name: j for j, s in enumerate(self.signals)}
        out = []
        for name in iter_names(log):
            full = self.aliases.get(name, self.single_output.get(name, name))
            if full not in by_name:
                known = list(by_name) + list(self.single_output) + list(self.aliases)
                block = name.partition(".")[0]
                hint = ""
                if block in self.leaves and len(self.leaves[block].outputs) > 1:
                    hint = f" Block {block!r} has several outputs: name one of {list(self.leaves[block].outputs)}."
                raise WiringError(f"log: no signal {name!r}.{hint}" + suggest(name, known))
            out.append(by_name[full])
        return out

    def _batch_of_inputs(self, inputs: Mapping[str, Any], n: int) -> int | None:
        """Batch size implied by input arrays of shape (n+1, N, *shape), if any."""
        sizes = set()
        for name, spec in inputs.items():
            if name in self.ext_sig and not callable(spec):
                shape = self.signals[self.ext_sig[name]].shape
                arr = np.asarray(spec)
                if arr.ndim == len(shape) + 2 and arr.shape[0] == n + 1 and arr.shape[2:] == shape:
                    sizes.add(arr.shape[1])
        if len(sizes) > 1:
            raise BatchSizeError(f"inputs: batched input arrays disagree on the batch size: {sorted(sizes)}")
        return sizes.pop() if sizes else None

    def _input_providers(
        self, inputs: Mapping[str, Any], n: int, N: int
    ) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
        providers: dict[str, Callable[[np.ndarray], np.ndarray]] = {}
        for name, spec in inputs.items():
            if name not in self.ext_sig:
                raise WiringError(
                    f"inputs: diagram {self.diagram.name!r} has no exported input {name!r}."
                    + suggest(name, self.ext_sig)
                )
            providers[name] = input_provider(name, spec, self.signals[self.ext_sig[name]].shape, n, self.dt)
        return providers


def input_provider(
    name: str, spec: Any, shape: tuple[int, ...], n: int, dt: float
) -> Callable[[np.ndarray], np.ndarray]:
    """Turn a user's input value into ``f(ticks) -> (len, [B,] *shape)``."""
    if callable(spec):

        def from_fn(ticks: np.ndarray) -> np.ndarray:
            v = np.asarray(spec(ticks * dt), dtype=float)
            if v.shape == shape and len(ticks) != 1:
                raise DiagramError(f"input {name!r}: the function must be vectorised over t (got shape {v.shape})")
            return v.reshape(len(ticks), *v.shape[1:]) if v.ndim else np.full((len(ticks), *shape), float(v))

        return from_fn
    arr = np.asarray(spec, dtype=float)
    if arr.shape == shape:
        return lambda ticks: np.broadcast_to(arr, (len(ticks), *shape))
    per_tick = arr.ndim >= 1 and arr.shape[0] == n + 1
    if per_tick and (arr.shape[1:] == shape or (arr.ndim == len(shape) + 2 and arr.shape[2:] == shape)):
        return lambda ticks: arr[ticks]
    raise DiagramError(
        f"input {name!r}: expected a constant of shape {shape} or an array of {n + 1} samples "
        f"(one per tick), got shape {arr.shape}"
    )


def _named(exc: BaseException, message: str) -> Exception:
    """The same kind of error with a message that names the block (ParameterError for plain ValueErrors)."""
    if isinstance(exc, DiagramError):
        try:
            return type(exc)(message)
        except TypeError:  # a subclass with another constructor: keep its class in the chain only
            return ParameterError(message)
    return ParameterError(message)


def _ticks(t_end: float, dt: float) -> int:
    if not (isinstance(t_end, (int, float, np.floating)) and math.isfinite(t_end) and t_end >= 0):
        raise ParameterError(f"t_end must be a finite time >= 0, got {t_end!r}")
    n = round(t_end / dt)
    if not math.isclose(n * dt, t_end, rel_tol=1e-9, abs_tol=1e-12):
        raise ParameterError(f"t_end = {t_end!r} s is not a multiple of dt = {dt!r} s")
    return int(n)


def _failure(cd: CompiledDiagram, e: Entry, k: int, exc: Exception) -> SimulationError:
    return SimulationError(
        f"block {e.path!r} ({type(e.block).__name__}) raised {type(exc).__name__}: {exc} "
        f"at tick {k} (t = {k * cd.dt:g} s)"
    )


def _progress(progress: bool | None, total: int) -> Any:
    if progress is False or (progress is None and total < 200_000):
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="tick", disable=None if progress is None else False, leave=False)
