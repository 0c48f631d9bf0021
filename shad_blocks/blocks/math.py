"""Memoryless math blocks: gains, sums, products, static nonlinearities."""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..core.block import Block, ParamView, as_shape, positive
from ..core.errors import ParameterError
from ._util import check_fits, matvec, per_member, value_shape


def _exceeds(a: Any, b: Any, shape: tuple[int, ...]) -> bool:
    """Whether some member and element of ``a`` exceeds ``b`` (constructor values, Batch or not)."""
    nd = 1 + len(shape)
    x = per_member(np.asarray(getattr(a, "values", [a]), dtype=float), nd)
    y = per_member(np.asarray(getattr(b, "values", [b]), dtype=float), nd)
    if x.shape[0] != y.shape[0] and 1 not in (x.shape[0], y.shape[0]):
        return False  # the batch sizes disagree: the compiler reports that as a BatchSizeError
    return bool(np.any(x > y))


class Gain(Block):
    """Multiply the input by a gain.

    Parameters
    ----------
    k : float or array_like
        Scalar, a vector (elementwise) or a matrix of shape (p, m) (``y = k @ u``).
    shape : int or tuple, optional
        Input shape for a scalar gain (default scalar).
    multiplication : {"auto", "elementwise", "matrix"}
        ``"auto"``: matrix for a 2-D ``k``, elementwise otherwise.
    unit_in, unit_out : str
        Units of the input and output ports ('' = unchecked).

    Ports
    -----
    u : in, shape ``shape`` (m,) for a matrix gain
    y : out, same shape (p,) for a matrix gain; feeds through from u.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(
        self,
        k: Any = 1.0,
        shape: int | Sequence[int] | None = None,
        multiplication: str = "auto",
        unit_in: str = "",
        unit_out: str = "",
    ) -> None:
        super().__init__()
        kshape = value_shape(k)
        if multiplication not in ("auto", "elementwise", "matrix"):
            raise ParameterError(
                f"Gain: multiplication must be 'auto', 'elementwise' or 'matrix', got {multiplication!r}"
            )
        self.matrix = multiplication == "matrix" or (multiplication == "auto" and len(kshape) == 2)
        self.declare_parameter("k", k)
        if self.matrix:
            if len(kshape) != 2:
                raise ParameterError(f"Gain: a matrix gain needs a 2-D k, got shape {kshape}")
            self.declare_input("u", (kshape[1],), unit_in)
            self.declare_output("y", (kshape[0],), unit_out)
        else:
            in_shape = kshape if shape is None else shape
            if shape is not None and kshape and tuple(np.atleast_1d(shape)) != kshape:
                raise ParameterError(f"Gain: k of shape {kshape} does not fit shape={shape!r}")
            self.declare_input("u", in_shape, unit_in)
            self.declare_output("y", in_shape, unit_out)

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        if self.matrix:
            return p.k
        return per_member(p.k, 1 + len(self.inputs["u"].shape))

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: np.ndarray) -> tuple[np.ndarray, ...]:
        if self.matrix:
            return (matvec(c, u[0]),)
        return (c * u[0],)


class Sum(Block):
    """Add and subtract inputs: ``y = sum(sign_i * u_i)``.

    Parameters
    ----------
    signs : str or sequence of {+1, -1}
        One sign per input, e.g. ``"+-"``.
    shape : int or tuple
        Shape of every input and of the output.
    unit : str
        Unit of the signal, checked when ports are connected ('' = unchecked).

    Ports
    -----
    u1 .. un : in, shape ``shape``
    y : out, shape ``shape``; feeds through from every input.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(self, signs: str | Sequence[int] = "++", shape: int | Sequence[int] = (), unit: str = "") -> None:
        super().__init__()
        if isinstance(signs, str):
            if not signs or set(signs) - {"+", "-"}:
                raise ParameterError(f"Sum: signs must be a string of '+' and '-', got {signs!r}")
            self.signs = tuple(1.0 if s == "+" else -1.0 for s in signs)
        else:
            self.signs = tuple(float(s) for s in signs)
            if not self.signs or any(s not in (1.0, -1.0) for s in self.signs):
                raise ParameterError(f"Sum: signs must be +1 or -1, got {signs!r}")
        for i in range(len(self.signs)):
            self.declare_input(f"u{i + 1}", shape, unit)
        self.declare_output("y", shape, unit)
        # specialise the common two-input cases (no Python loop per step)
        s = self.signs
        if s == (1.0, 1.0):
            self.output = self._add  # type: ignore[method-assign]
        elif s == (1.0, -1.0):
            self.output = self._sub  # type: ignore[method-assign]

    @staticmethod
    def _add(t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        return (u[0] + u[1],)

    @staticmethod
    def _sub(t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        return (u[0] - u[1],)

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        y = u[0] if self.signs[0] > 0 else -u[0]
        for s, v in zip(self.signs[1:], u[1:]):
            y = y + v if s > 0 else y - v
        return (y,)


class Product(Block):
    """Elementwise product and quotient of inputs, e.g. ``ops="**/"``.

    Parameters
    ----------
    ops : str
        One of ``*`` or ``/`` per input; the first input's op applies to 1.
    shape : int or tuple

    Ports
    -----
    u1 .. un : in, shape ``shape``
    y : out, shape ``shape``; feeds through.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(self, ops: str = "**", shape: int | Sequence[int] = ()) -> None:
        super().__init__()
        if not ops or set(ops) - {"*", "/"}:
            raise ParameterError(f"Product: ops must be a string of '*' and '/', got {ops!r}")
        self.ops = ops
        for i in range(len(ops)):
            self.declare_input(f"u{i + 1}", shape)
        self.declare_output("y", shape)

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        y = u[0] if self.ops[0] == "*" else 1.0 / u[0]
        for op, v in zip(self.ops[1:], u[1:]):
            y = y * v if op == "*" else y / v
        return (y,)


class Saturation(Block):
    """Clip the input to ``[lower, upper]``.

    Parameters
    ----------
    lower, upper : float or array_like
        Limits, ``lower <= upper``.
    shape : int or tuple
    unit : str
        Unit of the signal, checked when ports are connected ('' = unchecked).

    Ports
    -----
    u : in, shape ``shape``
    y : out, shape ``shape``; feeds through.

    Notes
    -----
    Declares its corners as zero crossings (``u - lower`` and ``u - upper`` per element): a
    variable-step run (``solver="dopri5"``) ends its step where the input reaches a limit, so the
    step never spans the switch. Fixed-step runs clip at each stage.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(self, lower: Any = -1.0, upper: Any = 1.0, shape: int | Sequence[int] = (), unit: str = "") -> None:
        super().__init__()
        check_fits("Saturation", shape, lower=lower, upper=upper)
        self.declare_parameter("lower", lower)
        self.declare_parameter("upper", upper)
        if _exceeds(lower, upper, as_shape(shape)):
            raise ParameterError("Saturation: parameter 'lower' must be <= 'upper'")
        self.declare_input("u", shape, unit)
        self.declare_output("y", shape, unit)
        self.declare_zero_crossings(2 * math.prod(as_shape(shape)))

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        nd = 1 + len(self.inputs["u"].shape)
        lo, hi = per_member(p.lower, nd), per_member(p.upper, nd)
        if np.any(lo > hi):
            raise ParameterError("parameter 'lower' must be <= 'upper'")
        return SimpleNamespace(lo=lo, hi=hi)

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        return (np.minimum(np.maximum(u[0], c.lo), c.hi),)

    def zero_crossings(self, t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> np.ndarray:
        lo, hi = np.broadcast_arrays(u[0] - c.lo, u[0] - c.hi)
        return np.concatenate((lo.reshape(lo.shape[0], -1), hi.reshape(hi.shape[0], -1)), axis=1)


class DeadZone(Block):
    """Zero inside ``[start, end]``, shifted input outside.

    ``y = u - end`` for ``u > end``, ``u - start`` for ``u < start``, else 0.

    Parameters
    ----------
    start, end : float
        Band edges, ``start <= end``.
    shape : int or tuple

    Ports
    -----
    u : in, shape ``shape``
    y : out, shape ``shape``; feeds through.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(self, start: float = -0.5, end: float = 0.5, shape: int | Sequence[int] = ()) -> None:
        super().__init__()
        check_fits("DeadZone", shape, start=start, end=end)
        self.declare_parameter("start", start)
        self.declare_parameter("end", end)
        # compare member by member (`start > end` raised TypeError for a Batch)
        if _exceeds(start, end, as_shape(shape)):
            raise ParameterError("DeadZone: parameter 'start' must be <= 'end'")
        self.declare_input("u", shape)
        self.declare_output("y", shape)

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        nd = 1 + len(self.inputs["u"].shape)
        lo, hi = per_member(p.start, nd), per_member(p.end, nd)
        if np.any(lo > hi):  # overrides via params= bypass the constructor's check
            raise ParameterError("parameter 'start' must be <= 'end'")
        return SimpleNamespace(lo=lo, hi=hi)

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        v = u[0]
        return (np.where(v > c.hi, v - c.hi, np.where(v < c.lo, v - c.lo, 0.0)),)


class Quantizer(Block):
    """Round to a multiple of ``interval``: ``y = q * floor(u / q + 1/2)``.

    Parameters
    ----------
    interval : float
        Quantisation step q > 0.
    shape : int or tuple
    unit : str
        Unit of the signal, checked when ports are connected ('' = unchecked).

    Ports
    -----
    u : in, shape ``shape``
    y : out, shape ``shape``; feeds through.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(self, interval: float = 1.0, shape: int | Sequence[int] = (), unit: str = "") -> None:
        super().__init__()
        check_fits("Quantizer", shape, interval=interval)
        self.declare_parameter("interval", interval, check=positive)
        self.declare_input("u", shape, unit)
        self.declare_output("y", shape, unit)

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        return per_member(p.interval, 1 + len(self.inputs["u"].shape))

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], q: np.ndarray) -> tuple[np.ndarray, ...]:
        return (q * np.floor(u[0] / q + 0.5),)
