"""Shared harness for the block-library tests: one block, given input signals, simulated.

Every block test in ``test_library.py`` goes through :func:`simulate_block`
(also available as the ``run_block`` fixture). It wraps the block under test
in a one-block diagram, drives each input port with an array over ticks
(through the diagram's exported inputs, or through ``FromArray`` sources),
simulates, and returns the outputs by port name.

Input and output layouts follow the results convention: ``(T, *shape)`` for
an unbatched signal and ``(N, T, *shape)`` for a batched one (batch first),
with ``T = n + 1`` ticks ``t = k * dt``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

import shad_blocks as sb


@dataclass
class BlockRun:
    """The outcome of :func:`simulate_block`."""

    #: time of each logged tick, shape (T,)
    t: np.ndarray
    #: output port name -> logged values, (T, *shape) or (N, T, *shape)
    outputs: dict[str, np.ndarray]
    results: sb.Results
    diagram: sb.Diagram
    #: the block's run constants (what its ``setup`` returned), e.g. discretised matrices
    consts: Any = field(repr=False, default=None)

    def __getitem__(self, port: str) -> np.ndarray:
        return self.outputs[port]

    @property
    def y(self) -> np.ndarray:
        """The only output (error for multi-output blocks)."""
        if len(self.outputs) != 1:
            raise KeyError(f"block has outputs {list(self.outputs)}; name one")
        return next(iter(self.outputs.values()))


def simulate_block(
    block: sb.Block,
    inputs: Mapping[str, Any] | Any = None,
    *,
    n: int | None = None,
    dt: float = 1e-3,
    feed: str = "export",
    name: str = "blk",
    params: Mapping[str, Any] | None = None,
    n_batch: int | None = None,
    mode: str = "interpreted",
) -> BlockRun:
    """Simulate ``block`` alone for ``n`` steps (ticks 0..n) and return its outputs.

    The library's analytic checks pin down the reference executor (``mode="interpreted"``); the
    compiled executor is held to it in test_compiled.py.

    Parameters
    ----------
    block
        The block under test; it is added to the diagram under ``name``
        (its path, which also seeds noise streams).
    inputs
        ``{port: values}``, or the values alone for a single-input block.
        Values are an array over ticks ``(n + 1, *shape)``, a batched array
        ``(N, n + 1, *shape)``, or a constant of the port's shape.
    n
        Number of steps; taken from the inputs when omitted.
    feed
        ``"export"``: inputs through the diagram's exported inputs;
        ``"fromarray"``: through ``FromArray`` sources (zoh on the tick grid).
    params
        Overrides ``{"param": value}`` of the block's parameters (``Batch`` allowed).
    n_batch
        Force a batched run (set automatically for batched input arrays).
    mode
        The executor (``simulate(mode=...)``).
    """
    ports = block.inputs
    if inputs is None:
        inputs = {}
    elif not isinstance(inputs, Mapping):
        if len(ports) != 1:
            raise TypeError(f"block has inputs {list(ports)}: pass a mapping")
        inputs = {next(iter(ports)): inputs}
    if set(inputs) != set(ports):
        raise TypeError(f"inputs {sorted(inputs)} do not match the block's ports {sorted(ports)}")

    # normalise every input to (N or None, n + 1, *shape)
    arrays: dict[str, np.ndarray] = {}
    constants: dict[str, np.ndarray] = {}
    batch_of: dict[str, int | None] = {}
    lengths = set()
    for port, value in inputs.items():
        shape = ports[port].shape
        arr = np.asarray(value, dtype=float)
        batch_of[port] = None
        if arr.shape == shape:  # a constant: expanded once n is known
            constants[port] = arr
            continue
        if arr.ndim == len(shape) + 1 and arr.shape[1:] == shape:
            lengths.add(arr.shape[0])
        elif arr.ndim == len(shape) + 2 and arr.shape[2:] == shape:
            batch_of[port] = arr.shape[0]
            lengths.add(arr.shape[1])
        else:
            raise ValueError(f"input {port!r}: shape {arr.shape} does not fit port shape {shape}")
        arrays[port] = arr
    if len(lengths) > 1:
        raise ValueError(f"inputs have different numbers of ticks: {sorted(lengths)}")
    if lengths:
        n_in = lengths.pop() - 1
        if n is not None and n != n_in:
            raise ValueError(f"n = {n} but the inputs have {n_in + 1} ticks")
        n = n_in
    if n is None:
        raise ValueError("give n (the number of steps) for a block without array inputs")
    for port, arr in constants.items():
        arrays[port] = np.broadcast_to(arr, (n + 1, *arr.shape)).copy()
    sizes = {N for N in batch_of.values() if N is not None}
    if len(sizes) > 1:
        raise ValueError(f"batched inputs disagree on N: {sorted(sizes)}")
    N_in = sizes.pop() if sizes else None

    d = sb.Diagram(f"test_{type(block).__name__}", dt=dt)
    d.add(name, block)
    provided: dict[str, np.ndarray] = {}
    if feed == "export":
        for port, arr in arrays.items():
            ext = f"in_{port}"
            d.export_input(ext, f"{name}.{port}")
            # the engine takes exported inputs time-first: (n + 1, N, *shape)
            provided[ext] = np.moveaxis(arr, 0, 1) if batch_of[port] is not None else arr
        if N_in is not None and n_batch is None:
            n_batch = N_in
    elif feed == "fromarray":
        times = np.arange(n + 1) * dt
        for port, arr in arrays.items():
            src = f"src_{port}"
            d.add(src, sb.FromArray(times, sb.Batch(arr) if batch_of[port] is not None else arr))
            d.connect(src, f"{name}.{port}")
    else:
        raise ValueError(f"feed must be 'export' or 'fromarray', got {feed!r}")

    full_params = {f"{name}.{k}": v for k, v in (params or {}).items()}
    res = d.simulate(
        n * dt,
        params=full_params,
        inputs=provided,
        n_batch=n_batch,
        log=[f"{name}.{p}" for p in block.outputs],
        mode=mode,
    )
    outputs = {p: res[f"{name}.{p}"] for p in block.outputs}

    cd = d.compile()
    ctx = cd.create_context(full_params, n_batch)
    order = [e.path for e in cd.entries] + list(cd.sources)
    consts = ctx.consts[order.index(name)]
    return BlockRun(t=res.t, outputs=outputs, results=res, diagram=d, consts=consts)


@pytest.fixture
def run_block():
    """The single-block harness :func:`simulate_block`."""
    return simulate_block
