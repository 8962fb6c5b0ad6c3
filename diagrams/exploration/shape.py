"""Shape exploration (paper Sec. 4.2 and 5.1, Figs. 1-3, 9, 10): one diagram, one run, a fitted surface.

:func:`shape_scan` assembles, on a 0.2 ms base tick (5 kHz)::

    path (RasterPath | CycloidPath, 1 kHz, gated) --p_d, v_d, a_d--> rig (the rig around ctrl)
    rig.scanning --> path.go

with the rig of :mod:`palpate.diagrams.exploration.rig` (robot, tissue, sensor chain,
position filter) around ``ctrl`` (HybridForceMotion, 1 kHz; its inner name is ``rig.ctrl``),

runs it until the path has been travelled (the path stops the run), and then,
exactly:

1. Point cloud: the robot position at every controller tick (1 kHz) at which the
   controller is in force control and its filtered normal force is at least
   ``contact_fraction F_d`` (the controller's own contact criterion; the true
   contact state is not used).
2. Filter (the paper's, for the cycloid by default): drop the points whose
   force error in the motion space, ``|W_bar f_filtered|`` (the desired
   motion-space force is 0), exceeds ``motion_force_threshold`` (0.02 N).
3. Fit: the points inside ``area`` are fitted on a grid of step ``grid_step``
   over ``area`` by :func:`palpate.diagrams.exploration.surface_fit.gridfit`.
4. Errors against the true height (``truth(x, y)``, default the HeightMap):
   ``Z_fit - Z_true`` at every grid node: max of the absolute value, RMS, mean,
   and cross-sections at constant y (the paper's Fig. 9b: Y = 95, 100, 105 mm
   are the centre and +-5 mm).

The scan plane is the plane through ``(x_c, y_c, surface(x_c, y_c))`` (the
centre of ``area``) perpendicular to the a-priori ``normal``; its (u, v)
rectangle is :func:`palpate.blocks.paper.paths.plane_area` of ``area``; raster lines run
along u (world x). The probe starts ``clearance`` above the surface at the
path's first point (placing the probe uses the surface; the scan does not).
The probe touches the surface at ``p_d + s w`` with s its distance along w
below the plane (the surface's offset plus the deflection), so where w is
tilted the contact points are displaced by ``s w_xy`` from the planned path
(about 0.7 mm on the kidney lobe): the raster's outer lines can fall short of
the area's edge, while the cycloid sweeps b beyond them.

Compensation (``compensate=True``, the default; beyond the paper, issue 15; the paper's
scan is ``compensate=False``, which every reproduction of its figures uses): the diagram
also holds a sine added to the force set-point and the continuous estimator of
:mod:`palpate.diagrams.exploration.scan_estimator` (``excitation`` and ``est``, see
:func:`shape_diagram`), and step 1 becomes: the *corrected* point ``est.surface`` =
``p_filtered + delta w`` (the filtered position moved out of the tissue by the estimated
indentation along w, Eq. (C4) of :mod:`palpate.blocks.paper.scan_estimation`) at every
controller tick that meets the contact criterion above, at which the estimator is fed
(``est.valid``) and whose indentation standard deviation (C5) is at most
``continuous.max_point_std``; the result's ``point_std`` holds those standard deviations,
``raw_contact`` the robot positions of the same ticks, ``estimates`` the stiffness,
damping and indentation there, and ``stiffness_map`` the one-scan stiffness map
(:class:`~palpate.diagrams.exploration.scan_estimator.ScanStiffnessMap`, from the same ticks
whose stiffness standard deviation is at most ``continuous.max_relative_std`` of the estimate,
placed ``continuous.map_lag`` s back along the path). Steps 2-4 are unchanged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from palpate.blocks import Sine
from palpate.blocks.checks import one_of, positive
from palpate.blocks.paper.hybrid import FORCE_CONTROL, HybridForceMotion
from palpate.blocks.paper.paths import CycloidPath, RasterPath, plane_area
from palpate.blocks.paper.projections import tangent_frame
from palpate.diagrams.diagram import Diagram
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

from .areas import area_within
from .rig import BASE_PERIOD, CONTROL_PERIOD, FILTERED_FORCE_NOISE, ROBOT_MASS, ROBOT_VISCOUS, RigSettings, rig_diagram
from .scan_estimator import EST_LOGGED, ContinuousSettings, ScanStiffnessMap, estimator_diagram, stiffness_map
from .surface_fit import gridfit

__all__ = ["shape_scan", "shape_diagram", "ShapeScanResult", "pattern_study", "direction_asymmetry", "PATTERNS",
           "ROBOT_MASS", "ROBOT_VISCOUS",
           "MOTION_BANDWIDTH_HZ", "FILTERED_FORCE_NOISE", "MOTION_FORCE_THRESHOLD", "SCAN_SPEED", "BASE_PERIOD"]

PATTERNS = ("cycloid", "raster")
MOTION_BANDWIDTH_HZ = 10.0
"""Natural frequency of the motion space's critically damped error dynamics, Hz."""
MOTION_FORCE_THRESHOLD = 0.02
"""The paper's threshold on the motion-space force error of a cycloid point, N."""
SCAN_SPEED = 2e-3
"""Tangential speed along the path, m/s."""
INNER_MARGIN = 1e-3
"""Margin, m, of the inner region over which ``inner_max`` and ``inner_rms`` are taken."""
LOGGED = ("rig.robot.p", "rig.ctrl.mode", "rig.ctrl.normal_force", "rig.ctrl.motion_force", "path.line", "path.v")


def _stiffness_map(surface: HeightMap, stiffness) -> StiffnessMap:
    if isinstance(stiffness, StiffnessMap):
        return stiffness
    k = np.asarray(stiffness, dtype=np.float64)
    if k.size != 1 or not np.isfinite(k).all() or not float(k.reshape(-1)[0]) > 0:
        raise ValueError(f"stiffness must be a StiffnessMap or a positive number of N/m, got {stiffness!r}")
    return StiffnessMap.uniform(surface.x, surface.y, float(k.reshape(-1)[0]))


def shape_diagram(surface: HeightMap, stiffness, path, *, normal, force=0.075, friction=0.1, seed=0,
                  noise=FILTERED_FORCE_NOISE, x0=(0.0, 0.0, 0.0), controller: dict | None = None,
                  tissue: dict | None = None, rig: RigSettings | None = None,
                  continuous: ContinuousSettings | None = None) -> Diagram:
    """The scan diagram of the module docstring around a ready path block (``gated=True``).

    stiffness: a StiffnessMap or a uniform stiffness (N/m); noise: the filtered
    force noise standard deviation (N) the sensor's raw noise is set to give;
    x0: the robot's initial position (m); controller, tissue: extra keyword
    arguments of HybridForceMotion and Tissue; rig: the rig's constants (default
    :class:`~palpate.diagrams.exploration.rig.RigSettings` with ``filtered_noise=noise``).
    The controller's inverse dynamics use the rig's robot model (mass, viscous and
    Coulomb friction).

    continuous: with settings (:class:`~palpate.diagrams.exploration.scan_estimator.ContinuousSettings`)
    the diagram also holds the excitation and the continuous estimator of
    :mod:`palpate.diagrams.exploration.scan_estimator`: ``excitation`` (a 1 kHz Sine of
    ``amplitude`` N at ``frequency`` Hz) drives ``rig.force_offset`` (the controller is built
    with ``force_input=True``), and ``est`` (:func:`~palpate.diagrams.exploration.scan_estimator.estimator_diagram`)
    reads ``rig.p_filtered``, ``rig.f_sensed`` and ``rig.scanning``. None (default): neither.
    """
    settings = RigSettings(filtered_noise=noise) if rig is None else rig
    wn = 2 * math.pi * MOTION_BANDWIDTH_HZ
    ctrl_kw = dict(mass=settings.robot_mass, kp=wn * wn, kd=2 * wn, normal=normal, force=force,
                   viscous=settings.robot_viscous, coulomb=settings.robot_coulomb, sample_time=CONTROL_PERIOD)
    ctrl_kw.update(controller or {})
    if continuous is not None:
        ctrl_kw["force_input"] = True
    tissue_kw = dict(friction=friction)
    tissue_kw.update(tissue or {})
    d = Diagram(BASE_PERIOD, name="shape_scan")
    d.add("path", path)
    d.add("rig", rig_diagram(Tissue(surface, _stiffness_map(surface, stiffness), **tissue_kw),
                             HybridForceMotion(**ctrl_kw), settings, seed=seed, x0=x0))
    d.connect("path.p", "rig.p_d")
    d.connect("path.v", "rig.v_d")
    d.connect("path.a", "rig.a_d")
    d.connect("rig.scanning", "path.go")
    if continuous is not None:
        d.add("excitation", Sine(continuous.amplitude, continuous.frequency, sample_time=CONTROL_PERIOD))
        d.add("est", estimator_diagram(normal, force, continuous, settings))
        d.connect("excitation.y", "rig.force_offset")
        d.connect("rig.p_filtered", "est.p")
        d.connect("rig.f_sensed", "est.f")
        d.connect("rig.scanning", "est.gate")
    return d


@dataclass
class ShapeScanResult:
    """What :func:`shape_scan` returns. Lengths in m, forces in N, times in s.

    points: (n, 3) the point cloud after the filter (inside and outside ``area``).
    contact: (m, 3) every contact point before the filter; ``kept`` (m,) which passed it.
    grid: (x_nodes, y_nodes, Z) the fitted surface, ``Z[j, i]`` at (x_nodes[i], y_nodes[j]).
    truth: (ny, nx) the true height at the nodes.
    errors: of ``E = Z - truth`` over the nodes: ``max`` (max |E|), ``rms``, ``mean``,
        ``shape_max`` (max |E - mean E|: the error left after removing a uniform
        offset such as the deflection), ``shape_std``, ``inner_max`` and ``inner_rms``
        (over the nodes at least ``INNER_MARGIN`` inside the area: the raster's
        contact points can fall short of the area's edge, see below), and
        ``cross_sections`` {y offset: (x, z_fit, z_true)} at ``y_c + offset``.
    samples: per contact point (1 kHz): ``line`` (path line, j + 0.5 on connectors),
        ``direction`` (3, unit direction of the desired motion), ``normal_force``,
        ``motion_force`` (``|W_bar f_filtered|``), ``t``.
    With compensation (module docstring) ``contact`` holds the corrected points and
    ``raw_contact`` (m, 3) the robot positions, ``point_std`` (m,) their standard deviations
    along w, ``estimates`` per point ``stiffness``, ``stiffness_std`` (N/m), ``damping``,
    ``damping_std`` (N s/m), ``indentation`` (m), ``p_filtered`` (m, 3), and
    ``stiffness_map`` the scan's stiffness map; without, these are None / empty.
    off_map: the probe went past the edge of the surface's grid during the run (a logged
    robot position outside ``surface.bounds``), where the compiled map kept the edge's
    values; the area itself must lie inside the grid (ValueError otherwise).
    """

    pattern: str
    points: np.ndarray
    contact: np.ndarray
    kept: np.ndarray
    grid: tuple[np.ndarray, np.ndarray, np.ndarray]
    truth: np.ndarray
    errors: dict
    samples: dict
    normal: np.ndarray
    area: tuple[float, float, float, float]
    simulated_time: float
    wall_time: float
    compile_time: float
    retractions: int
    stopped_by: str | None
    settings: dict = field(default_factory=dict)
    raw_contact: np.ndarray | None = None
    point_std: np.ndarray | None = None
    estimates: dict = field(default_factory=dict)
    stiffness_map: ScanStiffnessMap | None = None
    off_map: bool = False

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second of the run (compile excluded)."""
        return self.simulated_time / self.wall_time if self.wall_time > 0 else math.inf

    def residuals(self, truth=None) -> np.ndarray:
        """``z - truth(x, y)`` of every contact point (before the filter), m."""
        fn = self.settings["truth"] if truth is None else truth
        return self.contact[:, 2] - fn(self.contact[:, 0], self.contact[:, 1])

    def line_bias(self, truth=None) -> dict[int, float]:
        """Mean residual (m) of the contact points on each path line (connectors excluded)."""
        res = self.residuals(truth)
        line = self.samples["line"]
        return {int(j): float(res[line == j].mean()) for j in np.unique(line) if j == int(j)}

    def slope_along_motion(self, surface_normal=None) -> np.ndarray:
        """Per contact point, how steeply the surface rises along the desired motion, seen in the scan frame.

        ``-(n . d) / (n . w)`` with n the true unit surface normal at the point
        (``surface_normal(x, y)``, default the HeightMap's, continued past its grid's edge as the
        plant continued it for the probe: ``outside="edge"``), d the motion direction and w the
        a-priori normal: > 0 uphill (the probe must rise along w), < 0 downhill.
        """
        fn = partial(self.settings["surface"].normal, outside="edge") if surface_normal is None else surface_normal
        n = np.asarray(fn(self.contact[:, 0], self.contact[:, 1]), dtype=np.float64).reshape(-1, 3)
        return -np.einsum("ij,ij->i", n, self.samples["direction"]) / (n @ self.normal)

    def direction_bias(self, threshold: float = 0.1, surface_normal=None, truth=None) -> dict[int, tuple]:
        """Per path line: (mean residual uphill, mean residual downhill, points up, points down), m.

        Uphill: ``slope_along_motion > threshold``; downhill: ``< -threshold``
        (contact points of the line, before the filter). NaN where a line has none.
        """
        res = self.residuals(truth)
        slope = self.slope_along_motion(surface_normal)
        line = self.samples["line"]
        out = {}
        for j in np.unique(line):
            if j != int(j):
                continue
            up = (line == j) & (slope > threshold)
            down = (line == j) & (slope < -threshold)
            out[int(j)] = (float(res[up].mean()) if up.any() else math.nan,
                           float(res[down].mean()) if down.any() else math.nan, int(up.sum()), int(down.sum()))
        return out

    def refit(self, filter_points: bool | None = None, threshold: float | None = None,
              smoothness: float | None = None, grid_step: float | None = None) -> "ShapeScanResult":
        """The same scan with another point filter or fit (no new simulation); None keeps the setting."""
        st = dict(self.settings)
        for key, value in (("filter_points", filter_points), ("threshold", threshold), ("smoothness", smoothness),
                           ("grid_step", grid_step)):
            if value is not None:
                st[key] = value
        kept, grid, truth, errors = _fit(self.contact, self.samples["motion_force"], self.area, st)
        return replace(self, points=self.contact[kept], kept=kept, grid=grid, truth=truth, errors=errors,
                       settings=st)


def _fit(contact, motion_force, area, st):
    """(kept, grid, truth at the nodes, errors): steps 2-4 of the module docstring."""
    threshold = positive("motion_force_threshold (N)", st["threshold"])
    kept = motion_force <= threshold if st["filter_points"] else np.ones(contact.shape[0], dtype=bool)
    points = contact[kept]
    grid_step = positive("grid_step (m)", st["grid_step"])
    x_nodes = _nodes(area[0], area[1], grid_step)
    y_nodes = _nodes(area[2], area[3], grid_step)
    inside = ((points[:, 0] >= area[0]) & (points[:, 0] <= area[1])
              & (points[:, 1] >= area[2]) & (points[:, 1] <= area[3]))
    if inside.sum() < 3:
        raise ValueError(f"the scan left {int(inside.sum())} points inside the area; nothing to fit")
    Z = gridfit(points[inside, 0], points[inside, 1], points[inside, 2], x_nodes, y_nodes, st["smoothness"])
    gx, gy = np.meshgrid(x_nodes, y_nodes)
    truth = st["truth"]
    Z_true = np.asarray(truth(gx, gy), dtype=np.float64)
    err = Z - Z_true
    yc = 0.5 * (area[2] + area[3])
    sections = {}
    for dy in st["cross_sections"]:
        y = yc + float(dy)
        if area[2] <= y <= area[3]:
            sections[float(dy)] = (x_nodes.copy(), _bilinear_row(x_nodes, y_nodes, Z, y),
                                   np.asarray(truth(x_nodes, np.full_like(x_nodes, y)), dtype=np.float64))
    shape_err = err - err.mean()
    margin = float(st.get("inner_margin", INNER_MARGIN))
    inner = ((gx >= area[0] + margin) & (gx <= area[1] - margin) & (gy >= area[2] + margin) & (gy <= area[3] - margin))
    errors = {"max": float(np.abs(err).max()), "rms": float(np.sqrt(np.mean(err**2))), "mean": float(err.mean()),
              "shape_max": float(np.abs(shape_err).max()), "shape_std": float(shape_err.std()),
              "inner_max": float(np.abs(err[inner]).max()) if inner.any() else math.nan,
              "inner_rms": float(np.sqrt(np.mean(err[inner] ** 2))) if inner.any() else math.nan,
              "cross_sections": sections}
    return kept, (x_nodes, y_nodes, Z), Z_true, errors


def _nodes(lo: float, hi: float, step: float) -> np.ndarray:
    return np.linspace(lo, hi, max(3, int(round((hi - lo) / step)) + 1))


def _bilinear_row(x_nodes, y_nodes, Z, y):
    j = int(np.clip(np.searchsorted(y_nodes, y, side="right") - 1, 0, y_nodes.size - 2))
    t = (y - y_nodes[j]) / (y_nodes[j + 1] - y_nodes[j])
    return (1 - t) * Z[j] + t * Z[j + 1]


def shape_scan(surface: HeightMap, area, pattern: str = "cycloid", normal=(0.0, 0.0, 1.0), force: float = 0.075,
               spacing: float = 2e-3, a: float = 1e-3 / math.pi, b: float = 2e-3, friction: float = 0.1,
               seed: int = 0, speed: float = SCAN_SPEED, stiffness=40.0, truth=None,
               filter_points: bool | None = None, motion_force_threshold: float = MOTION_FORCE_THRESHOLD,
               grid_step: float = 0.5e-3, smoothness: float = 1.0, noise: float = FILTERED_FORCE_NOISE,
               clearance: float = 1e-3, cross_sections=(-5e-3, 0.0, 5e-3), specialize: bool | None = None,
               controller: dict | None = None, tissue: dict | None = None, progress: bool = False,
               max_duration: float | None = None, compensate: bool = True,
               continuous: ContinuousSettings | None = None, map_step: float = 1e-3) -> ShapeScanResult:
    """Scan ``area`` of ``surface`` under hybrid force-motion control and fit the surface (module docstring).

    surface: a ``palpate.plants.HeightMap`` (m). area: (x_min, x_max, y_min, y_max), m, in the
    world x-y plane. pattern: "cycloid" or "raster". normal: the a-priori normal
    (3). force: the desired normal force F_d, N. spacing: between raster lines, m.
    a, b: the trochoid of Eq. (3), m. friction: the tissue's Coulomb coefficient.
    seed: the force sensor's noise seed. speed: tangential speed, m/s.
    stiffness: a StiffnessMap or N/m (default 40, ``palpate.plants.phantoms.KIDNEY_STIFFNESS``).
    truth: callable (x, y) -> true height (default ``surface.height`` continued past the grid's edge,
        ``outside="edge"``, as the plant continued it: the residuals score every contact, off the grid too).
    filter_points: apply the motion-space force filter (default: for the cycloid only, as the paper, and
        only without compensation: the filter stood in for the varying indentation, which the
        compensation takes out).
    motion_force_threshold: N. grid_step: m. smoothness: gridfit's. noise: filtered force noise std, N.
    clearance: start height above the surface, m. cross_sections: y offsets from the
    area's centre, m.
    controller, tissue: extra keyword arguments for HybridForceMotion / Tissue.
    max_duration: simulated-time cap, s (default: 1.2 x the path's duration + 60 s; the log is
        preallocated for it).
    compensate: take the indentation out (default True; module docstring, "Compensation");
        False is the paper's scan, without the excitation and the estimator. continuous: the excitation and estimator settings
        (:class:`~palpate.diagrams.exploration.scan_estimator.ContinuousSettings`, default its
        defaults, chosen for soft tissue ~10-100 N/m). map_step: the stiffness map's grid step, m.
    specialize: compile the loop for this layout (default: without compensation only; the
        RLS kernel inlined into a specialized loop exceeds numba's SSA recursion limit).
    """
    if not isinstance(surface, HeightMap):
        raise ValueError(f"surface must be a plants.HeightMap, got {type(surface).__name__}")
    pattern = one_of("pattern", pattern, PATTERNS)
    area = area_within(area, surface.bounds, "the surface's grid")
    force = positive("force (N)", force)
    spacing = positive("spacing (m)", spacing)
    speed = positive("speed (m/s)", speed)
    clearance = positive("clearance (m)", clearance)
    threshold = positive("motion_force_threshold (N)", motion_force_threshold)
    positive("grid_step (m)", grid_step)
    if not (isinstance(friction, (int, float, np.floating)) and 0.0 <= float(friction) <= 1.0):
        raise ValueError(f"friction must be a coefficient in [0, 1], got {friction!r}")
    if not (isinstance(noise, (int, float, np.floating)) and math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a standard deviation >= 0 in N, got {noise!r}")
    try:
        e_u, e_v, e_w = tangent_frame(normal)
    except ValueError as exc:
        raise ValueError(str(exc)) from None
    truth = partial(surface.height, outside="edge") if truth is None else truth
    if filter_points is None:
        filter_points = pattern == "cycloid" and not compensate

    xc, yc = 0.5 * (area[0] + area[1]), 0.5 * (area[2] + area[3])
    origin = np.array([xc, yc, float(surface.height(xc, yc))])
    uv_area = plane_area(area, e_w, origin)
    if pattern == "cycloid":
        path = CycloidPath(uv_area, spacing, speed, a=a, b=b, normal=e_w, origin=origin, gated=True)
    else:
        path = RasterPath(uv_area, spacing, speed, normal=e_w, origin=origin, gated=True)
    start = origin + uv_area[0] * e_u + path.lines()[0] * e_v
    if pattern == "cycloid":
        start = start - b * e_v
    z_start = float(surface.height(start[0], start[1], outside="edge"))  # the cycloid may start past the grid's edge
    x0 = start + e_w * ((z_start - start[2]) / e_w[2] + clearance / e_w[2])
    if not isinstance(compensate, bool):
        raise ValueError(f"compensate must be True or False, got {compensate!r}")
    if continuous is not None and not isinstance(continuous, ContinuousSettings):
        raise ValueError(f"continuous must be a ContinuousSettings or None, got {type(continuous).__name__}")
    cont = (ContinuousSettings() if continuous is None else continuous) if compensate else None
    if specialize is None:
        specialize = not compensate
    d = shape_diagram(surface, stiffness, path, normal=e_w, force=force, friction=float(friction), seed=seed,
                      noise=float(noise), x0=x0, controller=controller, tissue=tissue, continuous=cont)
    t0 = time.perf_counter()
    sim = d.compile(log=list(LOGGED) + (list(EST_LOGGED) if compensate else []),
                    log_every=int(round(1e-3 / BASE_PERIOD)), progress=progress, specialize=specialize)
    compile_time = time.perf_counter() - t0
    duration = 1.2 * path.duration() + 60.0 if max_duration is None else positive("max_duration (s)", max_duration)
    t0 = time.perf_counter()
    res = sim.run(duration=duration)
    wall = time.perf_counter() - t0
    simulated_time = sim.k * sim.dt

    on_threshold = float(d.blocks["rig"].blocks["ctrl"].params["contact_fraction"]) * force
    normal_force = res["rig.ctrl.normal_force"][:, 0]
    in_contact = (res["rig.ctrl.mode"][:, 0] == FORCE_CONTROL) & (normal_force >= on_threshold)
    extra = {}
    if compensate:
        in_contact, contact, extra = _compensated(res, in_contact, cont, area, map_step)
    else:
        contact = res["rig.robot.p"][in_contact]
    velocity = res["path.v"][in_contact]
    speed_now = np.linalg.norm(velocity, axis=1, keepdims=True)
    samples = {"line": res["path.line"][in_contact, 0],
               "direction": np.divide(velocity, speed_now, out=np.zeros_like(velocity), where=speed_now > 0),
               "normal_force": normal_force[in_contact],
               "motion_force": np.linalg.norm(res["rig.ctrl.motion_force"][in_contact], axis=1),
               "t": res.t[in_contact]}
    gx0, gx1, gy0, gy1 = surface.bounds
    robot = res["rig.robot.p"]
    off_map = bool(np.any((robot[:, 0] < gx0) | (robot[:, 0] > gx1) | (robot[:, 1] < gy0) | (robot[:, 1] > gy1)))
    del res, normal_force, in_contact, velocity, speed_now, robot
    settings = dict(force=force, spacing=spacing, a=a, b=b, friction=float(friction), seed=seed, speed=speed,
                    filter_points=bool(filter_points), threshold=threshold, grid_step=grid_step,
                    smoothness=smoothness, noise=noise, truth=truth, surface=surface,
                    cross_sections=tuple(cross_sections), path_duration=path.duration(), stiffness=stiffness,
                    compensate=compensate, continuous=cont)
    if contact.shape[0] < 3:
        raise ValueError(f"the scan made contact at {contact.shape[0]} controller ticks; nothing to fit")
    kept, grid, Z_true, errors = _fit(contact, samples["motion_force"], area, settings)
    extra["off_map"] = off_map
    return ShapeScanResult(pattern, contact[kept], contact, kept, grid, Z_true, errors, samples, e_w, area,
                           simulated_time, wall, compile_time, int(sim.get_state("rig.ctrl")["retractions"]),
                           sim.stopped_by, settings, **extra)


def _compensated(res, in_contact, cont: ContinuousSettings, area, map_step):
    """(selected ticks, corrected points, the result's extra fields) of a compensated scan."""
    valid = in_contact & (res["est.valid"][:, 0] >= 0.5)
    std = res["est.indentation_std"][:, 0]
    chosen = valid & np.isfinite(std)
    if cont.max_point_std is not None:
        chosen &= std <= cont.max_point_std
    n = valid.size
    lag = int(round(cont.map_lag / CONTROL_PERIOD))
    placed = res["est.position"][np.clip(np.arange(n) - lag, 0, n - 1)]
    k, k_std = res["est.stiffness"][:, 0], res["est.stiffness_std"][:, 0]
    mapped = valid & (k_std <= cont.max_relative_std * k)
    try:
        smap = stiffness_map(placed[mapped], k[mapped], k_std[mapped], area, map_step)
    except ValueError:
        smap = None
    extra = dict(raw_contact=res["rig.robot.p"][chosen], point_std=std[chosen],
                 estimates={"stiffness": res["est.stiffness"][chosen, 0],
                            "stiffness_std": res["est.stiffness_std"][chosen, 0],
                            "damping": res["est.damping"][chosen, 0], "damping_std": res["est.damping_std"][chosen, 0],
                            "indentation": res["est.indentation"][chosen, 0],
                            "p_filtered": res["est.position"][chosen]},
                 stiffness_map=smap)
    return chosen, res["est.surface"][chosen], extra


SLOPE_BINS = ((0.1, 0.2), (0.2, 0.35), (0.35, 1.0))
"""|slope along the motion| bins over which uphill and downhill residuals are compared."""


def direction_asymmetry(result: ShapeScanResult, bins=SLOPE_BINS) -> float:
    """Mean over ``bins`` of (downhill - uphill) mean residual, m, at matched |slope along the motion|.

    > 0: points sliding uphill sit deeper than points sliding downhill on equally
    steep ground (the asymmetry of Fig. 2). Contact points on lines only, before
    the filter; bins with no uphill or no downhill points are skipped.
    """
    res = result.residuals()
    slope = result.slope_along_motion()
    on_line = result.samples["line"] == np.round(result.samples["line"])
    diffs = []
    for lo, hi in bins:
        up = on_line & (slope >= lo) & (slope < hi)
        down = on_line & (-slope >= lo) & (-slope < hi)
        if up.any() and down.any():
            diffs.append(res[down].mean() - res[up].mean())
    return float(np.mean(diffs)) if diffs else math.nan


def pattern_study(surface: HeightMap, area, frictions=(0.02, 0.1, 0.2, 0.3), seeds=(1, 2, 3),
                  **scan) -> list[dict]:
    """Raster against cycloid over friction coefficients and noise seeds (the Fig. 9/10 comparison).

    For each friction and seed both patterns are scanned once with
    :func:`shape_scan` (``scan`` holds its other arguments: normal, stiffness, truth,
    ...), and each scan is fitted with and without the motion-space force filter
    (:meth:`ShapeScanResult.refit`). One row per (friction, seed, pattern, filtered):
    the errors (m), the fraction of points kept, :func:`direction_asymmetry` (m),
    the wall and simulated times (s). The paper's pairing is the raster
    unfiltered against the cycloid filtered (``paper=True`` on those rows).
    """
    rows = []
    for mu in frictions:
        for seed in seeds:
            for pattern in PATTERNS:
                result = shape_scan(surface, area, pattern, friction=mu, seed=seed, **{"compensate": False, **scan})
                asymmetry = direction_asymmetry(result)
                for filtered in (False, True):
                    same = filtered == result.settings["filter_points"]
                    fit = result if same else result.refit(filter_points=filtered)
                    rows.append(dict(friction=mu, seed=seed, pattern=pattern, filtered=filtered,
                                     paper=filtered == (pattern == "cycloid"),
                                     **{k: v for k, v in fit.errors.items() if k != "cross_sections"},
                                     kept=float(fit.kept.mean()), asymmetry=asymmetry, wall=result.wall_time,
                                     simulated=result.simulated_time))
    return rows
