"""The block contract and the generic block library (the paper's blocks are in ``palpate.blocks.paper``)."""

from .base import Block, Port, StateSpaceLTI
from .computed_torque import ComputedTorque
from .control import PID, DiscreteIntegrator
from .delay import Delay
from .estimation import RLS
from .filters import Decimate, FirstOrderLowPass, MovingAverage, UnitDelay
from .function import Function
from .kalman import KalmanFilter
from .lti import DiscreteStateSpace, DiscreteTransferFunction, StateSpace, TransferFunction
from .math import Gain, Product, Saturation, Sum
from .noise import BandLimitedNoise, WhiteNoise
from .nonlinear import DeadZone, Quantizer, RateLimiter, Relay
from .ode import ODE
from .routing import Demux, Mux, Selector
from .sources import Chirp, Constant, Playback, Sine, Step
from .supervisory import Machine, StateMachine
from .switch import Switch
from .tables import LookupTable, LookupTable2D

__all__ = [
    "Block", "Port", "StateSpaceLTI",
    "Constant", "Step", "Sine", "Chirp", "Playback", "WhiteNoise", "BandLimitedNoise",
    "Gain", "Sum", "Product", "Saturation",
    "DeadZone", "Quantizer", "RateLimiter", "Relay", "LookupTable", "LookupTable2D", "Function",
    "Mux", "Demux", "Selector", "Switch",
    "UnitDelay", "Delay", "FirstOrderLowPass", "MovingAverage", "Decimate",
    "DiscreteStateSpace", "DiscreteTransferFunction", "StateSpace", "TransferFunction", "ODE",
    "PID", "DiscreteIntegrator", "ComputedTorque",
    "RLS", "KalmanFilter",
    "Machine", "StateMachine",
]

_MOVED_TO_PAPER = (
    "HybridForceMotion", "constraint_projection", "motion_projection", "tangent_frame", "surface_bases",
    "RasterPath", "CycloidPath", "plane_area", "ImpedanceModel", "ImpedanceEstimator",
    "LeastConstraint", "ForceCorrector", "CleftMonitor", "TargetRamp",
)


def __getattr__(name: str):
    if name in _MOVED_TO_PAPER:
        raise ImportError(f"palpate.blocks.{name} is one of the paper's blocks and moved in 0.3: "
                          f"from palpate.blocks.paper import {name}", name=name)
    raise AttributeError(f"module 'palpate.blocks' has no attribute {name!r}")

