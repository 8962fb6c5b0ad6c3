"""The 1 kHz force loop of hybrid force-motion control in contact, and its stability against stiffness.

The structure (paper Fig. 1, after Khatib's operational-space formulation, on a
flat surface whose normal is the robot's z axis, so the projections Omega and
Omega-bar select z and x, y)::

    setpoint f_d --+--> error = f_d - f_n --> PI (kd = 0) --+--> command = f_d + PI --> to_axis (0, 0, -command)
                   |                                         |                                  |
                   +-----------------------------------------+                                  | f_extra
                                                                                                v
    hold (start position) -------------------------------------------------> ComputedTorque, 1 kHz:
                                                                             f = m (kp (p_d - p) - kd v) + b v + f_extra
                                                                                                |
    f_n = z of f_filtered <-- sensor chain <-- Tissue (5 kHz) <-- CartesianRobot (5 kHz) <------+
    (feeds the error)         (5 kHz sensor, 40-tap MA, decimation by 5, 30-tap MA at 1 kHz)

* Free directions (x, y): computed-torque position control holding the start
  position (critically damped at :data:`TANGENT_BANDWIDTH_HZ`).
* Constrained direction (z, the normal): the PI on the filtered force error
  *commands a force*: the actuator force along -z is the setpoint (feedforward)
  plus the PI's output, added to the computed torque as its ``f_extra``.
  The computed torque's position gain along z is 0 (motion control is projected
  out of the force space) and its velocity gain is ``normal_damping / mass``:
  the velocity damping of the force space (Khatib's ``-Lambda k_v x'``), which
  also sets the free-space approach speed ``f_d / normal_damping`` (15 mm/s for
  0.075 N and 5 N s/m). The robot's viscous friction is compensated by the
  computed torque's model (``b v``), so along z the contact sees
  ``m z'' = -(f_d + PI) - D z' + f_n`` with ``D = normal_damping``.

So the contact force follows the setpoint at DC for any stiffness (feedforward,
``f_n = f_d``); what stiffness changes is the contact resonance
``sqrt(k / m)`` with damping ``(D + c) / (2 sqrt(k m))``, which the PI sees
through the sensor chain's 18.4 ms delay: a stiffer environment puts a lighter
damped resonance closer to the delay-limited crossover, and the loop loses
stability above a critical stiffness that falls as the gains rise.

The diagram is the rig of :mod:`palpate.diagrams.exploration.rig` (robot, tissue, sensor
chain; its constants are the rig's) around the controller (``rig.ctrl``, a nested diagram
with inputs ``p``, ``v``, ``f_sensed`` and output ``f``), so the signals are named
``rig.ctrl.pi.u``, ``rig.ctrl.normal.y``, ``rig.tissue.f``, ... (:data:`LOOP_BREAK`,
:data:`NORMAL_FORCE`).

Linearization: the diagram is multirate (robot, tissue, sensor and 40-tap
average at 5 kHz; controller and 30-tap average at 1 kHz; the decimation in
between), so it is linearized lifted to the 1 kHz control period
(``linearize(..., period=1e-3)``, also what ``linearize`` takes without ``period=``: the
slowest rate on the path), which is exact at the controller's ports; the
loop transfer is cut at the PI's input (``loop_break="rig.ctrl.pi.u"``); the rig's
position filter, on no path of the loop, is left out. The operating
point is the contact equilibrium: the probe at rest at depth ``f_d / k``, with
friction at rest (viscous below its regularization velocity). The tissue is
linear in contact, so its Jacobian is that of the equilibrium from the first
tick; the blocks between are linear (the sensor is ideal: noise 0, a 1e-14 N
resolution; a real quantizer has no derivative).

The same loop with the shape scan's ``palpate.blocks.paper.hybrid.HybridForceMotion`` in
force-control mode (``controller="hybrid"``) is the same linear system: the
controller's 3 x 9 gain from position, velocity and sensed force to the
actuator force agrees to 1e-6 (tests/system/test_force_loop.py).

Results (``examples/frequency_response.py``; robot 0.5 kg, tissue damping
1 N s/m, ``D = 5 N s/m``, 25 stiffnesses from 10 to 5000 N/m):

* recommended :data:`FORCE_KP` = 0.05, :data:`FORCE_KI` = 2 /s (the shape
  scan's ``HybridForceMotion`` defaults, with its ``force_kv`` = 10 /s = D / m):
  stable over the whole range; gain margin at least 11.2 dB (smallest near
  3 kN/m, where the contact resonance at ~12 Hz meets the chain's delay; 52 dB
  at 10 N/m), phase margin at least 52.3 deg (at 10 N/m; 90 deg above
  0.3 N/mm); gain crossover 0.25-0.32 Hz. With ``FORCE_KI`` = 1 /s the phase
  margin is at least 67 deg for 11.5 dB.
* the faster :data:`FAST_FORCE_KP` = 0.5, :data:`FAST_FORCE_KI` = 10 /s:
  32 deg of phase margin on liver-like tissue, but the loop loses stability at
  k = 360 N/m (0.36 N/mm, :func:`critical_stiffness`), a gain and phase margin
  of 0 dB / 0 deg at a 4.9 Hz oscillation; simulating the nonlinear diagram at
  0.8 and 1.25 times that stiffness, the force error's envelope shrinks to 0.51
  and grows to 2.1 times in 1.5 s, where the linearization's dominant pole
  predicts 0.51 and 2.24.

Boundaries are located two ways: :func:`critical_stiffness` (Brent's method on the
spectral radius, to ``rtol``) gives a value; :func:`boundary_bracket` bisects between a
stable and an unstable stiffness and gives the pair that holds the boundary, which is what
the stability study's figure draws (the grid's neighbouring samples in the quick run,
bisected to 0.2 % in the full run), never a point.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.optimize

from palpate.blocks import checks
from palpate.blocks.computed_torque import ComputedTorque
from palpate.blocks.control import PID
from palpate.blocks.math import Gain, Sum
from palpate.blocks.paper.hybrid import FORCE_CONTROL, FORCE_KI, FORCE_KP, FORCE_KV, HybridForceMotion
from palpate.blocks.routing import Selector
from palpate.blocks.sources import Constant
from palpate.diagrams.analysis import linearize, margins, poles
from palpate.diagrams.diagram import Diagram
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

from .rig import BASE_PERIOD, CONTROL_PERIOD, ROBOT_MASS, ROBOT_VISCOUS, RigSettings, rig_diagram

__all__ = [
    "FORCE_SETPOINT", "STIFFNESS_RANGE", "CONTROL_PERIOD", "BASE_PERIOD", "ROBOT_MASS", "ROBOT_VISCOUS",
    "TISSUE_DAMPING", "TISSUE_FRICTION", "NORMAL_DAMPING", "TANGENT_BANDWIDTH_HZ", "FORCE_KP", "FORCE_KI",
    "FAST_FORCE_KP", "FAST_FORCE_KI", "IDEAL_RESOLUTION", "LOOP_BREAK", "NORMAL_FORCE",
    "CONTROLLERS", "force_loop", "force_loop_controller", "force_controller", "force_loop_sim", "loop_transfer",
    "plant_transfer", "pi_transfer", "closed_loop_poles",
    "StudyPoint", "study_point", "margin_sweep", "spectral_radius", "critical_stiffness", "unstable_intervals",
    "boundary_bracket",
    "TimeResponse", "simulate",
]

FORCE_SETPOINT = 0.075
"""Desired normal force, N (paper Sec. 5.1)."""

STIFFNESS_RANGE = (10.0, 5000.0)
"""Environment stiffness studied, N/m: liver-like 0.01 N/mm to silicone-like 5 N/mm."""

TISSUE_DAMPING = 1.0
"""Kelvin-Voigt damping of the tissue, N s/m."""

TISSUE_FRICTION = 0.1
"""Probe-tissue friction coefficient."""

NORMAL_DAMPING = FORCE_KV * ROBOT_MASS
"""Active damping along the normal (the force space's velocity term), N s/m: the shape scan's
``FORCE_KV`` (1/s) times the rig's mass, 5 N s/m."""

TANGENT_BANDWIDTH_HZ = 10.0
"""Natural frequency of the critically damped position loop in the free directions, Hz."""

FAST_FORCE_KP = 0.5
"""A faster PI (N/N) that loses stability inside STIFFNESS_RANGE: the study's example of a boundary."""

FAST_FORCE_KI = 10.0
"""Integral gain of the faster PI, 1/s."""

IDEAL_RESOLUTION = 1e-14
"""Sensor resolution for linearization and noise-free runs, N.

Fine enough that the quantizer is invisible to the finite differences (steps of about 1e-7 N:
a 1e-9 N resolution would still bend the sensor's derivative by 1 %), coarse enough that
``force / resolution`` stays an exact integer over the sensor's 35 N range.
"""


def _flat_surface(stiffness: float):
    x = np.array([-0.05, 0.05])
    return HeightMap(x, x, np.zeros((2, 2))), StiffnessMap.uniform(x, x, float(stiffness))


CONTROLLERS = ("blocks", "hybrid")

LOOP_BREAK = {"blocks": "rig.ctrl.pi.u", "hybrid": "rig.ctrl.hybrid.f_sensed"}
"""Where :func:`force_loop`'s loop is cut for its loop transfer, per controller: the PI's input, or
the hybrid block's sensed-force input."""

NORMAL_FORCE = "rig.ctrl.normal.y"
"""The measured normal force in :func:`force_loop` with the library-blocks controller, N."""


def force_loop_controller(controller: str = "blocks", kp: float = FORCE_KP, ki: float = FORCE_KI, *,
                          setpoint: float = FORCE_SETPOINT, normal_damping: float = NORMAL_DAMPING,
                          mass: float = ROBOT_MASS, viscous: float = ROBOT_VISCOUS, hold=(0.0, 0.0, 0.0)) -> Diagram:
    """The force-motion controller as a nested diagram at the 1 kHz control period, for the rig.

    Exported inputs ``p`` (m), ``v`` (m/s) and ``f_sensed`` (N); output ``f``, the actuator force (N).
    kp (N/N), ki (1/s): the force PI. setpoint: N. normal_damping: N s/m. mass (kg), viscous (N s/m):
    the robot model. hold: the position held in the free directions, m.

    ``"blocks"``: ``normal`` (z of the sensed force), ``setpoint``, ``error`` (f_d - f_n), ``pi``
    (PID with kd = 0), ``command`` (f_d + PI), ``to_axis`` ((0, 0, -command)), ``ct`` (computed torque
    with kp = 0 and kd = normal_damping / mass along z), ``hold`` (the position held), ``zero``.
    ``"hybrid"``: ``hybrid``, the shape scan's ``HybridForceMotion`` in force-control mode with the
    normal along z, fed by ``hold`` and ``zero``.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    if not (np.isfinite(normal_damping) and normal_damping >= 0):
        raise ValueError(f"normal_damping must be a non-negative number of N s/m, got {normal_damping!r}")
    T = CONTROL_PERIOD
    kp_t, kd_t = ComputedTorque.gains(TANGENT_BANDWIDTH_HZ)
    d = Diagram(dt=None, name=f"force_{controller}")
    d.add("hold", Constant(np.asarray(hold, dtype=np.float64), sample_time=T))
    d.add("zero", Constant(np.zeros(3), sample_time=T))
    if controller == "hybrid":
        d.add("hybrid", HybridForceMotion(mass, kp_t, kd_t, normal=(0.0, 0.0, 1.0), force=setpoint, force_kp=kp,
                                          force_ki=ki, force_kv=normal_damping / mass, viscous=viscous,
                                          initial_mode=FORCE_CONTROL, sample_time=T))
        d.connect("hold.y", "hybrid.p_d")
        d.connect("zero.y", "hybrid.v_d", "hybrid.a_d")
        d.export_input("p", "hybrid.p", width=3)
        d.export_input("v", "hybrid.v", width=3)
        d.export_input("f_sensed", "hybrid.f_sensed", width=3)
        d.export_output("f", "hybrid.f")
        return d
    d.add("normal", Selector([2], sample_time=T))
    d.add("setpoint", Constant([setpoint], sample_time=T))
    d.add("error", Sum("+-", sample_time=T))
    d.add("pi", PID(kp=kp, ki=ki, kd=0.0, width=1, sample_time=T))
    d.add("command", Sum("++", sample_time=T))
    d.add("to_axis", Gain([[0.0], [0.0], [-1.0]], sample_time=T))
    d.add("ct", ComputedTorque(mass, kp=[kp_t, kp_t, 0.0], kd=[kd_t, kd_t, normal_damping / mass],
                               viscous=viscous, sample_time=T))
    d.export_input("p", "ct.p", width=3)
    d.export_input("v", "ct.v", width=3)
    d.export_input("f_sensed", "normal.u", width=3)
    d.connect("setpoint.y", "error.u1", "command.u1")
    d.connect("normal.y", "error.u2")
    d.connect("error.y", "pi.u")
    d.connect("pi.y", "command.u2")
    d.connect("command.y", "to_axis.u")
    d.connect("to_axis.y", "ct.f_extra")
    d.connect("hold.y", "ct.p_d")
    d.connect("zero.y", "ct.v_d", "ct.a_d")
    d.export_output("f", "ct.f")
    return d


def force_loop(stiffness: float, kp: float = FORCE_KP, ki: float = FORCE_KI, *, setpoint: float = FORCE_SETPOINT,
               normal_damping: float = NORMAL_DAMPING, mass: float = ROBOT_MASS, viscous: float = ROBOT_VISCOUS,
               tissue_damping: float = TISSUE_DAMPING, friction: float = TISSUE_FRICTION, depth: float | None = None,
               noise_std: float = 0.0, resolution: float = IDEAL_RESOLUTION, seed: int = 0,
               controller: str = "blocks") -> Diagram:
    """The force loop in contact with a flat tissue of ``stiffness`` N/m (module docstring), as a Diagram.

    kp (N/N), ki (1/s): the force PI. setpoint: N. normal_damping: N s/m. mass: kg.
    viscous: robot viscous friction, N s/m. tissue_damping: N s/m. friction: coefficient.
    depth: initial indentation, m (default ``setpoint / stiffness``: the equilibrium), where
    the robot starts at rest and the controller holds it in the free directions.
    noise_std (raw, N), resolution (N), seed: the force sensor (default ideal).
    controller: ``"blocks"`` (default) or ``"hybrid"``, :func:`force_loop_controller`; the loop
    is cut at :data:`LOOP_BREAK` of it. One block, ``rig``: the rig
    (:func:`~palpate.diagrams.exploration.rig.rig_diagram`, ``RigSettings(robot_mass=mass,
    robot_viscous=viscous, sensor_noise=noise_std, sensor_resolution=resolution)``) around the
    controller, ``rig.ctrl``.
    """
    if not (np.isfinite(stiffness) and stiffness > 0):
        raise ValueError(f"stiffness must be a positive number of N/m, got {stiffness!r}")
    depth = setpoint / stiffness if depth is None else float(depth)
    surface, field = _flat_surface(stiffness)
    start = np.array([0.0, 0.0, -depth])
    ctrl = force_loop_controller(controller, kp, ki, setpoint=setpoint, normal_damping=normal_damping, mass=mass,
                                 viscous=viscous, hold=start)
    rig = RigSettings(robot_mass=mass, robot_viscous=viscous, sensor_noise=noise_std, sensor_resolution=resolution)
    d = Diagram(dt=BASE_PERIOD, name="force_loop")
    d.add("rig", rig_diagram(Tissue(surface, field, damping=tissue_damping, friction=friction), ctrl, rig,
                             seed=seed, x0=start))
    return d


def force_controller(kp: float = FORCE_KP, ki: float = FORCE_KI, *, setpoint: float = FORCE_SETPOINT,
                     normal_damping: float = NORMAL_DAMPING, mass: float = ROBOT_MASS, viscous: float = ROBOT_VISCOUS,
                     controller: str = "blocks") -> tuple[Diagram, str]:
    """The controller of :func:`force_loop` alone, at 1 kHz, and the name of its force output.

    ``ctrl`` is :func:`force_loop_controller` (``controller="blocks"``: library blocks, a PID with
    kd = 0 for the force PI and a computed torque for the damping and the free directions;
    ``"hybrid"``: the shape scan's ``HybridForceMotion`` in force-control mode), holding the origin.
    Its measurements come from constants ``p_meas`` (at the origin), ``v_meas`` (at rest) and
    ``f_meas`` (the setpoint along z), so ``linearize(d, ["p_meas.y", "v_meas.y", "f_meas.y"],
    output)`` gives the controller's 3 x 9 gain from position, velocity and sensed force to the
    actuator force (``output`` = ``"ctrl.f"``, N): the same for both.
    """
    d = Diagram(dt=CONTROL_PERIOD, name="force_controller")
    d.add("p_meas", Constant(np.zeros(3)))
    d.add("v_meas", Constant(np.zeros(3)))
    d.add("f_meas", Constant([0.0, 0.0, setpoint]))
    d.add("ctrl", force_loop_controller(controller, kp, ki, setpoint=setpoint, normal_damping=normal_damping,
                                        mass=mass, viscous=viscous))
    d.connect("p_meas.y", "ctrl.p")
    d.connect("v_meas.y", "ctrl.v")
    d.connect("f_meas.y", "ctrl.f_sensed")
    return d, "ctrl.f"


def force_loop_sim(stiffness: float, kp: float = FORCE_KP, ki: float = FORCE_KI, log=(), **kw):
    """:func:`force_loop` compiled (``log``: the signals to record; none by default)."""
    return force_loop(stiffness, kp, ki, **kw).compile(log=list(log), progress=False)


def loop_transfer(stiffness: float, kp: float = FORCE_KP, ki: float = FORCE_KI, **kw) -> control.StateSpace:
    """The loop transfer ``L`` cut at :data:`LOOP_BREAK` (the PI's input), lifted to 1 kHz (negative-feedback sign)."""
    controller = kw.get("controller", "blocks")
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    return linearize(force_loop_sim(stiffness, kp, ki, **kw), loop_break=LOOP_BREAK[controller],
                     period=CONTROL_PERIOD)


def plant_transfer(stiffness: float, **kw) -> control.StateSpace:
    """``G``: from the PI's output to the force error with the PI cut out, so that ``L = -G C``.

    One linearization per stiffness serves every PI (:func:`margin_sweep`, :func:`critical_stiffness`).
    The library-blocks controller only: ``HybridForceMotion`` has no PI ports to cut between.
    """
    if kw.get("controller", "blocks") != "blocks":
        raise ValueError("plant_transfer cuts the loop between the PID block and its readers: controller='blocks' only")
    sim = force_loop_sim(stiffness, **kw)
    return linearize(sim, "rig.ctrl.command.u2", "rig.ctrl.error.y", loop_break="rig.ctrl.pi.y", period=CONTROL_PERIOD)


def pi_transfer(kp: float, ki: float) -> control.TransferFunction:
    """The PID block's PI (kd = 0) at 1 kHz: ``kp + ki T / (z - 1)``."""
    T = CONTROL_PERIOD
    return control.tf([kp, ki * T - kp], [1.0, -1.0], T)


def closed_loop_poles(stiffness: float, kp: float = FORCE_KP, ki: float = FORCE_KI, **kw):
    """Poles of the closed loop from a setpoint perturbation to the measured normal force (1 kHz)."""
    sim = force_loop_sim(stiffness, kp, ki, **kw)
    return poles(sim, "rig.ctrl.setpoint.y", NORMAL_FORCE, period=CONTROL_PERIOD)


@dataclass
class StudyPoint:
    """Margins and closed-loop stability of the force loop at one stiffness.

    stiffness: N/m. gain_margin_db: dB. phase_margin_deg: degrees. phase_crossover_hz and
    gain_crossover_hz: Hz. spectral_radius: largest closed-loop pole magnitude (1 kHz).
    """

    stiffness: float
    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover_hz: float
    gain_crossover_hz: float
    spectral_radius: float
    stable: bool


def _loop(G: control.StateSpace, kp: float, ki: float) -> control.StateSpace:
    return control.ss(-pi_transfer(kp, ki) * G)


def _radius(L: control.StateSpace) -> float:
    return float(np.abs(np.linalg.eigvals(control.feedback(L, 1).A)).max())


def _point(stiffness: float, G: control.StateSpace, kp: float, ki: float) -> StudyPoint:
    L = _loop(G, kp, ki)
    m = margins(L)
    radius = _radius(L)
    return StudyPoint(float(stiffness), m.gain_margin_db, m.phase_margin_deg, m.phase_crossover_hz,
                      m.gain_crossover_hz, radius, radius < 1.0)


def study_point(stiffness: float, kp: float = FORCE_KP, ki: float = FORCE_KI, **kw) -> StudyPoint:
    """Margins and stability at one stiffness (N/m)."""
    return _point(stiffness, plant_transfer(stiffness, **kw), kp, ki)


def margin_sweep(stiffnesses, gains=((FORCE_KP, FORCE_KI),), **kw) -> dict[tuple[float, float], list[StudyPoint]]:
    """Margins over ``stiffnesses`` (N/m) for each ``(kp, ki)``: one linearization per stiffness."""
    plants = [(float(k), plant_transfer(k, **kw)) for k in stiffnesses]
    return {(float(kp), float(ki)): [_point(k, G, kp, ki) for k, G in plants] for kp, ki in gains}


def spectral_radius(stiffness: float, kp: float = FORCE_KP, ki: float = FORCE_KI, **kw) -> float:
    """The largest closed-loop pole magnitude of the force loop at ``stiffness`` N/m (1 kHz; < 1: stable)."""
    return _radius(_loop(plant_transfer(stiffness, **kw), kp, ki))


def unstable_intervals(kp: float = FORCE_KP, ki: float = FORCE_KI, k_range=STIFFNESS_RANGE, *, grid: int = 64,
                       rtol: float = 1e-4, **kw) -> list[tuple[float, float]]:
    """Every stiffness interval (N/m) within ``k_range`` where the closed loop is unstable, in order.

    Unstable means a spectral radius of the closed-loop poles above 1 (:func:`spectral_radius`,
    1 kHz). The rules, exactly:

    1. ``rho(k)`` on ``grid`` log-spaced stiffnesses spanning ``k_range``.
    2. Every sign change of ``rho - 1`` between neighbours is a crossing, refined by Brent's
       method in log-stiffness to a relative width ``rtol``.
    3. Every local maximum of the sampled ``rho`` that is below 1 (the range's ends included)
       and every local minimum above 1 is refined by a bounded scalar search over its
       neighbouring grid intervals; if the refined extremum is on the other side of 1, the
       window it reveals (narrower than the grid) adds its two crossings, refined as in 2.
    4. The crossings, sorted, and the stability at ``k_range[0]`` give the intervals; an
       interval that reaches an end of the range ends there.

    With the default gains (the shape scan's PI, :data:`FORCE_KP`, :data:`FORCE_KI`) the list is
    empty over the default range.
    """
    lo_k, hi_k = (float(v) for v in k_range)
    if not (0.0 < lo_k < hi_k and np.isfinite(hi_k)):
        raise ValueError(f"k_range must be (low, high) with 0 < low < high < inf N/m, got {k_range!r}")
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 2:
        raise ValueError(f"grid must be an integer of at least 2 stiffnesses, got {grid!r}")
    cache: dict[float, float] = {}

    def excess(log_k: float) -> float:
        if log_k not in cache:
            cache[log_k] = spectral_radius(float(np.exp(log_k)), kp, ki, **kw) - 1.0
        return cache[log_k]

    xs = np.linspace(np.log(lo_k), np.log(hi_k), int(grid))
    es = np.array([excess(x) for x in xs])
    xtol = np.log1p(rtol)

    def crossing(a: float, b: float) -> float:
        return float(scipy.optimize.brentq(excess, a, b, xtol=xtol))

    crossings = [crossing(xs[i], xs[i + 1]) for i in range(len(xs) - 1) if np.sign(es[i]) != np.sign(es[i + 1])]
    for i in range(len(xs)):
        neighbours = [es[j] for j in (i - 1, i + 1) if 0 <= j < len(xs)]
        for sign in (1.0, -1.0):  # 1: a maximum below 1; -1: a minimum above 1
            if not (sign * es[i] < 0.0 and all(sign * es[i] >= sign * n for n in neighbours)):
                continue
            a, b = xs[max(i - 1, 0)], xs[min(i + 1, len(xs) - 1)]
            peak = float(scipy.optimize.minimize_scalar(lambda x: -sign * excess(x), bounds=(a, b), method="bounded",
                                                        options={"xatol": xtol}).x)
            if sign * excess(peak) > 0.0:
                crossings += [crossing(edge, peak) if excess(edge) * excess(peak) < 0.0 else edge
                              for edge in (a, b)]
    crossings = sorted(set(crossings))
    unstable = es[0] > 0.0
    edges = [xs[0]] if unstable else []
    edges += crossings
    if (len(edges) % 2) == 1:
        edges.append(xs[-1])
    return [(float(np.exp(a)), float(np.exp(b))) for a, b in zip(edges[0::2], edges[1::2]) if b > a]


def boundary_bracket(k_stable: float, k_unstable: float, kp: float = FORCE_KP, ki: float = FORCE_KI, *,
                     rtol: float = 2e-3, **kw) -> tuple[float, float]:
    """A stability boundary bracketed by bisection: ``(stable, unstable)`` stiffnesses (N/m), ``rtol`` apart.

    ``k_stable`` and ``k_unstable`` are stiffnesses where the closed loop is stable and unstable
    (:func:`spectral_radius` below and above 1), in either order. Bisection in log stiffness
    (the geometric mean of the two ends) keeps one end of each sign until
    ``max / min - 1 <= rtol``: a boundary (one of them, if several lie between) is inside the
    returned pair, which is no point estimate. Raises ValueError when the ends are not one
    stable and one unstable.
    """
    lo, hi = checks.positive("k_stable (N/m)", k_stable), checks.positive("k_unstable (N/m)", k_unstable)
    checks.positive("rtol", rtol)
    if lo == hi:
        raise ValueError(f"k_stable and k_unstable must differ, got {lo!r} N/m for both")
    if spectral_radius(lo, kp, ki, **kw) >= 1.0 or spectral_radius(hi, kp, ki, **kw) < 1.0:
        raise ValueError(f"k_stable = {lo:g} N/m must give a stable and k_unstable = {hi:g} N/m an unstable loop")
    while max(lo, hi) / min(lo, hi) - 1.0 > rtol:
        mid = float(np.sqrt(lo * hi))
        if spectral_radius(mid, kp, ki, **kw) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo, hi


def critical_stiffness(kp: float = FORCE_KP, ki: float = FORCE_KI, k_range=STIFFNESS_RANGE,
                       rtol: float = 1e-4, grid: int = 64, **kw) -> float | None:
    """The lowest stiffness (N/m) in ``k_range`` at which the closed loop is unstable, or None.

    The lower end of the first of :func:`unstable_intervals` (same rules and arguments); a loop
    unstable at ``k_range[0]`` returns ``k_range[0]``. Defaults: the gains the system uses.
    """
    intervals = unstable_intervals(kp, ki, k_range, grid=grid, rtol=rtol, **kw)
    return intervals[0][0] if intervals else None


@dataclass
class TimeResponse:
    """A nonlinear run of the force loop: the measured (filtered) and true normal force against time.

    t: s (1 kHz samples). force: filtered normal force, N. contact_force: true normal force, N.
    early_amplitude, late_amplitude: max |force - setpoint| over the second and the last
    quarter of the run, N. growth: late / early amplitude (below 1: settling; above 1: growing).
    """

    stiffness: float
    t: np.ndarray
    force: np.ndarray
    contact_force: np.ndarray
    early_amplitude: float
    late_amplitude: float

    @property
    def growth(self) -> float:
        return self.late_amplitude / self.early_amplitude if self.early_amplitude > 0 else np.inf

    @property
    def settled(self) -> bool:
        return self.growth < 1.0


def simulate(stiffness: float, kp: float = FORCE_KP, ki: float = FORCE_KI, duration: float = 2.0,
             setpoint: float = FORCE_SETPOINT, **kw) -> TimeResponse:
    """Run the nonlinear diagram for ``duration`` s from the equilibrium depth, the filters starting empty.

    The filtered force starts at 0 and the PI winds up while the chain fills (38 ms): that kick
    excites the loop, which then settles or oscillates with a growing amplitude.
    """
    sim = force_loop_sim(stiffness, kp, ki, log=[NORMAL_FORCE, "rig.tissue.f"], setpoint=setpoint, **kw)
    every = int(round(CONTROL_PERIOD / BASE_PERIOD))
    res = sim.run(duration=duration, log_every=every)
    force = res[NORMAL_FORCE][:, 0]
    contact = res["rig.tissue.f"][:, 2]
    n = force.size
    error = np.abs(force - setpoint)
    early = float(error[n // 4:n // 2].max())
    late = float(error[3 * n // 4:].max())
    return TimeResponse(float(stiffness), res.t, force, contact, early, late)
