"""The scalars that compare palpated nodes (the stiffness volume of Eq. (18), the normal stiffness)
and the split that classifies them into two materials."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["stiffness_volume", "normal_stiffness", "two_means_threshold", "material_groups", "separation_for",
           "SEPARATION", "ONE_MATERIAL_QUANTILES"]

SEPARATION = 6.0
"""Two materials when the contrast D exceeds SEPARATION robust within-group spreads."""

ONE_MATERIAL_QUANTILES = (
    (3, 3830.0), (4, 8686.0), (5, 3283.0), (6, 224.8), (7, 206.2), (8, 62.7), (9, 63.7), (10, 39.0), (12, 22.3),
    (14, 16.2), (17, 13.2), (20, 10.1), (25, 8.26), (30, 6.78), (40, 5.81), (50, 5.14), (70, 4.57), (100, 4.01),
)
"""``(n, q)``: the 99.9 % quantile of ``max(D, 2 G) / s_w`` (:func:`material_groups`) over 20,000 draws of n
independent Gaussian values (one material; numpy ``default_rng(12345)``). With few values the robust spread of
each group is itself uncertain, so one material's scatter reaches far larger ratios than the asymptotic 6."""


def separation_for(n: int, separation: float = SEPARATION) -> float:
    """The ratio ``max(D, 2 G) / s_w`` that two materials must exceed among ``n`` values: ``max(separation,
    q(n))``, q the one-material 99.9 % quantile of :data:`ONE_MATERIAL_QUANTILES` (log-log interpolation; its
    first entry below 3 values, ``separation`` beyond 100)."""
    ns = np.array([q[0] for q in ONE_MATERIAL_QUANTILES], dtype=np.float64)
    qs = np.array([q[1] for q in ONE_MATERIAL_QUANTILES], dtype=np.float64)
    if n > ns[-1]:
        return float(separation)
    q = float(np.exp(np.interp(math.log(max(n, ns[0])), np.log(ns), np.log(qs))))
    return max(float(separation), q)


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

def material_groups(g, separation: float = SEPARATION) -> dict:
    """The two-means split of values ``g`` (log V for a positive criterion) and whether it shows two materials.

    Returns ``threshold`` h (:func:`two_means_threshold` of g), ``stiff`` (bool per value, g > h),
    ``contrast`` D (mean of the stiff group minus mean of the other), ``spread`` s_w (1.4826 x the
    median over all values of |g - median of its group|: the estimates' scatter within a material,
    their uncertainty as the data show it), ``gap`` G (lowest stiff g minus highest other g) and
    ``two_materials``: both groups non-empty and ``D > c s_w`` (each group's mean more than ``c / 2``
    robust spreads from the split) or ``G > c s_w / 2`` (a clean gap, which keeps a small inclusion
    of few nodes), with ``c = separation_for(len(g), separation)``: ``separation`` (default 6), or
    more with fewer than 30 values, so that one material's scatter passes for two at most once in
    1,000 draws of Gaussian noise (:data:`ONE_MATERIAL_QUANTILES`). Otherwise the contrast is what
    the estimates' scatter explains: one material. ``needed``: c.
    """
    g = np.asarray(g, dtype=np.float64).reshape(-1)
    h = two_means_threshold(g)
    stiff = g > h
    hi, lo = g[stiff], g[~stiff]
    both = bool(hi.size and lo.size)
    contrast = float(hi.mean() - lo.mean()) if both else 0.0
    gap = float(hi.min() - lo.max()) if both else 0.0
    dev = np.concatenate([np.abs(grp - np.median(grp)) for grp in (hi, lo) if grp.size])
    spread = 1.4826 * float(np.median(dev))
    needed = separation_for(g.size, separation)
    two = both and (contrast > needed * spread or gap > 0.5 * needed * spread)
    return {"threshold": float(h), "stiff": stiff, "contrast": contrast, "spread": spread, "gap": gap,
            "two_materials": bool(two), "needed": needed}
