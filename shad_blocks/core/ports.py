"""Port declarations: the shape and unit of each input and output, and what an output feeds through from.

:meth:`~shad_blocks.core.block.Block.declare_input` and
:meth:`~shad_blocks.core.block.Block.declare_output` build these records; a diagram checks
shapes and units against them at ``connect`` and sorts its blocks by the feedthrough.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

Shape = tuple[int, ...]

#: Marker for "this output feeds through from every input".
ALL_INPUTS = "__all__"


def as_shape(shape: int | Sequence[int]) -> Shape:
    """Normalise a port shape: ``3 -> (3,)``, ``() -> ()`` (scalar)."""
    if isinstance(shape, (int, np.integer)):
        return (int(shape),) if shape != 0 else ()
    out = tuple(int(s) for s in shape)
    if any(s <= 0 for s in out):
        raise ValueError(f"port shape {out} has a non-positive dimension")
    return out


def shape_str(shape: Shape) -> str:
    """Human form of a port shape, as used in error messages."""
    return "scalar" if shape == () else "x".join(str(s) for s in shape)


@dataclass(frozen=True)
class InputPort:
    """Declaration of an input port: name, shape and unit.

    Attributes
    ----------
    name : str
        Port name (letters, digits and ``_``).
    shape : tuple of int
        Shape of the signal without the batch axis (``()`` for a scalar).
    unit : str
        Unit, checked against the driving output at ``connect`` (``""`` = unchecked).
    description : str
        What the port carries.
    """

    name: str
    shape: Shape
    unit: str = ""
    description: str = ""


@dataclass(frozen=True)
class OutputPort:
    """Declaration of an output port and the inputs it feeds through from.

    Attributes
    ----------
    name : str
        Port name (letters, digits and ``_``).
    shape : tuple of int
        Shape of the signal without the batch axis (``()`` for a scalar).
    unit : str
        Unit (``""`` = unchecked).
    description : str
        What the port carries.
    feedthrough : tuple of str
        The inputs whose value at the same tick the output depends on (``(ALL_INPUTS,)``: every input).
    """

    name: str
    shape: Shape
    unit: str = ""
    description: str = ""
    feedthrough: tuple[str, ...] = ()
