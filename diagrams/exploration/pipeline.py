"""The paper's whole system on an unknown organ: shape, then stiffness on the surface found, then the features found.

:func:`explore` runs, on a ``palpate.plants.Tissue`` and an x-y ``area`` (m), in simulation:

0. **Touch-down.** One palpation straight down (along -z) at the area's centre (or
   the first of the points the home rule below tries where the organ was felt),
   starting at ``home_height``: the first contact with the organ, its height there
   and its stiffness ``K0`` (3x3) with the preload ``P0`` (the force of the tissue on
   the probe at the operating point, N).
1. **Shape scan** (Sec. 4.2): the cycloid (default) or raster of
   :mod:`palpate.diagrams.exploration.shape` under hybrid force-motion control,
   planned in the plane through the touched point perpendicular to ``normal``,
   starting ``SCAN_CLEARANCE`` (2 mm) above that plane at the path's first point
   (the controller approaches until contact, and retracts if it starts inside); the
   contact points (force control, filtered normal force >= half the setpoint), for
   the cycloid filtered by the paper's 0.02 N motion-space force threshold, are
   fitted by :func:`~palpate.diagrams.exploration.surface_fit.gridfit` on a 0.5 mm
   grid: a :class:`SurfaceEstimate` with heights, normals and their uncertainty.
2. **Stiffness search** (Sec. 4.3, Algorithm 1): :func:`kernel_search` with every
   node palpated on the *estimated* surface along the *estimated* normal.
3. **Features** (Sec. 4.4, Algorithm 2): a stiffness boundary found by the search is
   followed by a predictor-corrector on palpations; a groove of the fitted surface
   by the compiled cleft follower (:class:`~palpate.diagrams.exploration.cleft.CleftFollower`),
   each started where it was found. ``ExplorationResult.features_note`` says when none was found.

Exploration reads only what it sensed: the robot's positions, the filtered forces
and the estimates made from them. It never calls the plants' ground-truth queries
(``HeightMap.height/normal/gradient``, ``StiffnessMap.tensor/along``,
``Tissue.contact_stiffness``, a ``Cleft``'s distance, frame or centre line, a
phantom's ``is_hard`` ...): the compiled Tissue kernels evaluate the geometry inside
the simulation (that is the physics), and :func:`score_exploration` compares the
result with the truth afterwards, separately.

The sensed defaults (exact rules; SI units)
-------------------------------------------
Every threshold and step explore needs is set from what it sensed, in this order:

* **Home.** The probe starts at ``home_height`` (m, world z; default 20 mm) above
  the area's centre and descends at 5 mm/s for at most 60 mm. If the contact
  comes within 5 ms of the start (the probe began inside the organ) the touch-down
  is repeated 60 mm higher. If none comes (above a cleft the probe meets only the
  slot's walls, which push sideways), it is tried at the centres of the area's four
  quarters in turn, then at all five again from 60 mm lower; at most 12 tries (then
  ValueError). Contact: the palpation's (filtered normal force > 0.03 N). The scan
  is planned through the touched point, wherever it was.
* **Force setpoint** ``F_d = min(0.075 N, max(0.05 N, K0_nn x 1 mm))`` with ``K0_nn``
  the touch-down's normal stiffness (N/m): the paper's 0.075 N unless that would
  indent the organ more than 1 mm, but never below 0.05 N (5 sigma of the filtered
  force, 0.01 N, so that contact is held).
* **Deflection.** The scan presses the organ by ``d = F_d / K_nn`` along the normal,
  so the fitted heights lie ``d / n_z`` below the surface. The estimate adds
  ``F_d / (K_nn(x, y) n_z(x, y))`` back (n_z of the raw fit's normal, fixed, so that
  the correction never feeds back into itself). ``K_nn(x, y)``: the touch-down's
  ``K0_nn`` while the coarse grid is palpated; then, refreshed after every node of the search
  (so that each node is placed on the surface corrected with every node before it),
  from the search's palpated nodes: per node the median of the positive ``K_nn`` of
  its 5 nearest nodes, itself included (an outlier of a sliding contact removed), as
  a compliance ``1 / K_nn`` interpolated linearly between the nodes (Delaunay; the
  nearest node outside their hull) and smoothed by a Gaussian of standard deviation
  ``step_min`` (the map's resolution), so that the correction adds no steps of its
  own to the surface's slopes. Its uncertainty enters ``height_std`` (below), with
  the nearest node's relative error.
* **Surface uncertainty.** ``height_std`` at a grid node is
  ``sqrt(s_fit^2 + s_defl^2)``: ``s_fit`` the RMS of the residuals ``z - Z(x, y)`` of
  the kept contact points within ``UNCERTAINTY_RADIUS`` (1 mm) of the node (nearest
  node's value where fewer than 10 points), ``s_defl = d * r_K`` with ``r_K`` the
  relative standard error of the normal stiffness used (its RLS standard error over
  its value, at least 5 %). ``normal_std`` (rad) is
  ``arctan(sqrt(2) height_std / UNCERTAINTY_RADIUS)``: the tilt two independent
  height errors of ``height_std`` one radius apart would give.
* **Palpation standoff** ``= 1 mm + 3 s`` and **travel** ``= 3 mm + 6 s`` (m), ``s =
  min(max(height_std), 1 mm)`` after the scan: where the approach starts above the
  estimated point and how far below it the approach may go before "no contact".
* **Steps.** ``a = sqrt(R delta0)``, the radius of the probe's contact patch (Hertz),
  with ``R = probe_radius`` (the instrument: 3.25 mm) and ``delta0 = P0_n / K0_nn``
  the touch-down's indentation at its operating point (P0_n its normal preload):
  nothing finer is resolved by a palpation. With ``S = min(width, height)`` of the
  area and ``levels`` L (default 2, the paper's 4 mm -> 1 mm): ``N = max(1, ceil(S /
  (2^L a)))``, ``step_max = S / N``, ``step_min = step_max / 2^L``. The kernel search
  covers the largest rectangle of whole ``step_max`` cells centred in the area.
  The boundary follower's predictor step is ``mu_p = step_min``, its first corrector
  step ``mu_p / 2``, its tolerance ``step_min / 4``.
* **eps** from the first coarse grid (:func:`sensed_eps`): the level-0 nodes are
  palpated first (in the search's own serpentine order; the search then reuses
  them). With V their criterion values (Eq. 18, (N/m)^3) split into two groups by
  the two-means threshold of ``log V``
  (:func:`~palpate.diagrams.exploration.stiffness_map.two_means_threshold`), ``V_lo``
  and ``V_hi`` the groups' medians, ``C = V_hi - V_lo`` (0 when a group is empty) and
  ``s_w`` the pooled robust spread within the groups (1.4826 times the median of
  ``|V - median of its group|`` over all nodes): ``eps = max(C / 2, 3 s_w,
  MIN_CONTRAST V_lo / 2)`` (:func:`stiffness_contrast`; the last term keeps a
  one-material organ's noise from being refined as if it were a boundary). A
  stiffness feature is *found* when ``C / 2 > 3 s_w`` and ``V_hi / V_lo >= 1 +
  MIN_CONTRAST`` (1.25: a 25 % change of V, about 8 % of stiffness).
* **Segmentation** (``is_stiff``): the same split of every node the search palpated;
  the threshold is ``t = (V_lo + V_hi) / 2``; each point takes the label of its
  nearest node (``V > t``: stiffer; the nearest-node rule of the kernel_search
  experiment); all False when the search's nodes show no feature by the test above.
* **Surface fit** (robust): gridfit of the contact points inside the area, then, up
  to 4 times, without the points farther from the fit than ``max(5 x 1.4826 MAD of
  the residuals, 0.25 mm)``. Dropped points more than ``FALL_DEPTH`` (2 mm) below
  the fit are *fallen*: where the surface gave way under the scanning probe.
* **Groove** (:func:`find_groove`), two kinds, the first found wins:
  a *cleft*: the grid nodes within one grid step of a fallen point (at least
  ``MIN_FALLEN`` = 20 of them); a *groove*: on the grid nodes at least 1 mm inside
  the area, ``kappa`` the largest eigenvalue of the fitted surface's Hessian over
  ``(1 + |grad Z|^2)^(3/2)`` (1/m, > 0 in a valley), the nodes with ``kappa > max(median
  + 8 x 1.4826 MAD of kappa, 1 / (10 probe_radius))``, kept when they lie at least ``3
  max(height_std)`` below a plane fitted to the nodes within ``2 spacing`` of them
  that are not groove nodes. Of either, the largest 8-connected set of nodes counts
  when its extent along its principal axis is at least ``2 spacing`` (two scan
  lines). Start: of its two ends along that axis, the one nearer the area's edge:
  the centroid of the nodes within ``spacing`` of the end; heading: the principal
  axis of the nodes within ``2 spacing`` of the start, pointing into the set. The
  cleft follower (:class:`~palpate.diagrams.exploration.cleft.CleftFollower`, its
  default settings, motion in the horizontal plane) is inserted ``cleft_depth`` (1.5
  mm) below the estimated surface there, for at most the area's perimeter.
  (On the repository's cleft phantoms the force-controlled scan itself fails: their
  slots have no floor and take the top surface away within a probe's reach, so the
  scanning probe falls in and is dragged out tens of millimetres deep; the rules
  are exercised on synthetic surfaces.)

Following a stiffness boundary (Algorithm 2 on the surface; :func:`follow_boundary`)
----------------------------------------------------------------------------------
Algorithm 2's predictor-corrector with the stiffness contrast in place of the force:
the criterion V of a palpation is *hard* when above the segmentation threshold t.
Start: among the search's exceeding pairs of the finest level compared, those with
one node on each side of t; their crossings ``c = a + (t - V_a)/(V_b - V_a) (b - a)``;
the crossing nearest the area's edge among those at least ``mu_p`` inside it (the
deepest if none is), heading along the principal axis of the
crossings within ``1.5 step_max`` of it (perpendicular to its pair if it has no
neighbour), into the area. Node 0 is the start, corrected as below. Then per node:

* predictor: ``p = node + mu_p h`` (h the heading; stop, "left_area", if p is outside
  the area); if the corrector below loses the boundary from there ("feature_lost"),
  the predictor is tried again with h turned by 60 deg towards the hard side, then
  by 60 deg towards the soft side (a corner), the corrector then stepping across the
  turned heading;
* corrector: palpate p; step ``mu_c = mu_p / 2`` across the heading (``m``: h turned
  by 90 deg towards the hard side) towards the other side, palpating at each step,
  until the side changes (at most 4 steps; a step more than ``mu_p`` outside the area
  or a failed palpation ends that direction); if it never changes, the same from p
  in the opposite direction (p's own palpation may be the wrong one), else stop
  "feature_lost" (or "left_area", "palpation_failed" if that ended it); then bisect
  the bracket, palpating its midpoint, until it is at most ``tol`` wide; the node is
  the threshold crossing interpolated linearly in V between the bracket's ends;
* the heading becomes the unit vector from the previous node to the new one; m is
  re-oriented towards the bracket's hard end;
* stop "closed" when a node after the third lies within ``mu_p`` of node 0;
  "max_length" after ``max_follow_length`` (default the area's perimeter).

If the walk did not close and node 0 lies more than ``mu_p`` inside the area, it is
repeated from node 0 with the opposite heading; the two walks form one path.

Time and length
---------------
``simulated_time`` is the sum of every simulation's duration (touch-down, scan,
palpations, cleft following). ``path_length`` is the robot's path in those
simulations (the 1 kHz or 5 kHz log of its position) plus a straight line for every
transit between two of them, which the simulation does not run.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, field

import numpy as np

from palpate.blocks.paper.hybrid import FORCE_CONTROL
from palpate.blocks.paper.projections import tangent_frame
from palpate.blocks.paper.paths import CycloidPath, RasterPath, plane_area
from palpate.plants.tissue import PROBE_RADIUS, Tissue

from .kernel_search import KernelSearchResult, kernel_search, stiffness_volume
from .shape import BASE_PERIOD, FILTERED_FORCE_NOISE, MOTION_FORCE_THRESHOLD, SCAN_SPEED, shape_diagram
from .stiffness_map import two_means_threshold
from .surface_fit import gridfit

__all__ = [
    "explore", "ExplorationResult", "SurfaceEstimate", "Feature", "PalpationRecord", "ExplorationScore",
    "score_exploration", "sensed_eps", "sensed_force", "sensed_steps", "stiffness_contrast", "find_groove",
    "follow_boundary", "plot_exploration", "explore_phantom", "EXPLORE_PHANTOMS",
    "HOME_HEIGHT", "MIN_CONTRAST", "UNCERTAINTY_RADIUS",
]

MM = 1e-3
HOME_HEIGHT = 20.0 * MM
"""World z (m) the probe starts the touch-down from, above the area's centre."""
TOUCHDOWN_TRAVEL = 60.0 * MM
"""Longest descent of one touch-down, m; a failed try moves the home by this much."""
TOUCHDOWN_SPEED = 5.0 * MM
"""Descent speed of the touch-down, m/s."""
TOUCHDOWN_TRIES = 12
"""Most touch-downs before explore gives up."""
PAPER_FORCE = 0.075
"""The paper's normal force setpoint of the shape scan, N."""
MIN_FORCE = 0.05
"""Smallest scan force: 5 sigma of the filtered force noise (0.01 N), N."""
MAX_SCAN_DEFLECTION = 1.0 * MM
"""Largest indentation the force rule accepts before it lowers the force, m."""
UNCERTAINTY_RADIUS = 1.0 * MM
"""Radius (m) of the neighbourhood of a grid node whose residuals give its height uncertainty."""
MIN_RELATIVE_K_ERROR = 0.05
MEDIAN_NODES = 5
"""The deflection rule's K_nn of a node: the median over this many nearest nodes."""
MIN_CONTRAST = 0.25
"""A stiffness feature needs V_hard / V_soft >= 1 + MIN_CONTRAST."""
SCAN_CLEARANCE = 2.0 * MM
"""The scan starts this far above the plane through the touched point, along the a-priori normal, m."""
GRID_STEP = 0.5 * MM
"""Node spacing of the fitted surface, m."""
CLEFT_DEPTH = 1.5 * MM
"""Insertion depth of the cleft follower below the estimated surface, m."""
GROOVE_MAD_FACTOR = 8.0
OUTLIER_PASSES = 4
OUTLIER_SIGMAS = 5.0
OUTLIER_FLOOR = 0.25 * MM
"""The robust fit drops points more than max(5 robust sigma, 0.25 mm) from the surface."""
FALL_DEPTH = 2.0 * MM
"""A dropped point this far below the fit is where the probe fell in (a cleft under the scan), m."""
MIN_FALLEN = 20
"""Fewest fallen scan points (20 ms of the scan at 1 kHz) that make a cleft."""
MAX_HEIGHT_STD = 1.0 * MM
"""The standoff and travel rules use at most this height uncertainty, m."""
STAGES = ("touchdown", "coarse", "kernel", "boundary", "cleft")
TURNS = (0.0, math.radians(60.0), math.radians(-60.0))
"""Headings the boundary follower's predictor tries, turned from the last one (a corner)."""


# ----------------------------------------------------------------------------
# validation


def _positive(field_: str, value, unit: str = "m") -> float:
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.generic)):
        raise ValueError(f"{field_} must be a positive number ({unit}), got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{field_} must be a positive finite number ({unit}), got {value!r}")
    return v


def _area(area) -> tuple[float, float, float, float]:
    try:
        vals = np.array(area, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"area must be (x_min, x_max, y_min, y_max) in m, got {area!r}") from None
    if vals.size != 4 or not np.isfinite(vals).all():
        raise ValueError(f"area must be four finite numbers (x_min, x_max, y_min, y_max) in m, got {area!r}")
    x0, x1, y0, y1 = (float(v) for v in vals)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"area is empty: need x_max > x_min and y_max > y_min, got {(x0, x1, y0, y1)}")
    if min(x1 - x0, y1 - y0) < 2 * MM:
        raise ValueError(f"area must be at least 2 mm wide and high, got {(x1 - x0) / MM:g} x {(y1 - y0) / MM:g} mm")
    return x0, x1, y0, y1


def _normal(value) -> np.ndarray:
    try:
        return tangent_frame(value)[2]
    except ValueError:
        raise ValueError(f"normal must be 3 finite numbers of nonzero length, got {value!r}") from None


# ----------------------------------------------------------------------------
# records


@dataclass
class PalpationRecord:
    """One palpation of an exploration. SI units, world frame.

    stage: one of ``STAGES`` ("touchdown", "coarse" and "kernel" of the stiffness search,
    "boundary" of the boundary follower, "cleft" a node of the cleft follower).
    point: where it was aimed (on the estimated surface); normal: along which.
    K (3x3, N/m), V (Eq. 18, (N/m)^3), K_nn (N/m); status and failed as the
    palpation's; duration (s); contact (3): where the approach first felt the organ
    (NaN if never); preload (3, N).
    """

    stage: str
    point: np.ndarray
    normal: np.ndarray
    K: np.ndarray
    V: float
    K_nn: float
    status: str
    failed: bool
    duration: float
    contact: np.ndarray
    preload: np.ndarray
    K_nn_std: float = math.nan

    @property
    def xy(self) -> np.ndarray:
        return self.point[:2]


@dataclass
class Feature:
    """A feature found and followed.

    kind: "boundary" (a stiffness boundary) or "groove" (a groove of the fitted surface,
    followed as a cleft). start (3), heading (3): where and along what the follower
    started (estimated). path (n, 3): the followed nodes, m. reason: why the follow
    ended. nodes: per node of a boundary, the bracket it was interpolated in;
    cleft: the :class:`~palpate.diagrams.exploration.cleft.CleftResult` of a groove.
    """

    kind: str
    start: np.ndarray
    heading: np.ndarray
    path: np.ndarray
    reason: str
    nodes: list = field(default_factory=list)
    cleft: object = None

    @property
    def length(self) -> float:
        """Length of the followed path in the x-y plane, m."""
        if self.path.shape[0] < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(self.path[:, :2], axis=0), axis=1)))


class SurfaceEstimate:
    """The fitted surface: heights, normals and their uncertainty, from the scan's contact points.

    ``x``, ``y``: the grid nodes (m); ``Z_fit`` (ny, nx): gridfit's heights of the
    contact points; ``deflection`` (ny, nx): what the scan force pressed the organ
    in (m, added back); ``Z = Z_fit + deflection``; ``height_std`` (ny, nx), m, and
    ``normal_std`` (ny, nx), rad (module docstring). Queries are vectorized and
    clamp to the grid's rectangle. Bicubic interpolation (``scipy`` splines through
    the nodes).
    """

    def __init__(self, x, y, Z_fit, deflection, height_std, fit_std, points_used: int):
        self.x = np.asarray(x, dtype=np.float64)
        self.y = np.asarray(y, dtype=np.float64)
        self.Z_fit = np.asarray(Z_fit, dtype=np.float64)
        self.fit_std = np.asarray(fit_std, dtype=np.float64)
        self.points_used = int(points_used)
        self.set_deflection(0.0, height_std)
        gx, gy = np.meshgrid(self.x, self.y)
        self.fit_nz = np.clip(self.normal(gx, gy)[..., 2], 0.2, 1.0)
        """n_z of the raw fit's normals at the nodes (the deflection rule's; fixed, so that
        the correction never feeds back into itself)."""
        self.set_deflection(deflection, height_std)

    def set_deflection(self, deflection, height_std) -> None:
        from scipy.interpolate import RectBivariateSpline

        self.deflection = np.broadcast_to(np.asarray(deflection, dtype=np.float64), self.Z_fit.shape).copy()
        self.height_std_grid = np.asarray(height_std, dtype=np.float64)
        self.normal_std_grid = np.arctan(math.sqrt(2.0) * self.height_std_grid / UNCERTAINTY_RADIUS)
        self.Z = self.Z_fit + self.deflection
        self._spline = RectBivariateSpline(self.x, self.y, self.Z.T, kx=3, ky=3, s=0)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1])

    def _clamp(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        return np.clip(x, self.x[0], self.x[-1]), np.clip(y, self.y[0], self.y[-1]), x.shape

    def height(self, x, y) -> np.ndarray:
        """Estimated surface height (m) at (x, y) m."""
        cx, cy, shape = self._clamp(x, y)
        return self._spline.ev(cx.ravel(), cy.ravel()).reshape(shape)

    def gradient(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        cx, cy, shape = self._clamp(x, y)
        gx = self._spline.ev(cx.ravel(), cy.ravel(), dx=1).reshape(shape)
        gy = self._spline.ev(cx.ravel(), cy.ravel(), dy=1).reshape(shape)
        return gx, gy

    def normal(self, x, y) -> np.ndarray:
        """Estimated unit upward normals (..., 3)."""
        gx, gy = self.gradient(x, y)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def hessian(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(z_xx, z_xy, z_yy) of the estimate, 1/m."""
        cx, cy, shape = self._clamp(x, y)
        f = [self._spline.ev(cx.ravel(), cy.ravel(), dx=a, dy=b).reshape(shape) for a, b in ((2, 0), (1, 1), (0, 2))]
        return f[0], f[1], f[2]

    def _bilinear(self, grid, x, y):
        from scipy.interpolate import RegularGridInterpolator

        cx, cy, shape = self._clamp(x, y)
        f = RegularGridInterpolator((self.y, self.x), grid)
        return f(np.column_stack([cy.ravel(), cx.ravel()])).reshape(shape)

    def height_std(self, x, y) -> np.ndarray:
        """Standard uncertainty of the height (m), bilinear between the nodes."""
        return self._bilinear(self.height_std_grid, x, y)

    def normal_std(self, x, y) -> np.ndarray:
        """Standard uncertainty of the normal's direction (rad), bilinear between the nodes."""
        return self._bilinear(self.normal_std_grid, x, y)


@dataclass
class ExplorationResult:
    """What :func:`explore` found. SI units (m, N, s, N/m).

    surface: the :class:`SurfaceEstimate`. stiffness: the
    :class:`~palpate.diagrams.exploration.kernel_search.KernelSearchResult` of the
    search on the estimated surface (its ``eps`` the sensed one). threshold: the
    segmentation's threshold on V ((N/m)^3). stiffness_feature: whether the search's
    nodes show two materials. features: the :class:`Feature` s followed;
    features_note: a sentence on what was found (or that nothing was). palpations:
    every :class:`PalpationRecord`, in order. rules: every sensed default with its
    value (force, steps, eps, standoff, ...). simulated_time (s), path_length (m): the
    module docstring's. scan: what the scan did (points, durations).
    """

    area: tuple
    surface: SurfaceEstimate
    stiffness: KernelSearchResult
    threshold: float
    stiffness_feature: bool
    features: list
    features_note: str
    palpations: list
    rules: dict
    simulated_time: float
    path_length: float
    scan: dict
    wall_time: float = 0.0
    stages: dict = field(default_factory=dict)

    def surface_height(self, x, y) -> np.ndarray:
        """The estimated surface height (m) at (x, y) m, vectorized."""
        return self.surface.height(x, y)

    def surface_normal(self, x, y) -> np.ndarray:
        """The estimated unit normals (..., 3) at (x, y) m."""
        return self.surface.normal(x, y)

    def _segmentation_nodes(self):
        ks = self.stiffness
        ok = np.isfinite(ks.criterion)
        return ks.positions[ok], ks.criterion[ok]

    def is_stiff(self, x, y) -> np.ndarray:
        """True where the stiffer material is (nearest palpated node above the threshold), vectorized.

        All False when the search found no stiffness feature (one material).
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        if not self.stiffness_feature:
            return np.zeros(x.shape, dtype=bool)
        from scipy.spatial import cKDTree

        pts, vals = self._segmentation_nodes()
        idx = cKDTree(pts).query(np.column_stack([x.ravel(), y.ravel()]))[1]
        return (vals[idx] > self.threshold).reshape(x.shape)

    @property
    def n_palpations(self) -> int:
        return len(self.palpations)

    @property
    def feature_paths(self) -> list:
        """The followed paths, (n, 3) each, m."""
        return [f.path for f in self.features]

    def summary(self) -> str:
        r = self.rules
        feats = "; ".join(f"{f.kind}: {f.path.shape[0]} nodes, {1e3 * f.length:.1f} mm, {f.reason}"
                          for f in self.features) or "none"
        return (f"scan {self.scan['pattern']} at {r['force']:.3g} N ({self.scan['points']} points), "
                f"kernel search {r['step_max'] / MM:.3g} -> {r['step_min'] / MM:.3g} mm, eps "
                f"{r['eps']:.3g} (N/m)^3, {self.stiffness.n_nodes} nodes; features: {feats}; "
                f"{self.n_palpations} palpations, {self.simulated_time:.0f} s simulated, "
                f"path {self.path_length:.3f} m")


# ----------------------------------------------------------------------------
# the sensed rules (pure functions, tested against closed forms)


def sensed_force(K_nn: float) -> float:
    """``F_d = min(0.075 N, max(0.05 N, K_nn x 1 mm))`` (module docstring); K_nn in N/m."""
    k = float(K_nn)
    if not (math.isfinite(k) and k > 0):
        return PAPER_FORCE
    return float(min(PAPER_FORCE, max(MIN_FORCE, k * MAX_SCAN_DEFLECTION)))


def sensed_steps(area, indentation: float, probe_radius: float = PROBE_RADIUS, levels: int = 2):
    """``(step_min, step_max, search_area)`` from the contact patch radius ``sqrt(probe_radius indentation)``.

    ``N = max(1, ceil(S / (2^levels a)))`` with ``S`` the area's shorter side;
    ``step_max = S / N``; ``step_min = step_max / 2^levels``; ``search_area`` the largest
    centred rectangle of whole step_max cells (module docstring). Lengths in m.
    """
    x0, x1, y0, y1 = _area(area)
    delta = _positive("indentation", indentation)
    a = math.sqrt(_positive("probe_radius", probe_radius) * delta)
    S = min(x1 - x0, y1 - y0)
    N = max(1, int(math.ceil(S / (2 ** levels * a) - 1e-9)))
    step_max = S / N
    step_min = step_max / 2 ** levels

    return step_min, step_max, _centred((x0, x1, y0, y1), step_max)


def stiffness_contrast(values) -> dict:
    """The two materials in ``values`` (NaN and values <= 0 ignored): see :func:`sensed_eps`.

    The groups: the two-means split of ``log(values)``
    (:func:`~palpate.diagrams.exploration.stiffness_map.two_means_threshold`; V is a product of
    three stiffnesses, so a material is a ratio, and an outlier does not capture a group).
    Returns ``low``, ``high`` (the groups' medians; high NaN when empty), ``t = (low + high) / 2``
    (the threshold between them; the largest value when one group is empty), ``C = high - low``
    (0 when one group is empty), ``spread`` = 1.4826 median |v - median of its group| (pooled
    over both groups) and ``n``.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size == 0:
        raise ValueError("values: no finite positive criterion values to set eps from (every palpation failed)")
    t_log = two_means_threshold(np.log(v))
    lo, hi = v[np.log(v) <= t_log], v[np.log(v) > t_log]
    dev = [np.abs(g - np.median(g)) for g in (lo, hi) if g.size]
    spread = 1.4826 * float(np.median(np.concatenate(dev)))
    low = float(np.median(lo)) if lo.size else math.nan
    high = float(np.median(hi)) if hi.size else math.nan
    if lo.size and hi.size:
        C, t = high - low, 0.5 * (low + high)
    else:
        C, t = 0.0, float(v.max())
    return {"t": float(t), "low": low, "high": high, "C": float(C), "spread": spread, "n": int(v.size)}


def sensed_eps(values) -> tuple[float, bool, dict]:
    """eps from the first coarse grid: ``(eps, feature_found, contrast)`` (module docstring).

    ``eps = max(C / 2, 3 s_w, MIN_CONTRAST V_lo / 2)``; found when ``C / 2 > 3 s_w`` and ``high / low >= 1 +
    MIN_CONTRAST``. ``values``: the coarse nodes' criterion values (any unit).
    """
    c = stiffness_contrast(values)
    eps = max(0.5 * c["C"], 3.0 * c["spread"], 0.5 * MIN_CONTRAST * c["low"])
    found = bool(0.5 * c["C"] > 3.0 * c["spread"] and c["low"] > 0 and c["high"] / c["low"] >= 1.0 + MIN_CONTRAST)
    return float(eps), found, c


# ----------------------------------------------------------------------------
# the probe: palpations on the estimated surface, with time and path bookkeeping


class _Odometer:
    """Simulated time and the robot's path over every simulation and transit."""

    def __init__(self):
        self.time = 0.0
        self.length = 0.0
        self.last = None
        self.by_stage: dict = {}

    def add(self, stage: str, positions: np.ndarray, duration: float) -> None:
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        length = float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1))) if len(pos) > 1 else 0.0
        if self.last is not None and len(pos):
            length += float(np.linalg.norm(pos[0] - self.last))
        if len(pos):
            self.last = pos[-1].copy()
        self.time += float(duration)
        self.length += length
        t, l_ = self.by_stage.get(stage, (0.0, 0.0))
        self.by_stage[stage] = (t + float(duration), l_ + length)


class _Probe:
    """``probe(point, normal)`` palpates with one compiled Palpator and records everything."""

    def __init__(self, tissue: Tissue, odometer: _Odometer, seed: int):
        from .palpation import Palpator

        self.palpator = Palpator(tissue, seed=seed)
        self.odometer = odometer
        self.records: list[PalpationRecord] = []
        self.stage = "coarse"
        self.cache: dict = {}

    def set_timing(self, **values) -> None:
        self.palpator.set_timing(**values)

    def palpate(self, point, normal):
        r = self.palpator.palpate(point, normal, log=["rig.world.y"])
        world = r.log["rig.world.y"]
        r.log = None
        self.odometer.add(self.stage, world, r.duration)
        contact = (r.point - r.contact_depth * r.normal) if math.isfinite(r.contact_depth) else np.full(3, np.nan)
        std = float(r.K_std_local[2, 2]) if np.all(np.isfinite(r.K_std_local)) else math.nan
        usable = not r.failed or r.status == "no convergence"
        self.records.append(PalpationRecord(self.stage, np.array(r.point), np.array(r.normal), np.array(r.K),
                                            float(r.V) if usable else math.nan, float(r.K_nn) if usable else math.nan,
                                            r.status, bool(r.failed), float(r.duration), contact,
                                            np.array(r.preload), std))
        return r

    def __call__(self, point, normal):
        key = (round(float(point[0]) / 1e-9), round(float(point[1]) / 1e-9))
        if key in self.cache:
            return self.cache.pop(key)
        return self.palpate(point, normal)


# ----------------------------------------------------------------------------
# stage 0 and 1: touch-down and shape scan


def _touchdown_points(area):
    """Where touch-downs are tried, in order: the centre, then the centres of the area's four quarters."""
    x0, x1, y0, y1 = area
    w, h = x1 - x0, y1 - y0
    return [(x0 + 0.5 * w, y0 + 0.5 * h)] + [(x0 + fx * w, y0 + fy * h) for fy in (0.25, 0.75) for fx in (0.25, 0.75)]


def _touchdown(probe: _Probe, area, home: float):
    """Palpate straight down from ``home`` (module docstring): (PalpationResult, contact point (3,), tries)."""
    z = np.array([0.0, 0.0, 1.0])
    s = probe.palpator.settings
    keep = {"approach_speed": s.approach_speed, "max_travel": s.max_travel}
    probe.set_timing(approach_speed=TOUCHDOWN_SPEED, max_travel=TOUCHDOWN_TRAVEL)
    probe.stage = "touchdown"
    points = _touchdown_points(area)
    tries, k, lowered = 0, 0, False
    try:
        while tries < TOUCHDOWN_TRIES:
            xy = points[k]
            tries += 1
            r = probe.palpate(np.array([xy[0], xy[1], home]) - s.standoff * z, z)
            pressed = r.phases.get("press")
            if r.status == "no contact" or pressed is None:
                k += 1
                if k == len(points):
                    if lowered:
                        break
                    k, lowered, home = 0, True, home - TOUCHDOWN_TRAVEL
                continue
            if pressed < 5e-3:
                home += TOUCHDOWN_TRAVEL
                continue
            if r.failed and r.status != "no convergence":
                raise ValueError(f"touch-down at ({xy[0]:g}, {xy[1]:g}) m failed: {r.status}")
            return r, r.point - r.contact_depth * z, tries
    finally:
        probe.set_timing(**keep)
        probe.stage = "coarse"
    raise ValueError(f"the touch-down found no surface under the area in {tries} tries (descending "
                     f"{TOUCHDOWN_TRAVEL / MM:g} mm from home_height and then from "
                     f"{TOUCHDOWN_TRAVEL / MM:g} mm lower): "
                     "is the area over the organ?")


def _tissue_kwargs(tissue: Tissue) -> dict:
    """The construction arguments that rebuild ``tissue`` inside the scan diagram (physics, not truth)."""
    p = tissue.params
    relax = tuple(float(v) for v in np.asarray(p["relaxation"]).reshape(-1))
    return dict(damping=float(p["damping"]), relaxation=None if relax[0] == relax[1] else relax,
                clefts=tissue.clefts, contact=tissue.contact, mass=float(p["mass"]),
                shear_ratio=float(p["shear_ratio"]), probe_radius=float(p["probe_radius"]))


def _scan_plan(area, e_w, origin, pattern, spacing, speed, a, b):
    uv = plane_area(area, e_w, origin)
    if pattern == "cycloid":
        path = CycloidPath(uv, spacing, speed, a=a, b=b, normal=e_w, origin=origin, gated=True)
    else:
        path = RasterPath(uv, spacing, speed, normal=e_w, origin=origin, gated=True)
    e_u, e_v, _ = tangent_frame(e_w)
    start = origin + uv[0] * e_u + path.lines()[0] * e_v
    if pattern == "cycloid":
        start = start - b * e_v
    return path, start


def _scan(tissue: Tissue, area, e_w, contact, pattern, spacing, speed, a, b, force, seed, odometer):
    """The shape scan from the touched point: (contact points, motion-space force, samples dict)."""
    xc, yc = 0.5 * (area[0] + area[1]), 0.5 * (area[2] + area[3])
    # the scan plane passes through the touched point, perpendicular to the a-priori normal
    z_origin = contact[2] - ((xc - contact[0]) * e_w[0] + (yc - contact[1]) * e_w[1]) / e_w[2]
    origin = np.array([xc, yc, z_origin])
    path, start = _scan_plan(area, e_w, origin, pattern, spacing, speed, a, b)
    x0 = start + SCAN_CLEARANCE * e_w
    p = tissue.params
    d = shape_diagram(tissue.surface, tissue.stiffness, path, normal=e_w, force=force, friction=float(p["friction"]),
                      seed=seed, noise=FILTERED_FORCE_NOISE, x0=x0, tissue=_tissue_kwargs(tissue))
    logged = ["rig.robot.p", "rig.ctrl.mode", "rig.ctrl.normal_force", "rig.ctrl.motion_force", "path.line"]
    sim = d.compile(log=logged, log_every=int(round(1e-3 / BASE_PERIOD)), progress=False, specialize=True)
    started = time.perf_counter()
    res = sim.run(duration=1.2 * path.duration() + 60.0)
    wall = time.perf_counter() - started
    duration = float(sim.k * sim.dt)
    robot = res["rig.robot.p"]
    odometer.add("scan", robot, duration)
    on = float(d.blocks["rig"].blocks["ctrl"].params["contact_fraction"]) * force
    fn = res["rig.ctrl.normal_force"][:, 0]
    contact_mask = (res["rig.ctrl.mode"][:, 0] == FORCE_CONTROL) & (fn >= on)
    pts = robot[contact_mask]
    motion = np.linalg.norm(res["rig.ctrl.motion_force"][contact_mask], axis=1)
    info = {"pattern": pattern, "force": force, "spacing": spacing, "simulated_s": duration, "wall_s": wall,
            "contact_points": int(pts.shape[0]), "retractions": int(sim.get_state("rig.ctrl")["retractions"]),
            "stopped_by": sim.stopped_by, "start": start, "origin": origin}
    return pts, motion, info


def _fit_surface(points, area, grid_step=GRID_STEP, smoothness=1.0):
    """Robust gridfit of the contact points inside the area (module docstring).

    Returns (x nodes, y nodes, Z, fit_std, points used, fallen points (k, 3)).
    """
    from scipy.interpolate import RegularGridInterpolator
    from scipy.spatial import cKDTree

    x0, x1, y0, y1 = area
    inside = (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
    pts = points[inside]
    if pts.shape[0] < 20:
        raise ValueError(f"the scan left {pts.shape[0]} contact points inside the area; nothing to fit "
                         "(is the area on the organ?)")
    xn = np.linspace(x0, x1, max(3, int(round((x1 - x0) / grid_step)) + 1))
    yn = np.linspace(y0, y1, max(3, int(round((y1 - y0) / grid_step)) + 1))
    use = np.ones(pts.shape[0], dtype=bool)
    for _ in range(OUTLIER_PASSES):
        Z = gridfit(pts[use, 0], pts[use, 1], pts[use, 2], xn, yn, smoothness)
        resid = pts[:, 2] - RegularGridInterpolator((yn, xn), Z)(np.column_stack([pts[:, 1], pts[:, 0]]))
        scale = 1.4826 * float(np.median(np.abs(resid[use] - np.median(resid[use]))))
        limit = max(OUTLIER_SIGMAS * scale, OUTLIER_FLOOR)
        new = np.abs(resid) <= limit
        if new.sum() < 20 or np.array_equal(new, use):
            break
        use = new
    fallen = pts[(~use) & (resid < -FALL_DEPTH)]
    resid, pts = resid[use], pts[use]
    gx, gy = np.meshgrid(xn, yn)
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    tree = cKDTree(pts[:, :2])
    fit_std = np.full(nodes.shape[0], np.nan)
    for i, near in enumerate(tree.query_ball_point(nodes, UNCERTAINTY_RADIUS)):
        if len(near) >= 10:
            fit_std[i] = math.sqrt(float(np.mean(resid[near] ** 2)))
    ok = np.isfinite(fit_std)
    if not ok.any():
        fit_std[:] = math.sqrt(float(np.mean(resid ** 2)))
    elif not ok.all():
        fill = cKDTree(nodes[ok]).query(nodes[~ok])[1]
        fit_std[~ok] = fit_std[ok][fill]
    return xn, yn, Z, fit_std.reshape(Z.shape), int(pts.shape[0]), fallen


def _deflection(surface: SurfaceEstimate, force: float, knn_grid, rel_err_grid):
    nz = surface.fit_nz
    d = force / (np.asarray(knn_grid) * nz)
    s = np.sqrt(surface.fit_std ** 2 + (d * np.maximum(rel_err_grid, MIN_RELATIVE_K_ERROR)) ** 2)
    return d, s


def _linear(points, values, q):
    """Linear interpolation on the Delaunay triangulation of ``points`` at ``q`` (NaN outside the hull).

    matplotlib's triangulation and its trapezoid-map point location: robust and fast where
    nodes and queries lie on common lattice lines (scipy's simplex walk is very slow there).
    """
    import matplotlib.tri as mtri

    out = np.full(q.shape[0], np.nan)
    try:
        tri = mtri.Triangulation(points[:, 0], points[:, 1])
        f = mtri.LinearTriInterpolator(tri, values)
    except (ValueError, RuntimeError):  # fewer than 3 nodes, or all on a line
        return out
    v = f(q[:, 0], q[:, 1])
    mask = np.ma.getmaskarray(v)
    out[~mask] = np.ma.getdata(v)[~mask]
    return out


def _palpated_knn(surface: SurfaceEstimate, records, smoothing: float):
    """(K_nn, relative error) on the surface's grid from the palpated nodes (module docstring's deflection rule).

    Per node the median of the positive K_nn of its 5 nearest nodes (itself included); their
    compliance ``1 / K_nn`` interpolated linearly between the nodes (Delaunay; the nearest node
    outside their hull), then smoothed by a Gaussian of standard deviation ``smoothing`` (m).
    """
    from scipy.ndimage import gaussian_filter
    from scipy.spatial import cKDTree

    good = [r for r in records if math.isfinite(r.K_nn) and r.K_nn > 0 and r.stage in ("coarse", "kernel")]
    if not good:
        return None
    pts = np.array([r.xy for r in good])
    knn = np.array([r.K_nn for r in good])
    tree = cKDTree(pts)
    k = min(MEDIAN_NODES, len(good))
    idx = tree.query(pts, k=k)[1].reshape(len(good), k)
    knn = np.median(knn[idx], axis=1)
    compliance = 1.0 / knn
    rel = np.array([r.K_nn_std / r.K_nn if math.isfinite(r.K_nn_std) else MIN_RELATIVE_K_ERROR for r in good])
    gx, gy = np.meshgrid(surface.x, surface.y)
    q = np.column_stack([gx.ravel(), gy.ravel()])
    near = tree.query(q)[1]
    c = _linear(pts, compliance, q)
    c = np.where(np.isfinite(c), c, compliance[near]).reshape(gx.shape)
    c = gaussian_filter(c, smoothing / float(np.mean(np.diff(surface.x))), mode="nearest")
    return 1.0 / c, rel[near].reshape(gx.shape)


# ----------------------------------------------------------------------------
# features: a stiffness boundary


def _crossing(a, b, Va, Vb, t):
    """Where V = t on the segment a-b, linear in V (clipped to the segment)."""
    if not (math.isfinite(Va) and math.isfinite(Vb)) or Va == Vb:
        return 0.5 * (np.asarray(a) + np.asarray(b))
    s = float(np.clip((t - Va) / (Vb - Va), 0.0, 1.0))
    return np.asarray(a) + s * (np.asarray(b) - np.asarray(a))


def _edge_distance(p, area) -> float:
    x0, x1, y0, y1 = area
    return float(min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1]))


def _inside(p, area, tol=1e-12) -> bool:
    x0, x1, y0, y1 = area
    return x0 - tol <= p[0] <= x1 + tol and y0 - tol <= p[1] <= y1 + tol


def _boundary_start(ks: KernelSearchResult, t: float, area, margin: float):
    """(start (2,), heading (2,), m (2, towards hard)) from the finest exceeding pairs across t, or None.

    The start is the crossing nearest the area's edge among those at least ``margin`` inside it
    (the deepest one if none is).
    """
    pairs = [(a, b, lev) for a, b, lev in ks.pairs
             if np.isfinite(ks.criterion[a]) and np.isfinite(ks.criterion[b])
             and (ks.criterion[a] > t) != (ks.criterion[b] > t)]
    if not pairs:
        return None
    finest = max(lev for _, _, lev in pairs)
    pairs = [p for p in pairs if p[2] == finest]
    cross = np.array([_crossing(ks.positions[a], ks.positions[b], ks.criterion[a], ks.criterion[b], t)
                      for a, b, _ in pairs])
    depth = np.array([_edge_distance(c, area) for c in cross])
    inner = depth >= margin
    k = int(np.argmin(np.where(inner, depth, np.inf))) if inner.any() else int(np.argmax(depth))
    start = cross[k]
    a, b, _ = pairs[k]
    hard, soft = (b, a) if ks.criterion[b] > t else (a, b)
    across = ks.positions[hard] - ks.positions[soft]
    across = across / np.linalg.norm(across)
    near = cross[np.linalg.norm(cross - start, axis=1) <= 1.5 * ks.step_max]
    if near.shape[0] >= 2:
        c = near - near.mean(axis=0)
        heading = np.linalg.svd(c, full_matrices=False)[2][0]
    else:
        heading = np.array([-across[1], across[0]])
    centre = np.array([0.5 * (area[0] + area[1]), 0.5 * (area[2] + area[3])])
    if heading @ (centre - start) < 0:
        heading = -heading
    m = np.array([-heading[1], heading[0]])
    if m @ across < 0:
        m = -m
    return start, heading / np.linalg.norm(heading), m


class _Side:
    """V at a point of the plane, palpated on the estimated surface; which side of t it is on."""

    def __init__(self, probe: _Probe, surface: SurfaceEstimate, t: float):
        self.probe, self.surface, self.t = probe, surface, t

    def __call__(self, xy):
        z = float(self.surface.height(xy[0], xy[1]))
        n = np.asarray(self.surface.normal(xy[0], xy[1])).reshape(3)
        r = self.probe(np.array([xy[0], xy[1], z]), n)
        usable = not r.failed or r.status == "no convergence"
        V = stiffness_volume(r.K) if usable else math.nan
        return V


def _correct(side: _Side, p, m, mu_c, tol, area, max_out=4):
    """Corrector: bracket the crossing from p across m (towards the other side) and bisect (module docstring).

    Returns (node (2,), (hard end, soft end), palpations, reason or None).
    """
    t = side.t
    q0 = np.asarray(p, dtype=np.float64)
    V0 = side(q0)
    if not math.isfinite(V0):
        return None, None, "palpation_failed"
    s0 = V0 > t
    p0, Vp = q0.copy(), V0
    q1, V1, why = None, None, "feature_lost"
    for direction in ((-m if s0 else m), (m if s0 else -m)):
        q0, V0 = p0, Vp
        for _ in range(max_out):
            q = q0 + mu_c * direction
            if not _inside(q, area, tol=2 * mu_c):
                why = "left_area"
                break
            Vq = side(q)
            if not math.isfinite(Vq):
                why = "palpation_failed"
                break
            if (Vq > t) != s0:
                q1, V1 = q, Vq
                break
            q0, V0 = q, Vq
        if q1 is not None:
            break
    if q1 is None:
        return None, None, why
    while np.linalg.norm(q1 - q0) > tol * (1 + 1e-9):
        qm = 0.5 * (q0 + q1)
        Vm = side(qm)
        if not math.isfinite(Vm):
            break
        if (Vm > t) == s0:
            q0, V0 = qm, Vm
        else:
            q1, V1 = qm, Vm
    node = _crossing(q0, q1, V0, V1, t)
    hard, soft = (q0, q1) if s0 else (q1, q0)
    return node, (hard, soft), None


def follow_boundary(side: _Side, start, heading, m, mu_p: float, tol: float, area, max_length: float):
    """Follow the stiffness boundary from ``start`` (module docstring): (path (n, 2), brackets, reason)."""
    mu_c = 0.5 * mu_p
    node, bracket, reason = _correct(side, start, m, mu_c, tol, area)
    if node is None:
        return np.zeros((0, 2)), [], "no_boundary_at_start" if reason == "feature_lost" else reason
    first = node.copy()
    m0 = m.copy()

    def walk(node, h, m, bracket):
        path, brackets = [node], [bracket]
        travelled, reason = 0.0, "max_length"
        while travelled < max_length:
            new, why = None, "left_area"
            for turn in TURNS:
                c, s_ = math.cos(turn), math.sin(turn)
                # turn towards the hard side first (m is h turned +90 deg or -90 deg)
                sign = 1.0 if (m @ np.array([-h[1], h[0]])) > 0 else -1.0
                ht = np.array([c * h[0] - sign * s_ * h[1], sign * s_ * h[0] + c * h[1]])
                p = node + mu_p * ht
                if not _inside(p, area):
                    why = "left_area"
                    if turn == 0.0:
                        break
                    continue
                mt = np.array([-ht[1], ht[0]])
                if mt @ m < 0:
                    mt = -mt
                new, br, why = _correct(side, p, mt, mu_c, tol, area)
                if new is not None or why != "feature_lost":
                    break
            if new is None:
                reason = why
                break
            step = new - node
            if np.linalg.norm(step) < 1e-9:
                reason = "stalled"
                break
            travelled += float(np.linalg.norm(step))
            h = step / np.linalg.norm(step)
            m = np.array([-h[1], h[0]])
            if m @ (br[0] - br[1]) < 0:
                m = -m
            node = new
            path.append(node)
            brackets.append(br)
            if len(path) >= 4 and np.linalg.norm(node - first) < mu_p:
                path.append(first.copy())
                reason = "closed"
                break
        return path, brackets, reason

    path, brackets, reason = walk(node, np.asarray(heading, dtype=np.float64), m0, bracket)
    if reason != "closed" and _edge_distance(first, area) > mu_p:
        back, back_brackets, back_reason = walk(first, -np.asarray(heading, dtype=np.float64), m0, bracket)
        path = back[::-1] + path[1:]
        brackets = back_brackets[::-1] + brackets[1:]
        reason = f"{back_reason} / {reason}"
    return np.array(path), brackets, reason


# ----------------------------------------------------------------------------
# features: a groove of the fitted surface


def find_groove(surface: SurfaceEstimate, area, spacing: float, fallen=None, probe_radius: float = PROBE_RADIUS):
    """The groove rule of the module docstring: dict(start, heading, nodes, kind, ...) or None.

    ``fallen``: (k, 3) scan points dropped far below the fit (where the probe fell in).
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    x0, x1, y0, y1 = area
    gx, gy = np.meshgrid(surface.x, surface.y)
    inner = (gx >= x0 + MM) & (gx <= x1 - MM) & (gy >= y0 + MM) & (gy <= y1 - MM)
    if inner.sum() < 9:
        return None
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    zxx, zxy, zyy = surface.hessian(gx, gy)
    dx, dy = surface.gradient(gx, gy)
    lam = 0.5 * (zxx + zyy) + np.sqrt(np.maximum(0.0, 0.25 * (zxx - zyy) ** 2 + zxy ** 2))
    kappa = lam / (1.0 + dx ** 2 + dy ** 2) ** 1.5
    k_in = kappa[inner]
    med = float(np.median(k_in))
    mad = float(np.median(np.abs(k_in - med)))
    thr = max(med + GROOVE_MAD_FACTOR * 1.4826 * mad, 1.0 / (10.0 * probe_radius))
    curved = inner & (kappa > thr)
    fell = np.zeros_like(curved)
    n_fallen = 0 if fallen is None else int(np.asarray(fallen).reshape(-1, 3).shape[0])
    if n_fallen >= MIN_FALLEN:
        d = cKDTree(np.asarray(fallen).reshape(-1, 3)[:, :2]).query(nodes)[0].reshape(gx.shape)
        fell = d <= float(np.mean(np.diff(surface.x)))
    best = None
    for kind, mask in (("cleft", fell), ("groove", curved)):
        if not mask.any():
            continue
        labels, n = ndimage.label(mask, structure=np.ones((3, 3)))
        sizes = ndimage.sum(mask, labels, index=np.arange(1, n + 1))
        comp = labels == int(np.argmax(sizes)) + 1
        pts = np.column_stack([gx[comp], gy[comp]])
        if pts.shape[0] < 3:
            continue
        axis = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][0]
        proj = (pts - pts.mean(axis=0)) @ axis
        extent = float(proj.max() - proj.min())
        if extent < 2 * spacing:
            continue
        depth = math.inf
        if kind == "groove":
            dist = cKDTree(pts).query(nodes)[0].reshape(gx.shape)
            ring = inner & ~mask & (dist <= 2 * spacing)
            if ring.sum() < 3:
                continue
            A = np.column_stack([np.ones(ring.sum()), gx[ring], gy[ring]])
            coef = np.linalg.lstsq(A, surface.Z[ring], rcond=None)[0]
            depth = float(np.median(coef[0] + coef[1] * gx[comp] + coef[2] * gy[comp] - surface.Z[comp]))
            if depth < 3.0 * float(np.max(surface.height_std_grid)):
                continue
        # the end nearest the area's edge: the centroid of the nodes within one spacing of it along the axis
        ends = [proj <= proj.min() + spacing, proj >= proj.max() - spacing]
        centroids = [pts[e].mean(axis=0) for e in ends]
        k = int(np.argmin([_edge_distance(c, area) for c in centroids]))
        start = centroids[k]
        near = pts[np.linalg.norm(pts - start, axis=1) <= 2 * spacing]
        heading = np.linalg.svd(near - near.mean(axis=0), full_matrices=False)[2][0] if near.shape[0] >= 2 else axis
        if heading @ (pts.mean(axis=0) - start) < 0:
            heading = -heading
        best = {"kind": kind, "start": start, "heading": heading / np.linalg.norm(heading), "nodes": pts,
                "kappa_threshold": thr, "depth": depth, "extent": extent, "fallen_points": n_fallen}
        break
    return best


def _follow_groove(tissue, surface, groove, area, cleft_depth, seed, odometer, probe: _Probe):
    from .cleft import CleftFollower, CleftSettings

    xy = groove["start"]
    z = float(surface.height(xy[0], xy[1]))
    start = np.array([xy[0], xy[1], z - cleft_depth])
    heading = np.r_[groove["heading"], 0.0]
    distance = 2.0 * ((area[1] - area[0]) + (area[3] - area[2]))
    follower = CleftFollower(tissue, CleftSettings())
    started = time.perf_counter()
    r = follower.run(start, heading, distance, seed=seed, log=["rig.world.y"], score=False)
    wall = time.perf_counter() - started
    odometer.add("cleft", r.log["rig.world.y"], r.duration)
    r.log = None
    for i in range(r.n_nodes):
        K = r.stiffness[i]
        if np.all(np.isfinite(K)):
            probe.records.append(PalpationRecord(
                "cleft", r.path[i].copy(), np.array([0.0, 0.0, 1.0]), K.copy(), stiffness_volume(K), float(K[2, 2]),
                "ok" if r.valid[i] else "no cleft", not bool(r.valid[i]), math.nan, np.full(3, np.nan),
                np.full(3, np.nan)))
    path = r.path[r.followed] if r.followed.any() else r.path[:1]
    return Feature("groove", start, heading, path, r.reason, cleft=r), wall


# ----------------------------------------------------------------------------
# explore


def explore(tissue: Tissue, area, *, normal=(0.0, 0.0, 1.0), pattern: str = "cycloid", spacing: float = 2.0 * MM,
            levels: int = 2, force: float | None = None, eps: float | None = None, step_min: float | None = None,
            follow: bool = True, max_follow_length: float | None = None, cleft_depth: float = CLEFT_DEPTH,
            home_height: float = HOME_HEIGHT, probe_radius: float = PROBE_RADIUS, scan_speed: float = SCAN_SPEED,
            seed: int = 0, progress=None) -> ExplorationResult:
    """Explore ``area`` of an unknown organ: shape, stiffness on the estimated surface, features (module docstring).

    Args:
        tissue: a ``palpate.plants.Tissue`` (simulated; only sensed data are used).
        area: ``(x_min, x_max, y_min, y_max)`` in m, the operator's region of interest.
        normal: the a-priori normal the scan is planned with (default the robot's z).
        pattern: "cycloid" (default) or "raster". spacing: scan line spacing, m.
        levels: kernel-search levels (step_max = 2^levels step_min; the paper's 2).
        force, eps, step_min: None (default) for the sensed rules; a number overrides
            one (N; the criterion's unit, (N/m)^3 for V; m).
        follow: follow the features found (default True).
        max_follow_length: longest boundary walk, m (default the area's perimeter).
        cleft_depth: insertion depth of the cleft follower below the estimated surface, m.
        home_height: world z the touch-down starts from, m. probe_radius: the probe's, m.
        scan_speed: tangential scan speed, m/s. seed: noise seeds of every sensor.
        progress: optional ``progress(stage: str, detail: str)`` callback.

    Returns an :class:`ExplorationResult`. Raises ValueError naming a bad argument.
    """
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue must be a plants.Tissue, got {type(tissue).__name__}")
    area = _area(area)
    e_w = _normal(normal)
    if abs(e_w[2]) < 0.2:
        raise ValueError(f"normal must point up from the organ (z component >= 0.2 of its length), got {normal!r}")
    if e_w[2] < 0:
        e_w = -e_w
    if pattern not in ("cycloid", "raster"):
        raise ValueError(f"pattern must be 'cycloid' or 'raster', got {pattern!r}")
    spacing = _positive("spacing", spacing)
    if isinstance(levels, bool) or not isinstance(levels, (numbers.Integral, np.integer)) or not 0 <= levels <= 4:
        raise ValueError(f"levels must be an integer in [0, 4], got {levels!r}")
    levels = int(levels)
    if force is not None:
        force = _positive("force", force, "N")
        if force >= 0.15:
            raise ValueError(f"force must be below the scan controller's 0.15 N force limit, got {force!r}")
    if eps is not None:
        if isinstance(eps, bool) or not isinstance(eps, (numbers.Real, np.generic)) \
                or not (math.isfinite(eps) and eps >= 0):
            raise ValueError(f"eps must be a finite number >= 0 (the criterion's unit), got {eps!r}")
        eps = float(eps)
    if step_min is not None:
        step_min = _positive("step_min", step_min)
        if step_min * 2 ** levels > min(area[1] - area[0], area[3] - area[2]) + 1e-12:
            raise ValueError(f"step_min = {step_min:g} m gives step_max = 2^levels step_min = "
                             f"{step_min * 2 ** levels:g} m, larger than the area's shorter side")
    if max_follow_length is not None:
        max_follow_length = _positive("max_follow_length", max_follow_length)
    cleft_depth = _positive("cleft_depth", cleft_depth)
    probe_radius = _positive("probe_radius", probe_radius)
    scan_speed = _positive("scan_speed", scan_speed, "m/s")
    if isinstance(home_height, bool) or not isinstance(home_height, (numbers.Real, np.generic)) \
            or not math.isfinite(home_height):
        raise ValueError(f"home_height must be a finite height in m, got {home_height!r}")
    if isinstance(seed, bool) or not isinstance(seed, (numbers.Integral, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    say = progress if callable(progress) else (lambda stage, detail: None)
    started = time.perf_counter()
    walls: dict = {}
    odo = _Odometer()
    probe = _Probe(tissue, odo, int(seed))
    a_cyc, b_cyc = 1e-3 / math.pi, 2e-3

    # 0. touch-down at the area's centre
    t0 = time.perf_counter()
    xc, yc = 0.5 * (area[0] + area[1]), 0.5 * (area[2] + area[3])
    td, contact0, tries = _touchdown(probe, area, float(home_height))
    K0 = np.asarray(td.K)
    K0_nn = float(td.K_nn)
    P0_n = float(td.preload_local[2])
    delta0 = P0_n / K0_nn if (K0_nn > 0 and P0_n > 0) else probe.palpator.settings.depth
    walls["touchdown"] = time.perf_counter() - t0
    say("touchdown", f"contact at z = {contact0[2] / MM:.2f} mm, K_nn {K0_nn / 1e3:.3g} N/mm")

    # 1. shape scan and fit
    t0 = time.perf_counter()
    F_d = sensed_force(K0_nn) if force is None else force
    pts, motion, scan_info = _scan(tissue, area, e_w, contact0, pattern, spacing, scan_speed, a_cyc, b_cyc, F_d,
                                   int(seed), odo)
    kept = motion <= MOTION_FORCE_THRESHOLD if pattern == "cycloid" else np.ones(len(pts), dtype=bool)
    xn, yn, Z, fit_std, used, fallen = _fit_surface(pts[kept], area)
    surface = SurfaceEstimate(xn, yn, Z, 0.0, fit_std, fit_std, used)
    rel0 = (float(td.K_std_local[2, 2]) / K0_nn) if (np.isfinite(td.K_std_local[2, 2]) and K0_nn > 0) else 0.0
    d, s = _deflection(surface, F_d, np.full(Z.shape, K0_nn), np.full(Z.shape, rel0))
    surface.set_deflection(d, s)
    scan_info.update(points=int(kept.sum()), points_in_area=used,
                     kept_fraction=float(kept.mean()) if len(kept) else 0.0,
                     fallen=int(fallen.shape[0]))
    walls["scan"] = time.perf_counter() - t0
    say("scan", f"{used} points, deflection {float(np.mean(d)) / MM:.3g} mm")

    # 2. stiffness search on the estimated surface
    t0 = time.perf_counter()
    sd = min(float(np.max(surface.height_std_grid)), MAX_HEIGHT_STD)
    standoff, travel = 1.0 * MM + 3.0 * sd, 3.0 * MM + 6.0 * sd
    probe.set_timing(standoff=standoff, max_travel=travel)
    if step_min is None:
        smin, smax, search_area = sensed_steps(area, delta0, probe_radius, levels)
    else:
        smin, smax = step_min, step_min * 2 ** levels
        search_area = _centred(area, smax)
    nx = int(round((search_area[1] - search_area[0]) / smax))
    ny = int(round((search_area[3] - search_area[2]) / smax))
    coarse = []
    for r_, j in enumerate(range(ny + 1)):
        cols = list(range(nx + 1))
        coarse += [(i, j) for i in (cols if r_ % 2 == 0 else cols[::-1])]
    probe.stage = "coarse"
    V_coarse = []
    for i, j in coarse:
        x, y = search_area[0] + i * smax, search_area[2] + j * smax
        point = np.array([x, y, float(surface.height(x, y))])
        n_ = np.asarray(surface.normal(x, y)).reshape(3)
        r = probe.palpate(point, n_)
        usable = not r.failed or r.status == "no convergence"
        V_coarse.append(stiffness_volume(r.K) if usable else math.nan)
        probe.cache[(round(x / 1e-9), round(y / 1e-9))] = r
    # the deflection from the palpated normal stiffness, refreshed while the search places its nodes
    def refresh(*_):
        near = _palpated_knn(surface, probe.records, smin)
        if near is not None:
            surface.set_deflection(*_deflection(surface, F_d, near[0], near[1]))

    refresh()
    eps_sensed, found_coarse, contrast = sensed_eps(V_coarse)
    eps_used = eps_sensed if eps is None else eps
    probe.stage = "kernel"
    ks = kernel_search(tissue, search_area, smin, smax, eps_used, palpate=probe, surface=surface, progress=refresh)
    probe.cache.clear()
    final = stiffness_contrast(ks.criterion)
    _, found, _ = sensed_eps(ks.criterion)
    threshold = final["t"]
    walls["kernel_search"] = time.perf_counter() - t0
    say("kernel_search", f"{ks.n_nodes} nodes, eps {eps_used:.3g}, feature {found}")

    refresh()

    # 3. features
    t0 = time.perf_counter()
    features, notes = [], []
    max_len = 2.0 * ((area[1] - area[0]) + (area[3] - area[2])) if max_follow_length is None else max_follow_length
    if found:
        begin = _boundary_start(ks, threshold, area, smin)
        if begin is None:
            notes.append("two materials, but no exceeding pair of the search straddles the threshold: "
                         "no boundary to start from")
        elif follow:
            probe.stage = "boundary"
            side = _Side(probe, surface, threshold)
            path2, brackets, reason = follow_boundary(side, begin[0], begin[1], begin[2], smin, 0.25 * smin, area,
                                                      max_len)
            start3 = np.r_[begin[0], float(surface.height(*begin[0]))]
            path3 = np.column_stack([path2, surface.height(path2[:, 0], path2[:, 1])]) if len(path2) else \
                np.zeros((0, 3))
            features.append(Feature("boundary", start3, np.r_[begin[1], 0.0], path3, reason, nodes=brackets))
            notes.append(f"a stiffness boundary, followed for {path3.shape[0]} nodes ({reason})")
        else:
            notes.append("a stiffness boundary (not followed: follow=False)")
    else:
        notes.append("no stiffness boundary: the palpated stiffness shows one material")
    groove = find_groove(surface, area, spacing, fallen, probe_radius)
    if groove is not None:
        if follow:
            feat, _ = _follow_groove(tissue, surface, groove, area, cleft_depth, int(seed), odo, probe)
            features.append(feat)
            what = "a groove of the fitted surface" if groove["kind"] == "groove" else \
                "a cleft (the scan's probe fell in along it)"
            notes.append(f"{what}, followed as a cleft for {feat.path.shape[0]} nodes ({feat.reason})")
        else:
            notes.append("a groove of the fitted surface (not followed: follow=False)")
    else:
        notes.append("no groove in the fitted surface")
    walls["features"] = time.perf_counter() - t0
    note = "; ".join(notes) + "."
    if not features:
        note = "No feature followed: " + note
    say("features", note)

    rules = {"force": F_d, "force_rule": "sensed" if force is None else "given", "touchdown_K_nn": K0_nn,
             "touchdown_indentation": delta0, "touchdown_tries": tries, "touchdown_contact": contact0,
             "contact_radius": math.sqrt(probe_radius * delta0), "step_min": smin, "step_max": smax,
             "levels": levels, "search_area": search_area, "eps": eps_used, "eps_sensed": eps_sensed,
             "eps_rule": "sensed" if eps is None else "given", "coarse_contrast": contrast,
             "coarse_feature": found_coarse, "standoff": standoff, "max_travel": travel,
             "height_std_max": sd, "mu_p": smin, "mu_c": 0.5 * smin, "boundary_tol": 0.25 * smin,
             "groove": None if groove is None else {k: v for k, v in groove.items() if k != "nodes"},
             "cleft_depth": cleft_depth}
    stages = {k: {"simulated_s": v[0], "path_m": v[1]} for k, v in odo.by_stage.items()}
    for k, v in walls.items():
        stages.setdefault(k, {})["wall_s"] = v
    return ExplorationResult(area=area, surface=surface, stiffness=_light(ks), threshold=threshold,
                             stiffness_feature=found, features=features, features_note=note,
                             palpations=probe.records, rules=rules, simulated_time=odo.time, path_length=odo.length,
                             scan=scan_info, wall_time=time.perf_counter() - started, stages=stages)


def _centred(area, step_max):
    x0, x1, y0, y1 = area

    def c(lo, hi):
        n = int(math.floor((hi - lo) / step_max + 1e-9))
        pad = 0.5 * ((hi - lo) - n * step_max)
        return lo + pad, lo + pad + n * step_max

    sx, sy = c(x0, x1), c(y0, y1)
    return sx[0], sx[1], sy[0], sy[1]


def _light(ks: KernelSearchResult) -> KernelSearchResult:
    """The search result without its per-node PalpationResult objects (they are in ``palpations``)."""
    ks.details = []
    return ks


# ----------------------------------------------------------------------------
# scoring: the truth, after the run


@dataclass
class ExplorationScore:
    """An exploration against the ground truth (lengths in m; rates as fractions).

    surface_max_error, surface_rms_error: of ``surface_height - true height`` over the
    fitted grid's nodes inside the area; surface_max_error_uncorrected: the same for
    the raw fit (before the deflection was added back). misclassified_rate: fraction
    of the kernel search's full-resolution grid nodes (step_min lattice) whose
    ``is_stiff`` differs from the truth; grid_nodes: their number. feature_path_error:
    the largest distance of a followed node to its true feature (the stiffness
    boundary for "boundary", the nearest cleft's curve for "groove"); NaN with no
    followed feature; feature_errors: per feature (kind, max, rms, nodes).
    false_features: followed features with no true feature of their kind.
    """

    surface_max_error: float
    surface_rms_error: float
    surface_max_error_uncorrected: float
    misclassified_rate: float
    grid_nodes: int
    feature_path_error: float
    feature_errors: list
    false_features: int
    palpations: int
    simulated_time: float
    path_length: float

    def as_dict_mm(self) -> dict:
        """The headline numbers in the summary's units (mm, fractions, s, m)."""
        def mm(v):
            return None if v is None or not math.isfinite(v) else 1e3 * v
        return {"surface_max_error_mm": mm(self.surface_max_error), "surface_rms_error_mm": mm(self.surface_rms_error),
                "surface_max_error_uncorrected_mm": mm(self.surface_max_error_uncorrected),
                "misclassified_rate": self.misclassified_rate, "grid_nodes": self.grid_nodes,
                "feature_path_error_mm": mm(self.feature_path_error),
                "feature_errors": [{"kind": k, "max_mm": mm(a), "rms_mm": mm(b), "nodes": n}
                                   for k, a, b, n in self.feature_errors],
                "false_features": self.false_features, "palpations": self.palpations,
                "simulated_s": self.simulated_time, "path_length_m": self.path_length}


def _truth_parts(truth):
    """(height(x, y), hard(x, y) or None, boundary points (m, 2) or None, cleft curves) of a phantom or Tissue."""
    surface = getattr(truth, "surface", None)
    if surface is None:
        raise ValueError(f"truth must be a plants.Tissue or a phantom of plants.phantoms, got {type(truth).__name__}")
    height = getattr(truth, "true_height", None) or surface.height
    clefts = list(getattr(truth, "clefts", ()) or ())
    if getattr(truth, "cleft", None) is not None:
        clefts.append(truth.cleft)
    return height, surface, clefts


def _true_volume(truth, x, y):
    """V of the contact stiffness a palpation should estimate, at points (x, y)."""
    if hasattr(truth, "contact_stiffness"):
        K = np.array([truth.contact_stiffness(a, b) for a, b in zip(np.ravel(x), np.ravel(y), strict=True)])
    else:
        stiff = truth.stiffness
        if stiff.is_tensor:
            K = np.asarray(stiff.tensor(np.ravel(x), np.ravel(y))).reshape(-1, 3, 3)
        else:
            from palpate.plants.contact import MINDLIN_SHEAR_RATIO

            n = np.asarray(truth.surface.normal(np.ravel(x), np.ravel(y))).reshape(-1, 3)
            k = np.asarray(stiff.tensor(np.ravel(x), np.ravel(y))).reshape(-1, 3, 3)[:, 0, 0]
            nn = np.einsum("ni,nj->nij", n, n)
            K = k[:, None, None] * (nn + MINDLIN_SHEAR_RATIO * (np.eye(3) - nn))
    return np.abs(np.linalg.det(K)).reshape(np.shape(x))


def score_exploration(result: ExplorationResult, truth, resolution: float = 0.05 * MM) -> ExplorationScore:
    """Score ``result`` against the ground truth of ``truth`` (a ``palpate.plants.Tissue`` or a phantom).

    The truth: heights from the phantom's exact ``true_height`` when it has one,
    else its HeightMap; the stiffer material from ``is_hard`` (the two-material
    phantom) or, for anything else, where V of the true contact stiffness (Eq. 18)
    exceeds the two-means threshold of its values on a ``resolution`` grid over the
    area (no stiffer material when those values vary by less than ``MIN_CONTRAST``);
    the true boundary is that region's edge; clefts are the phantom's or Tissue's.
    """
    if not isinstance(result, ExplorationResult):
        raise ValueError(f"result must be an ExplorationResult, got {type(result).__name__}")
    height, surface, clefts = _truth_parts(truth)
    x0, x1, y0, y1 = result.area
    s = result.surface
    gx, gy = np.meshgrid(s.x, s.y)
    z_true = np.asarray(height(gx, gy), dtype=np.float64)
    err = s.Z - z_true
    err_raw = s.Z_fit - z_true
    # the stiffer material
    fx = np.arange(x0, x1 + 0.5 * resolution, resolution)
    fy = np.arange(y0, y1 + 0.5 * resolution, resolution)
    qx, qy = np.meshgrid(fx, fy)
    if hasattr(truth, "is_hard"):
        fine_hard = np.asarray(truth.is_hard(qx, qy), dtype=bool)

        def hard(x, y):
            return np.asarray(truth.is_hard(x, y), dtype=bool)
    else:
        coarse = max(resolution, 0.1 * MM)
        cx = np.linspace(x0, x1, int(round((x1 - x0) / coarse)) + 1)
        cy = np.linspace(y0, y1, int(round((y1 - y0) / coarse)) + 1)
        qx, qy = np.meshgrid(cx, cy)
        V = _true_volume(truth, qx, qy)
        t = two_means_threshold(V)
        lo, hi = V[V <= t], V[V > t]
        contrast = bool(lo.size and hi.size and hi.mean() / lo.mean() >= 1 + MIN_CONTRAST)
        fine_hard = (V > t) if contrast else np.zeros(V.shape, dtype=bool)

        def hard(x, y):
            if not contrast:
                return np.zeros(np.shape(x), dtype=bool)
            return _true_volume(truth, x, y) > t
    ks = result.stiffness
    lx, ly = ks.full_grid()
    lqx, lqy = np.meshgrid(lx, ly)
    mis = float(np.mean(result.is_stiff(lqx, lqy) != hard(lqx, lqy)))
    # true boundary: edge cells of the fine mask
    edge = np.zeros_like(fine_hard)
    edge[:, :-1] |= fine_hard[:, :-1] != fine_hard[:, 1:]
    edge[:-1, :] |= fine_hard[:-1, :] != fine_hard[1:, :]
    boundary = np.column_stack([qx[edge], qy[edge]]) if edge.any() else None
    if hasattr(truth, "boundary_y"):
        bx = np.linspace(x0 - 2 * MM, x1 + 2 * MM, 4001)
        boundary = np.column_stack([bx, truth.boundary_y(bx)])
    from scipy.spatial import cKDTree

    errors, false = [], 0
    for f in result.features:
        if f.path.shape[0] == 0:
            continue
        xy = f.path[:, :2]
        if f.kind == "boundary":
            if boundary is None:
                false += 1
                continue
            dist = cKDTree(boundary).query(xy)[0]
        else:
            if not clefts:
                false += 1
                continue
            dist = np.min([c.distance_to_curve(xy) for c in clefts], axis=0)
        errors.append((f.kind, float(np.max(dist)), float(np.sqrt(np.mean(dist ** 2))), int(len(dist))))
    feature_error = max((e[1] for e in errors), default=math.nan)
    return ExplorationScore(float(np.max(np.abs(err))), float(np.sqrt(np.mean(err ** 2))),
                            float(np.max(np.abs(err_raw))),
                            mis, int(lqx.size), feature_error, errors, false, result.n_palpations,
                            result.simulated_time, result.path_length)


# ----------------------------------------------------------------------------
# phantoms for explore, and the figure


EXPLORE_PHANTOMS = ("two-material", "kidney-inclusion")
"""The organs :func:`explore_phantom` builds: the two-material silicone phantom (Fig. 11) and the kidney
lobe with a stiff disc inclusion. (Not the cleft phantoms: their slots have no floor and take the top
surface away within a probe's reach, so a force-controlled scan falls in; see the module docstring.)"""

INCLUSION_RATIO = 3.0
"""Stiffness of the kidney lobe's inclusion over the organ's (a stiff nodule)."""


@dataclass(frozen=True, eq=False)
class ExplorePhantom:
    """An organ for :func:`explore`: the Tissue, the operator's area (m) and the truth for scoring."""

    name: str
    tissue: Tissue
    area: tuple
    truth: object
    normal: tuple = (0.0, 0.0, 1.0)


def explore_phantom(name: str = "two-material") -> ExplorePhantom:
    """One of ``EXPLORE_PHANTOMS`` as a Tissue with its area and truth.

    * "two-material": ``stiffness_phantom()`` (friction 0.3), its 16 x 16 mm area.
    * "kidney-inclusion": the kidney lobe's surface (``kidney_lobe()``), 40 N/m, with a
      disc of radius 5 mm at (-2, 3) mm, ``INCLUSION_RATIO`` times stiffer; friction 0.3 (a
      palpation's preload slides the contact when its approach errs from the true normal
      by more than atan(mu): 17 deg at 0.3, 6 deg at 0.1);
      the lobe's 20 x 20 mm patch, scanned with its a-priori normal.
    """
    from palpate.plants.fields import Disc, StiffnessMap
    from palpate.plants.phantoms import KIDNEY_STIFFNESS, kidney_lobe, stiffness_phantom

    if name == "two-material":
        ph = stiffness_phantom()
        return ExplorePhantom(name, Tissue(ph.surface, ph.stiffness, friction=ph.friction), ph.bounds, ph)
    if name == "kidney-inclusion":
        lobe = kidney_lobe()
        x, y = lobe.surface.x, lobe.surface.y
        k = StiffnessMap.from_regions(x, y, KIDNEY_STIFFNESS,
                                      [Disc((-2.0 * MM, 3.0 * MM), 5.0 * MM, INCLUSION_RATIO * KIDNEY_STIFFNESS)])
        tissue = Tissue(lobe.surface, k, friction=0.3)
        return ExplorePhantom(name, tissue, lobe.bounds, _LobeTruth(lobe, tissue),
                              tuple(float(v) for v in lobe.a_priori_normal))
    raise ValueError(f"phantom must be one of {EXPLORE_PHANTOMS}, got {name!r}")


class _LobeTruth:
    """The lobe's exact height with the inclusion tissue's stiffness (for :func:`score_exploration`)."""

    def __init__(self, lobe, tissue):
        self.lobe, self.tissue = lobe, tissue
        self.surface, self.stiffness, self.clefts = tissue.surface, tissue.stiffness, ()

    def true_height(self, x, y):
        return self.lobe.true_height(x, y)

    def contact_stiffness(self, x, y):
        return self.tissue.contact_stiffness(x, y)


def plot_exploration(result: ExplorationResult, score: ExplorationScore | None = None, truth=None, path=None,
                     title: str | None = None):
    """The surface, the stiffness map with its segmentation, and the followed paths; saved to ``path`` if given.

    ``truth`` (optional, drawn only): a phantom with ``boundary_y`` or clefts, for the dashed true features.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x0, x1, y0, y1 = result.area
    s = result.surface
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(13, 5.8), layout="constrained")
    ext = np.array([s.x[0], s.x[-1], s.y[0], s.y[-1]]) / MM
    im = ax_a.imshow(s.Z / MM, origin="lower", extent=ext, cmap="viridis", aspect="equal")
    fig.colorbar(im, ax=ax_a, label="estimated height z [mm]", shrink=0.85)
    ax_a.contour(s.x / MM, s.y / MM, s.Z / MM, levels=12, colors="white", linewidths=0.4, alpha=0.6)
    ax_a.set_title(f"(a) estimated surface ({result.scan['pattern']} scan at {result.rules['force']:.3g} N, "
                   f"{result.scan['points']} points)\nmax height uncertainty "
                   f"{result.rules['height_std_max'] / MM:.2f} mm" +
                   ("" if score is None else f"; max error {score.surface_max_error / MM:.3g} mm"), fontsize=10)
    ks = result.stiffness
    ok = np.isfinite(ks.criterion)
    qx, qy = np.meshgrid(np.linspace(x0, x1, 241), np.linspace(y0, y1, 241))
    stiff = result.is_stiff(qx, qy)
    ax_b.imshow(np.where(stiff, 0.15, 0.45), origin="lower", extent=np.array(result.area) / MM, cmap="Greys",
                vmin=0, vmax=1, aspect="equal")
    sc = ax_b.scatter(ks.positions[ok, 0] / MM, ks.positions[ok, 1] / MM, c=np.log10(ks.criterion[ok]), s=18,
                      cmap="plasma", edgecolor="k", linewidths=0.3, zorder=3)
    fig.colorbar(sc, ax=ax_b, label="log10 V [(N/m)^3] (Eq. 18)", shrink=0.85)
    colours = {"boundary": "tab:red", "groove": "tab:cyan"}
    for f in result.features:
        if f.path.shape[0]:
            for ax in (ax_a, ax_b):
                ax.plot(f.path[:, 0] / MM, f.path[:, 1] / MM, "o-", color=colours.get(f.kind, "k"), ms=3, lw=1.4,
                        zorder=4, label=f"followed {f.kind} ({f.reason})" if ax is ax_b else None)
                ax.plot(f.start[0] / MM, f.start[1] / MM, "*", color=colours.get(f.kind, "k"), ms=12, mec="k",
                        zorder=5)
    if truth is not None:
        if hasattr(truth, "boundary_y"):
            bx = np.linspace(x0, x1, 400)
            ax_b.plot(bx / MM, truth.boundary_y(bx) / MM, "k--", lw=1.0, label="true boundary")
        elif hasattr(truth, "stiffness"):
            tx, ty = np.meshgrid(np.linspace(x0, x1, 101), np.linspace(y0, y1, 101))
            mask = _truth_mask(truth, np.column_stack([tx.ravel(), ty.ravel()])).reshape(tx.shape)
            if mask.any() and not mask.all():
                ax_b.contour(tx / MM, ty / MM, mask.astype(float), levels=[0.5], colors="k", linestyles="--",
                             linewidths=1.0)
                ax_b.plot([], [], "k--", lw=1.0, label="true boundary")
        for c in list(getattr(truth, "clefts", ()) or ()) + ([truth.cleft] if getattr(truth, "cleft", None) else []):
            pts = np.asarray(c.points)
            for ax in (ax_a, ax_b):
                ax.plot(pts[:, 0] / MM, pts[:, 1] / MM, "k--", lw=1.0, label="true cleft" if ax is ax_b else None)
    for ax in (ax_a, ax_b):
        ax.set_xlim(x0 / MM, x1 / MM)
        ax.set_ylim(y0 / MM, y1 / MM)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    mis = "" if score is None else f"\nmisclassified {100 * score.misclassified_rate:.1f} % of the grid"
    ax_b.set_title(f"(b) stiffness map: {ks.n_nodes} nodes palpated on the estimate (light: stiffer){mis}, "
                   f"eps {result.rules['eps'] / 1e9:.3g} N^3/mm^3 (sensed), "
                   f"steps {result.rules['step_max'] / MM:.3g} -> "
                   f"{result.rules['step_min'] / MM:.3g} mm", fontsize=10)
    handles, _ = ax_b.get_legend_handles_labels()
    if handles:
        ax_b.legend(fontsize=8, loc="upper right")
    fig.suptitle(title or f"explore: {result.n_palpations} palpations, {result.simulated_time:.0f} s simulated, "
                          f"path {result.path_length:.2f} m. {result.features_note}", fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


# ----------------------------------------------------------------------------
# the experiment of ``palpate reproduce`` and ``palpate explore``


def _nearest_misclassified(positions, values, lattice, hard) -> float:
    """Fraction of ``lattice`` points (k, 2) whose nearest node's label (the segmentation rule) differs from
    ``hard``."""
    from scipy.spatial import cKDTree

    ok = np.isfinite(values) & (values > 0)
    _, found, c = sensed_eps(values[ok])
    est = np.zeros(len(lattice), dtype=bool)
    if found:
        est = values[ok][cKDTree(positions[ok]).query(lattice)[1]] > c["t"]
    return float(np.mean(est != hard))


def _truth_mask(truth, xy):
    """The truth's stiffer material at points (k, 2): ``is_hard`` of a phantom, else V above its two-means split."""
    if hasattr(truth, "is_hard"):
        return np.asarray(truth.is_hard(xy[:, 0], xy[:, 1]), dtype=bool)
    V = _true_volume(truth, xy[:, 0], xy[:, 1])
    t = two_means_threshold(V)
    lo, hi = V[V <= t], V[V > t]
    if not (lo.size and hi.size and hi.mean() / lo.mean() >= 1 + MIN_CONTRAST):
        return np.zeros(len(xy), dtype=bool)
    return V > t


def explore_study(phantom: str = "two-material", seed: int = 0, area=None, quick: bool = False,
                  pattern: str = "cycloid", references: bool = True, keep: bool = False) -> dict:
    """One :func:`explore` of an :func:`explore_phantom`, scored, with the ground-truth placement beside it.

    ``quick``: scan lines 3 mm apart instead of 2 mm. ``references``: also run the
    kernel search with every node placed on the true surface along the true normal
    (the placement used before explore): with explore's sensed eps and steps, and, on
    the two-material phantom, exactly as the kernel_search experiment does (4 -> 1 mm,
    eps half the true contrast of V, ``run_stiffness_map``, nearest-node segmentation).
    Returns plain numbers (mm, s, m, fractions); ``keep`` adds the result and score
    objects (``"result"``, ``"score"``) for the figure.
    """
    from .palpation import Palpator

    ph = explore_phantom(phantom)
    area = ph.area if area is None else _area(area)
    r = explore(ph.tissue, area, normal=ph.normal, pattern=pattern, spacing=(3.0 if quick else 2.0) * MM,
                seed=int(seed))
    score = score_exploration(r, ph.truth)
    out = {"phantom": phantom, "seed": int(seed), "area_mm": [1e3 * v for v in area], "quick": bool(quick),
           **score.as_dict_mm(),
           "force_n": r.rules["force"], "eps_n3_per_mm3": r.rules["eps"] / 1e9,
           "step_min_mm": 1e3 * r.rules["step_min"], "step_max_mm": 1e3 * r.rules["step_max"],
           "search_nodes": r.stiffness.n_nodes, "ratio_searched": r.stiffness.ratio_searched,
           "stiffness_feature": r.stiffness_feature, "features_note": r.features_note,
           "features": [{"kind": f.kind, "nodes": int(f.path.shape[0]), "length_mm": 1e3 * f.length,
                         "reason": f.reason} for f in r.features],
           "palpations_by_stage": {s: sum(1 for p in r.palpations if p.stage == s) for s in STAGES},
           "stages": r.stages, "wall_s": r.wall_time, "scan_points": r.scan["points"]}
    if references:
        ks = r.stiffness
        lx, ly = ks.full_grid()
        lattice = np.column_stack([a.ravel() for a in np.meshgrid(lx, ly)])
        hard = _truth_mask(ph.truth, lattice)
        ref = kernel_search(ph.tissue, r.rules["search_area"], r.rules["step_min"], r.rules["step_max"],
                            r.rules["eps"], palpate=Palpator(ph.tissue, seed=int(seed)))
        rate = _nearest_misclassified(ref.positions, ref.criterion, lattice, hard)
        out["truth_sensed"] = {"misclassified_rate": rate,
                               "nodes": ref.n_nodes, "simulated_s": ref.simulated_time,
                               "estimated_misclassified_rate": score.misclassified_rate}
        if hasattr(ph.truth, "is_hard"):
            from .stiffness_map import phantom_tissue, run_stiffness_map, volume_contrast

            v_hard, v_soft = volume_contrast(ph.truth)
            eps_v = 0.5 * (v_hard - v_soft)
            run = run_stiffness_map(ph.truth, 1 * MM, 4 * MM, eps_v, "physical", "V",
                                    palpator=Palpator(phantom_tissue(ph.truth), seed=int(seed)), methods=("nearest",))
            out["truth_experiment"] = {"misclassified_rate": run.segmentations["nearest"].grid_misclassification,
                                       "nodes": run.n_nodes, "simulated_s": run.result.simulated_time,
                                       "eps_n3_per_mm3": eps_v / 1e9}
    if keep:
        out["result"], out["score"] = r, score
    return out


def _fmt(v, spec=".2f", scale=1.0, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(scale * v, spec) + unit


def explore_report(rows: list, kernel_search_rate: float | None = None) -> str:
    """The report's markdown on explore runs (from :func:`explore_study`'s rows): the table and the comparison."""
    lines = ["| organ | seed | surface max error (raw fit) | misclassified | ground-truth placement, same eps | "
             "feature path error | palpations | simulated | robot path |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        ts = r.get("truth_sensed", {})
        lines.append(
            f"| {r['phantom']} | {r['seed']} | {_fmt(r['surface_max_error_mm'], '.3f')} mm "
            f"({_fmt(r['surface_max_error_uncorrected_mm'], '.2f')} mm) | "
            f"{_fmt(r['misclassified_rate'], '.1f', 100, ' %')} | "
            f"{_fmt(ts.get('misclassified_rate'), '.1f', 100, ' %')} | {_fmt(r['feature_path_error_mm'], '.2f')} mm | "
            f"{r['palpations']} | {r['simulated_s']:.0f} s | {r['path_length_m']:.2f} m |")
    text = "\n".join(lines) + "\n"
    refs = [r for r in rows if "truth_sensed" in r]
    if refs:
        text += ("\nThe stiffness search alone, on the estimated surface against the ground-truth placement "
                 "(every node at the true height along the true normal):\n\n"
                 "| organ | seed | placement | eps [N^3/mm^3] | steps [mm] | search nodes | misclassified | "
                 "search simulated |\n|---|---:|---|---:|---:|---:|---:|---:|\n")
        for r in refs:
            steps = f"{r['step_max_mm']:.3g} -> {r['step_min_mm']:.3g}"
            search_s = sum(r["stages"].get(k, {}).get("simulated_s", 0.0) for k in ("coarse", "kernel"))
            text += (f"| {r['phantom']} | {r['seed']} | estimated surface (explore) | "
                     f"{r['eps_n3_per_mm3']:.4g} (sensed) | {steps} (sensed) | {r['search_nodes']} | "
                     f"{100 * r['misclassified_rate']:.1f} % | "
                     f"{search_s:.0f} s |\n")
            ts = r["truth_sensed"]
            text += (f"| {r['phantom']} | {r['seed']} | true surface, explore's eps and steps | "
                     f"{r['eps_n3_per_mm3']:.4g} | {steps} | {ts['nodes']} | {100 * ts['misclassified_rate']:.1f} % | "
                     f"{ts['simulated_s']:.0f} s |\n")
            te = r.get("truth_experiment")
            if te:
                text += (f"| {r['phantom']} | {r['seed']} | true surface, as the kernel_search experiment | "
                         f"{te['eps_n3_per_mm3']:.4g} (half the true contrast) | 4 -> 1 | {te['nodes']} | "
                         f"{100 * te['misclassified_rate']:.1f} % | {te['simulated_s']:.0f} s |\n")
    two = [r for r in rows if r["phantom"] == "two-material"]
    if two:
        est = float(np.mean([r["misclassified_rate"] for r in two]))
        exp = [r["truth_experiment"]["misclassified_rate"] for r in two if "truth_experiment" in r]
        same = [r["truth_sensed"]["misclassified_rate"] for r in two if "truth_sensed" in r]
        text += (f"\nOn the two-material phantom, placing every palpation on the *estimated* surface along the "
                 f"*estimated* normal misclassifies {100 * est:.1f} % of the 1 mm grid (mean over "
                 f"{len(two)} seed{'s' if len(two) != 1 else ''}; the issue's bound: 2 %)")
        if exp:
            text += (f"; the ground-truth placement used so far (the kernel_search experiment's search, "
                     f"4 -> 1 mm, eps half the true contrast) misclassifies {100 * float(np.mean(exp)):.1f} %")
        if same:
            text += (f", and the ground-truth placement with explore's own sensed eps and steps "
                     f"{100 * float(np.mean(same)):.1f} %")
        if kernel_search_rate is not None:
            text += f" (the kernel_search experiment of this run: {100 * kernel_search_rate:.1f} %)"
        text += ".\n\n"
    text += ("Every threshold and step came from what was sensed: the force from the touch-down's stiffness, "
             "eps from the contrast of the first coarse grid, the steps from the probe's contact radius at the "
             "touch-down's indentation (the rules are in diagrams/exploration/explore.py). The surface error is "
             "of the estimate with the scan force's deflection added back (in brackets: the raw fit, which lies "
             "F/k below the organ); the feature path error is the largest distance of a followed node to the "
             "true boundary.")
    return text
