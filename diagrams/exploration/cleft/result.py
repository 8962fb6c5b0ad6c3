"""What a cleft following returns (:class:`CleftResult`), from either implementation's node rows."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .settings import REASONS, CleftSettings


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
    off_map: a node of the compiled follower lies outside the tissue's maps (``Tissue.bounds``), where
    the run kept the edge's values.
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
    off_map: bool = False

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


