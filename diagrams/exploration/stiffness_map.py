"""Fig. 11: a kernel-search stiffness map of the two-material phantom, its segmentation, and a full raster.

The study (paper Sec. 5.2): the 16 x 16 mm phantom of ``palpate.plants.phantoms.stiffness_phantom``
(Shore A 41 below a sinusoidal boundary, Shore A 27 above; normal stiffness 3.77
and 2.17 N/mm at the 6.5 mm probe) is explored by :func:`kernel_search`; the map
of the normal stiffness K_zz (Fig. 11a), the in-plane cross-sections of the
stiffness ellipsoids with the node order (Fig. 11b), the ratio searched R_s
(the paper: 85 %), and the segmentation of the two materials against the true
boundary are compared with a full raster at the finest step.

Two ways to get a node's stiffness:

* ``mode="physical"``: every node is palpated by the compiled palpation diagram
  (``palpate.diagrams.exploration.palpation``) on a ``palpate.plants.Tissue`` of the phantom; the
  estimate comes from the simulated sensor data through the RLS (K, B, M and the
  preload jointly). The tissue responds elastically in 3-D while the contact
  sticks (isotropic, tangential stiffness 2/3 of the normal one), so the
  estimate is the full tensor and the criterion is the paper's V = s1 s2 s3
  (Eq. 18, (N/m)^3) by default; the normal stiffness ``K_nn`` (N/m) is an option.
* ``mode="function"`` (fast path): the node's K is read from the phantom's own
  stiffness map (``tensor=True``: diag(2/3 k, 2/3 k, k), Mindlin's tangential
  stiffness), optionally with relative Gaussian noise; the criterion can be V.

Segmentation (exact rules): the threshold between the materials is the
two-means split of the explored nodes' criterion values (start at the mean,
iterate ``t = (mean below t + mean above t) / 2`` to a fixed point), or a given
one. A node is *hard* when its value exceeds it. The estimated hard region is
the set of points of a fine evaluation grid (``resolution``, default 0.05 mm)
whose interpolated value exceeds the threshold: ``"nearest"`` explored node
(the Voronoi cells of the nodes) or ``"linear"`` (barycentric on the Delaunay
triangulation of the nodes; nearest outside their hull). Reported: the
symmetric-difference area between the estimated and the true hard region
(``phantom.is_hard`` on the same grid; mm^2 and as a fraction of the true hard
area), the misclassified-node rate of the explored nodes (own value against
the truth at the node) and of the full-resolution grid nodes (interpolated
value against the truth), and the largest distance of a misclassified grid
point from the true boundary.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from palpate.plants.contact import MINDLIN_SHEAR_RATIO
from palpate.plants.phantoms import StiffnessPhantom, stiffness_phantom
from palpate.plants.tissue import Tissue

from .criteria import stiffness_volume, two_means_threshold
from .kernel import KernelSearchResult, kernel_search

__all__ = [
    "phantom_tissue", "phantom_field", "two_means_threshold", "Segmentation", "segment",
    "StiffnessMapRun", "run_stiffness_map", "fig11_study", "plot_fig11", "MM", "volume_contrast",
]

MM = 1e-3


def phantom_tissue(phantom: StiffnessPhantom | None = None, friction: float | None = None) -> Tissue:
    """A Kelvin-Voigt ``palpate.plants.Tissue`` of the phantom (flat, z = 0); friction default the phantom's."""
    ph = stiffness_phantom() if phantom is None else phantom
    return Tissue(ph.surface, ph.stiffness, friction=ph.friction if friction is None else friction)


def phantom_field(phantom: StiffnessPhantom, relative_noise: float = 0.0, seed: int = 0):
    """The fast path: ``f(x, y)`` -> K (3x3, N/m) from the phantom's stiffness map (its tensor there).

    With ``relative_noise`` > 0 every entry is multiplied by ``1 + N(0, relative_noise^2)``
    (symmetrically), a stand-in for estimation error.
    """
    if not relative_noise >= 0:
        raise ValueError(f"relative_noise must be >= 0, got {relative_noise!r}")
    rng = np.random.default_rng(seed)

    def f(x, y):
        K = np.asarray(phantom.stiffness.tensor(x, y), dtype=np.float64).reshape(3, 3)
        if relative_noise > 0:
            E = rng.standard_normal((3, 3)) * relative_noise
            K = K * (1.0 + 0.5 * (E + E.T))
        return K

    return f


@dataclass
class Segmentation:
    """Segmentation of an exploration against the true boundary (see the module docstring).

    Areas in m^2; rates are fractions; ``estimated_hard`` and ``true_hard`` are
    boolean images on ``grid`` (rows along y).
    """

    threshold: float
    method: str
    symmetric_difference_area: float
    symmetric_difference_fraction: float
    node_misclassification: float
    grid_misclassification: float
    max_error_distance: float
    estimated_hard: np.ndarray
    true_hard: np.ndarray
    grid: tuple

    def summary(self) -> str:
        return (f"{self.method}: sym. diff. {self.symmetric_difference_area / MM**2:.2f} mm^2 "
                f"({100 * self.symmetric_difference_fraction:.1f} % of the hard area), misclassified nodes "
                f"{100 * self.node_misclassification:.1f} % explored / {100 * self.grid_misclassification:.1f} % "
                f"of the full grid, worst {self.max_error_distance / MM:.2f} mm from the boundary")


def _interpolate(points, values, qx, qy, method):
    from scipy.interpolate import LinearNDInterpolator
    from scipy.spatial import cKDTree

    q = np.column_stack([qx.ravel(), qy.ravel()])
    tree = cKDTree(points)
    nearest = values[tree.query(q)[1]]
    if method == "nearest":
        return nearest.reshape(qx.shape)
    if method != "linear":
        raise ValueError(f"method must be 'nearest' or 'linear', got {method!r}")
    lin = LinearNDInterpolator(points, values)(q)
    out = np.where(np.isfinite(lin), lin, nearest)
    return out.reshape(qx.shape)


def _distance_to_boundary(phantom: StiffnessPhantom, x, y) -> np.ndarray:
    """Distance (m) from (x, y) m to the phantom's material boundary: the phantom's own
    ``distance_to_boundary`` where it has one (the inclusion phantoms), else the nearest of
    2001 points of ``boundary_y`` over ``bounds`` widened by 2 mm."""
    if hasattr(phantom, "distance_to_boundary"):
        return np.asarray(phantom.distance_to_boundary(np.asarray(x, dtype=np.float64),
                                                       np.asarray(y, dtype=np.float64)), dtype=np.float64)
    xs = np.linspace(phantom.bounds[0] - 2 * MM, phantom.bounds[1] + 2 * MM, 2001)
    curve = np.column_stack([xs, phantom.boundary_y(xs)])
    from scipy.spatial import cKDTree

    return cKDTree(curve).query(np.column_stack([np.ravel(x), np.ravel(y)]))[0].reshape(np.shape(x))


def segment(result: KernelSearchResult, phantom: StiffnessPhantom, threshold: float | None = None,
            method: str = "nearest", resolution: float = 0.05 * MM) -> Segmentation:
    """Segment the explored nodes into hard and soft and compare with the phantom's truth."""
    ok = np.isfinite(result.criterion)
    if ok.sum() < 3:
        raise ValueError("segment needs at least three successful nodes")
    pts = result.positions[ok]
    vals = result.criterion[ok]
    t = two_means_threshold(vals) if threshold is None else float(threshold)
    node_truth = phantom.is_hard(pts[:, 0], pts[:, 1])
    node_rate = float(np.mean((vals > t) != node_truth))
    x0, x1, y0, y1 = result.area
    gx = np.arange(x0, x1 + 0.5 * resolution, resolution)
    gy = np.arange(y0, y1 + 0.5 * resolution, resolution)
    qx, qy = np.meshgrid(gx, gy)
    est = _interpolate(pts, vals, qx, qy, method) > t
    truth = phantom.is_hard(qx, qy)
    cell = resolution * resolution
    wrong = est != truth
    sym = float(wrong.sum() * cell)
    fx, fy = result.full_grid()
    fqx, fqy = np.meshgrid(fx, fy)
    grid_rate = float(np.mean((_interpolate(pts, vals, fqx, fqy, method) > t) != phantom.is_hard(fqx, fqy)))
    worst = float(_distance_to_boundary(phantom, qx[wrong], qy[wrong]).max()) if wrong.any() else 0.0
    return Segmentation(t, method, sym, sym / phantom.hard_area, node_rate, grid_rate, worst, est, truth, (gx, gy))


@dataclass
class StiffnessMapRun:
    """One exploration of the phantom and its segmentations."""

    label: str
    mode: str
    criterion: str
    result: KernelSearchResult
    segmentations: dict = field(default_factory=dict)
    wall_time: float = 0.0
    compile_time: float = 0.0

    @property
    def n_nodes(self) -> int:
        return self.result.n_nodes

    def K_nn_error(self, phantom: StiffnessPhantom, margin: float = 0.5 * MM) -> float:
        """Largest relative error of K_zz against the map at nodes farther than ``margin`` from the boundary."""
        pos = self.result.positions
        far = _distance_to_boundary(phantom, pos[:, 0], pos[:, 1]) > margin
        far &= np.isfinite(self.result.criterion)
        true = np.array([phantom.stiffness.along(x, y) for x, y in pos[far]]).ravel()
        return float(np.max(np.abs(self.result.K[far, 2, 2] - true) / true)) if far.any() else float("nan")


def run_stiffness_map(phantom: StiffnessPhantom, step_min: float, step_max: float, eps: float,
                      mode: str = "physical", criterion: str = "V", palpator=None, relative_noise: float = 0.0,
                      seed: int = 0, label: str | None = None, methods=("nearest", "linear")) -> StiffnessMapRun:
    """Kernel search of ``phantom.bounds`` and its segmentations (``step_max = step_min`` is the full raster)."""
    started = time.perf_counter()
    compile_time = 0.0
    if mode == "physical":
        if palpator is None:
            from .palpation import Palpator

            palpator = Palpator(phantom_tissue(phantom))
            compile_time = palpator.compile_time
        field_ = phantom_tissue(phantom)
        res = kernel_search(field_, phantom.bounds, step_min, step_max, eps, palpate=palpator, criterion=criterion)
    elif mode == "function":
        res = kernel_search(phantom_field(phantom, relative_noise, seed), phantom.bounds, step_min, step_max, eps,
                            criterion=criterion)
    else:
        raise ValueError(f"mode must be 'physical' or 'function', got {mode!r}")
    run = StiffnessMapRun(label or f"{mode} {criterion} {step_max / MM:g}->{step_min / MM:g} mm", mode,
                          criterion if isinstance(criterion, str) else "custom", res,
                          wall_time=time.perf_counter() - started, compile_time=compile_time)
    for method in methods:
        run.segmentations[method] = segment(res, phantom, method=method)
    return run


def volume_contrast(phantom: StiffnessPhantom, shear_ratio: float = MINDLIN_SHEAR_RATIO) -> tuple[float, float]:
    """(V_hard, V_soft), (N/m)^3: Eq. (18) of each material's isotropic contact tensor diag(r k, r k, k)."""
    d = np.diag([shear_ratio, shear_ratio, 1.0])
    return stiffness_volume(d * phantom.hard_stiffness), stiffness_volume(d * phantom.soft_stiffness)


def fig11_study(step_min: float = 1.0 * MM, step_max: float = 4.0 * MM, physical: bool = True, palpator=None,
                eps_fraction: float = 0.5, seed: int = 0) -> dict:
    """The Fig. 11 runs: kernel search and full raster, physical and fast path. Returns a dict of runs.

    eps is ``eps_fraction`` of the contrast between the materials: for V ``(V_hard -
    V_soft)`` of their isotropic tensors (shear ratio 2/3), for K_nn ``(k_hard - k_soft)``.
    Keys: ``"ks_function_V"``, ``"raster_function_V"`` (tensor phantom, V),
    ``"ks_function_Knn"``, and with ``physical``: ``"ks_physical"`` and
    ``"raster_physical"`` (palpated, on V, the paper's criterion) and
    ``"ks_physical_Knn"`` (palpated, on K_nn, the option).
    """
    ph_scalar = stiffness_phantom()
    ph_tensor = stiffness_phantom(tensor=True)
    eps_k = eps_fraction * (ph_scalar.hard_stiffness - ph_scalar.soft_stiffness)
    v_hard, v_soft = volume_contrast(ph_tensor)
    eps_v = eps_fraction * (v_hard - v_soft)
    runs = {
        "ks_function_V": run_stiffness_map(ph_tensor, step_min, step_max, eps_v, "function", "V",
                                           label="kernel search, fast path, V (Eq. 18)"),
        "raster_function_V": run_stiffness_map(ph_tensor, step_min, step_min, eps_v, "function", "V",
                                               label="full raster, fast path, V"),
        "ks_function_Knn": run_stiffness_map(ph_scalar, step_min, step_max, eps_k, "function", "K_nn",
                                             label="kernel search, fast path, K_nn"),
    }
    if physical:
        if palpator is None:
            from .palpation import Palpator

            palpator = Palpator(phantom_tissue(ph_scalar), seed=seed)
        runs["ks_physical"] = run_stiffness_map(ph_scalar, step_min, step_max, eps_v, "physical", "V",
                                                palpator=palpator, label="kernel search, palpated, V")
        runs["raster_physical"] = run_stiffness_map(ph_scalar, step_min, step_min, eps_v, "physical", "V",
                                                    palpator=palpator, label="full raster, palpated, V")
        runs["ks_physical_Knn"] = run_stiffness_map(ph_scalar, step_min, step_max, eps_k, "physical", "K_nn",
                                                    palpator=palpator, label="kernel search, palpated, K_nn")
        runs["ks_physical"].compile_time = palpator.compile_time
    runs["_eps"] = {"K_nn": eps_k, "V": eps_v}
    return runs


_CRITERION_NAMES = {"K_nn": ("$K_{nn}$", "normal stiffness"), "V": ("$V$", "stiffness volume (Eq. 18)")}


def plot_fig11(run: StiffnessMapRun, phantom: StiffnessPhantom, path=None, ellipse_scale: float | None = None,
               numbers: bool = True):
    """Fig. 11: (a) the normal-stiffness map (N/mm) with the true boundary, (b) in-plane ellipse cross-sections
    with the node order.

    Panel (a) draws what the search compared when its criterion is ``K_nn``
    (``n^T K n`` at each node; on the flat phantom, whose normal is z, this is
    the paper's ``K_zz``), and ``K_zz`` otherwise. The title names the search
    criterion and the colour bar the quantity drawn. ``ellipse_scale``: mm per N/m
    of the ellipses' semi-axes (default: the largest semi-axis is 0.45 step_min).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Ellipse, Patch

    res = run.result
    x0, x1, y0, y1 = res.area
    fig = plt.figure(figsize=(15, 7.2), layout="constrained")
    gs = fig.add_gridspec(1, 2, width_ratios=[1, 1.22])
    ax_a, ax_b = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])
    ax_a.set_label("(a)")
    ax_b.set_label("(b)")
    gx = np.linspace(x0, x1, 161)
    gy = np.linspace(y0, y1, 161)
    qx, qy = np.meshgrid(gx, gy)
    ok = np.all(np.isfinite(res.K.reshape(-1, 9)), axis=1) & np.isfinite(res.criterion)
    kzz = res.K[:, 2, 2]
    if run.criterion == "K_nn":
        drawn = res.criterion
        same = bool(np.allclose(drawn[ok], kzz[ok], rtol=1e-9, atol=0.0))
        name = "$K_{nn} = K_{zz}$" if same else "$K_{nn}$"
        what = "normal stiffness " + name + (" (flat phantom: normal along z)" if same else "")
    else:
        drawn = kzz
        name = "$K_{zz}$"
        what = "stiffness along the normal z, " + name
    shown = _interpolate(res.positions[ok], drawn[ok], qx, qy, "linear")
    extent = np.array([x0, x1, y0, y1]) / MM
    im = ax_a.imshow(shown / 1e3, origin="lower", extent=extent, cmap="viridis")
    cbar = fig.colorbar(im, ax=ax_a, label=f"{name} [N/mm]", shrink=0.85)
    cbar.ax.set_label("colorbar")
    bx = np.linspace(x0, x1, 400)
    for ax in (ax_a, ax_b):
        ax.plot(bx / MM, phantom.boundary_y(bx) / MM, "w--" if ax is ax_a else "k--", lw=1.2)
        ax.set_xlim(extent[0] - 0.6, extent[1] + 0.6)
        ax.set_ylim(extent[2] - 0.6, extent[3] + 0.6)
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    ax_a.plot(res.positions[:, 0] / MM, res.positions[:, 1] / MM, "w.", ms=3)
    ax_a.set_title(f"(a) {what}\n{res.n_nodes} nodes (white), $R_s$ = {100 * res.ratio_searched:.0f} %; "
                   "dashed: true boundary", fontsize=10)
    truth = phantom.is_hard(qx, qy)
    # the paper's shading: light = Shore A 41 (hard), dark = Shore A 27 (soft)
    ax_b.imshow(np.where(truth, 0.10, 0.35), origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1)
    ax_b.plot(res.positions[:, 0] / MM, res.positions[:, 1] / MM, "-", color="0.45", lw=0.6, zorder=1)
    sv = []
    for K in res.K:
        Kp = K[:2, :2]
        sv.append(np.linalg.svd(Kp, compute_uv=False).max() if np.all(np.isfinite(Kp)) else 0.0)
    scale = ellipse_scale or (0.45 * res.step_min / MM / max(max(sv), 1e-12))
    for k, (pos, K) in enumerate(zip(res.positions, res.K, strict=True)):
        if not np.all(np.isfinite(K)):
            continue
        U, s, _ = np.linalg.svd(K[:2, :2])
        angle = np.degrees(np.arctan2(U[1, 0], U[0, 0]))
        ax_b.add_patch(Ellipse(pos / MM, 2 * s[0] * scale, 2 * s[1] * scale, angle=angle, fill=False,
                               color="tab:red" if res.levels[k] else "tab:blue", lw=0.9, zorder=2))
        if numbers:
            ax_b.text(pos[0] / MM + 0.07, pos[1] / MM + 0.07, str(k + 1), fontsize=7, ha="left", va="bottom",
                      zorder=3, bbox={"boxstyle": "square,pad=0.05", "facecolor": "white", "edgecolor": "none",
                                      "alpha": 0.7})
    handles = [Patch(facecolor=plt.get_cmap("Greys")(0.10), edgecolor="0.5", label="Shore A 41 (hard)"),
               Patch(facecolor=plt.get_cmap("Greys")(0.35), edgecolor="0.5", label="Shore A 27 (soft)"),
               Line2D([], [], color="tab:blue", lw=0.9, label=f"ellipse: initial grid ({res.step_max / MM:g} mm)")]
    if np.any(res.levels > 0):
        handles.append(Line2D([], [], color="tab:red", lw=0.9, label="ellipse: refined by a kernel"))
    ax_b.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=len(handles),
                frameon=False)
    ax_b.set_title(f"(b) scan path, node order and in-plane stiffness ellipses\n(semi-axis 1 mm = "
                   f"{1 / scale / 1e3:.3g} N/mm; dashed: true boundary)", fontsize=10)
    base = run.label
    for suffix in (f", {run.criterion}", f" {run.criterion}"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
            break
    base = base.replace("K_nn", "$K_{nn}$")
    symbol, meaning = _CRITERION_NAMES.get(run.criterion, (run.criterion, "a function of K"))
    fig.suptitle(f"Fig. 11: stiffness map of the two-material phantom, {base}; search criterion: {meaning} {symbol}",
                 fontsize=11)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig
