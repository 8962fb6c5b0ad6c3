"""Real time and hardware in the loop: a paced runner, and a plant served over UDP.

- :class:`RealTimeRunner` (:mod:`.runner`) steps a compiled diagram once per period against
  the wall clock and returns a :class:`TimingReport` (lateness, misses, step times).
- :class:`PlantServer` (:mod:`.server`) serves a compiled diagram's exported ports over UDP
  from a child process; :class:`UdpPlant` (:mod:`.client`) steps it like a simulator. The
  wire format is in :mod:`.frames`.

Generic: nothing here knows what the diagram is. Names load on first use.
"""

from importlib import import_module as _import_module

_WHERE = {
    "RealTimeRunner": ".runner", "TimingReport": ".runner", "OverrunError": ".runner",
    "PlantServer": ".server", "UdpPlant": ".client", "PlantError": ".client", "FramedPlant": ".frames",
}

__all__ = list(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(_import_module(_WHERE[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
