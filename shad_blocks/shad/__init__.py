"""The SHAD robot: kinematics, avoidance maths, blocks and the simulated robot.

Blocks (see each docstring for its port table):

* controller: :class:`ForwardKinematics`, :class:`Admittance`,
  :class:`VelocityCommand`, :class:`PCompensation`
* plant: :class:`DrivePlant`, :class:`ContinuousDrivePlant`, :class:`IdealKinematicPlant`
* sensors: :class:`Encoder`, :class:`EncoderToAbsolute`, :class:`FTSensor`,
  :class:`SpeedCommandNoise`
* :func:`simulated_robot`: the plant side as one subsystem with fixed ports.

Defaults are documented in :mod:`shad_blocks.shad.params`.
"""

from . import params
from .controller import Admittance, ForwardKinematics, PCompensation, VelocityCommand
from .plant import ContinuousDrivePlant, DrivePlant, IdealKinematicPlant
from .robot import ROBOT_INPUTS, ROBOT_OUTPUTS, simulated_robot
from .sensors import Encoder, EncoderToAbsolute, FTSensor, SpeedCommandNoise

# The C emitters of the SHAD blocks, registered with the code generator (last: they use the blocks).
from . import c_emitters as _c_emitters  # noqa: E402, F401  isort: skip

__all__ = [
    "Admittance",
    "ContinuousDrivePlant",
    "DrivePlant",
    "Encoder",
    "EncoderToAbsolute",
    "FTSensor",
    "ForwardKinematics",
    "IdealKinematicPlant",
    "PCompensation",
    "ROBOT_INPUTS",
    "ROBOT_OUTPUTS",
    "SpeedCommandNoise",
    "VelocityCommand",
    "params",
    "simulated_robot",
]
