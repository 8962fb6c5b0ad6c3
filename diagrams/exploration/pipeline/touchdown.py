"""Stage 0 of explore: the touch-down, the first contact with the organ (package docstring's home rule)."""

from __future__ import annotations

import numpy as np

from .probe import _Probe
from .rules import MM, TOUCHDOWN_SPEED, TOUCHDOWN_TRAVEL, TOUCHDOWN_TRIES


def _touchdown_points(area):
    """Where touch-downs are tried, in order: the centre, then the centres of the area's four quarters."""
    x0, x1, y0, y1 = area
    w, h = x1 - x0, y1 - y0
    return [(x0 + 0.5 * w, y0 + 0.5 * h)] + [(x0 + fx * w, y0 + fy * h) for fy in (0.25, 0.75) for fx in (0.25, 0.75)]


def _touchdown(probe: _Probe, area, home: float):
    """Palpate straight down from ``home`` (package docstring): (PalpationResult, contact point (3,), tries)."""
    z = np.array([0.0, 0.0, 1.0])
    s = probe.palpator.settings
    keep = {"approach_speed": s.approach_speed, "max_travel": s.max_travel}
    probe.set_timing(approach_speed=TOUCHDOWN_SPEED, max_travel=TOUCHDOWN_TRAVEL)
    probe.stage = "touchdown"
    points = _touchdown_points(area)
    tries, k, lowered = 0, 0, False
    try:
        while tries < TOUCHDOWN_TRIES:
            xy = points[k]
            tries += 1
            r = probe.palpate(np.array([xy[0], xy[1], home]) - s.standoff * z, z)
            pressed = r.phases.get("press")
            if r.status == "no contact" or pressed is None:
                k += 1
                if k == len(points):
                    if lowered:
                        break
                    k, lowered, home = 0, True, home - TOUCHDOWN_TRAVEL
                continue
            if pressed < 5e-3:
                home += TOUCHDOWN_TRAVEL
                continue
            if r.failed and r.status != "no convergence":
                raise ValueError(f"touch-down at ({xy[0]:g}, {xy[1]:g}) m failed: {r.status}")
            return r, r.point - r.contact_depth * z, tries
    finally:
        probe.set_timing(**keep)
        probe.stage = "coarse"
    raise ValueError(f"the touch-down found no surface under the area in {tries} tries (descending "
                     f"{TOUCHDOWN_TRAVEL / MM:g} mm from home_height and then from "
                     f"{TOUCHDOWN_TRAVEL / MM:g} mm lower): "
                     "is the area over the organ?")


