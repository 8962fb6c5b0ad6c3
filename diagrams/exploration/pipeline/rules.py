"""The sensed rules of :func:`~palpate.diagrams.exploration.explore` and their constants (the package docstring
of :mod:`palpate.diagrams.exploration.pipeline` states every rule); the area's geometry.

Pure functions, tested against closed forms. SI units.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from palpate.blocks.checks import positive, vector3
from palpate.blocks.paper.projections import tangent_frame
from palpate.plants.tissue import PROBE_RADIUS

from ..areas import checked_area
from ..stiffness_map import two_means_threshold

MM = 1e-3
HOME_HEIGHT = 20.0 * MM
"""World z (m) the probe starts the touch-down from, above the area's centre."""
TOUCHDOWN_TRAVEL = 60.0 * MM
"""Longest descent of one touch-down, m; a failed try moves the home by this much."""
TOUCHDOWN_SPEED = 5.0 * MM
"""Descent speed of the touch-down, m/s."""
TOUCHDOWN_TRIES = 12
"""Most touch-downs before explore gives up."""
PAPER_FORCE = 0.075
"""The paper's normal force setpoint of the shape scan, N."""
MIN_FORCE = 0.05
"""Smallest scan force: 5 sigma of the filtered force noise (0.01 N), N."""
MAX_SCAN_DEFLECTION = 1.0 * MM
"""Largest indentation the force rule accepts before it lowers the force, m."""
UNCERTAINTY_RADIUS = 1.0 * MM
"""Radius (m) of the neighbourhood of a grid node whose residuals give its height uncertainty."""
MIN_RELATIVE_K_ERROR = 0.05
MEDIAN_NODES = 5
"""The deflection rule's K_nn of a node: the median over this many nearest nodes."""
MIN_CONTRAST = 0.25
"""A stiffness feature needs V_hard / V_soft >= 1 + MIN_CONTRAST."""
SCAN_CLEARANCE = 2.0 * MM
"""The scan starts this far above the plane through the touched point, along the a-priori normal, m."""
GRID_STEP = 0.5 * MM
"""Node spacing of the fitted surface, m."""
CLEFT_DEPTH = 1.5 * MM
"""Insertion depth of the cleft follower below the estimated surface, m."""
GROOVE_MAD_FACTOR = 8.0
OUTLIER_PASSES = 4
OUTLIER_SIGMAS = 5.0
OUTLIER_FLOOR = 0.25 * MM
"""The robust fit drops points more than max(5 robust sigma, 0.25 mm) from the surface."""
FALL_DEPTH = 2.0 * MM
"""A dropped point this far below the fit is where the probe fell in (a cleft under the scan), m."""
MIN_FALLEN = 20
"""Fewest fallen scan points (20 ms of the scan at 1 kHz) that make a cleft."""
MAX_HEIGHT_STD = 1.0 * MM
"""The standoff and travel rules use at most this height uncertainty, m."""
STAGES = ("touchdown", "coarse", "kernel", "boundary", "cleft")
TURNS = (0.0, math.radians(60.0), math.radians(-60.0))
"""Headings the boundary follower's predictor tries, turned from the last one (a corner)."""


def _area(area) -> tuple[float, float, float, float]:
    """The checked area (:func:`~palpate.diagrams.exploration.areas.checked_area`), at least 2 mm wide and high."""
    x0, x1, y0, y1 = checked_area(area)
    if min(x1 - x0, y1 - y0) < 2 * MM:
        raise ValueError(f"area must be at least 2 mm wide and high, got {(x1 - x0) / MM:g} x {(y1 - y0) / MM:g} mm")
    return x0, x1, y0, y1


def _normal(value) -> np.ndarray:
    """The unit normal of the plane through ``value`` (3 finite numbers, nonzero), as the scan plans it."""
    return tangent_frame(vector3("normal", value, nonzero=True))[2]


def sensed_force(K_nn: float) -> float:
    """``F_d = min(0.075 N, max(0.05 N, K_nn x 1 mm))`` (package docstring); K_nn in N/m."""
    k = float(K_nn)
    if not (math.isfinite(k) and k > 0):
        return PAPER_FORCE
    return float(min(PAPER_FORCE, max(MIN_FORCE, k * MAX_SCAN_DEFLECTION)))


def sensed_steps(area, indentation: float, probe_radius: float = PROBE_RADIUS, levels: int = 2):
    """``(step_min, step_max, search_area)`` from the contact patch radius ``sqrt(probe_radius indentation)``.

    ``N = max(1, ceil(S / (2^levels a)))`` with ``S`` the area's shorter side;
    ``step_max = S / N``; ``step_min = step_max / 2^levels``; ``search_area`` the largest
    centred rectangle of whole step_max cells (package docstring). Lengths in m.
    """
    x0, x1, y0, y1 = _area(area)
    delta = positive("indentation (m)", indentation)
    a = math.sqrt(positive("probe_radius (m)", probe_radius) * delta)
    S = min(x1 - x0, y1 - y0)
    N = max(1, int(math.ceil(S / (2 ** levels * a) - 1e-9)))
    step_max = S / N
    step_min = step_max / 2 ** levels

    return step_min, step_max, _centred((x0, x1, y0, y1), step_max)


def stiffness_contrast(values) -> dict:
    """The two materials in ``values`` (NaN and values <= 0 ignored): see :func:`sensed_eps`.

    The groups: the two-means split of ``log(values)``
    (:func:`~palpate.diagrams.exploration.stiffness_map.two_means_threshold`; V is a product of
    three stiffnesses, so a material is a ratio, and an outlier does not capture a group).
    Returns ``low``, ``high`` (the groups' medians; high NaN when empty), ``t = (low + high) / 2``
    (the threshold between them; the largest value when one group is empty), ``C = high - low``
    (0 when one group is empty), ``spread`` = 1.4826 median |v - median of its group| (pooled
    over both groups) and ``n``.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size == 0:
        raise ValueError("values: no finite positive criterion values to set eps from (every palpation failed)")
    t_log = two_means_threshold(np.log(v))
    lo, hi = v[np.log(v) <= t_log], v[np.log(v) > t_log]
    dev = [np.abs(g - np.median(g)) for g in (lo, hi) if g.size]
    spread = 1.4826 * float(np.median(np.concatenate(dev)))
    low = float(np.median(lo)) if lo.size else math.nan
    high = float(np.median(hi)) if hi.size else math.nan
    if lo.size and hi.size:
        C, t = high - low, 0.5 * (low + high)
    else:
        C, t = 0.0, float(v.max())
    return {"t": float(t), "low": low, "high": high, "C": float(C), "spread": spread, "n": int(v.size)}


def sensed_eps(values) -> tuple[float, bool, dict]:
    """eps from the first coarse grid: ``(eps, feature_found, contrast)`` (package docstring).

    ``eps = max(C / 2, 3 s_w, MIN_CONTRAST V_lo / 2)``; found when ``C / 2 > 3 s_w`` and ``high / low >= 1 +
    MIN_CONTRAST``. ``values``: the coarse nodes' criterion values (any unit).
    """
    c = stiffness_contrast(values)
    eps = max(0.5 * c["C"], 3.0 * c["spread"], 0.5 * MIN_CONTRAST * c["low"])
    found = bool(0.5 * c["C"] > 3.0 * c["spread"] and c["low"] > 0 and c["high"] / c["low"] >= 1.0 + MIN_CONTRAST)
    return float(eps), found, c


def _centred(area, step_max):
    x0, x1, y0, y1 = area

    def c(lo, hi):
        n = int(math.floor((hi - lo) / step_max + 1e-9))
        pad = 0.5 * ((hi - lo) - n * step_max)
        return lo + pad, lo + pad + n * step_max

    sx, sy = c(x0, x1), c(y0, y1)
    return sx[0], sx[1], sy[0], sy[1]


def _edge_distance(p, area) -> float:
    x0, x1, y0, y1 = area
    return float(min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1]))


def _inside(p, area, tol=1e-12) -> bool:
    x0, x1, y0, y1 = area
    return x0 - tol <= p[0] <= x1 + tol and y0 - tol <= p[1] <= y1 + tol
