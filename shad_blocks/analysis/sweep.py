"""Parameter sweeps: many runs of one diagram, one tidy table of metrics.

:func:`sweep` expands a full-factorial ``grid``, an explicit list of
``cases`` and/or noise ``seeds`` into N *members*, runs them as batched
simulations (every swept parameter passed as a :class:`~shad_blocks.Batch`
over the members), applies ``metrics`` to each run's results and returns a
pandas DataFrame: one row per member, one column per swept parameter, one
per metric.

Small sweeps are ONE batched run in this process. Large ones are split into
chunks of at most ``chunk_size`` members, run one after the other here, on
``processes`` local worker processes, or on a Dask distributed cluster
(``scheduler=``). Because a batched run equals its members' single runs bit
for bit, the table does not depend on how the members were chunked or where
they ran.

Member order: the grid's combinations in row-major order (the last key
varies fastest), or the cases in the order given; each crossed with the seed
replicates (innermost).

>>> import control, shad_blocks as sb
>>> def build():
...     d = sb.Diagram("adm", dt=0.01)
...     d.add("force", sb.Step(amplitude=10.0))
...     d.add("adm", sb.TransferFunction(control.tf([1.0], [100.0, 100.0])))
...     d.add("pos", sb.Integrator())
...     d.connect("force", "adm"); d.connect("adm", "pos")
...     return d
>>> def final_position(res):
...     return {"x_end": res["pos"][:, -1]}
>>> table = sb.sweep(build, grid={"force.amplitude": [1.0, 2.0], "pos.x0": [0.0, 1.0]},
...                  t_end=1.0, metrics=final_position)
>>> table.columns.tolist()
['force.amplitude', 'pos.x0', 'x_end']
>>> len(table)
4
"""

from __future__ import annotations

import io
import itertools
import math
import multiprocessing
import pickle
import sys
import threading
import uuid
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.block import Batch, validate_param_value
from ..core.compile import DEFAULT_MAX_LOG_BYTES, ticks_of
from ..core.diagram import Diagram
from ..core.errors import BatchSizeError, DiagramError, ParameterError, SimulationError
from ..core.results import Results

#: Default ceiling on the log of one chunk; a larger sweep is split into chunks.
DEFAULT_CHUNK_BYTES = 512 * 2**20

#: With ``progress=None`` a bar over chunks is shown from this many chunks on.
AUTO_PROGRESS_CHUNKS = 4


class SweepError(ValueError):
    """A sweep is specified wrongly (empty grid, grid and cases both given, bad metrics, ...)."""


# -- the public function ---------------------------------------------------------------------------------------


def sweep(
    build: Diagram | Callable[[], Diagram],
    grid: Mapping[str, Sequence[Any]] | None = None,
    cases: Sequence[Mapping[str, Any]] | None = None,
    seeds: Mapping[str, Sequence[Any]] | None = None,
    *,
    t_end: float,
    metrics: Callable[[Results], Any],
    log: Sequence[str] | str | None = None,
    chunk_size: int | None = None,
    processes: int | None = None,
    scheduler: Any = None,
    progress: bool | None = None,
) -> Any:
    """Run every member of a sweep and return one row of metrics per member.

    Parameters
    ----------
    build : Diagram or callable
        The diagram, or a function of no arguments returning it. Runs on
        worker processes or Dask load it from a pickle: pass a module-level
        function or a :func:`functools.partial` of one (with cloudpickle
        installed, which comes with Dask, lambdas and notebook functions work
        too). Its parameters must not be batched themselves: the sweep makes
        the batch.
    grid : dict, optional
        ``{"block path.param": [values, ...]}``: the full factorial of the lists.
    cases : list of dict, optional
        An explicit list of members, each ``{"block path.param": value}``,
        all setting the same parameters (or a DataFrame, one case per row).
        Not together with ``grid``.
    seeds : dict, optional
        ``{"noise block path.seed": [seeds, ...]}``: replicates crossed with
        every grid point or case. Several lists are zipped (replicate r takes
        the r-th seed of each), so they must have the same length.
    t_end : float
        Simulated time of each run, in seconds (a multiple of the base step).
    metrics : callable
        ``metrics(results) -> {name: array of shape (n,)}`` (or a DataFrame of
        n rows), one value per member of the batched ``results`` it gets
        (``results[name]`` has shape ``(n, T, ...)``, member-major and
        C-contiguous, so reductions over time round alike in every chunk).
    log : str or list of str, optional
        Signals to log (default: all). Logging only what ``metrics`` reads
        saves memory and lets more members go in one chunk.
    chunk_size : int, optional
        At most this many members per batched run. Default: all members in
        one run, split only to keep each run's log under
        ``DEFAULT_CHUNK_BYTES`` and, with ``processes``/``scheduler``, into
        one chunk per worker. Chunks are balanced (their sizes differ by at
        most one).
    processes : int, optional
        Run the chunks on this many local worker processes
        (:class:`concurrent.futures.ProcessPoolExecutor`; fork-server start
        method, spawn where there is none).
    scheduler : str or distributed.Client, optional
        Run the chunks on a Dask distributed cluster: a scheduler address such
        as ``"tcp://127.0.0.1:8786"`` (a client is opened and closed) or a
        :class:`distributed.Client` (left open). Needs
        ``pip install "shad-blocks[distributed]"``.
    progress : bool, optional
        A tqdm bar over chunks: ``None`` shows one from
        ``AUTO_PROGRESS_CHUNKS`` chunks on (on a terminal); ``True``
        forces it, ``False`` hides every bar. A single in-process run passes
        ``progress`` to :meth:`Diagram.simulate` instead.

    Returns
    -------
    pandas.DataFrame
        Indexed by member number (``"member"``); the swept parameters as
        columns named by their keys (array values as tuples), then the
        metrics.

    Raises
    ------
    SweepError
        Empty grid or cases, grid and cases both given, overlapping keys,
        metrics of the wrong length, ...
    ParameterError, BatchSizeError, WiringError
        From the diagram, with the sweep's context: unknown block or
        parameter, an invalid value (naming it), a parameter batched in the
        diagram itself, an unknown logged signal.
    """
    if not callable(metrics):
        raise TypeError(f"sweep: metrics must be a function of the results, got {type(metrics).__name__}")
    keys, columns, origin = _members(grid, cases, seeds)
    n_members = len(next(iter(columns.values())))
    _check_execution(chunk_size, processes, scheduler)

    diagram = _diagram_of(build)
    cd = _compile(diagram)
    try:
        n_ticks = ticks_of(t_end, cd.dt)
        log_sig = cd.plan.log_selection(log)
    except DiagramError as exc:
        raise _with_context(exc, "sweep") from exc
    _check_parameters(cd, keys, columns, origin)
    remote = processes is not None or scheduler is not None
    payload = _payload(build, metrics) if remote else None  # unpicklable? say so before starting anything

    client, own_client = _dask_client(scheduler) if scheduler is not None else (None, False)
    try:
        if client is not None:
            workers = _dask_workers(client)
        else:
            workers = processes or 1
        bytes_per_member = (n_ticks + 1) * sum(8 * math.prod(cd.signals[j].shape) for j in log_sig)
        size = _chunk_size(n_members, chunk_size, workers, bytes_per_member)
        bounds = _balanced(n_members, size)
        token = uuid.uuid4().hex
        tasks = [
            _Task(token, t_end, log, {k: columns[k][a:b] for k in keys}, a, b, len(bounds), i)
            for i, (a, b) in enumerate(bounds)
        ]
        bar = _bar(progress, len(tasks), single_here=not remote and len(tasks) == 1)
        try:
            if client is not None and payload is not None:
                outs = _run_dask(client, payload, tasks, bar)
            elif processes is not None and payload is not None:
                outs = _run_processes(payload, tasks, processes, bar)
            else:
                # one run: the core's bar over ticks as asked; several: theirs (auto) only without ours
                inner = False if progress is False or bar is not None else progress
                outs = []
                for task in tasks:
                    outs.append(_simulate_chunk(diagram, metrics, task, inner))
                    if bar is not None:
                        bar.update(1)
        finally:
            if bar is not None:
                bar.close()
    finally:
        if own_client and client is not None:
            client.close()
    return _table(keys, columns, outs)


# -- the members ------------------------------------------------------------------------------------------------


def _values(where: str, values: Any) -> list[Any]:
    if isinstance(values, (str, bytes, Mapping)) or not hasattr(values, "__iter__") or np.ndim(values) == 0:
        raise TypeError(
            f"sweep: {where} must be a list of values, got {type(values).__name__} {values!r} "
            "(wrap a single value in a list)"
        )
    out = list(values)
    if not out:
        raise SweepError(f"sweep: {where} has no values")
    return out


def _check_key(where: str, key: Any) -> str:
    if not isinstance(key, str) or "." not in key:
        raise SweepError(
            f"sweep: {where} key {key!r} must name a parameter as 'block path.parameter' "
            "(e.g. 'adm.B', 'robot/ft.seed')"
        )
    return key


def _members(
    grid: Mapping[str, Sequence[Any]] | None,
    cases: Sequence[Mapping[str, Any]] | None,
    seeds: Mapping[str, Sequence[Any]] | None,
) -> tuple[list[str], dict[str, list[Any]], dict[str, str]]:
    """Swept keys (column order), their value per member, and where each key came from."""
    if grid is not None and cases is not None:
        raise SweepError("sweep: give grid= (a full factorial) or cases= (an explicit list), not both")
    if grid is None and cases is None and seeds is None:
        raise SweepError("sweep: nothing to sweep: give grid=, cases= or seeds=")
    points: list[dict[str, Any]] = [{}]
    point_keys: list[str] = []
    origin: dict[str, str] = {}
    if grid is not None:
        if not isinstance(grid, Mapping):
            raise TypeError(f"sweep: grid must be a dict {{'block.param': [values]}}, got {type(grid).__name__}")
        if not grid:
            raise SweepError("sweep: grid is empty: give at least one 'block.param': [values] entry")
        point_keys = [_check_key("grid", k) for k in grid]
        lists = [_values(f"grid[{k!r}]", v) for k, v in grid.items()]
        points = [dict(zip(point_keys, combo)) for combo in itertools.product(*lists)]
        origin.update({k: "grid" for k in point_keys})
    elif cases is not None:
        if _is_dataframe(cases):
            cases = cases.to_dict("records")  # type: ignore[attr-defined]
        if isinstance(cases, (str, bytes, Mapping)) or not hasattr(cases, "__iter__"):
            raise TypeError(f"sweep: cases must be a list of dicts, got {type(cases).__name__}")
        cases = list(cases)
        if not cases:
            raise SweepError("sweep: cases is empty: give at least one {'block.param': value} case")
        for i, case in enumerate(cases):
            if not isinstance(case, Mapping):
                raise TypeError(f"sweep: cases[{i}] must be a dict {{'block.param': value}}, got {type(case).__name__}")
        if not cases[0]:
            raise SweepError("sweep: cases[0] is empty: every case must set at least one parameter")
        point_keys = [_check_key("cases", k) for k in cases[0]]
        for i, case in enumerate(cases[1:], start=1):
            if set(case) != set(point_keys):
                missing = [k for k in point_keys if k not in case]
                extra = [k for k in case if k not in point_keys]
                raise SweepError(
                    f"sweep: cases[{i}] sets other parameters than cases[0]; every case must set the same ones "
                    f"(missing: {missing}, extra: {extra})"
                )
        points = [dict(case) for case in cases]
        origin.update({k: "cases" for k in point_keys})
    replicates: list[dict[str, Any]] = [{}]
    seed_keys: list[str] = []
    if seeds is not None:
        if not isinstance(seeds, Mapping):
            raise TypeError(f"sweep: seeds must be a dict {{'block.seed': [seeds]}}, got {type(seeds).__name__}")
        if not seeds:
            raise SweepError("sweep: seeds is empty: give at least one 'block.seed': [seeds] entry")
        seed_keys = [_check_key("seeds", k) for k in seeds]
        clash = [k for k in seed_keys if k in origin]
        if clash:
            raise SweepError(f"sweep: {clash} given both in seeds and in {origin[clash[0]]}")
        lists = [_values(f"seeds[{k!r}]", v) for k, v in seeds.items()]
        lengths = {k: len(v) for k, v in zip(seed_keys, lists)}
        if len(set(lengths.values())) > 1:
            raise SweepError(
                f"sweep: the seeds lists are zipped into replicates, so they need the same length; got {lengths}"
            )
        replicates = [dict(zip(seed_keys, rep)) for rep in zip(*lists)]
        origin.update({k: "seeds" for k in seed_keys})
    keys = point_keys + seed_keys
    columns: dict[str, list[Any]] = {k: [] for k in keys}
    for point in points:
        for rep in replicates:
            for k in point_keys:
                columns[k].append(point[k])
            for k in seed_keys:
                columns[k].append(rep[k])
    return keys, columns, origin


# -- checks before anything runs ----------------------------------------------------------------------------------


def _check_execution(chunk_size: Any, processes: Any, scheduler: Any) -> None:
    if chunk_size is not None and not (isinstance(chunk_size, (int, np.integer)) and chunk_size >= 1):
        raise SweepError(f"sweep: chunk_size must be a positive number of members, got {chunk_size!r}")
    if processes is not None and not (isinstance(processes, (int, np.integer)) and processes >= 1):
        raise SweepError(f"sweep: processes must be a positive number of worker processes, got {processes!r}")
    if processes is not None and scheduler is not None:
        raise SweepError("sweep: give processes= (local workers) or scheduler= (a Dask cluster), not both")
    if scheduler is not None and not isinstance(scheduler, str) and not hasattr(scheduler, "submit"):
        raise TypeError(
            f"sweep: scheduler must be a Dask scheduler address or a distributed.Client, got {type(scheduler).__name__}"
        )


def _diagram_of(build: Any) -> Diagram:
    if isinstance(build, Diagram):
        return build
    if not callable(build):
        raise TypeError(f"sweep: build must be a Diagram or a function returning one, got {type(build).__name__}")
    d = build()
    if not isinstance(d, Diagram):
        raise TypeError(f"sweep: build() returned {type(d).__name__}, expected a shad_blocks Diagram")
    return d


def _compile(diagram: Diagram) -> Any:
    try:
        return diagram.compile()
    except DiagramError as exc:
        raise _with_context(exc, f"sweep: diagram {diagram.name!r}") from exc


def _check_parameters(cd: Any, keys: list[str], columns: dict[str, list[Any]], origin: dict[str, str]) -> None:
    """Unknown names and invalid values fail here, naming the key (and the value), before any run."""
    for key in keys:
        where = f"sweep: {origin[key]}[{key!r}]"
        path, _, pname = key.rpartition(".")
        if path not in cd.leaves or pname not in cd.leaves[path].params:
            try:
                cd.create_context({key: None})  # the core names the block or parameter and suggests
            except ParameterError as exc:
                raise _with_context(exc, where) from exc
            raise ParameterError(f"{where}: no such parameter")  # pragma: no cover - the core raised above
        spec = cd.leaves[path].params[pname]
        values = columns[key]
        try:
            validate_param_value(spec, Batch(values), where=f"block {path!r}")
        except ParameterError as exc:
            for v in dict.fromkeys(map(_hashable, values)):  # name the first bad value
                try:
                    validate_param_value(spec, _unhash(v), where=f"block {path!r}")
                except ParameterError as one:
                    raise ParameterError(f"{where} = {_unhash(v)!r}: {one}") from exc
            raise _with_context(exc, where) from exc
    batched = [
        f"{path}.{name} (N={len(p.value)})"
        for path, block in cd.leaves.items()
        for name, p in block.params.items()
        if isinstance(p.value, Batch) and f"{path}.{name}" not in keys
    ]
    if batched:
        raise BatchSizeError(
            f"sweep: parameter(s) {', '.join(batched)} are batched in the diagram itself; the sweep makes the batch, "
            "so build the diagram with plain values or sweep those parameters too (e.g. in cases=)"
        )


def _hashable(v: Any) -> Any:
    try:
        hash(v)
        return v
    except TypeError:
        return _Unhashable(v)


@dataclass(eq=False)
class _Unhashable:
    value: Any


def _unhash(v: Any) -> Any:
    return v.value if isinstance(v, _Unhashable) else v


def _with_context(exc: BaseException, where: str) -> BaseException:
    """The same exception class with ``where`` in front of the message (or ``exc`` itself)."""
    try:
        return type(exc)(f"{where}: {exc}")
    except Exception:  # an exception class with another constructor: leave it as it is
        return exc


# -- chunks -------------------------------------------------------------------------------------------------------


def _chunk_size(n: int, chunk_size: int | None, workers: int, bytes_per_member: int) -> int:
    if chunk_size is not None:
        size = int(chunk_size)
        if size * bytes_per_member > DEFAULT_MAX_LOG_BYTES:
            raise SweepError(
                f"sweep: chunks of {size} members would log {size * bytes_per_member / 2**30:.2f} GiB each "
                f"(limit {DEFAULT_MAX_LOG_BYTES / 2**30:.0f} GiB): pass a smaller chunk_size or log fewer signals "
                "(log=[...])"
            )
        return min(size, n)
    by_memory = max(1, DEFAULT_CHUNK_BYTES // max(1, bytes_per_member))
    return max(1, min(n, by_memory, math.ceil(n / max(1, workers))))


def _balanced(n: int, size: int) -> list[tuple[int, int]]:
    """Split members 0..n-1 into ceil(n/size) contiguous chunks whose sizes differ by at most one."""
    k = math.ceil(n / size)
    base, extra = divmod(n, k)
    bounds, a = [], 0
    for i in range(k):
        b = a + base + (1 if i < extra else 0)
        bounds.append((a, b))
        a = b
    return bounds


@dataclass
class _Task:
    """One chunk: what a worker needs besides the pickled build and metrics."""

    token: str
    t_end: float
    log: Any
    params: dict[str, list[Any]]
    start: int
    stop: int
    n_chunks: int
    index: int

    @property
    def where(self) -> str:
        chunk = f", chunk {self.index + 1} of {self.n_chunks}" if self.n_chunks > 1 else ""
        return f"sweep (members {self.start}..{self.stop - 1}{chunk})"


class _MemberMajor(Results):
    """The results as ``metrics`` sees them: ``res[name]`` is a C-contiguous (n, T, ...) copy.

    The core hands out a view of its (T, n, ...) buffer, whose layout depends on n, and numpy
    sums a contiguous row pairwise but a strided one sequentially: a metric reducing over time
    would round differently in a one-member chunk. A contiguous copy rounds alike for every n.
    """

    def __init__(self, res: Results) -> None:
        super().__init__(res.t, res._data, res.batched, res._aliases, res._single, res.meta)
        self._copies: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        full = self.resolve(name)
        if full not in self._copies:
            self._copies[full] = np.ascontiguousarray(super().__getitem__(full))
        return self._copies[full]


def _simulate_chunk(diagram: Diagram, metrics: Callable[[Results], Any], task: _Task, progress: bool | None) -> dict:
    params = {k: Batch(v) for k, v in task.params.items()}
    try:
        res = diagram.simulate(task.t_end, params=params, log=task.log, progress=progress)
    except (DiagramError, SimulationError) as exc:
        raise _with_context(exc, task.where) from exc
    return _check_metrics(metrics(_MemberMajor(res)), task.stop - task.start, task.where)


def _check_metrics(out: Any, n: int, where: str) -> dict[str, np.ndarray]:
    if _is_dataframe(out):
        if len(out) != n:
            raise SweepError(f"{where}: metrics returned a DataFrame of {len(out)} rows, expected {n} (one per member)")
        out = {c: out[c].to_numpy() for c in out.columns}
    elif not isinstance(out, Mapping):
        raise TypeError(
            f"{where}: metrics(results) must return a dict {{name: array of shape (n,)}} or a DataFrame, "
            f"got {type(out).__name__}"
        )
    if not out:
        raise SweepError(f"{where}: metrics returned no metric")
    checked: dict[str, np.ndarray] = {}
    for name, value in out.items():
        if not isinstance(name, str):
            raise TypeError(f"{where}: metric names must be strings, got {name!r}")
        arr = np.asarray(value)
        if arr.shape != (n,):
            raise SweepError(
                f"{where}: metric {name!r} has shape {arr.shape}, expected ({n},): one value per member of the "
                "batched results it was given (reduce over time and the signal's own axes, keep the batch axis)"
            )
        checked[name] = arr
    return checked


def _is_dataframe(obj: Any) -> bool:
    mod = type(obj).__module__
    return mod.startswith("pandas") and type(obj).__name__ == "DataFrame"


def _table(keys: list[str], columns: dict[str, list[Any]], outs: list[dict[str, np.ndarray]]) -> Any:
    import pandas as pd

    names = list(outs[0])
    for i, out in enumerate(outs[1:], start=1):
        if list(out) != names:
            raise SweepError(f"sweep: metrics returned {list(out)} for chunk {i + 1} but {names} for chunk 1")
    clash = [n for n in names if n in columns]
    if clash:
        raise SweepError(f"sweep: metric name(s) {clash} are also swept parameters; rename the metric(s)")
    data: dict[str, Any] = {k: [_cell(v) for v in columns[k]] for k in keys}
    for name in names:
        data[name] = np.concatenate([out[name] for out in outs])
    table = pd.DataFrame(data)
    table.index.name = "member"
    return table


def _cell(v: Any) -> Any:
    """A table cell for a parameter value: arrays and lists become (nested) tuples."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return tuple(_cell(x) for x in v)
    return v


# -- progress ---------------------------------------------------------------------------------------------------


def _bar(progress: bool | None, n_chunks: int, single_here: bool) -> Any:
    if progress is False or single_here or (progress is None and n_chunks < AUTO_PROGRESS_CHUNKS):
        return None
    from tqdm.auto import tqdm

    return tqdm(total=n_chunks, unit="chunk", desc="sweep", disable=None if progress is None else False, leave=False)


# -- workers ------------------------------------------------------------------------------------------------------


def _new_instance(cls: Any) -> Any:
    return cls.__new__(cls)


def _reduce_diagram(d: Diagram) -> tuple:
    state = dict(d.__dict__)
    state["_compiled"] = None  # generated code: rebuilt by the worker
    return (_new_instance, (type(d),), state)


class _Pickler(pickle.Pickler):
    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, Diagram):
            return _reduce_diagram(obj)
        return NotImplemented


def _pickler_class() -> type:
    try:
        import cloudpickle
    except ImportError:
        return _Pickler

    class _CloudPickler(cloudpickle.Pickler):  # type: ignore[misc,name-defined]
        def reducer_override(self, obj: Any) -> Any:
            if isinstance(obj, Diagram):
                return _reduce_diagram(obj)
            return super().reducer_override(obj)

    return _CloudPickler


def _dumps(obj: Any, what: str) -> bytes:
    cls = _pickler_class()
    buf = io.BytesIO()
    try:
        cls(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    except Exception as exc:
        raise TypeError(
            f"sweep: {what} cannot be pickled for the worker processes ({type(exc).__name__}: {exc}); pass a "
            "module-level function or a functools.partial of one (or install cloudpickle)"
        ) from exc
    data = buf.getvalue()
    main = sys.modules.get("__main__")
    if cls is _Pickler and b"__main__" in data and not getattr(main, "__file__", None):
        raise TypeError(
            f"sweep: {what} is defined in an interactive session (__main__), which worker processes cannot import; "
            "move it to a module, or install cloudpickle (it comes with shad-blocks[distributed])"
        )
    return data


def _payload(build: Any, metrics: Any) -> tuple[bytes, bytes]:
    what = "the diagram" if isinstance(build, Diagram) else "build"
    return _dumps(build, what), _dumps(metrics, "metrics")


_local = threading.local()


def _load(token: str, payload: tuple[bytes, bytes]) -> tuple[Diagram, Callable[[Results], Any]]:
    """The worker's diagram and metrics for this sweep (built once per worker thread and sweep)."""
    cached = getattr(_local, "sweep", None)
    if cached is None or cached[0] != token:
        objs = []
        for what, data in zip(("build", "metrics"), payload):
            try:
                objs.append(pickle.loads(data))
            except Exception as exc:
                raise SweepError(
                    f"sweep: a worker could not load {what} ({type(exc).__name__}: {exc}); it must be importable "
                    "there: a function of an installed module or a functools.partial of one"
                ) from exc
        _local.sweep = (token, _diagram_of(objs[0]), objs[1])
        cached = _local.sweep
    return cached[1], cached[2]


def _run_chunk(payload: tuple[bytes, bytes], task: _Task) -> dict[str, np.ndarray]:
    """Entry point of a worker process or Dask task."""
    diagram, metrics = _load(task.token, payload)
    return _simulate_chunk(diagram, metrics, task, False)


#: Imported once by the fork server, so each worker starts without importing them again. Third-party
#: libraries only: the project's own modules are imported afresh by every pool (edits are seen).
FORKSERVER_PRELOAD = ("numpy", "scipy.linalg", "scipy.signal", "control")


def _mp_context() -> Any:
    """Fork server where there is one (fresh, single-threaded parent; fast start), else spawn.

    Either way a worker gets its work by pickle (never a copy of this process's memory), so what
    it runs is what was pickled, and a multi-threaded parent (a Dask client, a notebook) is safe.
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    from multiprocessing import forkserver

    current = list(getattr(getattr(forkserver, "_forkserver", None), "_preload_modules", []) or [])
    ctx.set_forkserver_preload(current + [m for m in FORKSERVER_PRELOAD if m not in current])
    return ctx


def _run_processes(payload: tuple[bytes, bytes], tasks: list[_Task], processes: int, bar: Any) -> list[dict]:
    outs: list[Any] = [None] * len(tasks)
    ex = ProcessPoolExecutor(max_workers=min(processes, len(tasks)), mp_context=_mp_context())
    try:
        futures = {ex.submit(_run_chunk, payload, task): i for i, task in enumerate(tasks)}
        for fut in as_completed(futures):
            try:
                outs[futures[fut]] = fut.result()
            except BrokenProcessPool as exc:
                raise RuntimeError(
                    f"{tasks[futures[fut]].where}: a worker process died ({exc}); out of memory? "
                    "try a smaller chunk_size"
                ) from exc
            if bar is not None:
                bar.update(1)
    except BaseException:
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
    return outs


def _dask_client(scheduler: Any) -> tuple[Any, bool]:
    if not isinstance(scheduler, str):
        return scheduler, False
    try:
        from distributed import Client
    except ImportError:
        raise ImportError(
            "sweep(scheduler=...) needs Dask distributed: pip install 'shad-blocks[distributed]'"
        ) from None
    return Client(scheduler), True


def _dask_workers(client: Any) -> int:
    try:
        workers = client.scheduler_info()["workers"].values()
        return max(1, sum(int(w.get("nthreads", 1)) for w in workers))
    except Exception:
        return 1


def _run_dask(client: Any, payload: tuple[bytes, bytes], tasks: list[_Task], bar: Any) -> list[dict]:
    from distributed import as_completed as dask_completed

    outs: list[Any] = [None] * len(tasks)
    futures = [
        client.submit(_run_chunk, payload, task, key=f"shad-sweep-{task.token}-{task.index}", pure=False)
        for task in tasks
    ]
    index = {fut.key: i for i, fut in enumerate(futures)}
    try:
        for fut in dask_completed(futures):
            outs[index[fut.key]] = fut.result()
            if bar is not None:
                bar.update(1)
    except BaseException:
        client.cancel(futures)
        raise
    return outs


__all__ = ["AUTO_PROGRESS_CHUNKS", "DEFAULT_CHUNK_BYTES", "SweepError", "sweep"]
