"""The paper's palpation over the wire: the controller at 1 kHz here, the robot, tissue and sensor in another process.

    python examples/hardware_in_the_loop.py [--duration S] [--plot lateness.png]

The palpation controller (state machine, computed torque, impedance estimator) is compiled
on its own and stepped by a ``RealTimeRunner`` once per millisecond of wall-clock time. The
rig's physics (the robot, a homogeneous 1.5 N/mm tissue, the force sensor and its filters,
at 5 kHz) is served by a ``PlantServer`` in a child process; every controller tick sends the
force over UDP and gets back what the sensors read one millisecond later (5 plant ticks per
frame). Swap the ``PlantServer`` for a real robot answering the same frames and the
controller does not change.

Prints the runner's timing report and the stiffness estimated over the wire beside the one
the same palpation estimates in a single in-process diagram (they agree to rounding: the
split loop runs the same ticks in the same order).
"""

from __future__ import annotations

import argparse

import numpy as np

from palpate.diagrams.exploration.hil import palpate_over_udp
from palpate.diagrams.exploration.palpation import Palpator
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

MM = 1e-3
STIFFNESS = 1500.0  # N/m, silicone-like
POINT = np.array([1 * MM, -2 * MM, 0.0])
NORMAL = (0.0, 0.0, 1.0)


def tissue() -> Tissue:
    """A flat block of homogeneous tissue, 20 x 20 mm, friction 0.3 (the contact sticks under the excitation)."""
    axis = np.linspace(-10 * MM, 10 * MM, 41)
    return Tissue(HeightMap(axis, axis, np.zeros((41, 41))), StiffnessMap.uniform(axis, axis, STIFFNESS),
                  friction=0.3)


def main(duration: float | None = None, plot: str | None = None):
    """Palpate over UDP in real time, then in-process; print both; return (over_udp, in_process)."""
    over_udp = palpate_over_udp(tissue(), POINT, NORMAL, seed=0, duration=duration, timeout=0.2)
    report = over_udp.report
    print("real-time controller, plant over UDP:")
    print("  " + report.summary().replace("\n", "\n  "))
    print(f"  plant server: {over_udp.plant_priority}")
    in_process = Palpator(tissue(), specialize=False).palpate(POINT, NORMAL, seed=0)
    print(f"normal stiffness K_nn: over UDP {over_udp.K_nn:.6f} N/m ({over_udp.status}), "
          f"in-process {in_process.K_nn:.6f} N/m ({in_process.status}); the tissue's {STIFFNESS:g} N/m")
    if plot:
        report.plot().savefig(plot, dpi=120)
        print(f"wrote {plot}")
    return over_udp, in_process


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--plot", default=None, help="write the lateness histogram and trace to this PNG")
    args = parser.parse_args()
    main(args.duration, args.plot)
