"""The plants in closed loop: robot + tissue (stick-slip contact) + sensor chain + computed torque.

    python -m benchmarks.bench_plants

Base rate 5 kHz (0.2 ms), computed-torque controller at 1 kHz. The probe is
pressed 0.5 mm into a flat tissue of 200 N/m (friction 0.1) while tracing a
5 mm circle at 1 Hz, so contact, the 3-D elastic response, stick-slip
friction (at 31 mm/s the contact slides all the way round, at mu f_n) and
the sensor chain are all active. Target (issues 4 and 13): at least 200x
faster than real time. Writes benchmarks/results/plants.md.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from palpate.blocks import ComputedTorque, Sine
from palpate.diagrams import Diagram
from palpate.diagrams.exploration.sensing import sensor_chain
from palpate.plants import CartesianRobot, HeightMap, StiffnessMap, Tissue

HERE = Path(__file__).resolve().parent
DT = 2e-4
MASS = 0.2
RADIUS, FREQ, DEPTH = 5e-3, 1.0, 0.5e-3


def closed_loop() -> Diagram:
    w = 2 * np.pi * FREQ
    grid = np.linspace(-0.02, 0.02, 41)
    surface = HeightMap(grid, grid, np.zeros((41, 41)))
    stiffness = StiffnessMap(grid, grid, np.full((41, 41), 200.0))
    d = Diagram(dt=DT, name="plants-closed-loop")
    d.add("p_d", Sine(amplitude=[RADIUS, RADIUS, 0.0], frequency=FREQ, phase=[np.pi / 2, 0.0, 0.0],
                      offset=[0.0, 0.0, -DEPTH]))
    d.add("v_d", Sine(amplitude=[w * RADIUS, w * RADIUS, 0.0], frequency=FREQ, phase=[np.pi, np.pi / 2, 0.0]))
    d.add("a_d", Sine(amplitude=[w * w * RADIUS, w * w * RADIUS, 0.0], frequency=FREQ,
                      phase=[3 * np.pi / 2, np.pi, 0.0]))
    d.add("zero", Sine(amplitude=[0.0, 0.0, 0.0]))
    d.add("ct", ComputedTorque.critically_damped(MASS, 20.0, viscous=1.0))
    d.add("robot", CartesianRobot(MASS, viscous=1.0, coulomb=0.05, force_limit=10.0, x0=[RADIUS, 0.0, 0.0]))
    d.add("tissue", Tissue(surface, stiffness, friction=0.1))
    d.add("sensor", sensor_chain())
    for name in ("p_d", "v_d", "a_d"):
        d.connect(f"{name}.y", f"ct.{name}")
    d.connect("zero.y", "ct.f_extra")
    d.connect("robot.p", "ct.p", "tissue.p")
    d.connect("robot.v", "ct.v", "tissue.v")
    d.connect("ct.f", "robot.f")
    d.connect("tissue.f", "robot.f_ext", "sensor.f")
    return d


def measure(seconds: float = 20.0, specialize: bool = False) -> dict:
    t0 = time.perf_counter()
    sim = closed_loop().compile(log=["sensor.f_filtered", "robot.p", "tissue.sliding"], log_every=5,
                                specialize=specialize)
    compile_s = time.perf_counter() - t0
    best = np.inf
    for _ in range(3):
        sim.reset()
        t0 = time.perf_counter()
        res = sim.run(duration=seconds, progress=False)
        best = min(best, time.perf_counter() - t0)
    half = len(res) // 2
    fz = res["sensor.f_filtered"][half:, 2]
    sliding = float(np.mean(res["tissue.sliding"][half:, 0]))
    return dict(seconds=seconds, run_s=best, real_time_factor=seconds / best, compile_s=compile_s,
                ticks=int(round(seconds / DT)), ns_per_tick=1e9 * best / round(seconds / DT),
                mean_normal_force=float(fz.mean()), expected_normal_force=200.0 * DEPTH, sliding_fraction=sliding)


def main() -> int:
    rows = [("shared table loop (default)", measure()), ("`compile(specialize=True)`", measure(specialize=True))]
    lines = [
        "## Plants in closed loop (issue 4)",
        "",
        "Robot (0.2 kg, viscous 1 N s/m, Coulomb 0.05 N) + Tissue (flat, 200 N/m, 3-D elastic contact with "
        "stick-slip friction 0.1) + the paper's sensor chain + computed torque at 1 kHz, base rate 5 kHz, probe "
        "0.5 mm deep tracing a 5 mm circle at 1 Hz; 20 s simulated, best of 3. Target: at least 200x real time.",
        "",
        "| loop | compile [s] | run [s] | ns per 0.2 ms tick | x real time | mean filtered normal force [N] "
        "(k d = 0.1 N) | contact sliding |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in rows:
        lines.append(f"| {name} | {r['compile_s']:.2f} | {r['run_s']:.3f} | {r['ns_per_tick']:.0f} | "
                     f"{r['real_time_factor']:.0f} | {r['mean_normal_force']:.4f} | "
                     f"{100 * r['sliding_fraction']:.0f} % of ticks |")
        print(name, r)
    out = HERE / "results" / "plants.md"
    out.parent.mkdir(exist_ok=True)
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
