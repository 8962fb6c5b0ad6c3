"""Wiring, compiling and running diagrams of discrete-time blocks.

The names below load on first use (``from palpate.diagrams import Diagram`` imports
the engine then), so that ``palpate --version`` imports no numba.
"""

from palpate.diagrams.lazy import lazy_exports as _lazy_exports

_WHERE = {
    "Diagram": ".diagram", "BlockHandle": ".diagram", "PortRef": ".diagram",
    "DiagramError": ".errors", "SimulationError": ".errors", "SimulationInterrupted": ".errors", "CacheWarning": ".errors",
    "Results": ".results", "Simulator": ".runtime",
}

__all__ = [
    "Diagram", "BlockHandle", "PortRef", "Simulator", "Results",
    "DiagramError", "SimulationError", "SimulationInterrupted", "CacheWarning",
]

__getattr__, __dir__ = _lazy_exports(globals(), _WHERE, __all__)
