"""Bumpless transfer: a state machine hands a position loop from a coarse PID to a fine one.

The plant is a 1 kg mass with 0.5 N s/m of damping, driven through a 5 N
actuator limit. A ``StateMachine`` starts in mode ``coarse`` and switches to
``fine`` once the error has been under 5 cm for the first time after 1 s; a
``Switch`` applies the chosen PID's output. Both PIDs see the same error all
the time, so the idle one keeps integrating it:

* without tracking, the fine PID's integrator has wound up by the time it takes
  over, and the applied force jumps to the limit;
* with ``track=True`` each PID's ``track`` input is the force actually applied,
  its integrator follows by back-calculation, and taking over makes no jump.

Run ``python examples/bumpless_switch.py`` to print both jumps and write
``bumpless_switch.png``.
"""

from __future__ import annotations

import sys

import numpy as np

from palpate.blocks import PID, Machine, RateLimiter, Saturation, StateMachine, StateSpace, Step, Sum, Switch
from palpate.diagrams import Diagram

DT = 1e-3
MASS, DAMPING, FORCE_LIMIT = 1.0, 0.5, 5.0      # kg, N s/m, N
COARSE = dict(kp=20.0, ki=5.0, kd=8.0, derivative_filter=100.0)
FINE = dict(kp=40.0, ki=30.0, kd=10.0, derivative_filter=100.0)
TRACKING_GAIN = 100.0
"""kt [1/s] of both PIDs: the idle one follows the applied force within about 1 / kt = 10 ms."""


def supervisor() -> StateMachine:
    """Mode 0 ``coarse`` until |error| < 5 cm at t >= 1 s, then mode 1 ``fine``; output ``select`` = the mode."""
    m = Machine(modes=("coarse", "fine"), inputs={"e": 1}, outputs={"select": 1})
    e = m.input("e")
    m.transition("coarse", "fine", when=(m.time >= 1.0) & (abs(e) < 0.05))
    m.output("coarse", select=0.0)
    m.output("fine", select=1.0)
    return StateMachine(m)


def build(tracking: bool) -> Diagram:
    """The loop; with ``tracking`` both PIDs track the applied force."""
    d = Diagram(dt=DT, name="bumpless" if tracking else "bumping")
    d.add("step", Step(time=0.1, initial=0.0, final=0.5))
    d.add("ref", RateLimiter(rising=0.5, falling=-0.5))          # 0.5 m/s: no derivative kick
    d.add("err", Sum("+-"))
    tracks = dict(track=True, kt=TRACKING_GAIN) if tracking else {}
    d.add("coarse", PID(**COARSE, **tracks))
    d.add("fine", PID(**FINE, **tracks))
    d.add("mode", supervisor())
    d.add("switch", Switch(2))
    d.add("actuator", Saturation(-FORCE_LIMIT, FORCE_LIMIT))
    d.add("plant", StateSpace([[0.0, 1.0], [0.0, -DAMPING / MASS]], [[0.0], [1.0 / MASS]], [[1.0, 0.0]],
                              method="zoh"))
    d.connect("step.y", "ref.u")
    d.connect("ref.y", "err.u1")
    d.connect("plant.y", "err.u2")
    for pid in ("coarse", "fine"):
        d.connect("err.y", f"{pid}.u")
        if tracking:
            d.connect("actuator.y", f"{pid}.track")
    d.connect("err.y", "mode.e")
    d.connect("coarse.y", "switch.u1")
    d.connect("fine.y", "switch.u2")
    d.connect("mode.select", "switch.select")
    d.connect("switch.y", "actuator.u")
    d.connect("actuator.y", "plant.u")
    return d


def simulate(tracking: bool, duration: float = 4.0):
    sim = build(tracking).compile(log=["ref.y", "plant.y", "actuator.y", "mode.select"])
    return sim.run(duration=duration)


def switch_jump(res) -> tuple[float, float]:
    """(time of the switch in s, |applied force after - before| in N)."""
    select = res["mode.select"][:, 0]
    k = int(np.flatnonzero(np.diff(select) != 0)[0]) + 1
    force = res["actuator.y"][:, 0]
    return float(res.t[k]), float(abs(force[k] - force[k - 1]))


def main(path: str | None = "bumpless_switch.png"):
    results = {tracking: simulate(tracking) for tracking in (False, True)}
    jumps = {tracking: switch_jump(res) for tracking, res in results.items()}
    for tracking, (t, jump) in jumps.items():
        print(f"{'with' if tracking else 'without'} tracking: switch at {t:.3f} s, force jump {jump:.3f} N")
    if path:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
        top.plot(results[False].t, results[False]["ref.y"][:, 0], "k:", label="reference")
        for tracking, style in ((False, "tab:red"), (True, "tab:blue")):
            res = results[tracking]
            label = "with tracking" if tracking else "without tracking"
            top.plot(res.t, res["plant.y"][:, 0], color=style, label=label)
            bottom.plot(res.t, res["actuator.y"][:, 0], color=style, label=label)
            bottom.axvline(jumps[tracking][0], color=style, ls="--", lw=0.8)
        top.set_ylabel("position [m]")
        bottom.set_ylabel("applied force [N]")
        bottom.set_xlabel("time [s]")
        top.legend(loc="lower right")
        bottom.legend(loc="upper right")
        top.set_title("coarse PID -> fine PID at the dashed line")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return results, jumps


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "bumpless_switch.png")
