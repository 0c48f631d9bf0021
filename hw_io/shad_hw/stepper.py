"""The live loop's per-tick fast path: :class:`shad_blocks.core.TickStepper`, re-exported.

The stepper lives in the core (``shad_blocks.core.stepper``, also
``CompiledDiagram.stepper()``) because any loop that gets its inputs one tick
at a time needs it; this module keeps the name the live runner, the emulator
and the benchmarks have always imported.
"""

from __future__ import annotations

from shad_blocks.core.stepper import TickStepper

__all__ = ["TickStepper"]
