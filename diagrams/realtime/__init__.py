"""Real time and hardware in the loop: a paced runner, and a plant served over UDP.

- :class:`RealTimeRunner` (:mod:`.runner`) steps a compiled diagram once per period against
  the wall clock and returns a :class:`TimingReport` (lateness, misses, step times).
- :class:`PlantServer` (:mod:`.server`) serves a compiled diagram's exported ports over UDP
  from a child process; :class:`UdpPlant` (:mod:`.client`) steps it like a simulator. The
  wire format is in :mod:`.frames`.

Generic: nothing here knows what the diagram is. Names load on first use.
"""

from palpate.diagrams.lazy import lazy_exports as _lazy_exports

_WHERE = {
    "RealTimeRunner": ".runner", "TimingReport": ".runner", "OverrunError": ".runner",
    "PlantServer": ".server", "UdpPlant": ".client", "PlantError": ".client", "FramedPlant": ".frames",
}

__all__ = list(_WHERE)

__getattr__, __dir__ = _lazy_exports(globals(), _WHERE, __all__)
