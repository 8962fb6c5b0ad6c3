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
2. **Stiffness search** (Sec. 4.3, Algorithm 1): :func:`~palpate.diagrams.exploration.kernel.kernel_search` with every
   node palpated on the *estimated* surface along the *estimated* normal.
3. **Features** (Sec. 4.4, Algorithm 2): a stiffness boundary found by the search is
   followed by a predictor-corrector on palpations; a groove of the fitted surface
   by the compiled cleft follower (:class:`~palpate.diagrams.exploration.cleft.CleftFollower`),
   each started where it was found. ``ExplorationResult.features_note`` says when none was found.

The area must lie inside the tissue's maps (``Tissue.bounds``; ValueError naming the area
and the bounds, before anything runs), and a given scan ``force`` must be at least 0.03 N
(3 x the filtered force noise) and below 0.15 N. With one material (no stiffness feature by
the rule below) the result says so: ``one_material`` True, ``threshold`` NaN, ``is_stiff``
False everywhere. The arguments are the fields of :class:`ExploreSettings`, checked when it is
made.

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

from .boundary import follow_boundary
from .explorer import OPTIONS, ExploreSettings, explore
from .groove import find_groove
from .phantoms import EXPLORE_PHANTOMS, INCLUSION_RATIO, ExplorePhantom, explore_phantom
from .records import ExplorationResult, Feature, PalpationRecord
from .rules import (
    CLEFT_DEPTH, HOME_HEIGHT, MIN_CONTRAST, STAGES, UNCERTAINTY_RADIUS, sensed_eps, sensed_force, sensed_steps,
    stiffness_contrast,
)
from .scoring import ExplorationScore, score_exploration
from .surface import SurfaceEstimate

__all__ = [
    "explore", "ExploreSettings", "OPTIONS", "ExplorationResult", "SurfaceEstimate", "Feature", "PalpationRecord",
    "ExplorationScore", "score_exploration", "sensed_eps", "sensed_force", "sensed_steps", "stiffness_contrast",
    "find_groove", "follow_boundary", "explore_phantom", "ExplorePhantom", "EXPLORE_PHANTOMS", "INCLUSION_RATIO",
    "HOME_HEIGHT", "MIN_CONTRAST", "UNCERTAINTY_RADIUS", "CLEFT_DEPTH", "STAGES",
]
