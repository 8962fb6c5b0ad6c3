"""The paper's palpation controller exported to C (examples/c_deploy/palpation_controller.py) answers
recorded inputs with the same doubles as ``sim.step``.

The inputs are recorded from a short closed loop in Python: the compiled controller, stepped
with ``sim.step``, against a plain numpy plant (a point-mass probe on a spring-damper tissue
with a sensor's noise), with timings shortened so that the approach, press and settle take
about 0.2 s and the ImpedanceEstimator (RLS, Eq. 15) then runs for the rest of the 600 ticks.
The replayed C program (examples/c_deploy/replay.c) must give every output bit for bit: the
same machine code, no fastmath. An ``RLS`` block in the same diagram whose every update ends
in the floor's eigenvalue clip (three directions of a rotated regressor of 1e8, one check:
two rank-one repairs, then :func:`palpate.blocks.estimation.jacobi_eigen`) checks that path
in C too. One compile, one export.
"""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from palpate.blocks import RLS, Constant
from palpate.blocks.estimation import RLS_FLOOR
from palpate.diagrams.exploration.palpation import PalpationSettings
from palpate.diagrams.export import export_c
from palpate.diagrams.exploration.rig import CONTROL_PERIOD, ROBOT_MASS, ROBOT_VISCOUS

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "c_deploy"
CC = shutil.which("cc") or shutil.which("gcc")
PIE = ["-O2", "-Wall", "-Werror", "-fPIE", "-pie", "-Wl,-z,text"]
TICKS = 600
SHORT = PalpationSettings(standoff=0.2e-3, depth=0.1e-3, settle=0.05, excite_min=0.2, convergence_window=0.1)
"""Contact after about 0.1 s, excitation from about 0.2 s on (SI units, as PalpationSettings)."""
STIFFNESS, SHEAR, DAMPING = 1500.0, 1000.0, 2.0  # the numpy tissue: N/m normal, N/m tangential, N s/m
NOISE = 0.005  # N, the sensed force's noise std
SUBSTEPS = 5  # plant steps of 0.2 ms per controller tick
RLS_H = 1e8 * np.linalg.qr(np.random.default_rng(3).standard_normal((4, 4)))[0][:3]

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")


def load_example():
    if str(EXAMPLE) not in sys.path:
        sys.path.append(str(EXAMPLE))  # for its sibling udp_plant.py, as when it runs as a script
    spec = importlib.util.spec_from_file_location("c_deploy_palpation", EXAMPLE / "palpation_controller.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def diagram(example):
    """The example's controller, plus an RLS block whose floor clips at every update (input z, output theta)."""
    d = example.controller(SHORT)
    d.add("h", Constant(RLS_H.ravel()))
    d.add("rls", RLS(4, 3, initial_covariance=1.0))
    d.connect("h.y", "rls.h")
    d.export_input("z", "rls.z", width=3)
    d.export_output("theta", "rls.theta")
    d.export_output("P_diag", "rls.P_diag")
    return d


def closed_loop(sim, ticks: int, seed: int = 0):
    """(inputs, outputs, stopped): ``sim.step`` against the numpy plant; per tick the controller's inputs
    and outputs, flattened in export order, and whether a block has asked to stop."""
    rng = np.random.default_rng(seed)
    h = CONTROL_PERIOD / SUBSTEPS
    surface = -SHORT.standoff  # robot frame: its zero is standoff above the surface
    p, v, anchor = np.zeros(3), np.zeros(3), None
    tissue_force = np.zeros(3)
    inputs, outputs, stopped = [], [], []
    for _ in range(ticks):
        measured = {"p": p.copy(), "v": v.copy(), "f_sensed": tissue_force + NOISE * rng.standard_normal(3),
                    "p_filtered": p.copy(), "z": rng.standard_normal(3)}
        out = sim.step(**measured)
        inputs.append(np.concatenate([measured[name] for name in sim.inputs]))
        outputs.append(np.concatenate(list(out.values())))
        stopped.append(sim.stopped_by is not None)
        for _ in range(SUBSTEPS):
            depth = surface - p[2]
            if depth > 0.0:
                anchor = p[:2].copy() if anchor is None else anchor
                tissue_force = np.array([*(-SHEAR * (p[:2] - anchor) - DAMPING * v[:2]),
                                         max(STIFFNESS * depth - DAMPING * v[2], 0.0)])
            else:
                anchor, tissue_force = None, np.zeros(3)
            v = v + h * (out["f"] + tissue_force - ROBOT_VISCOUS * v) / ROBOT_MASS
            p = p + h * v
    return np.array(inputs), np.array(outputs), np.array(stopped)


def test_the_exported_palpation_controller_equals_sim_step_bit_for_bit(tmp_path):
    example = load_example()
    sim = diagram(example).compile(log=None, progress=False)
    export = export_c(sim, tmp_path, name="ctrl")
    exe = tmp_path / "replay"
    subprocess.run([CC, *PIE, f"-I{tmp_path}", str(EXAMPLE / "replay.c"), str(export.object_path), "-lm", "-o",
                    str(exe)], check=True)

    inputs, outputs, stopped = closed_loop(sim, TICKS)
    done = subprocess.run([str(exe)], input=np.ascontiguousarray(inputs).tobytes(), capture_output=True, check=True)
    replayed = np.frombuffer(done.stdout, dtype=np.float64).reshape(TICKS, export.n_outputs + 1)
    c_outputs, rc = replayed[:, :-1], replayed[:, -1]

    assert [p.name for p in export.inputs] == list(sim.inputs)
    assert c_outputs.shape == outputs.shape
    assert bool((c_outputs.view(np.uint64) == outputs.view(np.uint64)).all())
    assert not stopped.any() and not rc.any()  # the state machine is still exciting: no stop, in C neither

    at = {p.name: p.offset for p in export.outputs}
    updates = outputs[:, at["updates"]]
    # the loop reached the excitation and the ImpedanceEstimator's RLS ran in C for hundreds of samples
    assert updates[-1] > 200
    assert np.any(np.abs(outputs[:, at["K"]]) > 0)
    # the RLS block sits at its floor in the three measured directions: scaled variances 2-12 rho L
    P = sim.get_state("rls.P").reshape(4, 4)
    eig = np.linalg.eigvalsh(P)
    assert np.all((eig[:3] > 2 * RLS_FLOOR) & (eig[:3] < 12 * RLS_FLOOR)) and abs(eig[3] - 1.0) < 1e-6
