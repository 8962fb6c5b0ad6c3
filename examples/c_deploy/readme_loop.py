"""The README's "custom controller in twenty lines", exported to C (``main.c`` runs it).

    python readme_loop.py build        # writes build/loop.o and build/loop.h
    cc -O2 -Ibuild main.c build/loop.o -lm -o loop && ./loop > trajectory.txt

or ``make`` here, or ``palpate export examples/c_deploy/readme_loop.py:diagram -o build``.
The diagram is the README's, with the reference and the plant position exported as the
outputs ``ref`` and ``y`` (m), so the C program can print them.
"""

from __future__ import annotations

import sys

from palpate.blocks import PID, MovingAverage, Sine, StateSpace, Sum
from palpate.diagrams import Diagram

TICKS = 10_000
"""What main.c runs: 10 s at the 1 ms base period."""


def diagram() -> Diagram:
    d = Diagram(dt=1e-3)                                   # base period: 1 ms
    d.add("ref", Sine(amplitude=0.01, frequency=1.0))      # 10 mm, 1 Hz
    d.add("err", Sum("+-"))
    d.add("pid", PID(kp=200.0, ki=5000.0, kd=15.0, derivative_filter=200.0))
    d.add("plant", StateSpace([[0, 1], [-200, -4]], [[0], [2]], [[1, 0]], [[0]], method="zoh"))
    d.add("filt", MovingAverage(40))
    d.connect("ref.y", "err.u1")
    d.connect("filt.y", "err.u2")
    d.connect("err.y", "pid.u")
    d.connect("pid.y", "plant.u")
    d.connect("plant.y", "filt.u")
    d.export_output("ref", "ref.y")
    d.export_output("y", "plant.y")
    return d


def main(directory: str = "build"):
    from palpate.diagrams.export import export_c

    export = export_c(diagram(), directory, name="loop")
    print(f"wrote {export.object_path} and {export.header_path}")
    return export


if __name__ == "__main__":
    main(*sys.argv[1:2])
