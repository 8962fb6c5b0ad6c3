"""The README's twenty-line controller: PID position control of a mass-spring-damper."""

import numpy as np

from palpate.blocks import PID, MovingAverage, Sine, StateSpace, Sum
from palpate.diagrams import Diagram


def diagram() -> Diagram:
    """The loop at a 1 ms base period: a 10 mm, 1 Hz sine reference, the PID on the error, the plant."""
    d = Diagram(dt=1e-3)
    d.add("ref", Sine(amplitude=0.01, frequency=1.0))
    d.add("err", Sum("+-"))
    d.add("pid", PID(kp=200.0, ki=5000.0, kd=15.0, derivative_filter=200.0))
    d.add("plant", StateSpace([[0, 1], [-200, -4]], [[0], [2]], [[1, 0]], [[0]], method="zoh"))
    d.add("filt", MovingAverage(40))
    d.connect("ref.y", "err.u1")
    d.connect("filt.y", "err.u2")
    d.connect("err.y", "pid.u")
    d.connect("pid.y", "plant.u")
    d.connect("plant.y", "filt.u")
    return d


def main():
    """Run 10 s; returns the results (position and reference in m)."""
    sim = diagram().compile()
    res = sim.run(duration=10.0)
    worst = float(np.abs(res["plant.y"] - res["ref.y"])[2000:].max())
    print(f"max tracking error after 2 s: {1e3 * worst:.3f} mm of a 10 mm sine")
    return res


if __name__ == "__main__":
    main()
