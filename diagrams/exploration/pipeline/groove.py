"""A groove of the fitted surface (the package docstring's groove rule), followed as a cleft."""

from __future__ import annotations

import math
import time

import numpy as np

from palpate.plants.tissue import PROBE_RADIUS

from ..kernel import stiffness_volume
from .probe import _Probe
from .records import Feature, PalpationRecord
from .rules import GROOVE_MAD_FACTOR, MIN_FALLEN, MM, _edge_distance
from .surface import SurfaceEstimate


def find_groove(surface: SurfaceEstimate, area, spacing: float, fallen=None, probe_radius: float = PROBE_RADIUS):
    """The groove rule of the package docstring: dict(start, heading, nodes, kind, ...) or None.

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
    from ..cleft import CleftFollower, CleftSettings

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


