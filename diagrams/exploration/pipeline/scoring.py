"""Scoring an exploration against the ground truth, after the run (never during it)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..stiffness_map import two_means_threshold
from .records import ExplorationResult
from .rules import MIN_CONTRAST, MM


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


