"""Wiring, compiling and running diagrams of discrete-time blocks.

The names below load on first use (``from palpate.diagrams import Diagram`` imports
the engine then), so that ``palpate --version`` imports no numba.
"""

from importlib import import_module as _import_module

_WHERE = {
    "Diagram": ".diagram", "BlockHandle": ".diagram", "PortRef": ".diagram",
    "DiagramError": ".errors", "SimulationError": ".errors", "SimulationInterrupted": ".errors", "CacheWarning": ".errors",
    "Results": ".results", "Simulator": ".runtime",
}

__all__ = [
    "Diagram", "BlockHandle", "PortRef", "Simulator", "Results",
    "DiagramError", "SimulationError", "SimulationInterrupted", "CacheWarning",
]


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(_import_module(_WHERE[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
