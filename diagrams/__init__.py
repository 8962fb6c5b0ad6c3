"""Wiring, compiling and running diagrams of discrete-time blocks."""

from .diagram import BlockHandle, Diagram, PortRef
from .errors import DiagramError, SimulationError, SimulationInterrupted
from .results import Results
from .runtime import Simulator

__all__ = [
    "Diagram", "BlockHandle", "PortRef", "Simulator", "Results",
    "DiagramError", "SimulationError", "SimulationInterrupted",
]
