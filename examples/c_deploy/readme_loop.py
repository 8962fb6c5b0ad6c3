"""The README's "custom controller in twenty lines", exported to C (``main.c`` runs it).

    python readme_loop.py build        # writes build/loop.o and build/loop.h
    cc -O2 -Ibuild main.c build/loop.o -lm -o loop && ./loop > trajectory.txt

or ``make`` here, or ``palpate export examples/c_deploy/readme_loop.py:diagram -o build``.
The diagram is the README's, with the reference and the plant position exported as the
outputs ``ref`` and ``y`` (m), so the C program can print them.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

from palpate.diagrams import Diagram

TICKS = 10_000
"""What main.c runs: 10 s at the 1 ms base period."""


def diagram() -> Diagram:
    """examples/closed_loop.py's loop (read from that file: examples/ is no package), its
    reference and plant position exported."""
    d = runpy.run_path(str(Path(__file__).resolve().parents[1] / "closed_loop.py"))["diagram"]()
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
