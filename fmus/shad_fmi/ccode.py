"""C emitters: one function per block class that writes the block's C code.

An emitter receives a :class:`CBlock` (the block, its run constants from
``Block.setup`` of an unbatched context, and slots for its inputs, outputs,
state and parameters) and appends C statements to four sections:

* ``setup``  -- recompute the run constants from the FMU parameters
  (``m->P``) into ``m->K`` / ``m->U``; runs again whenever a parameter is set;
* ``init``   -- initial state ``m->X`` (runs at initialisation and whenever a
  fixed parameter such as ``x0`` is set before the first step);
* ``output`` -- the outputs at the current tick (``m->S``); for a source block
  ``kh`` (the held tick) and ``th = kh * dt`` are in scope;
* ``update`` -- the next state from the old state and the current signals.

The arithmetic mirrors the numpy code of each block operation by operation
(same association, same constants, ``0.0 + pairwise`` sums as numpy's
``add.reduce``), so the C run reproduces ``simulate()`` to the last bit
except where libm and numpy's SIMD kernels differ (``log`` on AVX512
machines: at most 1 ulp).

Register an emitter for another block class with :func:`register`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

import shad_blocks as sb
from shad_blocks.core.errors import DiagramError
from shad_blocks.core.rng import fnv1a64, mix64

if TYPE_CHECKING:
    from .model import ModelBuilder


class ExportError(DiagramError):
    """The diagram cannot be exported as an FMU (names the block and the reason)."""


class UnsupportedBlockError(ExportError):
    """A block type has no C emitter."""


#: block class -> emitter; looked up by exact type (a subclass may change behaviour)
C_EMITTERS: dict[type, Callable[[CBlock], None]] = {}


def register(*classes: type) -> Callable[[Callable[[CBlock], None]], Callable[[CBlock], None]]:
    """Decorator: register ``fn`` as the C emitter of the given block classes."""

    def deco(fn: Callable[[CBlock], None]) -> Callable[[CBlock], None]:
        for cls in classes:
            C_EMITTERS[cls] = fn
        return fn

    return deco


def emitter_for(block: sb.Block) -> Callable[[CBlock], None] | None:
    """The C emitter of ``block``'s exact class, or None."""
    return C_EMITTERS.get(type(block))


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


class CBlock:
    """What an emitter sees of one leaf block, and where it writes its C."""

    def __init__(self, builder: ModelBuilder, path: str, block: sb.Block, *, inputs: list[Slot],
                 outputs: list[Slot], state: Slot | None, consts: Any, params: dict[str, Any],
                 dt: float, period: int, source: bool) -> None:
        self._builder = builder
        self.path = path
        self.block = block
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
        """Expose parameter ``name`` as an FMU parameter; return its slot in ``m->P``.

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

    def fail(self, fmt: str, *args: str) -> str:
        """A C statement that records an error message (printf ``fmt``) and returns 1."""
        prefix = cstr(f"block '{self.path}' ({type(self.block).__name__}): ", fmt=True)
        a = "".join(", " + x for x in args)
        return f"{{ snprintf(m->msg, sizeof m->msg, {prefix} {cstr(fmt)}{a}); return 1; }}"

    def error(self, msg: str) -> ExportError:
        return ExportError(f"block {self.path!r} ({type(self.block).__name__}): {msg}")

    def state_init_from(self, x0: Slot) -> None:
        """``init``: the state from ``x0`` (one value for all states, or one each)."""
        assert self.x is not None
        n = self.x.size
        if x0.size not in (1, n):
            raise self.error(f"x0 has {x0.size} elements but the block has {n} states")
        for i in range(n):
            self.init.append(f"{self.x[i]} = {x0[0 if x0.size == 1 else i]};")


# -- sources ------------------------------------------------------------------------
TWO_PI = cfloat(2 * math.pi)


@register(sb.Constant)
def _constant(b: CBlock) -> None:
    v = b.param("value")
    y = b.y[0]
    for i, e in enumerate(v.bcast(y.shape, "trailing")):
        b.output.append(f"{y[i]} = {e};")


@register(sb.Step)
def _step(b: CBlock) -> None:
    amp = b.param("amplitude")
    ts = b.param("t_step", scalar=True)
    ini = b.param("initial")
    ks = b.const()
    y = b.y[0]
    b.setup.append(f"{ks[0]} = ceil({ts[0]} / SB_DT - 1e-9);")
    b.output.append(f"const double on = ((double){b.tick} >= {ks[0]}) ? 1.0 : 0.0;")
    a, i0 = amp.bcast(y.shape, "trailing"), ini.bcast(y.shape, "trailing")
    for i in range(y.size):
        b.output.append(f"{y[i]} = {i0[i]} + {a[i]} * on;")


@register(sb.Ramp)
def _ramp(b: CBlock) -> None:
    slope, t0, ini = (b.param(n, scalar=True) for n in ("slope", "t_start", "initial"))
    b.output.append(f"{b.y[0][0]} = {ini[0]} + {slope[0]} * sb_npmax({b.time} - {t0[0]}, 0.0);")


@register(sb.Sine)
def _sine(b: CBlock) -> None:
    amp, f, ph, bias = (b.param(n, scalar=True) for n in ("amplitude", "frequency", "phase", "bias"))
    b.output.append(f"{b.y[0][0]} = {bias[0]} + {amp[0]} * sin((({TWO_PI} * {f[0]}) * {b.time}) + {ph[0]});")


@register(sb.Chirp)
def _chirp(b: CBlock) -> None:
    f0, f1, t1, amp = (b.param(n, scalar=True) for n in ("f0", "f1", "t1", "amplitude"))
    t = b.time
    b.output.append(
        f"{b.y[0][0]} = {amp[0]} * sin({TWO_PI} * (({f0[0]} * {t}) + ((({f1[0]} - {f0[0]}) * ({t} * {t})) "
        f"/ (2.0 * {t1[0]}))));"
    )


@register(sb.FromArray)
def _from_array(b: CBlock) -> None:
    # the table is embedded (not an FMU parameter): times and values are fixed
    tt = np.asarray(b.c.times[0], dtype=float)
    vals = np.asarray(b.c.values[0], dtype=float)
    T = len(tt)
    y = b.y[0]
    n = y.size
    times = b.data(tt)
    table = b.data(vals.reshape(T, n))
    eps = 1e-12 * max(1.0, abs(float(tt[-1])))
    o = b.output
    o.append(f"const double t = {b.time};")
    if b.block.extrapolation == "error":
        o.append(f"if (t < {cfloat(tt[0] - 1e-12)} || t > {cfloat(tt[-1] + 1e-12)}) "
                 + b.fail(f"time %g s is outside the table ({tt[0]:g}..{tt[-1]:g} s)", "t"))
    o.append(f"const double tc = sb_npmin(sb_npmax(t, {cfloat(tt[0])}), {cfloat(tt[-1])});")
    o.append(f"int64_t i = sb_search_right({times}, {T}, tc + {cfloat(eps)}) - 1;")
    o.append("if (i < 0) i = 0;")
    o.append(f"if (i > {T - 1}) i = {T - 1};")
    if b.block.interpolation == "zoh" or T == 1:
        for e in range(n):
            o.append(f"{y[e]} = {table}[i * {n} + {e}];")
    else:
        o.append(f"const int64_t j = (i + 1 < {T - 1}) ? i + 1 : {T - 1};")
        o.append(f"const double span = (j > i) ? {times}[j] - {times}[i] : 1.0;")
        o.append(f"const double w = (tc - {times}[i]) / span;")
        for e in range(n):
            y0, y1 = f"{table}[i * {n} + {e}]", f"{table}[j * {n} + {e}]"
            o.append(f"{y[e]} = {y0} + w * ({y1} - {y0});")


# -- noise --------------------------------------------------------------------------
def _noise(b: CBlock, std: list[str], mean: list[str]) -> None:
    seed = b.param("seed", scalar=True)
    key = b.const(kind="u64")
    with np.errstate(over="ignore"):  # wrapping uint64 arithmetic, as in rng.stream_key
        path_key = int(mix64(np.uint64(fnv1a64(b.path))))
    b.setup.append(
        f"if (!({seed[0]} >= 0.0 && {seed[0]} == floor({seed[0]}) && {seed[0]} < 9007199254740992.0)) "
        + b.fail("parameter 'seed' must be a whole number in [0, 2**53), got %.17g", seed[0])
    )
    b.setup.append(f"{key[0]} = sb_mix64((uint64_t){seed[0]} ^ UINT64_C({path_key}));")
    y = b.y[0]
    n = y.size
    per = int(b.c.period_ticks)
    b.output.append(f"const uint64_t idx = (uint64_t)({b.tick} / {per}) * UINT64_C({n});")
    for e in range(n):
        b.output.append(f"{y[e]} = {mean[e]} + {std[e]} * sb_normal({key[0]}, idx + UINT64_C({e}));")


@register(sb.WhiteNoise)
def _white_noise(b: CBlock) -> None:
    shape = b.y[0].shape
    std = b.param("std").bcast(shape, "leading")
    mean = b.param("mean").bcast(shape, "leading")
    _noise(b, std, mean)


@register(sb.BandLimitedNoise)
def _band_limited_noise(b: CBlock) -> None:
    shape = b.y[0].shape
    power = b.param("noise_power")
    std = b.const(power.shape)
    for i in range(power.size):
        b.setup.append(f"{std[i]} = sqrt({power[i]} / {cfloat(b.dt_block)});")
    mean = b.param("mean").bcast(shape, "leading")
    _noise(b, std.bcast(shape, "leading"), mean)


# -- math ---------------------------------------------------------------------------
@register(sb.Gain)
def _gain(b: CBlock) -> None:
    k = b.param("k")
    u, y = b.u[0], b.y[0]
    if b.block.matrix:
        p, m = k.shape
        for r in range(p):
            b.output.append(f"{y[r]} = {np_sum([f'({k[r * m + j]} * {u[j]})' for j in range(m)])};")
    else:
        ke = k.bcast(u.shape, "leading")
        for i in range(u.size):
            b.output.append(f"{y[i]} = {ke[i]} * {u[i]};")


@register(sb.Sum)
def _sum(b: CBlock) -> None:
    y = b.y[0]
    signs = b.block.signs
    for i in range(y.size):
        e = b.u[0][i] if signs[0] > 0 else f"(-{b.u[0][i]})"
        for s, v in zip(signs[1:], b.u[1:]):
            e = f"({e} {'+' if s > 0 else '-'} {v[i]})"
        b.output.append(f"{y[i]} = {e};")


@register(sb.Product)
def _product(b: CBlock) -> None:
    y = b.y[0]
    ops = b.block.ops
    for i in range(y.size):
        e = b.u[0][i] if ops[0] == "*" else f"(1.0 / {b.u[0][i]})"
        for op, v in zip(ops[1:], b.u[1:]):
            e = f"({e} {op} {v[i]})"
        b.output.append(f"{y[i]} = {e};")


@register(sb.Saturation)
def _saturation(b: CBlock) -> None:
    u, y = b.u[0], b.y[0]
    lo = b.param("lower").bcast(u.shape, "leading")
    hi = b.param("upper").bcast(u.shape, "leading")
    for i in range(u.size):
        b.output.append(f"{y[i]} = sb_npmin(sb_npmax({u[i]}, {lo[i]}), {hi[i]});")


@register(sb.DeadZone)
def _dead_zone(b: CBlock) -> None:
    u, y = b.u[0], b.y[0]
    lo = b.param("start").bcast(u.shape, "leading")
    hi = b.param("end").bcast(u.shape, "leading")
    for i in range(u.size):
        v = u[i]
        b.output.append(f"{y[i]} = ({v} > {hi[i]}) ? ({v} - {hi[i]}) : (({v} < {lo[i]}) ? ({v} - {lo[i]}) : 0.0);")


@register(sb.Quantizer)
def _quantizer(b: CBlock) -> None:
    u, y = b.u[0], b.y[0]
    q = b.param("interval").bcast(u.shape, "leading")
    for i in range(u.size):
        b.output.append(f"{y[i]} = {q[i]} * floor({u[i]} / {q[i]} + 0.5);")


# -- routing ------------------------------------------------------------------------
@register(sb.Mux)
def _mux(b: CBlock) -> None:
    y = b.y[0]
    k = 0
    for u in b.u:
        for e in range(u.size):
            b.output.append(f"{y[k]} = {u[e]};")
            k += 1


@register(sb.Demux)
def _demux(b: CBlock) -> None:
    u = b.u[0]
    k = 0
    for y in b.y:
        for e in range(y.size):
            b.output.append(f"{y[e]} = {u[k]};")
            k += 1


# -- memory -------------------------------------------------------------------------
@register(sb.Integrator)
def _integrator(b: CBlock) -> None:
    x0 = b.param("x0", variability="fixed")
    gain = b.param("gain", scalar=True)
    assert b.x is not None
    u, y, x = b.u[0], b.y[0], b.x
    b.state_init_from(x0)
    tg, ctg = b.const(), b.const()
    b.setup.append(f"{tg[0]} = {cfloat(b.dt_block)} * {gain[0]};")
    if b.block.c:
        b.setup.append(f"{ctg[0]} = {cfloat(b.block.c * b.dt_block)} * {gain[0]};")
    for i in range(x.size):
        if b.block.c:
            b.output.append(f"{y[i]} = {x[i]} + {ctg[0]} * {u[i]};")
        else:
            b.output.append(f"{y[i]} = {x[i]};")
        b.update.append(f"{x[i]} = {x[i]} + {tg[0]} * {u[i]};")


@register(sb.UnitDelay)
def _unit_delay(b: CBlock) -> None:
    x0 = b.param("x0", variability="fixed")
    assert b.x is not None
    b.state_init_from(x0)
    for i in range(b.x.size):
        b.output.append(f"{b.y[0][i]} = {b.x[i]};")
        b.update.append(f"{b.x[i]} = {b.u[0][i]};")


@register(sb.ZeroOrderHold)
def _zoh(b: CBlock) -> None:
    for i in range(b.y[0].size):  # runs only at its sample ticks (k % period == 0)
        b.output.append(f"{b.y[0][i]} = {b.u[0][i]};")


@register(sb.RateLimiter)
def _rate_limiter(b: CBlock) -> None:
    rising = b.param("rising", scalar=True)
    falling = b.param("falling", scalar=True)
    x0 = b.param("x0", variability="fixed", scalar=True)
    assert b.x is not None
    b.state_init_from(x0)
    up, down = b.const(), b.const()
    b.setup.append(f"{up[0]} = {rising[0]} * {cfloat(b.dt_block)};")
    b.setup.append(f"{down[0]} = {falling[0]} * {cfloat(b.dt_block)};")
    u, y, x = b.u[0], b.y[0], b.x
    for i in range(x.size):
        nxt = f"{x[i]} + sb_npmin(sb_npmax({u[i]} - {x[i]}, {down[0]}), {up[0]})"
        b.output.append(f"{y[i]} = {nxt};")
        b.update.append(f"{x[i]} = {nxt};")


# -- LTI ----------------------------------------------------------------------------
@register(sb.StateSpace, sb.TransferFunction)
def _state_space(b: CBlock) -> None:
    # the discretised matrices are embedded; only x0 is an FMU parameter (fixed)
    c = b.c
    A, B, C, D = (np.asarray(getattr(c, n)[0], dtype=float) for n in "ABCD")
    nx = A.shape[0]
    u, y = b.u[0], b.y[0]
    m, p = u.size, y.size
    if nx == 0 or b.x is None:
        raise b.error("a system without states (a static gain) is not supported; use a Gain block")
    x = b.x
    x0 = b.param("x0", variability="fixed")
    if x0.size != nx:
        raise b.error(f"x0 must have {nx} elements, got {x0.size}")
    b.state_init_from(x0)
    if c.scalar:  # first-order SISO: the block's elementwise path
        has_d = getattr(b.block.output, "__name__", "") == "_output_siso_d"
        e = f"{cfloat(C[0, 0])} * {x[0]}"
        if has_d:
            e += f" + {cfloat(D[0, 0])} * {u[0]}"
        b.output.append(f"{y[0]} = {e};")
        b.update.append(f"{x[0]} = {cfloat(A[0, 0])} * {x[0]} + {cfloat(B[0, 0])} * {u[0]};")
        return
    for r in range(p):
        e = np_sum([f"({cfloat(C[r, j])} * {x[j]})" for j in range(nx)])
        if c.has_d:
            e += " + " + np_sum([f"({cfloat(D[r, j])} * {u[j]})" for j in range(m)])
        b.output.append(f"{y[r]} = {e};")
    b.update.append(f"double xn[{nx}];")
    for r in range(nx):
        ax = np_sum([f"({cfloat(A[r, j])} * {x[j]})" for j in range(nx)])
        bu = np_sum([f"({cfloat(B[r, j])} * {u[j]})" for j in range(m)])
        b.update.append(f"xn[{r}] = {ax} + {bu};")
    for r in range(nx):
        b.update.append(f"{x[r]} = xn[{r}];")


def supported_types() -> list[str]:
    """Names of the block classes with a C emitter, sorted."""
    return sorted(cls.__name__ for cls in C_EMITTERS)
