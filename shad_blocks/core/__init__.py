"""The framework: blocks, diagrams, compilation, contexts and results."""

from .block import ALL_INPUTS, Batch, Block, InputPort, OutputPort, Param, ParamView
from .compile import CompiledDiagram, CompiledFallbackWarning
from .context import Context
from .diagram import Diagram
from .errors import (
    AlgebraicLoopError,
    BatchSizeError,
    DiagramError,
    ParameterError,
    SampleTimeError,
    SimulationError,
    WiringError,
)
from .linearize import linearize
from .results import Results
from .stepper import TickStepper

__all__ = [
    "ALL_INPUTS",
    "AlgebraicLoopError",
    "Batch",
    "BatchSizeError",
    "Block",
    "CompiledDiagram",
    "CompiledFallbackWarning",
    "Context",
    "Diagram",
    "DiagramError",
    "InputPort",
    "OutputPort",
    "Param",
    "ParamView",
    "ParameterError",
    "Results",
    "SampleTimeError",
    "SimulationError",
    "TickStepper",
    "WiringError",
    "linearize",
]
