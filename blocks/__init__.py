"""The block contract and the generic block library (the paper's blocks are in ``palpate.blocks.paper``)."""

from .base import Block, Port, StateSpaceLTI
from .computed_torque import ComputedTorque
from .control import PID, DiscreteIntegrator
from .estimation import RLS
from .filters import Decimate, FirstOrderLowPass, MovingAverage, UnitDelay
from .lti import DiscreteStateSpace, DiscreteTransferFunction, StateSpace, TransferFunction
from .math import Gain, Product, Saturation, Sum
from .ode import ODE
from .routing import Demux, Mux, Selector
from .sources import Chirp, Constant, Playback, Sine, Step
from .supervisory import Machine, StateMachine

__all__ = [
    "Block", "Port", "StateSpaceLTI",
    "Constant", "Step", "Sine", "Chirp", "Playback",
    "Gain", "Sum", "Product", "Saturation",
    "Mux", "Demux", "Selector",
    "UnitDelay", "FirstOrderLowPass", "MovingAverage", "Decimate",
    "DiscreteStateSpace", "DiscreteTransferFunction", "StateSpace", "TransferFunction", "ODE",
    "PID", "DiscreteIntegrator", "ComputedTorque",
    "RLS",
    "Machine", "StateMachine",
]
