"""Following a cleft: the predictor-corrector of the paper's Algorithm 2 (Sec. 4.4, 5.3, Figs. 12, 13).

:class:`CleftFollower` builds and compiles, once per tissue, one diagram that
runs the whole of Algorithm 2 -- insertion, and for every node palpation
(the paper's excitation, the impedance RLS), the SVD of K, the predictor step,
the corrector steps -- under one :class:`~palpate.blocks.supervisory.StateMachine`, with
no Python between the ticks; :func:`follow_cleft` is the one-call form.
:func:`follow_cleft_model` runs the same rules (the same numba kernels) on a
quasi-static geometric model of a cleft (ground-truth K and wall force of
``palpate.plants.cleft``): milliseconds per path, for testing the logic and mapping
the failure boundary.

The diagram (``Diagram(dt=2e-4)``) is one block, ``rig``: the rig of
:mod:`palpate.diagrams.exploration.rig` (robot, ``origin``, tissue, sensor chain, position
filter; the robot's state is relative to ``origin``, ``lift`` above the insertion point, so
``reset()`` puts the probe back there), with the deprecated adhesion as its extra contact
element (``rig.contact``, a ``StickSlipFriction``), around the follower's controller
:func:`cleft_controller` (``rig.ctrl``, 1 kHz) ::

    rig:  robot.p --> world = robot.p + origin --> tissue --(+ contact.f)--> sensor chain --> f_sensed (1 kHz)
          robot.p --> the same filter as the force --> p_filtered
    ctrl: sm: target, speed --> ramp (TargetRamp) --> ramp.p + exc_p, ramp.v + exc_v, exc_a --> ct --> f (robot)
          est_p = p_filtered - p0, est_f = -f_sensed, reset --> est (ImpedanceEstimator, with bias) --> K
          K, sm.heading, monitor.step_length --> pred (LeastConstraint) --> direction, step, valid --> sm
          f_sensed, sm.cdir, sm.clen --> corr (ForceCorrector) --> step, direction, |P f| --> sm
          sm.node, sm.n_nodes, ... --> monitor (CleftMonitor): path length, cycling, remedy, done, node table

The state machine (modes; every number is a parameter of ``sm``)
-----------------------------------------------------------------
``insert``   ramp from ``lift`` above the start down to the start point along the
             plane normal at ``insert_speed``.
``relax``    hold ``relax`` s (the foam's stress relaxation after insertion,
             tau = 0.5 s).
``release``  the walls dragged the probe on its way in: they hold it at their
             sliding limit along the normal, and an excitation on top of that
             would make them slide. Ramp back along the normal at
             ``release_speed`` until the filtered normal force ``f . n`` is 0
             (the walls' shear unloaded), at most ``release_max``; where the
             ramp stopped becomes node 0 (Algorithm 2: ``p <- p_start``).
``settle``   hold ``settle`` s, the estimator in reset; latch the filtered position
             ``p0`` and force ``f0``.
``palpate``  the paper's excitation (``amplitude`` peak to peak, 0.1 mm; 0.8, 0.9,
             1.0 Hz on the local u, v, w axes of the plane) with velocity and
             acceleration feed-forward; the estimator gets ``p_filt - p0`` and
             ``-f_filt`` (the force the probe applies) and estimates the preload
             jointly with K, B, M. It ends once the estimator has converged and ``excite_min``
             s have passed, or at ``excite_max`` s. Then: the cleft test fails
             (``pred.valid`` = 0) -> ``settle`` and palpate again, at most
             ``retries`` times at one node, then -> ``lost``; the monitor says done (path length
             reached or node table full) -> ``finished``; else latch the predictor
             step ``target <- node + pred.step`` and ``heading <- pred.direction``
             (the sign rule's memory), reset the corrector (length ``mu_c``, no
             previous direction) -> ``predict``.
``predict``  ramp to the target at ``move_speed``; on arrival -> ``check``.
``check``    hold ``check`` s (the robot stops, the 38 ms filter chain fills). If
             ``|P f| <= eps_f`` or ``max_corrector_steps`` were made: the target is the
             new node -> ``settle``; else latch ``target <- target + corr.step`` (its
             bisection length and direction) -> ``correct``.
``correct``  ramp to the target; on arrival -> ``check``.
``lost``, ``finished``, ``force_limit`` (|f| > ``force_limit`` in any mode): terminal.

Choosing eps_f: above the force noise (3 sigma of the filtered force) and above
every in-plane force no correction can remove -- e.g. a preload's in-plane
part on the top surface of a slope, ``f_n * slope`` in a fixed plane of motion
(inside a slot the walls' forces are horizontal and balance on the centre
line). Below it every corrector runs to its bound and slides the probe along
the cleft (``CleftResult.corrector_saturated`` counts such nodes).

Node, path and errors. Node i is where the corrector ended (the commanded
position; the robot's static error there is below a micrometre in the plane).
``CleftResult.path`` holds every node, in world coordinates; ``error`` the
distance of every node to the true curve (``Cleft.distance_to_curve``);
``max_error`` and ``rms_error`` are over the *followed* nodes, those whose
palpation passed the cleft test (the node where the cleft was lost, past its
end, is reported but not counted). ``predicted`` are the predictor's targets
and ``predicted_error`` their distances (the sagitta of the path, before
correction).

Durations (defaults, simulated): insertion 0.5 s + relax 1.5 s + release
(up to 1 s); per node settle 0.3 s, excitation 5 s, predictor 0.2 s (1 mm at
5 mm/s), each check 0.06 s and each corrector step 0.05 s: about 5.9 s per
node (the walls' breakaway costs a corrector step or two at every node). The
5 s are the paper's three frequencies made orthogonal (4, 4.5 and 5 periods of
0.8, 0.9 and 1.0 Hz). The 45.6 mm foam cut at mu_p = 1 mm: 56 nodes (each step
gains mu_p less the walls' breakaway), 330 s simulated, about 1.7 s of wall
time with the shared table loop. The estimate always comes from the simulated
sensor data through the RLS.

Friction and cycling. The cleft's walls are tissue (``palpate.plants.cleft``):
they stick to the probe and hold it along the cleft with their shear
stiffness up to ``mu N`` (N their normal forces), then slide. A predictor
step shorter than the walls' breakaway displacement ``mu delta / r_s``
(delta their penetration, r_s the shear ratio) drags them elastically, and
the corrector, following the force, returns the probe near the previous node:
the paper's cycling (Fig. 13), here from the tissue itself wherever the walls
are sticky (``kidney_fissure``: 8 <= x <= 10 mm); the remedy's larger steps
break the friction. While the walls stick, palpation feels them along the
cleft with ``r_s = 2/3`` of their stiffness across it, so the cleft test
accepts an anisotropy up to 0.8 (bulk tissue is isotropic in the plane: 1).
An :class:`Adhesion` (the ``rig.contact`` block, always in the diagram, mu = 0
by default) is deprecated: it adds a separate elasto-plastic layer on top of the
tissue's own stick-slip.
"""

from __future__ import annotations

import copy
import math
import numbers
import time
import warnings
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from palpate.blocks import Constant, Sum
from palpate.blocks.paper.cleft_following import (
    CleftMonitor,
    ForceCorrector,
    LeastConstraint,
    StickSlipFriction,
    TargetRamp,
    corrector_step,
    least_constraint,
    monitor_node,
    stick_slip_anchor,
)
from palpate.blocks.supervisory import Machine, StateMachine, concat
from palpate.diagrams.diagram import Diagram
from palpate.plants.cleft import Cleft
from palpate.plants.contact import MINDLIN_SHEAR_RATIO, probe_reach_array
from palpate.plants.tissue import Tissue

from .palpation import PalpationSettings, local_frame
from .rig import BASE_PERIOD, CONTROL_PERIOD, rig_diagram

__all__ = [
    "CleftSettings", "CleftResult", "Adhesion", "CleftFollower", "follow_cleft", "follow_cleft_model",
    "cleft_machine", "cleft_controller", "cleft_diagram", "phantom_tissue", "phantom_start", "REASONS", "MODES",
    "CLEFT_ROBOT_COULOMB",
]

MODES = ("insert", "relax", "release", "settle", "palpate", "predict", "check", "correct", "lost", "finished",
         "force_limit")
REASONS = ("distance", "max_nodes", "feature_lost", "no_cleft_at_start", "force_limit", "timeout")
"""Why an exploration ended: the path length was reached; the node table filled; the cleft test
failed at a later node (the cleft's end, or a bend the predictor left); it failed at the start (no
cleft there); the force limit; the time limit."""

MM = 1e-3

CLEFT_ROBOT_COULOMB = 0.05
"""Coulomb friction per axis of the follower's robot, N (the rig's robot, ``rig.ROBOT_COULOMB``, has none).

The excitation is one pure sinusoid per axis, so a robot that tracks it exactly moves with position and
acceleration collinear on every axis, and the impedance RLS separates K from M only through what is not
sinusoidal in the motion: the force noise then trades K against M. Dry friction, compensated by the
computed torque's model (the smoothed sign of the desired velocity), makes the robot stick for a moment at
each reversal (tracking error 1.7 um instead of 0.3 um), and that separates them. Measured on the straight
150 N/m cleft of ``tests/system/test_follow_cleft.py``, 6 sensor seeds: the singular values of K within
2.7 % of the walls' with 0.05 N, up to 6.9 % off without; on its bulk tissue (4 seeds) the estimated M
within 0.07 kg of 0 with it, up to 0.33 kg off without. A palpation that excited each axis at two
frequencies would not need it.
"""


# ----------------------------------------------------------------------------
# settings


def _positive(field_: str, value, allow_zero=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.generic)):
        raise ValueError(f"{field_}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{field_}: expected a finite value {'>= 0' if allow_zero else '> 0'}, got {v!r}")
    return v


def _vector3(field_: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{field_}: expected 3 finite numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{field_}: expected 3 finite numbers, got {value!r}")
    return arr


@dataclass(frozen=True)
class Adhesion:
    """Deprecated: an extra adhesion layer (``palpate.blocks.paper.cleft_following.StickSlipFriction``).

    The tissue itself now sticks and slides (``palpate.plants.tissue``; a cleft's walls have
    their own friction, ``palpate.plants.cleft``); passing an Adhesion to a follower warns.
    stiffness: k_s, N/m, the tangential (presliding) stiffness of the stuck layer.
    mu: static coefficient in ``region`` (xmin, xmax, ymin, ymax, m; None: everywhere);
    mu_outside elsewhere. The probe breaks free after a tangential displacement of
    ``mu N / k_s`` (N the normal force).
    """

    stiffness: float
    mu: float
    region: tuple | None = None
    mu_outside: float = 0.0

    def __post_init__(self):
        _positive("adhesion.stiffness", self.stiffness)
        _positive("adhesion.mu", self.mu, allow_zero=True)
        _positive("adhesion.mu_outside", self.mu_outside, allow_zero=True)
        if self.region is not None:
            r = np.asarray(self.region, dtype=np.float64).reshape(-1)
            if r.size != 4 or np.isnan(r).any() or r[0] > r[1] or r[2] > r[3]:
                raise ValueError(f"adhesion.region: expected (xmin, xmax, ymin, ymax) in m, got {self.region!r}")


@dataclass(frozen=True)
class CleftSettings:
    """Every setting of the cleft follower; SI units (m, N, s).

    Algorithm 2: ``mu_p`` predictor step (m), ``mu_c`` first corrector step (m),
    ``eps_f`` force threshold of the corrector (N), ``max_corrector_steps`` its
    bound, ``shrink`` the corrector's step factor at a force reversal (1: the
    paper's fixed step). ``plane_normal``: motion restricted to the plane through
    the start with this normal (None: free 3-D motion). Cleft test:
    ``anisotropy_max``, ``wall_ratio_min`` (``palpate.blocks.paper.cleft_following``; stuck walls
    give 2/3, bulk tissue 1: the default 0.8 lies between).
    ``palpation_retries``: palpations repeated at a node whose palpation failed the
    cleft test before the exploration ends (a noisy estimate gets a second chance;
    a real end of the cleft fails again). Cycling: ``window`` N nodes,
    ``progress_fraction``, ``boost``, ``boost_max``,
    ``remedy`` (on by default). ``max_nodes``: size of the node table.
    Motion: ``move_speed`` (m/s) of predictor and corrector moves, ``check`` (s)
    hold after each move before reading the force, ``lift`` (m) above the start
    where the insertion begins, ``relax`` (s) hold after insertion,
    ``release_max`` (m, >= 0; 0 skips it) and ``release_speed`` (m/s) of the
    release back along the normal that unloads the walls' shear after insertion.
    Palpation: ``amplitude`` (peak to peak, m) and ``frequencies`` (Hz, local
    u, v, w) of the excitation, the paper's 0.1 mm and 0.8, 0.9, 1.0 Hz; the
    robot, sensor, estimator and the ``settle``, ``excite_min``, ``excite_max``,
    ``approach_speed`` (insertion), ``force_limit`` timings from ``palpation``
    (a :class:`~palpate.diagrams.exploration.palpation.PalpationSettings`; by default the
    rig's robot with :data:`CLEFT_ROBOT_COULOMB` of Coulomb friction, 5 s excitations).
    """

    mu_p: float = 1.0 * MM
    mu_c: float = 0.25 * MM
    release_max: float = 0.5 * MM
    release_speed: float = 0.5 * MM
    eps_f: float = 0.01
    max_corrector_steps: int = 12
    shrink: float = 0.5
    plane_normal: tuple | None = (0.0, 0.0, 1.0)
    anisotropy_max: float = 0.8
    wall_ratio_min: float = 0.3
    palpation_retries: int = 1
    window: int = 3
    progress_fraction: float = 0.3
    boost: float = 2.0
    boost_max: float = 4.0
    remedy: bool = True
    max_nodes: int = 200
    move_speed: float = 5.0 * MM
    check: float = 0.06
    lift: float = 1.0 * MM
    relax: float = 1.5
    amplitude: float = 0.1 * MM
    frequencies: tuple = (0.8, 0.9, 1.0)
    palpation: PalpationSettings = field(default_factory=lambda: PalpationSettings(
        excite_min=5.0, excite_max=5.0, robot_coulomb=CLEFT_ROBOT_COULOMB))

    def __post_init__(self):
        for name in ("mu_p", "mu_c", "eps_f", "move_speed", "check", "lift", "amplitude", "boost_max",
                     "progress_fraction", "release_speed"):
            _positive(f"settings.{name}", getattr(self, name))
        _positive("settings.relax", self.relax, allow_zero=True)
        _positive("settings.release_max", self.release_max, allow_zero=True)
        for name, lo in (("max_corrector_steps", 0), ("palpation_retries", 0), ("window", 1), ("max_nodes", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (numbers.Integral, np.integer)) or v < lo:
                raise ValueError(f"settings.{name}: expected an integer >= {lo}, got {v!r}")
        if not 0 < float(self.shrink) <= 1:
            raise ValueError(f"settings.shrink: expected a factor in (0, 1], got {self.shrink!r}")
        if not 0 < float(self.anisotropy_max) <= 1:
            raise ValueError(f"settings.anisotropy_max: expected a ratio in (0, 1], got {self.anisotropy_max!r}")
        _positive("settings.wall_ratio_min", self.wall_ratio_min, allow_zero=True)
        if not float(self.boost) > 1 or not math.isfinite(float(self.boost)):
            raise ValueError(f"settings.boost: expected a factor > 1, got {self.boost!r}")
        if float(self.boost_max) < 1:
            raise ValueError(f"settings.boost_max: expected a factor >= 1, got {self.boost_max!r}")
        if self.plane_normal is not None:
            n = _vector3("settings.plane_normal", self.plane_normal)
            if not np.linalg.norm(n) > 0:
                raise ValueError(f"settings.plane_normal: expected a nonzero direction or None, "
                                 f"got {self.plane_normal!r}")
        f = np.asarray(self.frequencies, dtype=np.float64).reshape(-1)
        if f.shape != (3,) or not np.all(np.isfinite(f) & (f > 0)):
            raise ValueError(f"settings.frequencies: expected three positive frequencies (Hz), "
                             f"got {self.frequencies!r}")
        if not isinstance(self.palpation, PalpationSettings):
            raise ValueError(f"settings.palpation: expected a PalpationSettings, got {type(self.palpation).__name__}")

    @property
    def normal(self) -> np.ndarray | None:
        """The unit plane normal, or None."""
        if self.plane_normal is None:
            return None
        n = np.asarray(self.plane_normal, dtype=np.float64)
        return n / np.linalg.norm(n)

    def plane_array(self) -> np.ndarray:
        """``[has_plane, nx, ny, nz]`` as the kernels take it."""
        n = self.normal
        return np.zeros(4) if n is None else np.r_[1.0, n]


def _check_run_inputs(start, heading, distance, settings: CleftSettings):
    start = _vector3("start", start)
    heading = _vector3("heading", heading)
    distance = _positive("distance", distance)
    n = settings.normal
    h = heading if n is None else heading - (heading @ n) * n
    if not np.linalg.norm(h) > 1e-12 * max(1.0, np.linalg.norm(heading)):
        raise ValueError(f"heading: expected a direction with a component in the plane of motion, got {heading!r}")
    return start, h / np.linalg.norm(h), distance


def phantom_tissue(phantom, friction: float = 0.1, **kw) -> Tissue:
    """A ``palpate.plants.Tissue`` of a phantom of ``palpate.plants.phantoms`` with a cleft (``foam_cleft``, ``kidney_fissure``).

    The foam's stress relaxation (``instantaneous_stiffness``, ``equilibrium_stiffness``,
    ``relaxation_time``) is included when the phantom has it; ``kw`` go to Tissue.
    """
    for name in ("surface", "stiffness", "cleft"):
        if not hasattr(phantom, name):
            raise ValueError(f"phantom: expected a plants.phantoms phantom with a cleft (no {name!r})")
    if hasattr(phantom, "relaxation_time") and "relaxation" not in kw:
        kw["relaxation"] = (phantom.instantaneous_stiffness, phantom.equilibrium_stiffness, phantom.relaxation_time)
    return Tissue(phantom.surface, phantom.stiffness, friction=friction, clefts=[phantom.cleft], **kw)


def phantom_start(phantom, depth: float) -> tuple[np.ndarray, np.ndarray]:
    """``(start, heading)``: the cleft's first point, ``depth`` (m) below the surface there, and its tangent."""
    depth = _positive("depth", depth)
    xy = np.asarray(phantom.cleft.points[0], dtype=np.float64)
    z = float(np.asarray(phantom.surface.height(xy[0], xy[1])).reshape(-1)[0])
    return np.r_[xy, z - depth], np.r_[phantom.cleft.tangents[0], 0.0]


# ----------------------------------------------------------------------------
# result


@dataclass
class CleftResult:
    """One exploration along a cleft. Positions in m (world), stiffness in N/m, forces in N.

    path (n, 3): the nodes (node 0 the start). predicted (n, 3): the predictor's
    target from each node (NaN where no step was taken). stiffness (n, 3, 3): the
    estimate at each node (NaN if not palpated). singular_values (n, 3):
    sigma_normal, sigma_wall, sigma_least. directions (n, 3): predictor directions.
    step_lengths (n,): predictor step from each node. corrections (n,): corrector
    steps that led to each node. force (n,): |P f| when the node was accepted.
    cycling (n,), valid (n,): flags. travelled: progress along the path, m: the sum of
    each node-to-node displacement along the predictor direction that led to it
    (so a corrector pulling the probe back counts negative). reason: one of
    ``REASONS``; success: the requested distance was covered. error (n,): distance
    of each node to the true curve (None without a known cleft); max_error,
    rms_error over the followed (valid) nodes. duration: simulated s (None for the
    geometric model); wall_time: s. log: the run's Results when logging was asked.
    """

    path: np.ndarray
    predicted: np.ndarray
    stiffness: np.ndarray
    singular_values: np.ndarray
    directions: np.ndarray
    step_lengths: np.ndarray
    corrections: np.ndarray
    force: np.ndarray
    cycling: np.ndarray
    valid: np.ndarray
    travelled: float
    reason: str
    error: np.ndarray | None = None
    predicted_error: np.ndarray | None = None
    duration: float | None = None
    wall_time: float = 0.0
    settings: CleftSettings | None = None
    log: object = None
    phases: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.reason == "distance"

    @property
    def n_nodes(self) -> int:
        return int(self.path.shape[0])

    @property
    def followed(self) -> np.ndarray:
        """Mask of the nodes whose palpation passed the cleft test."""
        return self.valid.astype(bool)

    @property
    def max_error(self) -> float:
        if self.error is None or not self.followed.any():
            return math.nan
        return float(np.max(self.error[self.followed]))

    @property
    def rms_error(self) -> float:
        if self.error is None or not self.followed.any():
            return math.nan
        return float(np.sqrt(np.mean(self.error[self.followed] ** 2)))

    @property
    def total_corrections(self) -> int:
        return int(np.nansum(self.corrections))

    @property
    def corrector_saturated(self) -> int:
        """Nodes whose corrector stopped at ``max_corrector_steps`` with |P f| still above eps_f.

        Many of them mean eps_f is below a force no correction removes (e.g. the
        normal preload's in-plane part on a slope): raise eps_f.
        """
        if self.settings is None:
            return 0
        s = self.settings
        return int(np.sum((self.corrections >= s.max_corrector_steps) & (self.force > s.eps_f)))

    def summary(self) -> str:
        err = "" if self.error is None else (f", error max {1e3 * self.max_error:.3f} mm rms "
                                             f"{1e3 * self.rms_error:.3f} mm")
        dur = "" if self.duration is None else f", {self.duration:.1f} s simulated"
        sat = f" ({self.corrector_saturated} saturated)" if self.corrector_saturated else ""
        return (f"{self.n_nodes} nodes, {1e3 * self.travelled:.1f} mm, reason {self.reason}, "
                f"{self.total_corrections} corrector steps{sat}, {int(self.cycling.sum())} cycling{err}{dur}")


def _truth_distance(clefts, points) -> np.ndarray | None:
    if not clefts:
        return None
    pts = np.asarray(points, dtype=np.float64)
    ok = np.all(np.isfinite(pts), axis=1)
    out = np.full(len(pts), np.nan)
    if ok.any():
        out[ok] = np.min([c.distance_to_curve(pts[ok]) for c in clefts], axis=0)
    return out


# ----------------------------------------------------------------------------
# the geometric model: quasi-static Algorithm 2 on a Cleft


class _Walls:
    """The quasi-static walls of a slot (``palpate.plants.cleft``): penetration forces and stick-slip shear.

    In the horizontal plane: a wall in contact at penetration delta pushes with
    ``k_wall delta`` along its push direction; along the cleft it holds the probe
    with its shear stiffness ``k_t = shear_ratio k_wall`` from where it stuck,
    up to ``mu k_wall delta``, and slides beyond (the shear displacement u is
    advanced by each move's component along the tangent and clamped to
    ``mu k_wall delta / k_t``). No damping, relaxation or mass: the model is
    quasi-static.
    """

    def __init__(self, cleft: Cleft, reach: float, mu: float, shear_ratio: float):
        self.cleft, self.reach, self.shear = cleft, float(reach), float(shear_ratio)
        own = cleft.friction is not None
        self.mu_of = (lambda q: float(cleft.friction_at(q[:2]))) if own else (lambda q: float(mu))
        self.u = np.zeros(2)  # shear displacement of the left and right wall along t, m

    def penetrations(self, p):
        left, right = self.cleft.wall_penetrations(p[:2], self.reach)
        return np.array([float(left), float(right)])

    def move(self, p0, p1):
        """Advance the walls' shear from p0 to p1 (a short straight move)."""
        f = self.cleft.frame(p1[:2])
        t = np.r_[f.tangent, 0.0]
        delta = self.penetrations(p1)
        k_w = self.cleft.wall_stiffness
        limit = self.mu_of(p1) * k_w * delta / (self.shear * k_w)
        self.u = np.where(delta > 0, np.clip(self.u + (p1 - p0) @ t, -limit, limit), 0.0)

    def force(self, p):
        """In-plane force (3, N) of the walls on the probe at p."""
        f = self.cleft.frame(p[:2])
        t = np.r_[f.tangent, 0.0]
        m = np.r_[-f.tangent[1], f.tangent[0], 0.0]
        delta = self.penetrations(p)
        k_w = self.cleft.wall_stiffness
        push = -k_w * delta[0] * m + k_w * delta[1] * m
        shear = -self.shear * k_w * np.sum(np.where(delta > 0, self.u, 0.0)) * t
        return push + shear

    def stiffness(self, p):
        """The walls' tensor while they stick (``Cleft.stiffness``)."""
        return self.cleft.stiffness(p[:2], self.reach, self.shear).reshape(3, 3)


def follow_cleft_model(cleft: Cleft, start, heading, distance, settings: CleftSettings | None = None, *,
                       stiffness_noise: float = 0.0, seed: int = 0, adhesion: Adhesion | None = None,
                       friction: float = 0.0, shear_ratio: float = MINDLIN_SHEAR_RATIO,
                       probe_radius: float = 3.25 * MM, depth: float | None = None,
                       normal_force: float = 0.3, substep: float = 0.02 * MM, **overrides) -> CleftResult:
    """Algorithm 2 with the rules of the compiled follower on a quasi-static geometric model.

    The model: the probe's tip is ``depth`` (m; default ``-start[2]``, a top surface at
    z = 0) below the top surface, so its reach into the slot's walls is ``a =
    probe_reach(depth, probe_radius)``. At a probe position p the palpation returns the
    walls' tensor while they stick (``cleft.stiffness(p, a, shear_ratio)``, the tensor
    ``palpate.plants.Tissue`` reports) plus, with ``stiffness_noise`` (N/m), a symmetric
    Gaussian perturbation of that std on every entry; the sensed force is the walls'
    penetration forces and their stick-slip shear along the cleft (:class:`_Walls`;
    friction the cleft's own or ``friction``, updated every ``substep`` of each straight
    move), plus ``normal_force`` along z (projected out by the plane), plus a deprecated
    :class:`Adhesion`'s ``-k_s P (p - a)``. Moves are exact (no dynamics, no sensor
    noise). The same kernels as the compiled blocks decide: :func:`least_constraint`
    (sign rule and cleft test), :func:`corrector_step`, :func:`monitor_node` (cycling,
    remedy, path length). ``overrides`` replace fields of ``settings``.
    """
    if not isinstance(cleft, Cleft):
        raise ValueError(f"cleft: expected a plants.cleft.Cleft, got {type(cleft).__name__}")
    s = replace(settings or CleftSettings(), **overrides) if overrides else (settings or CleftSettings())
    start, h, distance = _check_run_inputs(start, heading, distance, s)
    _positive("stiffness_noise", stiffness_noise, allow_zero=True)
    _positive("normal_force", normal_force, allow_zero=True)
    _positive("substep", substep)
    _positive("friction", friction, allow_zero=True)
    _positive("shear_ratio", shear_ratio)
    _positive("probe_radius", probe_radius)
    depth = -float(start[2]) if depth is None else _positive("depth", depth)
    if adhesion is not None and not isinstance(adhesion, Adhesion):
        raise ValueError(f"adhesion: expected an Adhesion or None, got {type(adhesion).__name__}")
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    plane = s.plane_array()
    n = s.normal if s.normal is not None else np.array([0.0, 0.0, 1.0])
    walls = _Walls(cleft, float(probe_reach_array(depth, probe_radius)), friction, shear_ratio)
    d, sv = np.zeros(3), np.zeros(3)
    S, W, V, w = np.zeros(9), np.zeros(9), np.zeros(9), np.zeros(3)
    step, cdir_new = np.zeros(3), np.zeros(3)
    ring = np.zeros(3 * (s.window + 1))
    p = start.copy()
    anchor = p.copy()

    def force_at(q, a):
        f = walls.force(q) + normal_force * n
        if adhesion is not None:
            disp = q - a
            disp -= (disp @ n) * n
            f -= adhesion.stiffness * disp
        return f

    def mu_at(q):
        if adhesion is None:
            return 0.0
        r = adhesion.region
        inside = r is None or (r[0] <= q[0] <= r[1] and r[2] <= q[1] <= r[3])
        return adhesion.mu if inside else adhesion.mu_outside

    def move(q0, q1, a):
        n_sub = max(1, int(math.ceil(np.linalg.norm(q1 - q0) / substep)))
        prev = q0
        for i in range(1, n_sub + 1):
            q = q0 + (q1 - q0) * (i / n_sub)
            walls.move(prev, q)
            prev = q
            if adhesion is not None:
                limit = mu_at(q) * normal_force / adhesion.stiffness
                a = np.array(stick_slip_anchor(q[0], q[1], q[2], a[0], a[1], a[2], n[0], n[1], n[2], limit))
        return q1.copy(), a

    rows = []
    travelled, mult, hold, n_seen = 0.0, 1.0, 0.0, 0

    def register(q, corrections, fmag, direction):
        nonlocal travelled, mult, hold, n_seen
        travelled, _, cyc, mult, hold = monitor_node(ring, n_seen, s.window, q, direction, travelled, mult, hold,
                                                     s.mu_p, s.progress_fraction, s.boost, s.boost_max,
                                                     1.0 if s.remedy else 0.0)
        n_seen += 1
        rows.append(dict(node=q.copy(), corrections=corrections, force=fmag, cycling=cyc, multiplier=mult,
                         K=np.full((3, 3), np.nan), direction=np.full(3, np.nan), sv=np.full(3, np.nan),
                         valid=0.0, predicted=np.full(3, np.nan), step_length=math.nan))

    f0 = force_at(p, anchor)
    register(p, 0, float(np.linalg.norm(f0 - (f0 @ n) * n)), h)
    reason = None
    while reason is None:
        for attempt in range(s.palpation_retries + 1):
            K = walls.stiffness(p).copy()
            if stiffness_noise > 0:
                E = rng.normal(0.0, stiffness_noise, (3, 3))
                K += np.triu(E) + np.triu(E, 1).T
            anis, wall = least_constraint(K.ravel(), plane, h, d, sv, S, W, V, w)
            valid = anis <= s.anisotropy_max and wall >= s.wall_ratio_min
            if valid:
                break
        row = rows[-1]
        length = s.mu_p * mult
        row.update(K=K, direction=d.copy(), sv=sv.copy(), valid=1.0 if valid else 0.0, step_length=length)
        if not valid:
            reason = "no_cleft_at_start" if n_seen == 1 else "feature_lost"
            break
        if travelled >= distance:
            reason = "distance"
            break
        if n_seen >= s.max_nodes:
            reason = "max_nodes"
            break
        target = p + length * d
        row["predicted"] = target.copy()
        p, anchor = move(p, target, anchor)
        h = d.copy()
        clen, cdir, n_corr = s.mu_c, np.zeros(3), 0
        while True:
            mag, clen_next = corrector_step(force_at(p, anchor), plane, cdir, clen, s.shrink, step, cdir_new)
            if mag <= s.eps_f or n_corr >= s.max_corrector_steps:
                break
            p, anchor = move(p, p + step, anchor)
            cdir, clen = cdir_new.copy(), clen_next
            n_corr += 1
        register(p, n_corr, mag, h)
    return _result_from_rows(rows, travelled, reason, [cleft], s, time.perf_counter() - started, None)


def _result_from_rows(rows, travelled, reason, clefts, settings, wall, duration, log=None, phases=None):
    path = np.array([r["node"] for r in rows])
    predicted = np.array([r["predicted"] for r in rows])
    return CleftResult(
        path=path, predicted=predicted, stiffness=np.array([r["K"] for r in rows]),
        singular_values=np.array([r["sv"] for r in rows]), directions=np.array([r["direction"] for r in rows]),
        step_lengths=np.array([r["step_length"] for r in rows]),
        corrections=np.array([r["corrections"] for r in rows], dtype=np.float64),
        force=np.array([r["force"] for r in rows]), cycling=np.array([r["cycling"] > 0.5 for r in rows]),
        valid=np.array([r["valid"] > 0.5 for r in rows]), travelled=float(travelled), reason=reason,
        error=_truth_distance(clefts, path), predicted_error=_truth_distance(clefts, predicted),
        duration=duration, wall_time=wall, settings=settings, log=log, phases=phases or {},
    )


# ----------------------------------------------------------------------------
# the compiled follower


def cleft_machine(settings: CleftSettings = CleftSettings()) -> Machine:
    """The sequence of the module docstring as a :class:`~palpate.blocks.supervisory.Machine` (robot-relative coordinates).

    Inputs: ``f`` (3, filtered force, N), ``pf`` (3, filtered position, m), ``ramp``
    (3, the commanded position, m), ``arrived`` (1), ``pred_step``, ``pred_dir`` (3), ``valid`` (1), ``corr_step``,
    ``corr_dir`` (3), ``corr_mag``, ``corr_len`` (1), ``converged``, ``done`` (1).
    Outputs: ``target`` (3), ``speed`` (1), ``exc_p``, ``exc_v``, ``exc_a`` (3),
    ``est_p``, ``est_f`` (3), ``reset`` (1), ``heading``, ``cdir`` (3), ``clen`` (1),
    ``node`` (3), ``n_nodes``, ``n_corr``, ``palpating`` (1). Parameters: ``start``
    (3, the insertion point relative to the robot's zero), ``heading`` (3), ``mu_c``,
    ``eps_f``, ``max_corr``, ``retries``, ``insert_speed``, ``move_speed``, ``relax``, ``settle``,
    ``check``, ``excite_min``, ``excite_max``, ``amplitude``, ``force_limit``, ``release_max``,
    ``release_speed``.
    """
    s = settings
    ps = s.palpation
    n = s.normal if s.normal is not None else np.array([0.0, 0.0, 1.0])
    R = local_frame(n)
    params = dict(start=np.zeros(3), heading=np.array([1.0, 0.0, 0.0]), mu_c=s.mu_c, eps_f=s.eps_f,
                  max_corr=float(s.max_corrector_steps), retries=float(s.palpation_retries),
                  insert_speed=ps.approach_speed, move_speed=s.move_speed,
                  relax=s.relax, settle=ps.settle, check=s.check, excite_min=ps.excite_min,
                  excite_max=ps.excite_max, amplitude=s.amplitude, force_limit=ps.force_limit,
                  release_max=s.release_max, release_speed=s.release_speed)
    m = Machine(
        modes=MODES, initial="insert",
        inputs={"f": 3, "pf": 3, "ramp": 3, "arrived": 1, "pred_step": 3, "pred_dir": 3, "valid": 1, "corr_step": 3,
                "corr_dir": 3, "corr_mag": 1, "corr_len": 1, "converged": 1, "done": 1},
        outputs={"target": 3, "speed": 1, "exc_p": 3, "exc_v": 3, "exc_a": 3, "est_p": 3, "est_f": 3, "reset": 1,
                 "heading": 3, "cdir": 3, "clen": 1, "node": 3, "n_nodes": 1, "n_corr": 1, "palpating": 1},
        registers={"target": 3, "node": 3, "heading": 3, "cdir": 3, "clen": 1, "n_corr": 1, "n_nodes": 1,
                   "n_retry": 1, "p0": 3, "f0": 3},
        params=params, frequencies=tuple(float(v) for v in s.frequencies),
        terminal=("lost", "finished", "force_limit"),
    )
    P, inp, reg = m.param, m.input, m.register
    f, pf = inp("f"), inp("pf")
    dwell = m.dwell
    zero3 = m.const(np.zeros(3))
    A = 0.5 * P("amplitude")
    sines = R @ (concat(*[m.sin(i) for i in range(3)]) * A)
    vel = R @ (concat(*[m.omega(i) * m.cos(i) for i in range(3)]) * A)
    acc = R @ (concat(*[(-1.0 * m.omega(i) * m.omega(i)) * m.sin(i) for i in range(3)]) * A)
    arrived = (inp("arrived") > 0.5) & (dwell >= 2.0 * m.period)

    m.transition("*", "force_limit", when=f.norm() > P("force_limit"), name="force limit")
    m.transition("insert", "relax", when=arrived & (dwell >= 0.01), latch={"target": P("start"),
                                                                          "heading": P("heading")},
                 name="inserted")
    m.transition("relax", "release", when=dwell >= P("relax"), name="relaxed")
    unloaded = (f.dot(m.const(n)) <= 0.0) | (dwell * P("release_speed") >= P("release_max"))
    m.transition("release", "settle", when=unloaded,
                 latch={"target": inp("ramp"), "node": inp("ramp"), "n_nodes": reg("n_nodes") + 1.0, "n_corr": 0.0},
                 name="node 0")
    m.transition("settle", "palpate", when=dwell >= P("settle"), latch={"p0": pf, "f0": f}, name="settled")
    ended = ((dwell >= P("excite_min")) & (inp("converged") > 0.5)) | (dwell >= P("excite_max"))
    valid = inp("valid") > 0.5
    m.transition("palpate", "settle", when=ended & ~valid & (reg("n_retry") < P("retries") - 0.5),
                 latch={"n_retry": reg("n_retry") + 1.0}, name="palpate again")
    m.transition("palpate", "lost", when=ended & ~valid, name="cleft test failed")
    m.transition("palpate", "finished", when=ended & valid & (inp("done") > 0.5), name="done")
    m.transition("palpate", "predict", when=ended & valid,
                 latch={"target": reg("node") + inp("pred_step"), "heading": inp("pred_dir"), "n_corr": 0.0,
                        "clen": P("mu_c"), "cdir": zero3, "n_retry": 0.0}, name="predictor step")
    m.transition(("predict", "correct"), "check", when=arrived, name="arrived")
    accept = (dwell >= P("check")) & ((inp("corr_mag") <= P("eps_f")) | (reg("n_corr") >= P("max_corr") - 0.5))
    m.transition("check", "settle", when=accept,
                 latch={"node": reg("target"), "n_nodes": reg("n_nodes") + 1.0}, name="node accepted")
    m.transition("check", "correct", when=dwell >= P("check"),
                 latch={"target": reg("target") + inp("corr_step"), "cdir": inp("corr_dir"),
                        "clen": inp("corr_len"), "n_corr": reg("n_corr") + 1.0}, name="corrector step")

    m.output("*", target=reg("target"), speed=P("move_speed"), exc_p=zero3, exc_v=zero3, exc_a=zero3,
             est_p=zero3, est_f=zero3, reset=1.0, heading=reg("heading"), cdir=reg("cdir"), clen=reg("clen"),
             node=reg("node"), n_nodes=reg("n_nodes"), n_corr=reg("n_corr"), palpating=0.0)
    m.output("insert", target=P("start"), speed=P("insert_speed"))
    m.output("release", target=P("start") + m.const(n) * P("release_max"), speed=P("release_speed"))
    m.output("palpate", exc_p=sines, exc_v=vel, exc_a=acc, est_p=pf - reg("p0"), est_f=zero3 - f, reset=0.0,
             palpating=1.0)
    return m


def _warn_adhesion(adhesion) -> None:
    if adhesion is not None and adhesion.mu > 0:
        warnings.warn("Adhesion is deprecated: palpate.plants.Tissue sticks and slides by itself (a cleft's walls "
                      "with their own friction, palpate.plants.cleft); an Adhesion adds a second layer on top",
                      DeprecationWarning, stacklevel=3)


def _region(a: Adhesion) -> tuple:
    return tuple(a.region) if a.region is not None else (-np.inf, np.inf, -np.inf, np.inf)


def cleft_controller(settings: CleftSettings = CleftSettings()) -> Diagram:
    """The follower's controller (module docstring) as a nested diagram at 1 kHz, for the rig.

    Exported inputs ``p`` (m), ``v`` (m/s) of the robot, ``f_sensed`` (the filtered force, N) and
    ``p_filtered`` (m); output ``f``, the actuator force (N). Blocks: ``sm``, ``ramp``, ``p_d``,
    ``v_d``, ``ct``, ``f_extra``, ``est``, ``pred``, ``corr``, ``monitor``. The computed torque's
    model and the estimator's noise are the rig's of ``settings.palpation``.
    """
    if not isinstance(settings, CleftSettings):
        raise ValueError(f"settings: expected a CleftSettings, got {type(settings).__name__}")
    s, ps = settings, settings.palpation
    rig = ps.rig()
    n = s.normal
    Tc = CONTROL_PERIOD
    d = Diagram(dt=None, name="cleft_controller")
    d.add("sm", StateMachine(cleft_machine(s), sample_time=Tc))
    d.add("ramp", TargetRamp(np.zeros(3), sample_time=Tc))
    d.add("p_d", Sum("++", width=3, sample_time=Tc))
    d.add("v_d", Sum("++", width=3, sample_time=Tc))
    d.add("ct", rig.computed_torque(ps.bandwidth, sample_time=Tc))
    d.add("f_extra", Constant(np.zeros(3)))
    d.add("est", ps.estimator())
    d.add("pred", LeastConstraint(n, s.anisotropy_max, s.wall_ratio_min, sample_time=Tc))
    d.add("corr", ForceCorrector(n, s.shrink, sample_time=Tc))
    d.add("monitor", CleftMonitor(s.mu_p, 1.0, max_nodes=s.max_nodes, window=s.window,
                                  progress_fraction=s.progress_fraction, boost=s.boost, boost_max=s.boost_max,
                                  remedy=s.remedy, sample_time=Tc))
    d.export_input("p", "ct.p", width=3)
    d.export_input("v", "ct.v", width=3)
    d.export_input("f_sensed", "sm.f", "corr.f", width=3)
    d.export_input("p_filtered", "sm.pf", width=3)
    d.connect("sm.target", "ramp.target")
    d.connect("ramp.p", "sm.ramp")
    d.connect("sm.speed", "ramp.speed")
    d.connect("ramp.p", "p_d.u1")
    d.connect("sm.exc_p", "p_d.u2")
    d.connect("ramp.v", "v_d.u1")
    d.connect("sm.exc_v", "v_d.u2")
    d.connect("p_d.y", "ct.p_d")
    d.connect("v_d.y", "ct.v_d")
    d.connect("sm.exc_a", "ct.a_d")
    d.connect("f_extra.y", "ct.f_extra")
    d.connect("ramp.arrived", "sm.arrived")
    d.connect("sm.est_p", "est.p")
    d.connect("sm.est_f", "est.f")
    d.connect("sm.reset", "est.reset")
    d.connect("est.converged", "sm.converged")
    d.connect("est.K", "pred.K", "monitor.K")
    d.connect("sm.heading", "pred.previous")
    d.connect("monitor.step_length", "pred.length")
    d.connect("pred.step", "sm.pred_step", "monitor.step")
    d.connect("pred.direction", "sm.pred_dir", "monitor.direction")
    d.connect("pred.valid", "sm.valid", "monitor.valid")
    d.connect("pred.singular_values", "monitor.singular_values")
    d.connect("sm.cdir", "corr.previous")
    d.connect("sm.clen", "corr.length")
    d.connect("corr.step", "sm.corr_step")
    d.connect("corr.direction", "sm.corr_dir")
    d.connect("corr.magnitude", "sm.corr_mag", "monitor.force")
    d.connect("corr.length_next", "sm.corr_len")
    d.connect("monitor.done", "sm.done")
    d.connect("sm.node", "monitor.node")
    d.connect("sm.n_nodes", "monitor.n_nodes")
    d.connect("sm.n_corr", "monitor.corrections")
    d.connect("sm.palpating", "monitor.palpating")
    d.export_output("f", "ct.f")
    return d


def _stick(adhesion: Adhesion | None, normal) -> StickSlipFriction:
    a = adhesion if adhesion is not None else Adhesion(1.0, 0.0)
    return StickSlipFriction(a.stiffness, a.mu, a.mu_outside, _region(a),
                             normal=normal if normal is not None else (0.0, 0.0, 1.0))


def cleft_diagram(tissue: Tissue, settings: CleftSettings = CleftSettings(), adhesion: Adhesion | None = None,
                  seed: int = 0) -> Diagram:
    """The follower's diagram of the module docstring on ``Diagram(dt=2e-4)`` (a copy of ``tissue`` inside).

    One block, ``rig``: :func:`~palpate.diagrams.exploration.rig.rig_diagram` with the robot and
    sensor of ``settings.palpation`` (its :meth:`~PalpationSettings.rig`) around
    :func:`cleft_controller` (inner names ``rig.ctrl.sm``, ``rig.ctrl.monitor``, ...), its extra
    contact element ``rig.contact`` the adhesion (a ``StickSlipFriction``; without an adhesion
    its mu is 0 and its force exactly 0). seed: the sensor's noise seed.
    """
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue: expected a plants.Tissue, got {type(tissue).__name__}")
    if adhesion is not None and not isinstance(adhesion, Adhesion):
        raise ValueError(f"adhesion: expected an Adhesion or None, got {type(adhesion).__name__}")
    d = Diagram(dt=BASE_PERIOD, name="cleft_follower")
    d.add("rig", rig_diagram(copy.deepcopy(tissue), cleft_controller(settings), settings.palpation.rig(), seed=seed,
                             extra_contact=_stick(adhesion, settings.normal)))
    return d


class CleftFollower:
    """Follows clefts of one tissue with one compiled diagram (see the module docstring).

    ``follower.run(start, heading, distance, seed=...)`` explores from ``start``
    (m, world, the insertion point inside the cleft at the working depth) with
    the initial ``heading`` (the sign rule's first reference) for a path length
    of ``distance`` (m). Compiled once here; every run only sets parameters and
    resets (the start, the heading, the distance, the sensor seed, and the
    settings listed in :meth:`set`).

    Args:
        tissue: a ``palpate.plants.Tissue`` (copied into the diagram); its clefts are the
            ground truth of ``CleftResult.error``.
        settings: :class:`CleftSettings`.
        adhesion: deprecated: an extra :class:`Adhesion` layer, or None (the tissue sticks and
            slides by itself).
        specialize: compile the loop for this layout (see ``Diagram.compile``).
    """

    TUNABLE = ("mu_p", "mu_c", "eps_f", "max_corrector_steps", "shrink", "anisotropy_max", "wall_ratio_min",
               "palpation_retries",
               "progress_fraction", "boost", "boost_max", "remedy", "move_speed", "check", "relax", "amplitude",
               "release_max", "release_speed")

    def __init__(self, tissue: Tissue, settings: CleftSettings | None = None, adhesion: Adhesion | None = None,
                 specialize: bool = False):
        self.settings = settings if settings is not None else CleftSettings()
        if not isinstance(self.settings, CleftSettings):
            raise ValueError(f"settings: expected a CleftSettings, got {type(self.settings).__name__}")
        self.tissue = tissue
        _warn_adhesion(adhesion)
        self.adhesion = adhesion
        self.diagram = cleft_diagram(tissue, self.settings, adhesion)
        started = time.perf_counter()
        self.sim = self.diagram.compile(log=[], progress=False, specialize=specialize)
        self.compile_time = time.perf_counter() - started
        ctrl = self.diagram.blocks["rig"].blocks["ctrl"]
        self.sm = ctrl.blocks["sm"]
        self.monitor = ctrl.blocks["monitor"]

    def set(self, **values) -> None:
        """Change settings (names in ``TUNABLE``) for later runs without recompiling."""
        unknown = set(values) - set(self.TUNABLE)
        if unknown:
            raise ValueError(f"set: {sorted(unknown)} cannot change without a new compile; tunable: {self.TUNABLE}")
        new = replace(self.settings, **values)  # validates
        sim = self.sim
        sim.set_param("rig.ctrl.sm.mu_c", new.mu_c)
        sim.set_param("rig.ctrl.sm.eps_f", new.eps_f)
        sim.set_param("rig.ctrl.sm.max_corr", float(new.max_corrector_steps))
        sim.set_param("rig.ctrl.sm.retries", float(new.palpation_retries))
        sim.set_param("rig.ctrl.sm.move_speed", new.move_speed)
        sim.set_param("rig.ctrl.sm.check", new.check)
        sim.set_param("rig.ctrl.sm.relax", new.relax)
        sim.set_param("rig.ctrl.sm.release_max", new.release_max)
        sim.set_param("rig.ctrl.sm.release_speed", new.release_speed)
        sim.set_param("rig.ctrl.sm.amplitude", new.amplitude)
        sim.set_param("rig.ctrl.corr.shrink", new.shrink)
        sim.set_param("rig.ctrl.pred.anisotropy_max", new.anisotropy_max)
        sim.set_param("rig.ctrl.pred.wall_ratio_min", new.wall_ratio_min)
        sim.set_param("rig.ctrl.monitor.mu_p", new.mu_p)
        sim.set_param("rig.ctrl.monitor.progress_fraction", new.progress_fraction)
        sim.set_param("rig.ctrl.monitor.boost", new.boost)
        sim.set_param("rig.ctrl.monitor.boost_max", new.boost_max)
        sim.set_param("rig.ctrl.monitor.remedy", 1.0 if new.remedy else 0.0)
        self.settings = new

    def max_duration(self, distance: float) -> float:
        """A time limit (s) for a path of ``distance``: 4x the nodes at mu_p, each at its longest, plus insertion."""
        s, ps = self.settings, self.settings.palpation
        nodes = min(s.max_nodes, 4 * int(math.ceil(distance / s.mu_p)) + 4)
        per_node = ((1 + s.palpation_retries) * (ps.settle + ps.excite_max) + s.boost_max * s.mu_p / s.move_speed
                    + 2 * s.check
                    + s.max_corrector_steps * (s.check + s.mu_c / s.move_speed + 0.01))
        insert = s.lift / ps.approach_speed + s.relax + s.release_max / s.release_speed + 0.1
        return insert + nodes * per_node

    def set_adhesion(self, adhesion: Adhesion | None) -> None:
        """Deprecated: an extra adhesion layer from the next run on (None: none); no recompile."""
        if adhesion is not None and not isinstance(adhesion, Adhesion):
            raise ValueError(f"adhesion: expected an Adhesion or None, got {type(adhesion).__name__}")
        _warn_adhesion(adhesion)
        a = adhesion if adhesion is not None else Adhesion(1.0, 0.0)
        self.sim.set_param("rig.contact.stiffness", a.stiffness)
        self.sim.set_param("rig.contact.mu_stick", a.mu)
        self.sim.set_param("rig.contact.mu_outside", a.mu_outside)
        self.sim.set_param("rig.contact.region", np.asarray(_region(a), dtype=np.float64))
        self.adhesion = adhesion

    def run(self, start, heading, distance, seed: int = 0, log=None, log_every: int = 5,
            max_duration: float | None = None, score: bool = True) -> CleftResult:
        """Explore from ``start`` along ``heading`` for ``distance`` m; returns a :class:`CleftResult`.

        seed: the force sensor's noise seed. log: signals to record (e.g. ``["rig.p_world",
        "rig.ctrl.sm.mode", "rig.f_sensed"]``), every ``log_every`` ticks. max_duration:
        simulated time limit, s (default :meth:`max_duration`); reaching it gives
        the reason "timeout". score: compute ``CleftResult.error`` from the tissue's clefts
        (ground truth, default True); False leaves it None, so that a run reads nothing
        of the true cleft (an exploration scores it separately).
        """
        s = self.settings
        start, h, distance = _check_run_inputs(start, heading, distance, s)
        n = s.normal if s.normal is not None else np.array([0.0, 0.0, 1.0])
        origin = start + s.lift * n
        sim = self.sim
        sim.set_param("rig.origin.value", origin)
        sim.set_param("rig.ctrl.sm.start", start - origin)
        sim.set_param("rig.ctrl.sm.heading", h)
        sim.set_param("rig.ctrl.monitor.distance", distance)
        sim.set_param("rig.chain.sensor.seed", float(seed))
        sim.reset()
        limit = self.max_duration(distance) if max_duration is None else _positive("max_duration", max_duration)
        started = time.perf_counter()
        res = sim.run(duration=limit, log=log if log is not None else [], log_every=log_every, progress=False)
        wall = time.perf_counter() - started
        state = sim.get_state("rig.ctrl.sm")
        mode = self.sm.modes[int(round(float(state["mode"])))]
        entry = state["entry_times"]
        phases = {m_: float(entry[i]) for i, m_ in enumerate(self.sm.modes) if entry[i] >= 0}
        rec = self.monitor.records(sim.get_state("rig.ctrl.monitor"))
        nodes = rec["node"].shape[0]
        if sim.stopped_by != "rig.ctrl.sm":
            reason = "timeout"
        elif mode == "lost":
            reason = "no_cleft_at_start" if nodes <= 1 else "feature_lost"
        elif mode == "force_limit":
            reason = "force_limit"
        elif nodes >= s.max_nodes:
            reason = "max_nodes"
        else:
            reason = "distance"
        palpated = rec["palpated"][:, 0] > 0.5
        predicted = np.where(palpated[:, None] & (rec["valid"] > 0.5), rec["node"] + rec["step"], np.nan) + origin
        if nodes:
            predicted[-1] = np.nan  # the last node's step was never taken
        rows = []
        for i in range(nodes):
            rows.append(dict(
                node=rec["node"][i] + origin, predicted=predicted[i],
                K=rec["K"][i].reshape(3, 3) if palpated[i] else np.full((3, 3), np.nan),
                sv=rec["singular_values"][i], direction=rec["direction"][i],
                step_length=float(np.linalg.norm(rec["step"][i])) if palpated[i] else math.nan,
                corrections=float(rec["corrections"][i, 0]), force=float(rec["force"][i, 0]),
                cycling=float(rec["cycling"][i, 0]), valid=float(rec["valid"][i, 0]) if palpated[i] else 0.0))
        travelled = float(rec["travelled"][-1, 0]) if nodes else 0.0
        duration = float(sim.k * sim.dt)
        clefts = list(self.tissue.clefts) if score else []
        return _result_from_rows(rows, travelled, reason, clefts, s, wall, duration,
                                 log=res if log is not None else None, phases=phases)


def follow_cleft(tissue: Tissue, start, heading, distance, mu_p: float | None = None, mu_c: float | None = None,
                 eps_f: float | None = None, *, settings: CleftSettings | None = None,
                 adhesion: Adhesion | None = None, seed: int = 0, log=None, score: bool = True,
                 **overrides) -> CleftResult:
    """Follow a cleft of ``tissue`` from ``start`` (m) along ``heading`` for ``distance`` (m): Algorithm 2.

    One compiled diagram runs the whole loop (see the module docstring);
    ``mu_p`` (m), ``mu_c`` (m), ``eps_f`` (N) and any other :class:`CleftSettings`
    field given as a keyword override ``settings``. For many runs on one tissue,
    keep a :class:`CleftFollower`. ``score=False`` leaves ``CleftResult.error`` None (no
    ground-truth query; see :meth:`CleftFollower.run`). Returns a :class:`CleftResult`.
    """
    s = settings if settings is not None else CleftSettings()
    if not isinstance(s, CleftSettings):
        raise ValueError(f"settings: expected a CleftSettings, got {type(s).__name__}")
    for name, value in (("mu_p", mu_p), ("mu_c", mu_c), ("eps_f", eps_f)):
        if value is not None:
            overrides[name] = value
    unknown = set(overrides) - {f for f in asdict(s)}
    if unknown:
        raise ValueError(f"unknown settings {sorted(unknown)}; CleftSettings fields: {list(asdict(s))}")
    s = replace(s, **overrides)
    _check_run_inputs(start, heading, distance, s)
    return CleftFollower(tissue, s, adhesion).run(start, heading, distance, seed=seed, log=log, score=score)
