"""Shape and stiffness from one continuous scan, with the probe's indentation taken out: the study and its
figures (issue 15; beyond the paper: its future work). The estimator itself is
:mod:`palpate.diagrams.exploration.scan_estimator`; the scan is
:func:`palpate.diagrams.exploration.shape.shape_scan` with ``compensate=True``.

:func:`continuous_scan_study` returns plain data (lengths in mm, stiffness in N/m, times in s):

* ``kidney``: the kidney lobe (``palpate.plants.phantoms.kidney_lobe``, its 20 x 20 mm patch,
  friction 0.1, the paper's a-priori normal), both patterns, compensated and not, each
  fitted with and without the paper's motion-space force filter;
* ``saddle``: the same on :func:`saddle_bump`, a steeper surface (a 25 deg tilted saddle
  with a 3 mm bump, slopes up to 51 deg) with the paper's a-priori normal error;
* ``like_for_like``: raster against cycloid treated alike (both filtered, both
  unfiltered), the paper's pairing (filtered cycloid against unfiltered raster) as a
  second, labelled row, compensated and not;
* ``stiffness``: the one-scan stiffness map of the two-material phantom
  (``palpate.plants.phantoms.stiffness_phantom``): the misclassified fraction of its
  1 mm grid, no discrete palpation.

Each scan row holds ``max_error_mm``, ``rms_error_mm``, ``mean_error_mm``, ``inner_max_mm``,
``simulated_s``, ``wall_s``, ``retractions``. The figures: :func:`figure_cross_sections`
(compensated against uncompensated surfaces) and :func:`figure_stiffness_map`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.phantoms import KIDNEY_STIFFNESS, kidney_lobe, stiffness_phantom

from .scan_estimator import ContinuousSettings
from .shape import PATTERNS, shape_scan

__all__ = ["SaddleBump", "saddle_bump", "continuous_scan_study", "kidney_comparison", "saddle_comparison", "default_fit",
           "like_for_like", "stiffness_scan", "figure_cross_sections", "figure_stiffness_map",
           "PHANTOM_CONTINUOUS", "STUDY_FRICTION"]

MM = 1e-3
STUDY_FRICTION = 0.1
"""The friction of the shape rows (the shape experiment's headline friction)."""


def _angles_deg(normals: np.ndarray, direction: np.ndarray) -> np.ndarray:
    d = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    return np.degrees(np.arccos(np.clip(normals @ d, -1.0, 1.0)))


@dataclass(frozen=True, eq=False)
class SaddleBump:
    """A tilted saddle with a Gaussian bump, 20 x 20 mm (``bounds``), uniform stiffness. m, N/m.

    ``z = tan(tilt) x + (x^2 - y^2) / (2 R) + A exp(-((x - x_b)^2 + (y - y_b)^2) / (2 s^2))``.
    The a-priori normal is the patch's mean normal tilted by ``a_priori_tilt_deg`` towards
    its steepest normal (as :func:`palpate.plants.phantoms.kidney_lobe` does); the error
    statistics are over a 201 x 201 sampling of ``bounds``.
    """

    surface: HeightMap
    stiffness: StiffnessMap
    bounds: tuple[float, float, float, float]
    tilt_deg: float
    saddle_radius: float
    bump_height: float
    bump_width: float
    bump_centre: tuple[float, float]
    a_priori_normal: np.ndarray
    a_priori_error_mean_deg: float
    a_priori_error_std_deg: float
    a_priori_error_max_deg: float
    max_slope_deg: float

    def true_height(self, x, y) -> np.ndarray:
        """Exact height (m) at (x, y) m."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        xb, yb = self.bump_centre
        s = self.bump_width
        return (math.tan(math.radians(self.tilt_deg)) * x + (x * x - y * y) / (2 * self.saddle_radius)
                + self.bump_height * np.exp(-((x - xb) ** 2 + (y - yb) ** 2) / (2 * s * s)))

    def true_normal(self, x, y) -> np.ndarray:
        """Exact unit upward normals (..., 3) at (x, y) m."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        xb, yb = self.bump_centre
        s = self.bump_width
        g = self.bump_height * np.exp(-((x - xb) ** 2 + (y - yb) ** 2) / (2 * s * s))
        gx = math.tan(math.radians(self.tilt_deg)) + x / self.saddle_radius - g * (x - xb) / (s * s)
        gy = -y / self.saddle_radius - g * (y - yb) / (s * s)
        n = np.stack(np.broadcast_arrays(-gx, -gy, np.ones_like(gx)), axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


def saddle_bump(tilt_deg: float = 25.0, saddle_radius: float = 25 * MM, bump_height: float = 3 * MM,
                bump_width: float = 2.5 * MM, bump_centre=(3 * MM, -2 * MM), a_priori_tilt_deg: float = 4.0,
                stiffness: float = KIDNEY_STIFFNESS, spacing: float = 0.25 * MM) -> SaddleBump:
    """The steeper surface of the study: defaults give normals up to 51 deg from vertical and an
    a-priori error of mean 19.1, std 6.3, max 37.5 deg (the paper's: 19, 8, 38)."""
    half = 10 * MM
    axis = np.linspace(-half - 2 * MM, half + 2 * MM, int(round((2 * half + 4 * MM) / spacing)) + 1)
    draft = SaddleBump(None, None, (-half, half, -half, half), float(tilt_deg), float(saddle_radius),
                       float(bump_height), float(bump_width), (float(bump_centre[0]), float(bump_centre[1])),
                       np.zeros(3), 0.0, 0.0, 0.0, 0.0)
    gx, gy = np.meshgrid(axis, axis)
    surface = HeightMap(axis, axis, draft.true_height(gx, gy))
    grid = np.linspace(-half, half, 201)
    sx, sy = np.meshgrid(grid, grid)
    normals = draft.true_normal(sx, sy).reshape(-1, 3)
    mean = normals.mean(axis=0)
    mean /= np.linalg.norm(mean)
    steepest = normals[np.argmax(_angles_deg(normals, mean))]
    axis_of_tilt = np.cross(mean, steepest)
    axis_of_tilt /= np.linalg.norm(axis_of_tilt)
    t = math.radians(a_priori_tilt_deg)
    a_priori = mean * math.cos(t) + np.cross(axis_of_tilt, mean) * math.sin(t)
    a_priori.setflags(write=False)
    error = _angles_deg(normals, a_priori)
    return replace(draft, surface=surface, stiffness=StiffnessMap.uniform(axis, axis, float(stiffness)),
                   a_priori_normal=a_priori, a_priori_error_mean_deg=float(error.mean()),
                   a_priori_error_std_deg=float(error.std()), a_priori_error_max_deg=float(error.max()),
                   max_slope_deg=float(np.degrees(np.arccos(normals[:, 2].min()))))


PHANTOM_CONTINUOUS = ContinuousSettings(amplitude=0.03, frequency=5.0, time_constant=0.2)
"""Excitation and estimator for the silicone phantom (2-4 N/mm): a faster excitation (5 Hz, below the
probe-tissue resonance of 10-14 Hz) and a 0.2 s window (0.4 mm of path at 2 mm/s) for a 1 mm map; the
amplitude keeps F_d plus the peak tissue force plus 3 noise sigmas under the controller's 0.15 N limit."""


def _scan_row(label: str, r, **extra) -> dict:
    e = r.errors
    return dict(label=label, pattern=r.pattern, compensated=bool(r.settings["compensate"]),
                filtered=bool(r.settings["filter_points"]), max_error_mm=1e3 * e["max"],
                rms_error_mm=1e3 * e["rms"], mean_error_mm=1e3 * e["mean"], inner_max_mm=1e3 * e["inner_max"],
                shape_max_mm=1e3 * e["shape_max"], kept=float(r.kept.mean()), points=int(r.points.shape[0]),
                simulated_s=float(r.simulated_time), wall_s=float(r.wall_time), compile_s=float(r.compile_time),
                retractions=int(r.retractions), **extra)


def _sections_mm(r) -> dict:
    return {f"{1e3 * dy:+g}": [(1e3 * np.asarray(a)).tolist() for a in v]
            for dy, v in r.errors["cross_sections"].items()}


def _surface_comparison(name: str, surface, area, normal, stiffness, truth, seed: int, friction: float,
                        patterns=PATTERNS, continuous: ContinuousSettings | None = None) -> dict:
    """Both patterns, compensated and not, each fitted with and without the motion-space filter."""
    rows, sections, timing = [], {}, {}
    for pattern in patterns:
        for compensate in (False, True):
            r = shape_scan(surface, area, pattern, normal=normal, friction=friction, seed=seed, stiffness=stiffness,
                           truth=truth, compensate=compensate, continuous=continuous if compensate else None)
            timing[(pattern, compensate)] = r.simulated_time
            for filtered in (False, True):
                fit = r if filtered == r.settings["filter_points"] else r.refit(filter_points=filtered)
                default = filtered == r.settings["filter_points"]
                rows.append(_scan_row(name, fit, default=default))
                if default:
                    sections[f"{pattern}, {'compensated' if compensate else 'uncompensated'}"] = _sections_mm(fit)
            if compensate:
                rows[-1]["point_std_mm"] = rows[-2]["point_std_mm"] = 1e3 * float(np.median(r.point_std))
                rows[-1]["stiffness_mean"] = rows[-2]["stiffness_mean"] = float(np.mean(r.estimates["stiffness"]))
    ratio = {p: timing[(p, True)] / timing[(p, False)] for p in patterns}
    return dict(rows=rows, sections=sections, time_ratio=ratio, seed=seed, friction=friction,
                area_mm=[1e3 * v for v in area])


def kidney_comparison(seed: int = 0, friction: float = STUDY_FRICTION, patterns=PATTERNS) -> dict:
    """The kidney lobe over its 20 x 20 mm patch: ``rows`` (one per pattern, compensation and filter),
    ``sections`` (the default fits' cross-sections, mm: {label: {y offset: [x, z_fit, z_true]}}),
    ``time_ratio`` (compensated over uncompensated simulated time, per pattern)."""
    lobe = kidney_lobe()
    out = _surface_comparison("kidney lobe", lobe.surface, lobe.bounds, lobe.a_priori_normal, lobe.stiffness,
                              lobe.true_height, seed, friction, patterns)
    out.update(a_priori_error_mean_deg=lobe.a_priori_error_mean_deg,
               a_priori_error_max_deg=lobe.a_priori_error_max_deg)
    return out


def saddle_comparison(seed: int = 0, friction: float = STUDY_FRICTION, patterns=PATTERNS) -> dict:
    """:func:`kidney_comparison` on :func:`saddle_bump`."""
    sb = saddle_bump()
    out = _surface_comparison("saddle with bump", sb.surface, sb.bounds, sb.a_priori_normal, sb.stiffness,
                              sb.true_height, seed, friction, patterns)
    out.update(a_priori_error_mean_deg=sb.a_priori_error_mean_deg, a_priori_error_std_deg=sb.a_priori_error_std_deg,
               a_priori_error_max_deg=sb.a_priori_error_max_deg, max_slope_deg=sb.max_slope_deg)
    return out


def default_fit(rows, pattern: str, compensated: bool) -> dict:
    """The comparison row of ``pattern``'s default fit (the filter ``shape_scan`` applies by default),
    compensated or not."""
    return next(r for r in rows if r["pattern"] == pattern and r["compensated"] == compensated and r["default"])


def _pick(rows, pattern, compensated, filtered) -> dict:
    return next(r for r in rows if r["pattern"] == pattern and r["compensated"] == compensated
                and r["filtered"] == filtered)


def like_for_like(rows) -> list[dict]:
    """Raster against cycloid from comparison rows: ``reduction_pct = 100 (raster max - cycloid max) / raster max``
    with both filtered, both unfiltered, and (labelled ``paper pairing``) the filtered cycloid against
    the unfiltered raster, each uncompensated and compensated. In that order: like for like first."""
    out = []
    for compensated in (False, True):
        for label, cf, rf in (("both filtered", True, True), ("both unfiltered", False, False),
                              ("paper pairing: cycloid filtered, raster unfiltered", True, False)):
            c, r = _pick(rows, "cycloid", compensated, cf), _pick(rows, "raster", compensated, rf)
            out.append(dict(comparison=label, compensated=compensated, like_for_like=cf == rf,
                            raster_max_error_mm=r["max_error_mm"], cycloid_max_error_mm=c["max_error_mm"],
                            reduction_pct=100.0 * (r["max_error_mm"] - c["max_error_mm"]) / r["max_error_mm"]))
    return out


def stiffness_scan(seed: int = 0, spacing: float = 1 * MM, continuous: ContinuousSettings = PHANTOM_CONTINUOUS,
                   grid_step: float = 1 * MM) -> dict:
    """One compensated raster scan of the two-material phantom: its stiffness map, no discrete palpation.

    Returns ``misclassified_rate`` (fraction of the ``grid_step`` grid over the phantom's 16 x 16 mm
    whose class differs from ``phantom.is_hard``), ``misclassified`` ([x, y] mm of those nodes),
    ``threshold`` (N/m), the true ``hard_stiffness``/``soft_stiffness`` (N/m) and the nodes' mean
    and std per true class, the map (``x_mm``, ``y_mm``, ``K`` and ``K_std`` in N/m, rows along y),
    the surface's max error (mm), ``simulated_s``, ``wall_s``, ``retractions``.
    """
    ph = stiffness_phantom()
    r = shape_scan(ph.surface, ph.bounds, "raster", friction=ph.friction, seed=seed, stiffness=ph.stiffness,
                   spacing=spacing, compensate=True, continuous=continuous, map_step=grid_step)
    m = r.stiffness_map
    gx, gy = np.meshgrid(*m.grid)
    truth = ph.is_hard(gx, gy)
    wrong = (m.K > m.threshold) != truth
    return dict(misclassified_rate=float(wrong.mean()),
                misclassified=(1e3 * np.column_stack([gx[wrong], gy[wrong]])).tolist(),
                nodes=int(wrong.size), threshold=float(m.threshold), hard_stiffness=float(ph.hard_stiffness),
                soft_stiffness=float(ph.soft_stiffness), hard_nodes_mean=float(m.K[truth].mean()),
                hard_nodes_std=float(m.K[truth].std()), soft_nodes_mean=float(m.K[~truth].mean()),
                soft_nodes_std=float(m.K[~truth].std()), x_mm=(1e3 * m.grid[0]).tolist(),
                y_mm=(1e3 * m.grid[1]).tolist(),
                K=m.K.tolist(), K_std=m.K_std.tolist(), surface_max_error_mm=1e3 * r.errors["max"],
                simulated_s=float(r.simulated_time), wall_s=float(r.wall_time), retractions=int(r.retractions),
                seed=seed, spacing_mm=1e3 * spacing, settings=dict(amplitude=continuous.amplitude,
                                                                 frequency=continuous.frequency,
                                                                 time_constant=continuous.time_constant))


def continuous_scan_study(seed: int = 0, friction: float = STUDY_FRICTION) -> dict:
    """The whole study of the module docstring; plain data. ``headline``: the compensated kidney-lobe max
    error of each pattern's default fit (mm), the like-for-like reductions (uncompensated, the paper's
    scans treated alike), the phantom map's misclassified rate, the compensated-over-uncompensated time ratios."""
    t0 = time.perf_counter()
    kidney = kidney_comparison(seed, friction)
    saddle = saddle_comparison(seed, friction)
    stiff = stiffness_scan(seed)
    lfl = {"kidney": like_for_like(kidney["rows"]), "saddle": like_for_like(saddle["rows"])}

    def reduction(name, label, compensated):
        return next(x["reduction_pct"] for x in lfl[name]
                    if x["comparison"] == label and x["compensated"] == compensated)

    headline = {
        "kidney_compensated_max_error_mm": {p: default_fit(kidney["rows"], p, True)["max_error_mm"] for p in PATTERNS},
        "kidney_uncompensated_max_error_mm": {p: default_fit(kidney["rows"], p, False)["max_error_mm"] for p in PATTERNS},
        "saddle_compensated_max_error_mm": {p: default_fit(saddle["rows"], p, True)["max_error_mm"] for p in PATTERNS},
        "saddle_uncompensated_max_error_mm": {p: default_fit(saddle["rows"], p, False)["max_error_mm"] for p in PATTERNS},
        "like_for_like_reduction_pct": {"both unfiltered": reduction("kidney", "both unfiltered", False),
                                        "both filtered": reduction("kidney", "both filtered", False)},
        "paper_pairing_reduction_pct": reduction("kidney", "paper pairing: cycloid filtered, raster unfiltered", False),
        "scan_stiffness_misclassified_rate": stiff["misclassified_rate"],
        "time_ratio": {"kidney": kidney["time_ratio"], "saddle": saddle["time_ratio"]},
    }
    return dict(kidney=kidney, saddle=saddle, like_for_like=lfl, stiffness=stiff, headline=headline,
                wall_s=time.perf_counter() - t0)


# ----------------------------------------------------------------------------
# figures


def figure_cross_sections(study: dict, pattern: str = "cycloid"):
    """Compensated against uncompensated cross-sections (mm) of ``pattern``'s default fits, one panel per
    surface of ``study`` (:func:`continuous_scan_study`'s ``kidney`` and ``saddle``, or either alone)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    surfaces = [(k, study[k]) for k in ("kidney", "saddle") if k in study] or [("scan", study)]
    fig, axes = plt.subplots(len(surfaces), 1, figsize=(10, 4.2 * len(surfaces)), squeeze=False, layout="constrained")
    for ax, (name, data) in zip(axes[:, 0], surfaces):
        unc, comp = data["sections"][f"{pattern}, uncompensated"], data["sections"][f"{pattern}, compensated"]
        rows = data["rows"]
        e_u = default_fit(rows, pattern, False)["max_error_mm"]
        e_c = default_fit(rows, pattern, True)["max_error_mm"]
        centre = 0.5 * (data["area_mm"][2] + data["area_mm"][3])
        for j, key in enumerate(unc):
            x, zu, zt = (np.asarray(v) for v in unc[key])
            _, zc, _ = (np.asarray(v) for v in comp[key])
            color = f"C{j}"
            ax.plot(x, zt, "-", color="k", lw=2.5, alpha=0.25)
            ax.plot(x, zu, "--", color=color, lw=1.2)
            ax.plot(x, zc, "-", color=color, lw=1.2, label=f"y = {centre + float(key):+.0f} mm")
        ax.plot([], [], "-", color="k", lw=2.5, alpha=0.25, label="ground truth")
        ax.plot([], [], "--", color="0.4", label=f"uncompensated (max error {e_u:.2f} mm)")
        ax.plot([], [], "-", color="0.4", label=f"compensated (max error {e_c:.2f} mm)")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("z [mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
        title = {"kidney": "kidney lobe", "saddle": "tilted saddle with a bump (steeper)"}.get(name, name)
        ax.set_title(f"{title}, {pattern} scan: the indentation taken out (solid) against the raw probe "
                     f"path (dashed)", fontsize=10)
    fig.suptitle("Shape from one continuous scan: cross-sections, compensated vs uncompensated", fontsize=11)
    return fig


def figure_stiffness_map(stiffness: dict, kernel_search=None):
    """The one-scan stiffness map of the phantom (:func:`stiffness_scan`'s result): (a) K along w (N/mm)
    with the true boundary, the two-means contour and the misclassified nodes, (b) its standard
    deviation; with ``kernel_search`` (a :class:`~palpate.diagrams.exploration.kernel.KernelSearchResult`
    of the same phantom) (c) the kernel search's palpated nodes beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ph = stiffness_phantom()
    x, y = np.asarray(stiffness["x_mm"]), np.asarray(stiffness["y_mm"])
    K, K_std = np.asarray(stiffness["K"]) / 1e3, np.asarray(stiffness["K_std"]) / 1e3
    n = 3 if kernel_search is not None else 2
    fig, axes = plt.subplots(1, n, figsize=(5.4 * n, 5.0), layout="constrained")
    xs = np.linspace(ph.bounds[0], ph.bounds[1], 400)
    step = x[1] - x[0]
    extent = (x[0] - step / 2, x[-1] + step / 2, y[0] - step / 2, y[-1] + step / 2)
    im = axes[0].imshow(K, origin="lower", extent=extent, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=axes[0], label="stiffness along w [N/mm]", shrink=0.85)
    axes[0].contour(x, y, K, levels=[stiffness["threshold"] / 1e3], colors="white", linewidths=1.2)
    wrong = np.asarray(stiffness["misclassified"]).reshape(-1, 2)
    axes[0].plot(wrong[:, 0], wrong[:, 1], "x", color="red", ms=8, mew=2,
                 label=f"misclassified: {len(wrong)} of {stiffness['nodes']} "
                       f"({100 * stiffness['misclassified_rate']:.1f} %)")
    axes[0].set_title(f"(a) one scan, no palpation: map and two-means split "
                      f"({stiffness['threshold'] / 1e3:.2f} N/mm, white)", fontsize=9)
    hi = float(np.percentile(K_std, 97))
    im = axes[1].imshow(K_std, origin="lower", extent=extent, cmap="magma", interpolation="nearest",
                        vmin=float(K_std.min()), vmax=hi)
    fig.colorbar(im, ax=axes[1], label="standard deviation [N/mm]", shrink=0.85, extend="max")
    axes[1].set_title(f"(b) its standard deviation (RLS covariance; colours capped at {hi:.2f}, "
                      f"max {K_std.max():.2f} N/mm at the scan's start)", fontsize=8)
    for ax in axes[:2]:
        ax.plot(1e3 * xs, 1e3 * ph.boundary_y(xs), "--", color="orange", lw=1.5, label="true boundary")
    if kernel_search is not None:
        from .kernel import plot_kernel_search

        plot_kernel_search(kernel_search, ax=axes[2], numbers_on=False, unit=MM, unit_label="mm",
                           title=f"(c) kernel search: {kernel_search.n_nodes} palpated nodes")
        axes[2].plot(1e3 * xs, 1e3 * ph.boundary_y(xs), "--", color="orange", lw=1.5)
        axes[2].set_xlim(extent[0], extent[1])
        axes[2].set_ylim(extent[2], extent[3])
    for ax in axes[:2]:
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal")
    axes[0].legend(fontsize=7, loc="upper right")
    s = stiffness["settings"]
    fig.suptitle(f"Two-material phantom from one continuous raster scan ({stiffness['spacing_mm']:g} mm lines, "
                 f"{s['amplitude']:g} N at {s['frequency']:g} Hz on the force set-point, {s['time_constant']:g} s "
                 f"window; true {stiffness['soft_stiffness'] / 1e3:.2f} / "
                 f"{stiffness['hard_stiffness'] / 1e3:.2f} N/mm)",
                 fontsize=10)
    return fig
