"""The memo of compiled runs: the context and generated model of a run, per (parameters, batch size).

A compiled run needs a context (the resolved parameters and the run
constants ``Block.setup`` derives from them) and the generated model with
its run source. Both depend on the parameter values only, so they are
memoised on the plan (``Plan.executor_cache["c"]``, the last
:data:`_MEMO_SIZE` parameter sets), keyed by the values
(:func:`_value_key`: numbers, arrays and strings by value, other objects by
identity). A run of the defaults first compares
:func:`~shad_blocks.core.param_values.change_count` with the count at which
its entry was last found: equal, nothing was assigned since (stored values
are read-only), so the entry is reused without reading a single value; that
keeps a repeated run's cost independent of the block count. The library a
memoised model builds into and the structs after setup are kept on the entry
by the first run (:func:`.run.simulate_compiled`).

Whether a batch runs in lanes is the run's choice (:func:`.run.for_batch_loop`,
which reads the run's settings); the variant with the lane code is built here,
once per entry (:func:`lane_variant`).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.block import Batch
from ..core.param_values import ParamArray, change_count
from ..core.plan import Plan, plan_of
from .build import BuildInfo, Library, run_source
from .interface import GeneratedModel
from .model import build_model

if TYPE_CHECKING:
    from ..core.context import Context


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
    #: the same run with the lane code (:func:`lane_variant`), built on the first batch that runs in lanes
    with_lanes: _Prepared | None = None


def lane_variant(cd: Plan, prep: _Prepared) -> _Prepared:
    """``prep``'s run with the lane code (:mod:`.lanes`), built on the first call and kept on ``prep``.

    A single run or a stepper never asks for it, so it never pays gcc's time
    for the lane code; :func:`.run.for_batch_loop` asks for a batch that runs
    in lanes.

    Parameters
    ----------
    cd : Plan
        The plan ``prep`` belongs to.
    prep : _Prepared
        An entry of :func:`prepared`.
    """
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
