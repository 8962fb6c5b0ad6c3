"""The palpation of one point split at the wire: the controller here, the rig's physics in a served plant.

The in-process palpation (:mod:`palpate.diagrams.exploration.palpation`) runs the rig
(robot, tissue, sensor chain, position filter: :mod:`palpate.diagrams.exploration.rig`) and
its 1 kHz controller in one diagram on the 5 kHz base tick. Here they are two diagrams::

    controller (1 kHz, this process)                      plant (5 kHz, a PlantServer's child)
    p, v, f_sensed, p_filtered --> palpation_controller --f-->  UDP  --> f --> rig (robot, tissue,
            ^                                                                 sensor chain, filter)
            +------------------ UDP <-- p, v, f_sensed, p_filtered ----------------+

:func:`controller_diagram` is :func:`~palpate.diagrams.exploration.palpation.palpation_controller`
on its own ``Diagram(dt=1e-3)``; :func:`plant_diagram` is the rig around a controller that only
passes the force command ``f`` through, on ``Diagram(dt=2e-4)``. Served with
``ticks_per_frame=5`` and ``reply="after"`` (:mod:`palpate.diagrams.realtime.frames`), a step
frame applies the controller's force over five plant ticks and replies with what the plant
shows at the next 1 kHz instant, so controller tick ``j`` reads the plant at base tick ``5 j``
and its force drives ticks ``5 j .. 5 j + 4``, as in the single diagram: the estimate agrees
with the in-process palpation's to rounding (the controller's clock is ``j * 1 ms`` instead
of ``5 j * 0.2 ms``).

:func:`palpate_over_udp` runs that loop under a :class:`~palpate.diagrams.realtime.RealTimeRunner`
(or as fast as it goes with ``real_time=False``) and returns the estimate with the timing report.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from palpate.blocks import Constant, Gain
from palpate.diagrams.diagram import Diagram
from palpate.plants.tissue import Tissue

from .criteria import stiffness_volume
from .palpation import DT, STATUS, PalpationSettings, local_frame, palpation_controller
from .rig import CONTROL_PERIOD, WIRED_INPUTS, rig_diagram

__all__ = ["controller_diagram", "plant_diagram", "palpate_over_udp", "UdpPalpation", "TICKS_PER_FRAME"]

TICKS_PER_FRAME = round(CONTROL_PERIOD / DT)
"""Plant ticks (5 kHz) per controller tick (1 kHz): 5."""


def controller_diagram(settings: PalpationSettings = PalpationSettings(), amplitude: float = 0.1e-3,
                       frequencies=(0.8, 0.9, 1.0)) -> Diagram:
    """The palpation controller alone on ``Diagram(dt=1e-3)``: block ``ctrl``; inputs ``p``, ``v``,
    ``f_sensed``, ``p_filtered`` (3 each, m, m/s, N, m); output ``f`` (3, the robot's force, N)."""
    d = Diagram(dt=CONTROL_PERIOD, name="palpation_controller")
    d.add("ctrl", palpation_controller(settings, amplitude, frequencies))
    for port in WIRED_INPUTS:
        d.export_input(port, f"ctrl.{port}", width=3)
    d.export_output("f", "ctrl.f")
    return d


def plant_diagram(tissue: Tissue, settings: PalpationSettings = PalpationSettings(), seed: int = 0,
                  origin=(0.0, 0.0, 0.0)) -> Diagram:
    """The rig without its controller on ``Diagram(dt=2e-4)`` (a copy of ``tissue`` inside).

    Input ``f`` (3, N): the force on the robot, held between frames. Outputs ``p``, ``v``
    (robot frame, m, m/s), ``f_sensed`` (filtered force, N, 1 kHz), ``p_filtered`` (m, 1 kHz).
    origin: the world position of the robot's zero, m (the palpation's start point).
    seed: the sensor noise seed.
    """
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue must be a plants.Tissue, got {type(tissue).__name__}")
    command = Diagram(dt=None, name="force_command")
    command.add("hold", Gain(1.0))
    command.export_input("f_command", "hold.u", width=3)
    command.export_output("f", "hold.y")
    rig = rig_diagram(copy.deepcopy(tissue), command, settings.rig(), seed=seed)
    rig.blocks["origin"] = Constant(np.asarray(origin, dtype=np.float64).reshape(3))
    d = Diagram(dt=DT, name="palpation_plant")
    d.add("rig", rig)
    d.export_input("f", "rig.f_command", width=3)
    for port in WIRED_INPUTS:
        d.export_output(port, f"rig.{port}")
    return d


@dataclass
class UdpPalpation:
    """A palpation over the wire. K (3x3, world) and K_local (u, v, w), N/m; K_nn = w^T K w, N/m;
    V: Eq. (18), (N/m)^3; status: one of palpation's ``STATUS`` values ("timeout" when the run
    ended before the sequence did); ticks: controller ticks run; report: the
    :class:`~palpate.diagrams.realtime.TimingReport` (None with ``real_time=False``);
    plant_priority: the served plant's scheduling."""

    K: np.ndarray
    K_local: np.ndarray
    K_nn: float
    V: float
    status: str
    ticks: int
    report: object = None
    plant_priority: str = ""


def palpate_over_udp(tissue: Tissue, point, normal, settings: PalpationSettings | None = None, *,
                     amplitude: float = 0.1e-3, frequencies=(0.8, 0.9, 1.0), seed: int = 0,
                     duration: float | None = None, real_time: bool = True, on_overrun: str = "skip",
                     timeout: float = 0.05, retries: int = 3, pin: bool = True,
                     realtime_priority: bool = True) -> UdpPalpation:
    """Palpate ``point`` (m) along ``normal`` with the controller here and the plant served over UDP.

    The plant runs in a :class:`~palpate.diagrams.realtime.PlantServer` child (5 plant ticks per
    frame, ``reply="after"``); the controller is stepped by a
    :class:`~palpate.diagrams.realtime.RealTimeRunner` at 1 kHz (``real_time=False``: back to
    back, no pacing). duration: at most this many seconds (default the sequence's longest,
    ``settings.max_duration``); the state machine ends the run when the sequence is done.
    Other arguments as :class:`~palpate.diagrams.exploration.palpation.Palpator`'s and the
    runner's.
    """
    from palpate.diagrams.realtime import PlantServer, RealTimeRunner, UdpPlant

    s = PalpationSettings() if settings is None else settings
    point = np.asarray(point, dtype=np.float64).reshape(-1)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"point must be a finite 3-vector in m, got {point!r}")
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue must be a plants.Tissue, got {type(tissue).__name__}")
    tissue.check_inside(point[0], point[1])
    R = local_frame(normal)
    origin = point + s.standoff * R[:, 2]
    limit = s.max_duration if duration is None else float(duration)
    ctrl = controller_diagram(s, amplitude, frequencies).compile(log=[], progress=False)
    ctrl.set_param("ctrl.rot_in.gain", np.kron(np.eye(3), R.T))
    ctrl.set_param("ctrl.rot_out.gain", np.kron(np.eye(3), R))
    with PlantServer(plant_diagram(tissue, s, seed, origin), ticks_per_frame=TICKS_PER_FRAME, reply="after",
                     realtime=realtime_priority) as server, \
            UdpPlant(server.address, timeout=timeout, retries=retries) as plant:
        latest = [plant.reset()]

        def read():
            return latest[0]

        def write(outputs):
            latest[0] = plant.step(f=outputs["f"])

        report = None
        if real_time:
            runner = RealTimeRunner(ctrl, period=CONTROL_PERIOD, read=read, write=write, on_overrun=on_overrun,
                                    pin=pin, realtime=realtime_priority)
            report = runner.run(duration=limit)
        else:
            for _ in range(math.ceil(limit / CONTROL_PERIOD - 1e-9)):
                write(ctrl.step(**read()))
                if ctrl.stopped_by is not None:
                    break
        priority = server.priority
    regs = ctrl.block("ctrl.sm").registers_of(ctrl.get_state("ctrl.sm"))
    code = int(round(float(regs["status"][0]))) if ctrl.stopped_by == "ctrl.sm" else 4
    K_local = regs["K"].reshape(3, 3).copy()
    K = R @ K_local @ R.T
    return UdpPalpation(K=K, K_local=K_local, K_nn=float(K_local[2, 2]), V=stiffness_volume(K), status=STATUS[code],
                        ticks=int(ctrl.k), report=report, plant_priority=priority)
