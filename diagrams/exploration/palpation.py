"""Palpation of one point (paper Sec. 4.3, 5.2): one compiled diagram, reused for every node.

:class:`Palpator` builds and compiles, once per tissue, the diagram ::

    origin --+                       +--> tissue.f --> sensor_chain (5 kHz -> 1 kHz) ----> f (world)
             |                       |                                                      |
    robot.p -+-> Sum -> tissue.p ----+                                                      v
    robot.p ----> the same moving-average chain (40 @ 5 kHz, sample 1:5, 30 @ 1 kHz) -> p_f  Mux(f, p_f, p)
    robot.v ----> tissue.v                                                                  |  R^T (x3)
                                                                                            v
              +--------------------- StateMachine "sm" (1 kHz, local frame u, v, w) <-------+
              |  cmd (p_d, v_d, a_d) --> R (x3) --> ComputedTorque (1 kHz) --> robot.f
              |  est_p = p_f - p0, est_f = f - f0, reset ------> ImpedanceEstimator (1 kHz)
              +<---------------- K, B, M, K_std, converged, updates -----------+

The robot's state is relative to the node's start point ``origin`` (translation
invariance of the Cartesian robot: its position in the world is ``origin +
robot.p``), so ``reset()`` puts the probe back at the start point of whichever
node is next; a node changes only parameters -- ``origin.value``, the rotations
``rot_in.gain`` / ``rot_out.gain`` of the local frame and the sensor's noise seed
-- never the compiled code.

Local frame: ``w`` = the unit surface normal (out of the tissue), ``u`` = the world
x axis projected on the tangent plane (the y axis if x is within 10 deg of w),
``v = w x u``; R = [u v w] maps local to world.

The sequence (modes of the state machine; every number is a parameter of ``sm``)
--------------------------------------------------------------------------------
``approach``  start ``standoff`` above the point; ``p_d = -v_a t w``. Contact when the
              filtered normal force ``f . w > contact_force``: latch the position,
              go to ``press``. No contact within ``(standoff + max_travel) / v_a``:
              ``retract``, status *no contact*.
``press``     continue the ramp until ``p_d . w`` is ``depth`` below the contact position.
``settle``    hold ``target`` for ``settle`` s (filters and tissue settle); then latch the
              filtered position p0 (the operating point) and force f0, go to ``excite``.
``excite``    ``p_d = target + (A sin(2 pi f_u t), A sin(2 pi f_v t), A sin(2 pi f_w t))``
              in (u, v, w), ``A = amplitude / 2`` (amplitude is peak to peak), with
              velocity and acceleration feedforward; the estimator gets the position
              deviation ``p_f - p0`` and the force the probe applies, ``-f`` (both
              through the same filter, so the sensor chain's 18.4 ms delay cancels),
              and estimates K, B, M and the force bias jointly
              (``palpate.blocks.estimation.ImpedanceEstimator``): the bias is the force
              applied at p0, minus the preload, so no single sample's preload is
              subtracted. It is held in reset in every other mode. Leave when the
              estimator reports ``converged`` and at least ``excite_min`` s have
              passed (status *ok*), or after ``excite_max`` s (status *no
              convergence*); K, B, M, their stds, the bias and its std and the
              sample count are latched into registers on the way out.
``retract``   ramp back along +w at ``retract_speed`` for ``retract_time`` s, then ``done``
              (terminal: the run stops).
Force limit: in approach, press, settle and excite, ``|f| > force_limit`` goes to
``retract`` with status *force limit* (checked first).

Durations (defaults; the paper's excitation ran longer, these keep a node
around 2-3 s of simulated time): approach 0.5 s from 1 mm at 2 mm/s, press
0.1 s (0.2 mm), settle 0.3 s, excitation 1.0 s minimum (two 0.5 s convergence
windows) to 4 s maximum, retract 0.2 s. The estimate always comes from the
simulated, filtered sensor data through the RLS of the ImpedanceEstimator.

What the estimate sees on a ``palpate.plants.Tissue``: while the contact sticks
(tangential force below mu times the preload), the tissue's 3-D elastic
response ``f = -K d`` (K its local tensor; a scalar map is isotropic with the
shear ratio 2/3) plus damping, so the estimate is the full tensor and V =
s1 s2 s3 (Eq. 18) carries the material's stiffness, as in the paper. The
excitation's tangential displacement (up to 0.07 mm) stays within the
presliding range ``mu f_n / k_t = mu delta / (2/3)`` when
``mu > (2/3) 0.07 mm / delta``, delta the press less the normal excitation's
0.05 mm: about 0.13 at the 0.4 mm press (``depth``). With less friction the
contact slides at the excitation's peaks, the response is hysteretic and the
tangential entries do not converge (the paper's "sensitivity of the
ellipsoids parallel to the surface" to slip).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from palpate.blocks import Constant, Demux, Gain, Mux
from palpate.blocks.paper.estimation import ImpedanceEstimator
from palpate.blocks.supervisory import Machine, StateMachine, concat
from palpate.diagrams.diagram import Diagram
from palpate.plants.tissue import Tissue

from .criteria import stiffness_volume
from .rig import CONTROL_PERIOD, ROBOT_COULOMB, ROBOT_MASS, ROBOT_VISCOUS, SENSOR_RESOLUTION, RigSettings, rig_diagram
from .sensing import SAMPLE_PERIOD

__all__ = ["Palpator", "PalpationResult", "PalpationSettings", "palpate", "palpation_machine",
           "palpation_diagram", "palpation_controller", "local_frame", "STATUS"]

DT = SAMPLE_PERIOD  # 0.2 ms, the sensor's 5 kHz
STATUS = {0: "ok", 1: "no contact", 2: "force limit", 3: "no convergence", 4: "timeout"}
MODES = ("approach", "press", "settle", "excite", "retract", "done")


@dataclass(frozen=True)
class PalpationSettings:
    """Every setting of a palpation; SI units. The timing values are state-machine parameters.

    standoff: start distance above the point along the normal, m.
    depth: indentation commanded beyond the detected contact, m (0.4 mm: the contact
        then sticks under the 0.1 mm excitation for friction above about 0.13; module docstring).
    approach_speed: m/s. max_travel: how far below the point the approach may go
        before giving up (no contact), m.
    contact_force: filtered normal force that detects contact, N.
    settle: hold time before excitation, s.
    excite_min, excite_max: s; the estimate is accepted once converged after
        excite_min; at excite_max the node fails with *no convergence*.
    retract_speed: m/s; retract_time: s.
    force_limit: |f| above which the node is abandoned, N.
    robot_mass (kg), robot_viscous (N s/m), robot_coulomb (N): the Cartesian robot
        (default the rig's, :mod:`palpate.diagrams.exploration.rig`).
    bandwidth: natural frequency of the computed-torque error dynamics, Hz
        (critically damped; 40 Hz gives a position-loop stiffness m (2 pi 40)^2
        = 32 kN/m at 0.5 kg, 8x the phantom's hard material).
    sensor_noise, sensor_resolution: ForceSensor noise std and quantization, N.
    convergence_window (s), change_tol, std_tol: the ImpedanceEstimator's rule
        (K only; change_tol 3 % between 0.5 s windows).

    Measured with these defaults (flat and 11 deg tilted homogeneous tissue,
    isotropic, friction 0.3, 10 noise seeds each): every node converged; the
    largest entry error of the 3x3 K over its largest entry 0.55-1.0 % on
    average (worst 2.4 %) at 1.5, 2.2 and 3.8 N/mm, K_nn within 0.7 %, the
    preload within 0.3 %; excitation 2.0-2.2 s on average. At 0.3 N/mm (forces
    near the 1/160 N quantization) K errs 4.5 % on average (worst 9.5 %), K_nn
    2.4 %. With friction below about 0.13 the contact slides at the
    excitation's peaks and the tangential entries do not converge. On the
    two-material phantom (friction 0.3): 3.2 s of simulated time per node,
    every node converged, boundary nodes included (K is the map's at the point
    where the contact stuck).
    """

    standoff: float = 1.0e-3
    approach_speed: float = 2.0e-3
    max_travel: float = 3.0e-3
    contact_force: float = 0.03
    depth: float = 0.4e-3
    settle: float = 0.3
    excite_min: float = 1.0
    excite_max: float = 4.0
    retract_speed: float = 5.0e-3
    retract_time: float = 0.2
    force_limit: float = 3.0
    robot_mass: float = ROBOT_MASS
    robot_viscous: float = ROBOT_VISCOUS
    robot_coulomb: float = ROBOT_COULOMB
    bandwidth: float = 40.0
    sensor_noise: float = 1.0 / 160.0
    sensor_resolution: float = SENSOR_RESOLUTION
    convergence_window: float = 0.5
    change_tol: float = 0.03
    std_tol: float = 0.02

    def __post_init__(self):
        for name, value in asdict(self).items():
            may_be_zero = name in ("robot_viscous", "robot_coulomb")
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and (value >= 0 if may_be_zero else value > 0)):
                raise ValueError(f"PalpationSettings.{name} must be a {'non-negative' if may_be_zero else 'positive'} "
                                 f"finite number, got {value!r}")
        if self.excite_max < self.excite_min:
            raise ValueError(f"PalpationSettings.excite_max ({self.excite_max}) must be >= excite_min ({self.excite_min})")

    def rig(self) -> RigSettings:
        """The rig's constants of these settings (robot and sensor)."""
        return RigSettings(robot_mass=self.robot_mass, robot_viscous=self.robot_viscous,
                           robot_coulomb=self.robot_coulomb, sensor_noise=self.sensor_noise,
                           sensor_resolution=self.sensor_resolution)

    def estimator(self) -> ImpedanceEstimator:
        """The impedance estimator of a palpation: 1 kHz, with a reset input, this sensor's filtered
        force noise, and the convergence rule of these settings."""
        return ImpedanceEstimator(CONTROL_PERIOD, force_noise_std=self.rig().force_noise_std, with_reset=True,
                                  convergence_window=self.convergence_window, change_tol=self.change_tol,
                                  std_tol=self.std_tol)

    @property
    def max_duration(self) -> float:
        """An upper bound on one palpation's simulated time, s."""
        approach = (self.standoff + self.max_travel) / self.approach_speed
        return approach + self.depth / self.approach_speed + self.settle + self.excite_max + self.retract_time + 0.1


TIMING_PARAMS = ("standoff", "approach_speed", "max_travel", "contact_force", "depth", "settle", "excite_min",
                 "excite_max", "retract_speed", "retract_time", "force_limit")


def local_frame(normal) -> np.ndarray:
    """R = [u v w] (columns, world coordinates) with w the unit normal; see the module docstring."""
    n = np.asarray(normal, dtype=np.float64).reshape(-1)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
        raise ValueError(f"normal must be a finite nonzero 3-vector, got {normal!r}")
    w = n / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < math.cos(math.radians(10)) else np.array([0.0, 1.0, 0.0])
    u = ref - (ref @ w) * w
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    return np.column_stack([u, v, w])


def palpation_machine(settings: PalpationSettings = PalpationSettings(), amplitude: float = 0.1e-3,
                      frequencies=(0.8, 0.9, 1.0)) -> Machine:
    """The palpation sequence as a :class:`~palpate.blocks.supervisory.Machine` (local frame u, v, w).

    Inputs: ``local`` (9) = [f (filtered force), p_f (filtered position), p (position)]
    in the local frame, N and m; ``est`` (44) = [K, B, M, K_std (9 each), converged,
    updates, bias, bias_std (3 each)] of the estimator. Outputs: ``cmd`` (9) = [p_d,
    v_d, a_d] local, ``est_p``, ``est_f`` (3 each), ``reset`` (1). Registers:
    ``contact``, ``ramp``, ``target``, ``p0``, ``f0``, ``bias``, ``bias_std`` (3 each),
    ``K``, ``B``, ``M``, ``K_std`` (9 each), ``status``, ``converged``, ``updates`` (1
    each). Parameters: the timing fields of :class:`PalpationSettings` and
    ``amplitude`` (peak to peak, m).
    """
    freqs = tuple(float(f) for f in frequencies)
    if len(freqs) != 3 or not all(math.isfinite(f) and f > 0 for f in freqs):
        raise ValueError(f"frequencies must be three positive frequencies in Hz (u, v, w), got {frequencies!r}")
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be a positive peak-to-peak amplitude in m, got {amplitude!r}")
    params = {name: getattr(settings, name) for name in TIMING_PARAMS}
    params["amplitude"] = float(amplitude)
    m = Machine(
        modes=MODES, initial="approach",
        inputs={"local": 9, "est": 44},
        outputs={"cmd": 9, "est_p": 3, "est_f": 3, "reset": 1},
        registers={"contact": 3, "ramp": 3, "target": 3, "p0": 3, "f0": 3, "K": 9, "B": 9, "M": 9, "K_std": 9,
                   "status": 1, "converged": 1, "updates": 1, "bias": 3, "bias_std": 3},
        params=params, frequencies=freqs, terminal=("done",),
    )
    P = m.param
    local, est = m.input("local"), m.input("est")
    f, pf, p = local[0:3], local[3:6], local[6:9]
    t, dwell = m.time, m.dwell
    zero3 = m.const(np.zeros(3))
    w_hat = np.array([0.0, 0.0, 1.0])
    va, vr = P("approach_speed"), P("retract_speed")
    approach_pos = m.const(w_hat) * (-1.0 * va * t)
    ramp = m.register("ramp")
    target = m.register("target")
    A = 0.5 * P("amplitude")
    sines = concat(*[m.sin(i) for i in range(3)]) * A
    vel = concat(*[m.omega(i) * m.cos(i) for i in range(3)]) * A
    acc = concat(*[(-1.0 * m.omega(i) * m.omega(i)) * m.sin(i) for i in range(3)]) * A
    excite_pos = target + sines
    press_pos = ramp + m.const(w_hat) * (-1.0 * va * t)
    latch_estimate = {"K": est[0:9], "B": est[9:18], "M": est[18:27], "K_std": est[27:36],
                      "converged": est[36], "updates": est[37], "bias": est[38:41], "bias_std": est[41:44]}
    too_hard = f.norm() > P("force_limit")

    # force limit first, in every mode with contact possible
    for mode, position in (("approach", approach_pos), ("press", press_pos), ("settle", target),
                           ("excite", excite_pos)):
        latch = {"status": 2.0, "ramp": position}
        if mode == "excite":
            latch.update(latch_estimate)
        m.transition(mode, "retract", when=too_hard, latch=latch, name=f"{mode}: force limit")
    m.transition("approach", "press", when=f.dot(w_hat) > P("contact_force"),
                 latch={"contact": p, "ramp": approach_pos}, name="contact")
    m.transition("approach", "retract", when=dwell >= (P("standoff") + P("max_travel")) / va,
                 latch={"status": 1.0, "ramp": approach_pos}, name="no contact")
    m.transition("press", "settle",
                 when=press_pos.dot(w_hat) <= m.register("contact").dot(w_hat) - P("depth"),
                 latch={"target": concat(ramp[0], ramp[1], m.register("contact")[2] - P("depth"))}, name="pressed")
    m.transition("settle", "excite", when=dwell >= P("settle"), latch={"p0": pf, "f0": f}, name="settled")
    m.transition("excite", "retract", when=(est[36] > 0.5) & (dwell >= P("excite_min")),
                 latch={"status": 0.0, "ramp": excite_pos, **latch_estimate}, name="converged")
    m.transition("excite", "retract", when=dwell >= P("excite_max"),
                 latch={"status": 3.0, "ramp": excite_pos, **latch_estimate}, name="no convergence")
    m.transition("retract", "done", when=dwell >= P("retract_time"), name="retracted")

    m.output("*", cmd=concat(ramp, zero3, zero3), est_p=zero3, est_f=zero3, reset=1.0)
    m.output("approach", cmd=concat(approach_pos, m.const(w_hat) * (-1.0 * va), zero3))
    m.output("press", cmd=concat(press_pos, m.const(w_hat) * (-1.0 * va), zero3))
    m.output("settle", cmd=concat(target, zero3, zero3))
    m.output("excite", cmd=concat(excite_pos, vel, acc), est_p=pf - m.register("p0"), est_f=zero3 - f, reset=0.0)
    m.output("retract", cmd=concat(ramp + m.const(w_hat) * (vr * t), m.const(w_hat) * vr, zero3))
    return m


def _blockdiag(R: np.ndarray, n: int) -> np.ndarray:
    return np.kron(np.eye(n), R)


def palpation_controller(settings: PalpationSettings = PalpationSettings(), amplitude=0.1e-3,
                         frequencies=(0.8, 0.9, 1.0)) -> Diagram:
    """The palpation's controller (module docstring) as a nested diagram at 1 kHz, for the rig.

    Exported inputs ``p``, ``v`` (robot), ``f_sensed``, ``p_filtered``; output ``f``.
    Blocks: ``mux_in``, ``rot_in``, ``sm``, ``rot_out``, ``split``, ``ct``, ``f_extra``,
    ``est``, ``mux_est``.
    """
    s = settings
    d = Diagram(dt=None, name="palpation_controller")
    d.add("mux_in", Mux([3, 3, 3], sample_time=CONTROL_PERIOD))
    d.add("rot_in", Gain(np.eye(9), sample_time=CONTROL_PERIOD))
    d.add("sm", StateMachine(palpation_machine(s, amplitude, frequencies), sample_time=CONTROL_PERIOD))
    d.add("rot_out", Gain(np.eye(9), sample_time=CONTROL_PERIOD))
    d.add("split", Demux([3, 3, 3], sample_time=CONTROL_PERIOD))
    d.add("ct", s.rig().computed_torque(s.bandwidth))
    d.add("f_extra", Constant(np.zeros(3)))
    d.add("est", s.estimator())
    d.add("mux_est", Mux([9, 9, 9, 9, 1, 1, 3, 3], sample_time=CONTROL_PERIOD))
    d.export_input("f_sensed", "mux_in.u1", width=3)
    d.export_input("p_filtered", "mux_in.u2", width=3)
    d.export_input("p", "mux_in.u3", "ct.p", width=3)
    d.export_input("v", "ct.v", width=3)
    d.connect("mux_in.y", "rot_in.u")
    d.connect("rot_in.y", "sm.local")
    d.connect("sm.cmd", "rot_out.u")
    d.connect("rot_out.y", "split.u")
    d.connect("split.y1", "ct.p_d")
    d.connect("split.y2", "ct.v_d")
    d.connect("split.y3", "ct.a_d")
    d.connect("f_extra.y", "ct.f_extra")
    d.connect("sm.est_p", "est.p")
    d.connect("sm.est_f", "est.f")
    d.connect("sm.reset", "est.reset")
    for i, name in enumerate(("K", "B", "M", "K_std", "converged", "updates", "bias", "bias_std")):
        d.connect(f"est.{name}", f"mux_est.u{i + 1}")
    d.connect("mux_est.y", "sm.est")
    d.export_output("f", "ct.f")
    return d


def palpation_diagram(tissue: Tissue, settings: PalpationSettings = PalpationSettings(), amplitude=0.1e-3,
                      frequencies=(0.8, 0.9, 1.0), seed: int = 0) -> Diagram:
    """The palpation diagram of the module docstring on ``Diagram(dt=2e-4)`` (a copy of ``tissue`` inside).

    One block, ``rig``: the rig (:func:`palpate.diagrams.exploration.rig.rig_diagram`: robot,
    ``origin``, tissue, sensor chain, position filter) around :func:`palpation_controller`
    (inner names ``rig.ctrl.sm``, ``rig.ctrl.est``, ...). Reused by other explorations as a
    template.
    """
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue must be a plants.Tissue, got {type(tissue).__name__}")
    d = Diagram(dt=DT, name="palpation")
    d.add("rig", rig_diagram(copy.deepcopy(tissue), palpation_controller(settings, amplitude, frequencies),
                             settings.rig(), seed=seed))
    return d


@dataclass
class PalpationResult:
    """One palpation. Stiffness in N/m, damping N s/m, mass kg, in the world frame unless ``_local``.

    V: Eq. (18), c_m = 1, (N/m)^3. K_nn: the normal stiffness ``w^T K w``.
    preload (3, world), preload_local (3, u v w): the force of the tissue on the probe at
    the operating point p0 (N; along +w, out of the tissue, for a pressing probe), from
    the estimator's jointly estimated bias (its negative: the bias is the force the probe
    applies); preload_std_local (3): its standard errors, N. operating_point (3, world): p0,
    the filtered position the excitation is about, m.
    duration: simulated s from the start of the approach to the end of the retraction.
    failed: True unless status is "ok"; status one of ``STATUS``' values.
    phases: entry time (s) of every mode reached.
    off_map: True when the probe drifted past the edge of the tissue's maps (its start, its
    contact or its operating point outside ``Tissue.bounds``): there the run kept the edge's
    values, so the estimate is of the edge, not of the point. The point itself must lie inside
    the maps (ValueError naming it and the bounds otherwise).
    """

    point: np.ndarray
    normal: np.ndarray
    frame: np.ndarray
    K: np.ndarray
    B: np.ndarray
    M: np.ndarray
    K_local: np.ndarray
    K_std_local: np.ndarray
    V: float
    K_nn: float
    duration: float
    status: str
    failed: bool
    updates: int
    contact_depth: float
    phases: dict = field(default_factory=dict)
    operating_point: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    preload: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    preload_local: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    preload_std_local: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    wall_time: float = 0.0
    log: object = None
    off_map: bool = False


class Palpator:
    """Palpates points of one tissue with one compiled palpation diagram.

    ``palpator(point, normal)`` runs a palpation (a :class:`PalpationResult`);
    ``palpator.palpate(point, normal, seed=None, log=None)`` also logs signals.
    Compiled once here; every node only sets parameters and resets.

    Args:
        tissue: a ``palpate.plants.Tissue`` (copied into the diagram).
        amplitude: peak-to-peak excitation, m (default 0.1 mm, the paper's).
        frequencies: Hz on the local u, v, w axes (default 0.8, 0.9, 1.0, the paper's).
        settings: :class:`PalpationSettings`.
        specialize: compile the loop for this layout (faster runs; see ``Diagram.compile``).
        seed: first sensor-noise seed; node n uses ``seed + n`` unless given.
    """

    def __init__(self, tissue: Tissue, amplitude: float = 0.1e-3, frequencies=(0.8, 0.9, 1.0),
                 settings: PalpationSettings | None = None, specialize: bool = True, seed: int = 0):
        self.settings = PalpationSettings() if settings is None else settings
        self.diagram = palpation_diagram(tissue, self.settings, amplitude, frequencies, seed)
        self.tissue = tissue
        started = time.perf_counter()
        self.sim = self.diagram.compile(log=[], progress=False, specialize=specialize)  # log=None trips the engine (see report)
        self.compile_time = time.perf_counter() - started
        self.sm = self.diagram.blocks["rig"].blocks["ctrl"].blocks["sm"]
        self.seed = int(seed)
        self.count = 0
        self.amplitude = float(amplitude)
        self.frequencies = tuple(float(f) for f in frequencies)

    def set_excitation(self, amplitude=None, frequencies=None) -> None:
        """Change the excitation without recompiling."""
        if amplitude is not None:
            if not (math.isfinite(amplitude) and amplitude > 0):
                raise ValueError(f"amplitude must be a positive peak-to-peak amplitude in m, got {amplitude!r}")
            self.sim.set_param("rig.ctrl.sm.amplitude", float(amplitude))
            self.amplitude = float(amplitude)
        if frequencies is not None:
            freqs = np.asarray(frequencies, dtype=np.float64)
            if freqs.shape != (3,) or not np.all(np.isfinite(freqs) & (freqs > 0)):
                raise ValueError(f"frequencies must be three positive frequencies in Hz, got {frequencies!r}")
            self.sim.set_param("rig.ctrl.sm.frequencies", freqs)
            self.frequencies = tuple(freqs.tolist())

    def set_timing(self, **values) -> None:
        """Change timing parameters of the sequence (names of :class:`PalpationSettings`) without recompiling."""
        for name, value in values.items():
            if name not in TIMING_PARAMS:
                raise ValueError(f"set_timing: {name!r} is not a timing parameter; they are {TIMING_PARAMS}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"set_timing: {name} must be positive and finite, got {value!r}")
            self.sim.set_param(f"rig.ctrl.sm.{name}", float(value))
        self.settings = PalpationSettings(**{**asdict(self.settings), **values})

    def __call__(self, point, normal) -> PalpationResult:
        return self.palpate(point, normal)

    def palpate(self, point, normal, seed: int | None = None, log=None) -> PalpationResult:
        """Palpate ``point`` (m, on the surface) along ``normal``; ``log`` as in ``run``."""
        point = np.asarray(point, dtype=np.float64).reshape(-1)
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise ValueError(f"point must be a finite 3-vector in m, got {point!r}")
        self.tissue.check_inside(point[0], point[1])
        R = local_frame(normal)
        w = R[:, 2]
        sim = self.sim
        sim.set_param("rig.origin.value", point + self.settings.standoff * w)
        sim.set_param("rig.ctrl.rot_in.gain", _blockdiag(R.T, 3))
        sim.set_param("rig.ctrl.rot_out.gain", _blockdiag(R, 3))
        sim.set_param("rig.chain.sensor.seed", float(self.seed + self.count if seed is None else seed))
        self.count += 1
        sim.reset()
        started = time.perf_counter()
        res = sim.run(duration=self.settings.max_duration, log=log, progress=False)
        wall = time.perf_counter() - started
        state = sim.get_state("rig.ctrl.sm")
        regs = self.sm.registers_of(state)
        stopped = sim.stopped_by == "rig.ctrl.sm"
        code = int(round(float(regs["status"][0]))) if stopped else 4
        K_local = regs["K"].reshape(3, 3)
        entry = state["entry_times"]
        phases = {mode: float(entry[i]) for i, mode in enumerate(self.sm.modes) if entry[i] >= 0}
        K = R @ K_local @ R.T
        B = R @ regs["B"].reshape(3, 3) @ R.T
        M = R @ regs["M"].reshape(3, 3) @ R.T
        contact = regs["contact"]
        depth = -float(contact[2]) - self.settings.standoff if "press" in phases else math.nan
        preload_local = -np.asarray(regs["bias"], dtype=np.float64).reshape(3)
        origin = point + self.settings.standoff * w
        p0 = origin + R @ np.asarray(regs["p0"], dtype=np.float64).reshape(3)
        reached = [origin] + [q for q in (p0, point - depth * w) if np.all(np.isfinite(q))]
        off_map = not bool(np.all(self.tissue.contains(*np.array(reached)[:, :2].T)))
        return PalpationResult(
            point=point, normal=w, frame=R, K=K, B=B, M=M, K_local=K_local,
            K_std_local=regs["K_std"].reshape(3, 3), V=stiffness_volume(K), K_nn=float(K_local[2, 2]),
            duration=float(phases.get("done", sim.k * sim.dt)), status=STATUS[code], failed=code != 0,
            updates=int(regs["updates"][0]), contact_depth=depth,
            phases=phases, wall_time=wall, log=res if log is not None else None,
            operating_point=p0, preload=R @ preload_local, preload_local=preload_local,
            preload_std_local=np.asarray(regs["bias_std"], dtype=np.float64).reshape(3).copy(),
            off_map=off_map,
        )


_PALPATORS: dict = {}


def palpate(tissue: Tissue, point, normal, amplitude: float = 0.1e-3, frequencies=(0.8, 0.9, 1.0),
            settings: PalpationSettings | None = None, seed: int | None = None, log=None) -> PalpationResult:
    """Palpate one point of ``tissue`` (see the module docstring); returns a :class:`PalpationResult`.

    The compiled diagram is kept per tissue and settings and reused by later calls
    (amplitude and frequencies are set as parameters, not compiled in).
    """
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue must be a plants.Tissue, got {type(tissue).__name__}")
    at = np.asarray(point, dtype=np.float64).reshape(-1)
    if at.shape == (3,) and np.all(np.isfinite(at)):
        tissue.check_inside(at[0], at[1])  # before the compile of a new Palpator
    settings = PalpationSettings() if settings is None else settings
    key = (id(tissue), settings)
    entry = _PALPATORS.get(key)
    if entry is None or entry[0] is not tissue:
        entry = (tissue, Palpator(tissue, amplitude, frequencies, settings))
        _PALPATORS[key] = entry
    palpator = entry[1]
    palpator.set_excitation(amplitude, frequencies)
    return palpator.palpate(point, normal, seed=seed, log=log)
