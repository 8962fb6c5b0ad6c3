"""Every setting of the cleft follower (:class:`CleftSettings`), the checks of a run's inputs, and the
phantoms' tissue and start."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from palpate.blocks.checks import integer, non_negative, positive, vector3

from palpate.plants.tissue import Tissue

from ..palpation import PalpationSettings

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
            positive(f"settings.{name}", getattr(self, name))
        non_negative("settings.relax", self.relax)
        non_negative("settings.release_max", self.release_max)
        for name, lo in (("max_corrector_steps", 0), ("palpation_retries", 0), ("window", 1), ("max_nodes", 1)):
            integer(f"settings.{name}", getattr(self, name), lo)
        if not 0 < float(self.shrink) <= 1:
            raise ValueError(f"settings.shrink: expected a factor in (0, 1], got {self.shrink!r}")
        if not 0 < float(self.anisotropy_max) <= 1:
            raise ValueError(f"settings.anisotropy_max: expected a ratio in (0, 1], got {self.anisotropy_max!r}")
        non_negative("settings.wall_ratio_min", self.wall_ratio_min)
        if not float(self.boost) > 1 or not math.isfinite(float(self.boost)):
            raise ValueError(f"settings.boost: expected a factor > 1, got {self.boost!r}")
        if float(self.boost_max) < 1:
            raise ValueError(f"settings.boost_max: expected a factor >= 1, got {self.boost_max!r}")
        if self.plane_normal is not None:
            vector3("settings.plane_normal", self.plane_normal, nonzero=True)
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
    start = vector3("start (m)", start)
    heading = vector3("heading", heading)
    distance = positive("distance (m)", distance)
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
    depth = positive("depth (m)", depth)
    xy = np.asarray(phantom.cleft.points[0], dtype=np.float64)
    z = float(np.asarray(phantom.surface.height(xy[0], xy[1])).reshape(-1)[0])
    return np.r_[xy, z - depth], np.r_[phantom.cleft.tangents[0], 0.0]


