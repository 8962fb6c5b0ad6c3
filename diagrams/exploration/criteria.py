"""The scalars that compare palpated nodes (the stiffness volume of Eq. (18), the normal stiffness)
and the split that classifies them into two materials."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["stiffness_volume", "normal_stiffness", "two_means_threshold"]


def stiffness_volume(K) -> float:
    """Eq. (18) with ``c_m = 1``: the product of the singular values of K (= |det K|), (N/m)^3."""
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    if not np.all(np.isfinite(K)):
        return math.nan
    return float(np.prod(np.linalg.svd(K, compute_uv=False)))


def normal_stiffness(K, normal) -> float:
    """``n^T K n``: the stiffness along the unit ``normal`` (3,), N/m."""
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    return float(n @ K @ n)


def two_means_threshold(values) -> float:
    """The two-means split of ``values``: start at the mean, iterate ``t = (mean below t + mean
    above t) / 2`` to a fixed point (at most 100 times); NaNs ignored. Same units as ``values``."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("two_means_threshold needs at least one finite value")
    t = float(v.mean())
    for _ in range(100):
        lo, hi = v[v <= t], v[v > t]
        if lo.size == 0 or hi.size == 0:
            return t
        new = 0.5 * (lo.mean() + hi.mean())
        if new == t:
            break
        t = float(new)
    return t
