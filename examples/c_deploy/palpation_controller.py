"""The paper's palpation controller exported to C, palpating a tissue served over UDP.

    python palpation_controller.py [--ticks N]

The controller (1 kHz, :func:`palpate.diagrams.exploration.palpation.palpation_controller`,
the paper's Sec. 4.3): the state machine of approach, press, settle, excite and retract,
the computed-torque position loop (40 Hz, critically damped) and the
:class:`~palpate.blocks.paper.ImpedanceEstimator`, the RLS of Eq. (15) with the regressor of
Eq. (11), which estimates K, B and M (Eq. 9) from the filtered position and force while the
probe is excited by the sines of Sec. 5.2 (0.1 mm peak to peak at 0.8, 0.9 and 1.0 Hz).
Exported with ``export_c`` as ``ctrl`` (build/palpation/ctrl.o and ctrl.h) and stepped by
``udp_controller.c``, the C program of udp_plant.py, unchanged: it sends each tick's force
in a UDP frame and gets back what the rig's sensors read. The plant (5 kHz): the rig (robot,
tissue, force-sensor chain, position filter; ``palpate.diagrams.exploration.hil.plant_diagram``)
on a flat 1.5 N/mm tissue, served by a ``PlantServer`` with five plant ticks a frame and
``reply="after"``. The same controller then runs in Python (``sim.step``) against the same
served plant: the two trajectories must be the same doubles.

Besides the force ``f`` (N, robot frame) the controller exports what its estimator reports:
``K`` (9, N/m, row-major), ``K_std`` (9, N/m), ``updates`` (samples used) and ``converged``
(0/1). The state machine latches the estimate at the tick it leaves the excitation, and holds
the estimator in reset from the next tick on, so the estimate of the palpation is ``K`` at
the last tick with ``updates > 0``. The surface is flat (normal +z), so the local frame of the
controller (u, v, w) is the robot's (x, y, z) and its rotations ``rot_in.gain`` and
``rot_out.gain`` keep their identity default; for another normal a C program sets them with
``ctrl_set_param`` (both are settable, see ctrl.h).

``replay.c`` steps the same object on recorded inputs (stdin to stdout);
tests/diagrams/test_export_palpation.py uses it to compare the C outputs with ``sim.step``
bit for bit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from udp_plant import MM, STIFFNESS, build, run_over_udp, tissue  # the sibling example, beside this file

from palpate.diagrams import Diagram
from palpate.diagrams.exploration.hil import plant_diagram
from palpate.diagrams.exploration.palpation import PalpationSettings, palpation_controller
from palpate.diagrams.exploration.rig import CONTROL_PERIOD, WIRED_INPUTS

HERE = Path(__file__).resolve().parent
BUILD = HERE / "build" / "palpation"
SHEAR_RATIO = 2.0 / 3.0
"""Tangential over normal stiffness of a scalar stiffness map (plants.tissue)."""
ESTIMATES = ("K", "K_std", "updates", "converged")
"""The estimator's outputs the controller exports after ``f``."""


def controller(settings: PalpationSettings = PalpationSettings(), amplitude: float = 0.1e-3,
               frequencies=(0.8, 0.9, 1.0)) -> Diagram:
    """The palpation controller on ``Diagram(dt=1e-3)``: block ``ctrl``.

    Inputs ``p``, ``v``, ``f_sensed``, ``p_filtered`` (3 each: m, m/s, N, m; robot frame, in
    the order the served plant replies); outputs ``f`` (3, N), then ``K``, ``K_std`` (9 each,
    N/m), ``updates``, ``converged`` (1 each) of its ImpedanceEstimator ``ctrl.est``.
    amplitude: peak to peak, m; frequencies: of the u, v, w excitation, Hz.
    """
    inner = palpation_controller(settings, amplitude, frequencies)
    for name in ESTIMATES:
        inner.export_output(name, f"est.{name}")
    d = Diagram(dt=CONTROL_PERIOD, name="palpation_controller")
    d.add("ctrl", inner)
    for port in WIRED_INPUTS:
        d.export_input(port, f"ctrl.{port}", width=3)
    for name in ("f",) + ESTIMATES:
        d.export_output(name, f"ctrl.{name}")
    return d


def latched_estimate(outputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """K, K_std (3x3, N/m), updates and converged at the last tick with ``updates > 0``: what the
    state machine latched when it left the excitation. ``outputs``: per-tick arrays by name."""
    used = np.flatnonzero(outputs["updates"][:, 0] > 0)
    if used.size == 0:
        raise ValueError("the estimator used no sample: the palpation never reached the excitation")
    k = used[-1]
    return {"K": outputs["K"][k].reshape(3, 3), "K_std": outputs["K_std"][k].reshape(3, 3),
            "updates": outputs["updates"][k, 0], "converged": outputs["converged"][k, 0], "tick": k}


def split(rows: np.ndarray, widths: dict[str, int]) -> dict[str, np.ndarray]:
    """Columns of per-tick rows by name, in the order of ``widths``."""
    out, at = {}, 0
    for name, width in widths.items():
        out[name] = rows[:, at:at + width]
        at += width
    return out


def main(ticks: int = 4000, settings: PalpationSettings = PalpationSettings(), seed: int = 0):
    """Export, build, palpate from C and from Python against one served plant; returns (C rows, Python rows).

    Each row: the controller's inputs (12) and outputs (22) of one tick."""
    sim = controller(settings).compile(log=None, progress=False)
    export, exe = build(sim, BUILD)
    origin = (0.0, 0.0, settings.standoff)  # the robot's zero: standoff above the surface point (0, 0, 0)
    c_rows, python_rows = run_over_udp(sim, export, exe, plant_diagram(tissue(), settings, seed=seed, origin=origin),
                                       ticks)
    widths = {**{p.name: p.width for p in export.inputs}, **{p.name: p.width for p in export.outputs}}
    rows = split(c_rows, widths)
    estimate = latched_estimate(rows)
    same = bool((c_rows.view(np.uint64) == python_rows.view(np.uint64)).all())
    print(" t (s)   probe z (mm)   sensed f_z (N)   commanded f_z (N)   K samples used")
    for k in list(range(0, ticks, ticks // 10)) + [ticks - 1]:
        z = (rows["p"][k, 2] + settings.standoff) / MM
        print(f"{k * CONTROL_PERIOD:6.3f} {z:13.4f} {rows['f_sensed'][k, 2]:16.4f} {rows['f'][k, 2]:18.4f}"
              f" {rows['updates'][k, 0]:14.0f}")
    truth = STIFFNESS * np.diag([SHEAR_RATIO, SHEAR_RATIO, 1.0])
    K, K_std = estimate["K"], estimate["K_std"]
    print(f"estimate latched at t = {estimate['tick'] * CONTROL_PERIOD:.3f} s from {estimate['updates']:.0f} samples "
          f"({'converged' if estimate['converged'] > 0.5 else 'not converged'}), N/mm:")
    for i in range(3):
        print("  " + "  ".join(f"{K[i, j] / 1e3:7.4f} +- {K_std[i, j] / 1e3:6.4f}" for j in range(3))
              + f"    (tissue: {'  '.join(f'{truth[i, j] / 1e3:6.4f}' for j in range(3))})")
    print(f"C and Python controllers over UDP, {ticks} ticks: {'identical' if same else 'DIFFERENT'} trajectories")
    return c_rows, python_rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000, help="controller ticks (1 ms each; default 4000)")
    main(parser.parse_args().ticks)
