"""The general block library (sources, math, routing, memory, LTI, noise, user functions, FMU import)."""

from .discrete import Integrator, RateLimiter, UnitDelay, ZeroOrderHold
from .fmu import FMU
from .function import Function
from .lti import StateSpace, TransferFunction
from .math import DeadZone, Gain, Product, Quantizer, Saturation, Sum
from .noise import BandLimitedNoise, WhiteNoise
from .ode import ODE
from .routing import Demux, Mux
from .sources import Chirp, Constant, FromArray, Ramp, Sine, Step

# The C emitters of the blocks above, registered with the code generator (last: they use the blocks).
from . import c_emitters as _c_emitters  # noqa: E402, F401  isort: skip

__all__ = [
    "BandLimitedNoise",
    "Chirp",
    "Constant",
    "DeadZone",
    "Demux",
    "FMU",
    "FromArray",
    "Function",
    "ODE",
    "Gain",
    "Integrator",
    "Mux",
    "Product",
    "Quantizer",
    "RateLimiter",
    "Ramp",
    "Saturation",
    "Sine",
    "StateSpace",
    "Step",
    "Sum",
    "TransferFunction",
    "UnitDelay",
    "WhiteNoise",
    "ZeroOrderHold",
]
