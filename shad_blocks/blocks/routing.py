"""Signal routing: Mux (concatenate) and Demux (split)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.block import Block
from ..core.errors import ParameterError


def _sizes(sizes: Sequence[int] | int, who: str) -> tuple[int, ...]:
    if isinstance(sizes, int):
        sizes = (1,) * sizes
    out = tuple(int(s) for s in sizes)
    if not out or any(s < 1 for s in out):
        raise ParameterError(f"{who}: sizes must be positive integers, got {sizes!r}")
    return out


class Mux(Block):
    """Concatenate inputs into one vector.

    Parameters
    ----------
    sizes : int or sequence of int
        Size of each input (1 = scalar input); an int n means n scalars.

    Ports
    -----
    u1 .. un : in, scalar (size 1) or (size,)
    y : out, (sum(sizes),); feeds through.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(self, sizes: Sequence[int] | int = 2) -> None:
        super().__init__()
        self.sizes = _sizes(sizes, "Mux")
        for i, s in enumerate(self.sizes):
            self.declare_input(f"u{i + 1}", () if s == 1 else (s,))
        self.declare_output("y", (sum(self.sizes),))

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        parts = [v.reshape(v.shape[0], -1) for v in u]
        n = max(p.shape[0] for p in parts)
        return (np.concatenate([np.broadcast_to(p, (n, p.shape[1])) for p in parts], axis=1),)


class Demux(Block):
    """Split a vector into parts.

    Parameters
    ----------
    sizes : int or sequence of int
        Size of each output (1 = scalar output); an int n means n scalars.

    Ports
    -----
    u : in, (sum(sizes),)
    y1 .. yn : out, scalar (size 1) or (size,); feed through.
    """

    #: a pure function of the inputs (no t, no state): may be evaluated over a chunk
    time_invariant = True

    def __init__(self, sizes: Sequence[int] | int = 2) -> None:
        super().__init__()
        self.sizes = _sizes(sizes, "Demux")
        self.declare_input("u", (sum(self.sizes),))
        self._slices = []
        start = 0
        for i, s in enumerate(self.sizes):
            self.declare_output(f"y{i + 1}", () if s == 1 else (s,))
            self._slices.append(start if s == 1 else slice(start, start + s))
            start += s

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        v = u[0]
        return tuple(v[:, sl] for sl in self._slices)
