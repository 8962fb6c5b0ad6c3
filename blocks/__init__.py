"""The block contract and the block library."""

from .base import Block, Port, StateSpaceLTI
from .filters import FirstOrderLowPass, MovingAverage, UnitDelay
from .math import Gain, Sum
from .sources import Constant, Sine, Step

__all__ = [
    "Block", "Port", "StateSpaceLTI",
    "Constant", "Step", "Sine",
    "Gain", "Sum",
    "UnitDelay", "FirstOrderLowPass", "MovingAverage",
]
