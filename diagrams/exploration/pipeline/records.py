"""What an exploration records: its palpations, the features it followed and its result."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..kernel import KernelSearchResult
from .rules import MM
from .surface import SurfaceEstimate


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


@dataclass
class ExplorationResult:
    """What :func:`explore` found. SI units (m, N, s, N/m).

    surface: the :class:`SurfaceEstimate`. stiffness: the
    :class:`~palpate.diagrams.exploration.kernel.KernelSearchResult` of the
    search on the estimated surface (its ``eps`` the sensed one). threshold: the
    segmentation's threshold on V ((N/m)^3; NaN with one material). stiffness_feature:
    whether the search's nodes show two materials (the package docstring's rule on the
    contrast against the nodes' robust scatter); ``one_material`` its negation. features: the :class:`Feature` s followed;
    features_note: a sentence on what was found (or that nothing was). palpations:
    every :class:`PalpationRecord`, in order. rules: every sensed default with its
    value (force, steps, eps, standoff, ...). simulated_time (s), path_length (m): the
    package docstring's. scan: what the scan did (points, durations).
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
    def one_material(self) -> bool:
        """True when the palpated stiffness shows one material (threshold NaN, ``is_stiff`` False everywhere)."""
        return not self.stiffness_feature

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


