"""Stage 1 of explore: the shape scan, the robust fit of its contact points and the estimated surface
with its uncertainty and the scan force's deflection added back (package docstring)."""

from __future__ import annotations

import math
import time

import numpy as np

from palpate.blocks.paper.hybrid import FORCE_CONTROL
from palpate.blocks.paper.paths import CycloidPath, RasterPath, plane_area
from palpate.blocks.paper.projections import tangent_frame
from palpate.plants.tissue import Tissue

from ..shape import BASE_PERIOD, FILTERED_FORCE_NOISE, shape_diagram
from ..surface_fit import gridfit
from .rules import (
    FALL_DEPTH, GRID_STEP, MEDIAN_NODES, MIN_RELATIVE_K_ERROR, OUTLIER_FLOOR, OUTLIER_PASSES, OUTLIER_SIGMAS,
    SCAN_CLEARANCE, UNCERTAINTY_RADIUS,
)


class SurfaceEstimate:
    """The fitted surface: heights, normals and their uncertainty, from the scan's contact points.

    ``x``, ``y``: the grid nodes (m); ``Z_fit`` (ny, nx): gridfit's heights of the
    contact points; ``deflection`` (ny, nx): what the scan force pressed the organ
    in (m, added back); ``Z = Z_fit + deflection``; ``height_std`` (ny, nx), m, and
    ``normal_std`` (ny, nx), rad (package docstring). Queries are vectorized and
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
    """Robust gridfit of the contact points inside the area (package docstring).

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
    """(K_nn, relative error) on the surface's grid from the palpated nodes (package docstring's deflection rule).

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


