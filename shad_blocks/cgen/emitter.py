"""The emitter registry and what an emitter works with.

An emitter is a function of one :class:`CBlock` (the block, its run
constants from ``Block.setup`` of an unbatched context, and slots for its
inputs, outputs, state and parameters) that appends C statements to four
sections:

* ``setup``  -- recompute the run constants from the parameters (``m->P``)
  into ``m->K`` / ``m->U``; runs again whenever a parameter is set, and may
  refuse a parameter value (:meth:`CBlock.require`);
* ``init``   -- initial state ``m->X`` (runs at initialisation and whenever a
  parameter is set before the first step);
* ``output`` -- the outputs at the current tick (``m->S``); ``k`` is the tick,
  and for a source block ``kh`` (the held tick) and ``th = kh * dt`` are in
  scope;
* ``update`` -- the next state from the old state and the current signals.

The arithmetic mirrors the numpy code of each block operation by operation
(same association, same constants, ``0.0 + pairwise`` sums as numpy's
``add.reduce``), so the C run reproduces ``simulate()`` to the last bit
except where libm and numpy's SIMD kernels or BLAS/LAPACK differ (a few ulp).

Emitters are looked up by the block's *exact* class (a subclass may change
behaviour); register one with :func:`register`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.block import Block
from ..core.errors import DiagramError

if TYPE_CHECKING:
    from .model import ModelBuilder


class CodegenError(DiagramError):
    """The diagram cannot be turned into C (names the block and the reason)."""


class UnsupportedBlockError(CodegenError):
    """A block type has no C emitter."""


Emitter = Callable[["CBlock"], None]

#: block class -> emitter; looked up by exact type (a subclass may change behaviour)
C_EMITTERS: dict[type, Emitter] = {}


def register(*classes: type) -> Callable[[Emitter], Emitter]:
    """Decorator: register ``fn`` as the C emitter of the given block classes."""

    def deco(fn: Emitter) -> Emitter:
        for cls in classes:
            C_EMITTERS[cls] = fn
        return fn

    return deco


def emitter_for(block: Block) -> Emitter | None:
    """The C emitter of ``block``'s exact class, or None."""
    return C_EMITTERS.get(type(block))


def supported_types() -> list[str]:
    """Names of the block classes with a C emitter, sorted."""
    return sorted(cls.__name__ for cls in C_EMITTERS)


# -- C text helpers ------------------------------------------------------------------
def cfloat(x: Any) -> str:
    """A C double literal that round-trips ``x`` exactly (repr of a Python float)."""
    v = float(x)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    r = repr(v)
    return f"({r})" if r.startswith("-") else r


def cstr(text: str, fmt: bool = False) -> str:
    """A C string literal; with ``fmt`` also escape ``%`` for printf formats."""
    out = []
    for ch in text:
        if ch in "\\\"":
            out.append("\\" + ch)
        elif ch == "%" and fmt:
            out.append("%%")
        elif 32 <= ord(ch) < 127:
            out.append(ch)
        else:
            out.extend(f"\\{b:03o}" for b in ch.encode("utf-8"))
    return '"' + "".join(out) + '"'


def _pairwise(t: Sequence[str]) -> str:
    # numpy's pairwise_sum (loops_utils.h.src): 8 accumulators, blocks of 128
    n = len(t)
    if n < 8:
        e = "0.0"
        for x in t:
            e = f"({e} + {x})"
        return e
    if n <= 128:
        r = list(t[:8])
        i = 8
        while i < n - n % 8:
            for j in range(8):
                r[j] = f"({r[j]} + {t[i + j]})"
            i += 8
        res = f"((({r[0]} + {r[1]}) + ({r[2]} + {r[3]})) + (({r[4]} + {r[5]}) + ({r[6]} + {r[7]})))"
        while i < n:
            res = f"({res} + {t[i]})"
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return f"({_pairwise(t[:n2])} + {_pairwise(t[n2:])})"


def np_sum(terms: Sequence[str]) -> str:
    """C expression summing ``terms`` with the association of numpy's ``sum(axis=-1)``.

    numpy starts the reduction from the identity 0.0 and adds the pairwise
    sum of the row (checked bit for bit against numpy for n = 1..300).
    """
    return f"(0.0 + {_pairwise(list(terms))})"


def index_map(src_shape: tuple[int, ...], dst_shape: tuple[int, ...], align: str) -> list[int]:
    """For each element of ``dst_shape`` (C order), the flat index of the source element.

    ``align="leading"`` is the blocks' ``per_member`` rule (trailing axes of
    size 1 are appended to the source); ``"trailing"`` is plain numpy
    broadcasting.
    """
    idx = np.arange(int(np.prod(src_shape)) if src_shape else 1).reshape(src_shape)
    if align == "leading":
        if len(src_shape) > len(dst_shape):
            raise ValueError(f"shape {src_shape} has more axes than {dst_shape}")
        idx = idx.reshape(src_shape + (1,) * (len(dst_shape) - len(src_shape)))
    return [int(i) for i in np.broadcast_to(idx, dst_shape).ravel()]


@dataclass(frozen=True)
class Slot:
    """A run of doubles (or uint64) in one of the model arrays."""

    array: str  # "m->S", "m->X", "m->P", "m->K", "m->U"
    offset: int
    shape: tuple[int, ...]

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1

    def __getitem__(self, i: int) -> str:
        if not 0 <= i < self.size:
            raise IndexError(i)
        return f"{self.array}[{self.offset + i}]"

    def elems(self) -> list[str]:
        return [self[i] for i in range(self.size)]

    def bcast(self, shape: tuple[int, ...], align: str = "leading") -> list[str]:
        """Element expressions of this slot broadcast to ``shape``."""
        return [self[i] for i in index_map(self.shape, shape, align)]

    def ptr(self) -> str:
        """A C pointer to the first element (``&m->X[12]``)."""
        return f"&{self.array}[{self.offset}]"


class CBlock:
    """What an emitter sees of one leaf block, and where it writes its C."""

    def __init__(self, builder: ModelBuilder, path: str, block: Block, *, inputs: list[Slot],
                 outputs: list[Slot], state: Slot | None, consts: Any, params: dict[str, Any],
                 dt: float, period: int, source: bool) -> None:
        self._builder = builder
        self.path = path
        #: the leaf block (typed Any: an emitter reads the attributes of its exact class)
        self.block: Any = block
        self.u = inputs
        self.y = outputs
        self.x = state
        #: the block's run constants (``Block.setup`` of an unbatched context)
        self.c = consts
        #: resolved parameter values of this leaf (defaults + overrides)
        self.params = params
        #: the diagram's base step and the block's own step (``dt * period``)
        self.dt = float(dt)
        self.dt_block = float(dt) * period
        self.period = period
        self.is_source = source
        #: C names, in the output section of a source, of the held tick and time
        self.tick = "kh"
        self.time = "th"
        self.setup: list[str] = []
        self.init: list[str] = []
        self.output: list[str] = []
        self.update: list[str] = []

    # -- resources -------------------------------------------------------------------
    def param(self, name: str, *, variability: str | None = None, scalar: bool = False,
              description: str = "") -> Slot:
        """Expose parameter ``name`` as a model parameter; return its slot in ``m->P``.

        ``variability`` defaults to ``"tunable"`` (``"fixed"`` for parameters
        declared ``tunable=False``). Fixed parameters can only be set before
        the first step; setting one re-runs the ``init`` section.
        """
        spec = self.block.params[name]
        value = np.asarray(self.params[name], dtype=float)
        if scalar and value.size != 1:
            raise self.error(f"parameter {name!r} must be a scalar for the C export, got shape {value.shape}")
        if scalar:
            value = value.reshape(())
        var = variability or ("tunable" if spec.tunable else "fixed")
        off = self._builder.alloc_param(f"{self.path}.{name}", value, var, description or spec.doc
                                        or f"{type(self.block).__name__} parameter {name}")
        return Slot("m->P", off, value.shape)

    def const(self, shape: tuple[int, ...] = (), kind: str = "double") -> Slot:
        """Slots for run constants computed in ``setup`` (``kind="u64"`` for uint64_t)."""
        n = int(np.prod(shape)) if shape else 1
        off = self._builder.alloc_const(n, kind)
        return Slot("m->K" if kind == "double" else "m->U", off, tuple(shape))

    def data(self, values: Any, ctype: str = "double") -> str:
        """A ``static const`` array embedded in the C code; returns its name."""
        arr = np.asarray(values).ravel()
        if ctype == "double":
            items = [cfloat(v) for v in arr]
        else:
            items = [str(int(v)) for v in arr]
        return self._builder.add_data(ctype, items)

    def helper(self, name: str, code: str) -> str:
        """Add a C helper (types, static functions) to the model once; returns ``name``.

        Emitters of several blocks of one class share their helpers: the
        first one that asks adds the code, the others get the same name.
        """
        self._builder.add_helper(name, code)
        return name

    def fail(self, fmt: str, *args: str, at_tick: bool = False) -> str:
        """A C statement that records an error message (printf ``fmt``) and returns 1.

        The message starts with ``block '<path>' (<Type>): ``; with
        ``at_tick`` (output section only: ``sb_updates`` cannot fail) it ends with the tick and
        time, as ``simulate``'s run-time errors do.
        """
        prefix = cstr(f"block '{self.path}' ({type(self.block).__name__}): ", fmt=True)
        a = "".join(", " + x for x in args)
        if at_tick:
            fmt += " at tick %lld (t = %g s)"
            a += ", (long long)k, (double)k * SB_DT"
        return f"{{ snprintf(m->msg, sizeof m->msg, {prefix} {cstr(fmt)}{a}); return 1; }}"

    def require(self, cond: str, fmt: str, *args: str) -> None:
        """``setup``: refuse parameter values for which ``cond`` (a C expression) is false."""
        self.setup.append(f"if (!({cond})) " + self.fail(fmt, *args))

    def error(self, msg: str) -> CodegenError:
        return CodegenError(f"block {self.path!r} ({type(self.block).__name__}): {msg}")

    def state_init_from(self, x0: Slot) -> None:
        """``init``: the state from ``x0`` (one value for all states, or one each)."""
        assert self.x is not None
        n = self.x.size
        if x0.size not in (1, n):
            raise self.error(f"x0 has {x0.size} elements but the block has {n} states")
        for i in range(n):
            self.init.append(f"{self.x[i]} = {x0[0 if x0.size == 1 else i]};")
