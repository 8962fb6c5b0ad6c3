"""explore(): the stages in order, on a checked :class:`ExploreSettings` (package docstring)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace

import numpy as np

from palpate.blocks.checks import finite, integer, non_negative, positive
from palpate.plants.tissue import PROBE_RADIUS, Tissue

from ..areas import area_within
from ..kernel import KernelSearchResult, kernel_search, stiffness_volume
from ..shape import FILTERED_FORCE_NOISE, MOTION_FORCE_THRESHOLD, SCAN_SPEED
from .boundary import _boundary_start, _Side, follow_boundary
from .groove import _follow_groove, find_groove
from .probe import _Odometer, _Probe
from .records import ExplorationResult, Feature
from .rules import (
    CLEFT_DEPTH, HOME_HEIGHT, MAX_HEIGHT_STD, MM, _area, _centred, _normal, sensed_eps, sensed_force,
    sensed_steps, stiffness_contrast,
)
from .surface import SurfaceEstimate, _deflection, _fit_surface, _palpated_knn, _scan
from .touchdown import _touchdown


MIN_SCAN_FORCE = 3.0 * FILTERED_FORCE_NOISE
"""The smallest scan force :func:`explore` accepts, N: below it the filtered force noise loses the contact."""


@dataclass(frozen=True)
class ExploreSettings:
    """Every setting of :func:`explore`, checked at construction; SI units (m, N, s).

    normal: the a-priori normal the scan is planned with (default the robot's z; at least
    0.2 of its length along z, either sign). pattern: "cycloid" (default) or "raster".
    spacing: scan line spacing, m. levels: kernel-search levels, an integer in [0, 4]
    (step_max = 2^levels step_min; the paper's 2). force, eps, step_min: None (default) for
    the sensed rules; a number overrides one (N, below the scan controller's 0.15 N limit;
    the criterion's unit, (N/m)^3 for V, >= 0; m). follow: follow the features found.
    max_follow_length: longest boundary walk, m (None: the area's perimeter). cleft_depth:
    insertion depth of the cleft follower below the estimated surface, m. home_height: world
    z the touch-down starts from, m. probe_radius: the probe's, m. scan_speed: tangential
    scan speed, m/s. seed: noise seeds of every sensor, an integer >= 0.
    """

    normal: tuple = (0.0, 0.0, 1.0)
    pattern: str = "cycloid"
    spacing: float = 2.0 * MM
    levels: int = 2
    force: float | None = None
    eps: float | None = None
    step_min: float | None = None
    follow: bool = True
    max_follow_length: float | None = None
    cleft_depth: float = CLEFT_DEPTH
    home_height: float = HOME_HEIGHT
    probe_radius: float = PROBE_RADIUS
    scan_speed: float = SCAN_SPEED
    seed: int = 0

    def __post_init__(self):
        e_w = _normal(self.normal)
        if abs(e_w[2]) < 0.2:
            raise ValueError(f"normal must point up from the organ (z component >= 0.2 of its length), "
                             f"got {self.normal!r}")
        if self.pattern not in ("cycloid", "raster"):
            raise ValueError(f"pattern must be 'cycloid' or 'raster', got {self.pattern!r}")
        set_ = object.__setattr__
        set_(self, "spacing", positive("spacing (m)", self.spacing))
        set_(self, "levels", integer("levels", self.levels, 0, 4))
        if self.force is not None:
            force = positive("force (N)", self.force)
            if force >= 0.15:
                raise ValueError(f"force must be below the scan controller's 0.15 N force limit, got {self.force!r}")
            if force < MIN_SCAN_FORCE:
                raise ValueError(f"force must be at least {MIN_SCAN_FORCE:g} N (3 x the filtered force noise of "
                                 f"{FILTERED_FORCE_NOISE:g} N) for the scan to hold contact, got {self.force!r}")
            set_(self, "force", force)
        if self.eps is not None:
            set_(self, "eps", non_negative("eps (the criterion's unit)", self.eps))
        if self.step_min is not None:
            set_(self, "step_min", positive("step_min (m)", self.step_min))
        if self.max_follow_length is not None:
            set_(self, "max_follow_length", positive("max_follow_length (m)", self.max_follow_length))
        set_(self, "cleft_depth", positive("cleft_depth (m)", self.cleft_depth))
        set_(self, "probe_radius", positive("probe_radius (m)", self.probe_radius))
        set_(self, "scan_speed", positive("scan_speed (m/s)", self.scan_speed))
        finite("home_height (m, world z)", self.home_height)
        integer("seed", self.seed, 0)

    @property
    def unit_normal(self) -> np.ndarray:
        """The a-priori unit normal, pointing up (z >= 0)."""
        e_w = _normal(self.normal)
        return -e_w if e_w[2] < 0 else e_w

    def check_area(self, area) -> tuple[float, float, float, float]:
        """``area`` as (x_min, x_max, y_min, y_max), m, checked against these settings' step_min."""
        area = _area(area)
        if self.step_min is not None and \
                self.step_min * 2 ** self.levels > min(area[1] - area[0], area[3] - area[2]) + 1e-12:
            raise ValueError(f"step_min = {self.step_min:g} m gives step_max = 2^levels step_min = "
                             f"{self.step_min * 2 ** self.levels:g} m, larger than the area's shorter side")
        return area


OPTIONS = tuple(f.name for f in fields(ExploreSettings))
"""The keyword options of :func:`explore`: the fields of :class:`ExploreSettings`."""


def explore(tissue: Tissue, area, settings: ExploreSettings | None = None, *, progress=None,
            **options) -> ExplorationResult:
    """Explore ``area`` of an unknown organ: shape, stiffness on the estimated surface, features (package docstring).

    Args:
        tissue: a ``palpate.plants.Tissue`` (simulated; only sensed data are used).
        area: ``(x_min, x_max, y_min, y_max)`` in m, the operator's region of interest.
        settings: an :class:`ExploreSettings` (default: its defaults).
        progress: optional ``progress(stage: str, detail: str)`` callback.
        **options: any field of :class:`ExploreSettings` by name (``normal``, ``pattern``,
            ``spacing``, ``levels``, ``force``, ``eps``, ``step_min``, ``follow``,
            ``max_follow_length``, ``cleft_depth``, ``home_height``, ``probe_radius``,
            ``scan_speed``, ``seed``), replacing that field of ``settings``.

    Returns an :class:`ExplorationResult`. Raises ValueError naming a bad argument.
    """
    if not isinstance(tissue, Tissue):
        raise ValueError(f"tissue must be a plants.Tissue, got {type(tissue).__name__}")
    if settings is None:
        settings = ExploreSettings()
    elif not isinstance(settings, ExploreSettings):
        raise ValueError(f"settings must be an ExploreSettings or None, got {type(settings).__name__}")
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"explore: unknown option(s) {', '.join(unknown)}; the options are {', '.join(OPTIONS)}")
    if options:
        settings = replace(settings, **options)
    area = area_within(settings.check_area(area), tissue.bounds, "the tissue's maps (Tissue.bounds)")
    e_w = settings.unit_normal
    pattern, spacing, levels = settings.pattern, settings.spacing, settings.levels
    force, eps, step_min, follow = settings.force, settings.eps, settings.step_min, settings.follow
    max_follow_length, cleft_depth = settings.max_follow_length, settings.cleft_depth
    home_height, probe_radius, scan_speed, seed = (settings.home_height, settings.probe_radius, settings.scan_speed,
                                                   settings.seed)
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
    if not any(math.isfinite(v) and v > 0 for v in V_coarse):
        statuses = sorted({p.status for p in probe.records if p.stage == "coarse"})
        rule = "sensed from the touch-down" if force is None else "given"
        raise ValueError(f"every palpation of the first coarse grid failed ({', '.join(statuses)}) on the surface "
                         f"scanned at force = {F_d:g} N ({rule}): the fitted surface is not where the organ is "
                         "(is the scan force holding contact, and the area on the organ?)")
    eps_sensed, found_coarse, contrast = sensed_eps(V_coarse)
    eps_used = eps_sensed if eps is None else eps
    probe.stage = "kernel"
    ks = kernel_search(tissue, search_area, smin, smax, eps_used, palpate=probe, surface=surface, progress=refresh)
    probe.cache.clear()
    final = stiffness_contrast(ks.criterion)
    _, found, _ = sensed_eps(ks.criterion)
    threshold = final["t"] if found else math.nan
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


def _light(ks: KernelSearchResult) -> KernelSearchResult:
    """The search result without its per-node PalpationResult objects (they are in ``palpations``)."""
    ks.details = []
    return ks


