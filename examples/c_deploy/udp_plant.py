"""A controller exported to C drives the rig's robot, tissue and force sensor, served over UDP.

    python udp_plant.py [--ticks N]

The controller (1 kHz): a computed-torque position controller with the rig's robot model
(``RigSettings.computed_torque``, 20 Hz, critically damped) pressing the probe from 1 mm above
a 1.5 N/mm tissue to 1 mm into it; exported with ``export_c`` and stepped by
``udp_controller.c``, a C program with no Python in it, which sends each tick's force in a UDP
frame and gets back what the sensors read. The plant (5 kHz): the rig around the force command
(``palpate.diagrams.exploration.hil.plant_diagram``), served by a ``PlantServer`` with five plant
ticks a frame and ``reply="after"``. The same controller then runs in Python against the same
served plant (``sim.step`` and ``UdpPlant``): the two trajectories must be the same doubles.

``palpation_controller.py`` does the same with the paper's palpation controller.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
from pathlib import Path

import numpy as np

from palpate.blocks import ComputedTorque, Constant, Mux
from palpate.diagrams import Diagram
from palpate.diagrams.exploration.hil import TICKS_PER_FRAME, plant_diagram
from palpate.diagrams.exploration.palpation import PalpationSettings
from palpate.diagrams.exploration.rig import CONTROL_PERIOD, RigSettings
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

HERE = Path(__file__).resolve().parent
MM = 1e-3
STIFFNESS = 1500.0  # N/m
START, DEPTH = 1 * MM, 1 * MM  # m: the probe starts this high above the surface and is sent this deep


def tissue() -> Tissue:
    axis = np.linspace(-10 * MM, 10 * MM, 41)
    return Tissue(HeightMap(axis, axis, np.zeros((41, 41))), StiffnessMap.uniform(axis, axis, STIFFNESS),
                  friction=0.3)


def controller() -> Diagram:
    """Inputs p, v, f_sensed, p_filtered (3 each, in the order the plant replies); output f (3, N)."""
    d = Diagram(dt=CONTROL_PERIOD, name="press")
    d.add("ct", RigSettings().computed_torque(20.0))
    d.add("p_d", Constant([0.0, 0.0, -(START + DEPTH)]))    # robot frame: its zero is START above the surface
    d.add("zero", Constant(np.zeros(3)))
    d.add("unread", Mux([3, 3]))                              # the filtered force and position: not used here
    d.connect("p_d.y", "ct.p_d")
    d.connect("zero.y", "ct.v_d", "ct.a_d", "ct.f_extra")
    d.export_input("p", "ct.p", width=3)
    d.export_input("v", "ct.v", width=3)
    d.export_input("f_sensed", "unread.u1", width=3)
    d.export_input("p_filtered", "unread.u2", width=3)
    d.export_output("f", "ct.f")
    return d


def plant() -> Diagram:
    return plant_diagram(tissue(), PalpationSettings(), seed=0, origin=(0.0, 0.0, START))


def compiler() -> str:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("the C deployment examples need a C compiler (cc or gcc) on PATH")
    return cc


def build(sim, directory: Path = HERE / "build", driver: str = "udp_controller.c"):
    """Export ``sim`` as ``ctrl`` into ``directory`` and link ``driver`` (a C file here) with it.

    Returns ``(export, executable)``."""
    from palpate.diagrams.export import export_c

    export = export_c(sim, directory, name="ctrl")
    exe = Path(directory) / Path(driver).stem
    subprocess.run([compiler(), "-O2", "-Wall", f"-I{directory}", str(HERE / driver), str(export.object_path),
                    "-lm", "-o", str(exe)], check=True)
    return export, exe


def run_over_udp(sim, export, exe, plant_diagram_: Diagram, ticks: int):
    """The exported controller ``exe`` (udp_controller.c) and ``sim`` itself, each for ``ticks`` ticks
    against one ``PlantServer`` of ``plant_diagram_``; returns (C rows, Python rows), each row a tick's
    inputs then outputs, as udp_controller.c prints them."""
    from palpate.diagrams.realtime import PlantServer, UdpPlant

    width = export.n_inputs + export.n_outputs
    with PlantServer(plant_diagram_, ticks_per_frame=TICKS_PER_FRAME, reply="after") as server:
        host, port = server.address
        done = subprocess.run([str(exe), host, str(port), str(ticks)], capture_output=True, check=True)
        c_rows = np.frombuffer(done.stdout, dtype=np.float64).reshape(ticks, width)
        python_rows = []
        with UdpPlant(server.address) as robot:
            measured = robot.reset()
            for _ in range(ticks):
                inputs = {name: measured[name] for name in sim.inputs}
                out = sim.step(**inputs)
                python_rows.append(np.concatenate([*inputs.values(), *out.values()]))
                measured = robot.step(f=out["f"])
    return c_rows, np.array(python_rows)


def main(ticks: int = 1500):
    """Export, build, run in C and in Python against one served plant; return (C rows, Python rows)."""
    sim = controller().compile(log=None, progress=False)
    export, exe = build(sim)
    c_rows, python_rows = run_over_udp(sim, export, exe, plant(), ticks)
    print(" t (s)   probe z (mm)   sensed f_z (N)   commanded f_z (N)    [C; Python identical below]")
    for k in list(range(0, ticks, ticks // 10)) + [ticks - 1]:
        z = (c_rows[k, 2] + START) / MM
        print(f"{k * CONTROL_PERIOD:6.3f} {z:13.4f} {c_rows[k, 8]:16.4f} {c_rows[k, 12 + 2]:18.4f}")
    same = bool((c_rows.view(np.uint64) == python_rows.view(np.uint64)).all())
    print(f"C and Python controllers over UDP, {ticks} ticks: {'identical' if same else 'DIFFERENT'} trajectories")
    # at rest the controller is a spring m w^2 (p_d - p) against the tissue's k (-z): where they balance
    spring = RigSettings().robot_mass * ComputedTorque.gains(20.0)[0]
    z_rest = (spring * -(START + DEPTH) - STIFFNESS * START) / (spring + STIFFNESS) + START
    print(f"at rest: probe at {(c_rows[-1, 2] + START) / MM:.4f} mm, where the controller's {spring:.0f} N/m "
          f"balances the tissue's {STIFFNESS:g} N/m at {z_rest / MM:.4f} mm (no integral action)")
    return c_rows, python_rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=1500, help="controller ticks (1 ms each; default 1500)")
    main(parser.parse_args().ticks)
