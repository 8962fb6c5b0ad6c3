"""The rectangle of an exploration: ``area = (x_min, x_max, y_min, y_max)`` in m, checked once for every
search, scan and exploration, and against the extent of what is explored (a tissue's or a surface's maps)."""

from __future__ import annotations

import numpy as np

from palpate.blocks.checks import show

__all__ = ["checked_area", "area_within"]


def checked_area(area, field: str = "area") -> tuple[float, float, float, float]:
    """``area`` as four floats (x_min, x_max, y_min, y_max), m, with x_min < x_max and y_min < y_max.

    ValueError naming ``field`` and the value otherwise.
    """
    try:
        vals = np.array(area, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be (x_min, x_max, y_min, y_max) in m, got {area!r}") from None
    if vals.size != 4 or not np.isfinite(vals).all():
        raise ValueError(f"{field} must be four finite numbers (x_min, x_max, y_min, y_max) in m, got {show(area)}")
    x0, x1, y0, y1 = (float(v) for v in vals)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"{field} is empty: need x_max > x_min and y_max > y_min, got {(x0, x1, y0, y1)}")
    return x0, x1, y0, y1


def area_within(area, bounds, what: str, field: str = "area", tol: float = 1e-12) -> tuple[float, float, float, float]:
    """:func:`checked_area`, and inside ``bounds`` (x_min, x_max, y_min, y_max, m) of ``what`` (e.g. "the
    tissue's maps"); ValueError naming the area and the bounds otherwise."""
    a = checked_area(area, field)
    x0, x1, y0, y1 = (float(v) for v in bounds)
    if a[0] < x0 - tol or a[1] > x1 + tol or a[2] < y0 - tol or a[3] > y1 + tol:
        raise ValueError(f"{field} {list(a)} m lies outside {what}, x in [{x0:g}, {x1:g}] m and y in "
                         f"[{y0:g}, {y1:g}] m")
    return a
