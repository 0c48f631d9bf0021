"""A block around a user's Python function, with declared ports."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ..core.block import ALL_INPUTS, Block, ParamView


class Function(Block):
    """Call ``fn(t, *inputs, **params)`` every step.

    ``fn`` receives each input as an array of shape ``(B, *port shape)``
    (B the batch size, or 1) and each parameter as an array with a leading
    axis of length B; it returns one array (single output) or a tuple of
    arrays, each ``(B or 1, *port shape)``. It must be pure: state belongs
    in state-holding blocks, so runs stay reproducible and batchable.

    Parameters
    ----------
    fn : callable
    inputs : mapping of name -> shape
    outputs : mapping of name -> shape
    feedthrough : bool or iterable of input names
        Whether the outputs depend on the current inputs (default True).
    params : mapping of name -> value, optional
        Numeric parameters passed to ``fn`` as keyword arguments (batchable).

    Ports
    -----
    (as declared by ``inputs`` and ``outputs``)
    """

    c_support = False

    def __init__(
        self,
        fn: Callable[..., Any],
        inputs: Mapping[str, int | Sequence[int]] | None = None,
        outputs: Mapping[str, int | Sequence[int]] | None = None,
        feedthrough: bool | Iterable[str] = True,
        params: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if not callable(fn):
            raise TypeError(f"Function: fn must be callable, got {type(fn).__name__}")
        self.fn = fn
        for name, shape in (inputs or {}).items():
            self.declare_input(name, shape)
        if not outputs:
            raise ValueError("Function: declare at least one output, e.g. outputs={'y': ()}")
        ft: Iterable[str] | str = (
            ALL_INPUTS if feedthrough is True else (() if feedthrough is False else tuple(feedthrough))
        )
        # an unknown name would otherwise surface as a bare KeyError when the diagram is compiled
        unknown = [] if ft == ALL_INPUTS else [name for name in ft if name not in self._inputs]
        if unknown:
            raise ValueError(
                f"Function: feedthrough names unknown input(s) {unknown}; the inputs are {list(self._inputs)}"
            )
        for name, shape in outputs.items():
            self.declare_output(name, shape, feedthrough=ft)
        for name, value in (params or {}).items():
            self.declare_parameter(name, value)
        self._single = len(outputs) == 1

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        return {name: getattr(p, name) for name in self.params}

    def output(self, t: float, x: None, u: tuple[np.ndarray, ...], c: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        out = self.fn(t, *u, **c)
        if self._single:
            return (np.asarray(out, dtype=float),)
        return tuple(out)
