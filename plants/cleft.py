"""A cleft: a curve in the tissue plane whose walls resist motion across it.

The cleft is a planar curve (a polyline, or an interpolating cubic spline
resampled into a dense polyline) that runs through the depth of the medium.
A probe near it feels a stiffness tensor (N/m)

    K(p) = k_t(d) t t^T + k_wall m m^T + k_depth e_z e_z^T,

where t is the unit tangent of the curve at the closest point, m = e_z x t the
in-plane normal, d the distance from the probe to the curve, and

    k_t(d) = k_wall - (k_wall - k_along) * influence(d),
    influence(d) = 1 for d <= w/2, a C1 smoothstep to 0 at d = w, 0 beyond,

with w the cleft width. Inside the cleft the tangent is the direction of least
stiffness in the plane (and in 3-D when k_along < k_depth); far from it the
medium is isotropic in the plane with stiffness k_wall. Open ends are rounded:
the distance beyond an end is the distance to the end point.

Tangents are continuous along the curve: each vertex has a unit tangent (the
spline derivative, or the bisector of its two segments for a polyline), and a
point inside a segment takes the normalised linear blend of its two vertex
tangents. The signed distance is positive on the left of the tangent
(counter-clockwise side seen from +z).

Packed layout for numba kernels (``Cleft.pack()``), all float64:

    [n, width, wall, along, depth, nchunks, chunk,            header (7)
     px[n], py[n], s[n], tx[n], ty[n],                        vertices, arclength, tangents
     cx[nchunks], cy[nchunks], r[nchunks]]                    bounding circles

Chunk c covers vertices c*chunk .. min((c+1)*chunk, n-1); its bounding circle
(centre cx, cy, radius r) lets the kernel skip chunks that cannot hold the
closest point. Units: m and N/m.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

CLEFT_HEADER = 7
CHUNK = 16


class ClosestPoint(NamedTuple):
    """Closest point on a cleft to query points (leading shape of the query)."""

    point: np.ndarray
    """(..., 2) closest point on the curve, m."""
    tangent: np.ndarray
    """(..., 2) unit tangent there, pointing towards increasing arclength."""
    signed_distance: np.ndarray
    """(...) distance to the curve, m, positive on the left of the tangent."""
    arclength: np.ndarray
    """(...) arclength of the closest point from the first vertex, m."""


def _positive(name: str, value, allow_zero: bool) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: expected a finite value {bound}, got {v!r}")
    return v


def _control_points(points) -> np.ndarray:
    p = np.array(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points: expected shape (n, 2) in m, got {p.shape}")
    if p.shape[0] < 2:
        raise ValueError(f"points: a cleft needs at least 2 points, got {p.shape[0]}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points: contains NaN or inf; expected finite coordinates (m)")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    if np.any(seg == 0):
        bad = int(np.argmax(seg == 0))
        raise ValueError(f"points: consecutive points {bad} and {bad + 1} coincide; expected distinct points")
    return p


def _bisector_tangents(p: np.ndarray) -> np.ndarray:
    d = np.diff(p, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.empty_like(p)
    t[0], t[-1] = d[0], d[-1]
    mid = d[:-1] + d[1:]
    norm = np.linalg.norm(mid, axis=1, keepdims=True)
    t[1:-1] = np.where(norm > 1e-12, mid / np.where(norm > 0, norm, 1.0), d[1:])
    return t


def influence(distance, width: float) -> np.ndarray:
    """Weight in [0, 1] of the cleft's anisotropy at ``distance`` (m) from its curve."""
    d = np.abs(np.asarray(distance, dtype=np.float64))
    s = np.clip((d - 0.5 * width) / (0.5 * width), 0.0, 1.0)
    return 1.0 - s * s * (3.0 - 2.0 * s)


def _tensor(tx, ty, distance, width, wall, along, depth) -> np.ndarray:
    k_t = wall - (wall - along) * influence(distance, width)
    t = np.stack([tx, ty, np.zeros_like(tx)], axis=-1)
    m = np.stack([-ty, tx, np.zeros_like(tx)], axis=-1)
    k = (k_t[..., None, None] * t[..., :, None] * t[..., None, :]
         + wall * m[..., :, None] * m[..., None, :])
    k[..., 2, 2] += depth
    return k


class Cleft:
    """A planar curve inside the medium with anisotropic wall stiffness.

    Parameters
    ----------
    points : (n, 2) curve points in the plane, m, n >= 2, consecutive points distinct.
    width : cleft width w, m (> 0): full anisotropy within w/2 of the curve,
        fading to none at w (see module doc).
    wall_stiffness : stiffness across the cleft, N/m (> along_stiffness).
    along_stiffness : stiffness along the tangent inside the cleft, N/m (>= 0).
    depth_stiffness : stiffness along z, N/m (>= 0).
    spline : if True, pass an interpolating cubic spline (not-a-knot ends,
        chord-length parameter) through ``points`` and resample it into
        ``samples`` vertices uniformly in the parameter; otherwise the points
        are the polyline.
    samples : number of vertices of the resampled spline; default
        ``max(256, 16 * (n - 1) + 1)``.
    """

    def __init__(self, points, width, wall_stiffness, along_stiffness, depth_stiffness,
                 *, spline: bool = False, samples: int | None = None):
        control = _control_points(points)
        self.width = _positive("width", width, allow_zero=False)
        self.wall_stiffness = _positive("wall_stiffness", wall_stiffness, allow_zero=False)
        self.along_stiffness = _positive("along_stiffness", along_stiffness, allow_zero=True)
        self.depth_stiffness = _positive("depth_stiffness", depth_stiffness, allow_zero=True)
        if not self.along_stiffness < self.wall_stiffness:
            raise ValueError(
                f"along_stiffness: expected less than wall_stiffness ({self.wall_stiffness!r} N/m),"
                f" got {self.along_stiffness!r} N/m"
            )
        self.control_points = control
        if spline:
            n = samples if samples is not None else max(256, 16 * (len(control) - 1) + 1)
            if int(n) < 2:
                raise ValueError(f"samples: expected at least 2 vertices, got {samples!r}")
            chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(control, axis=0), axis=1))])
            curve = CubicSpline(chord, control, axis=0)
            u = np.linspace(0.0, chord[-1], int(n))
            vertices = curve(u)
            deriv = curve(u, 1)
            norm = np.linalg.norm(deriv, axis=1, keepdims=True)
            fallback = _bisector_tangents(vertices)
            tangents = np.where(norm > 1e-12, deriv / np.where(norm > 0, norm, 1.0), fallback)
        else:
            vertices = control.copy()
            tangents = _bisector_tangents(vertices)
        seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
        self.points = vertices
        self.tangents = tangents
        self.arclengths = np.concatenate([[0.0], np.cumsum(seg)])
        for a in (self.control_points, self.points, self.tangents, self.arclengths):
            a.setflags(write=False)

    @property
    def length(self) -> float:
        """Arclength of the curve, m."""
        return float(self.arclengths[-1])

    def closest(self, xy) -> ClosestPoint:
        """Closest point, tangent, signed distance and arclength for points (..., 2) m.

        Brute force over all segments (numpy); the packed kernel
        :func:`cleft_closest` gives the same answer faster.
        """
        q = np.asarray(xy, dtype=np.float64)
        if q.shape[-1:] != (2,):
            raise ValueError(f"xy: expected points of shape (..., 2) in m, got {q.shape}")
        flat = q.reshape(-1, 2)
        seg_index = np.empty(len(flat), dtype=np.int64)
        seg_u = np.empty(len(flat))
        a = self.points[:-1]
        d = np.diff(self.points, axis=0)
        dd = np.einsum("ij,ij->i", d, d)
        block = max(1, 2_000_000 // max(1, len(a)))
        for start in range(0, len(flat), block):
            p = flat[start:start + block, None, :]
            u = np.clip(np.einsum("mij,ij->mi", p - a, d) / dd, 0.0, 1.0)
            gap = p - (a + u[..., None] * d)
            best = np.argmin(np.einsum("mij,mij->mi", gap, gap), axis=1)
            seg_index[start:start + block] = best
            seg_u[start:start + block] = u[np.arange(len(best)), best]
        point = a[seg_index] + seg_u[:, None] * d[seg_index]
        tangent = ((1 - seg_u)[:, None] * self.tangents[seg_index]
                   + seg_u[:, None] * self.tangents[seg_index + 1])
        tnorm = np.linalg.norm(tangent, axis=1, keepdims=True)
        seg_dir = d[seg_index] / np.sqrt(dd[seg_index])[:, None]
        tangent = np.where(tnorm > 1e-12, tangent / np.where(tnorm > 0, tnorm, 1.0), seg_dir)
        gap = flat - point
        dist = np.linalg.norm(gap, axis=1)
        cross = tangent[:, 0] * gap[:, 1] - tangent[:, 1] * gap[:, 0]
        signed = np.where(cross >= 0, dist, -dist)
        s = self.arclengths[seg_index] + seg_u * np.sqrt(dd[seg_index])
        lead = q.shape[:-1]
        return ClosestPoint(point.reshape(lead + (2,)), tangent.reshape(lead + (2,)),
                            signed.reshape(lead), s.reshape(lead))

    def distance_to_curve(self, points) -> np.ndarray:
        """Unsigned distance (m) from points (..., 2) or (..., 3) (z ignored) to the curve."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] not in ((2,), (3,)):
            raise ValueError(f"points: expected shape (..., 2) or (..., 3) in m, got {p.shape}")
        return np.abs(self.closest(p[..., :2]).signed_distance)

    def point_at(self, arclength) -> np.ndarray:
        """Curve points (..., 2) m at arclength(s) m, clamped to [0, length]."""
        s = np.clip(np.asarray(arclength, dtype=np.float64), 0.0, self.length)
        return np.stack([np.interp(s, self.arclengths, self.points[:, k]) for k in (0, 1)], axis=-1)

    def tangent_at(self, arclength) -> np.ndarray:
        """Unit tangents (..., 2) at arclength(s) m, clamped to [0, length]."""
        s = np.clip(np.asarray(arclength, dtype=np.float64), 0.0, self.length)
        t = np.stack([np.interp(s, self.arclengths, self.tangents[:, k]) for k in (0, 1)], axis=-1)
        return t / np.linalg.norm(t, axis=-1, keepdims=True)

    def influence(self, xy) -> np.ndarray:
        """Weight in [0, 1] of the cleft's anisotropy at points (..., 2) m."""
        return influence(self.closest(xy).signed_distance, self.width)

    def stiffness(self, xy) -> np.ndarray:
        """Stiffness tensors (..., 3, 3), N/m, felt by a probe at points (..., 2) m."""
        c = self.closest(xy)
        return _tensor(c.tangent[..., 0], c.tangent[..., 1], c.signed_distance, self.width,
                       self.wall_stiffness, self.along_stiffness, self.depth_stiffness)

    def pack(self) -> np.ndarray:
        """Flat float64 array for :func:`cleft_closest` and :func:`cleft_stiffness_at` (module doc)."""
        n = len(self.points)
        nseg = n - 1
        nchunks = (nseg + CHUNK - 1) // CHUNK
        centres = np.empty((nchunks, 2))
        radii = np.empty(nchunks)
        for c in range(nchunks):
            v = self.points[c * CHUNK: min((c + 1) * CHUNK, nseg) + 1]
            lo, hi = v.min(axis=0), v.max(axis=0)
            centres[c] = 0.5 * (lo + hi)
            radii[c] = np.max(np.linalg.norm(v - centres[c], axis=1)) * (1 + 1e-12)
        header = [n, self.width, self.wall_stiffness, self.along_stiffness, self.depth_stiffness, nchunks, CHUNK]
        return np.concatenate([header, self.points[:, 0], self.points[:, 1], self.arclengths,
                               self.tangents[:, 0], self.tangents[:, 1],
                               centres[:, 0], centres[:, 1], radii]).astype(np.float64)

    def __repr__(self) -> str:
        return (f"Cleft({len(self.points)} vertices, length {self.length:.4g} m, width {self.width:.3g} m,"
                f" wall {self.wall_stiffness:.4g} / along {self.along_stiffness:.4g}"
                f" / depth {self.depth_stiffness:.4g} N/m)")


# ----------------------------------------------------------------------------
# numba kernels over the packed cleft

@njit(cache=True)
def _search_chunk(packed, px0, py0, first, last, x, y, best_d2, best_seg, best_u):
    """Exact search over segments first..last-1; returns the improved (d2, seg, u)."""
    for i in range(first, last):
        ax = packed[px0 + i]
        ay = packed[py0 + i]
        dx = packed[px0 + i + 1] - ax
        dy = packed[py0 + i + 1] - ay
        u = ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)
        if u < 0.0:
            u = 0.0
        elif u > 1.0:
            u = 1.0
        gx = x - (ax + u * dx)
        gy = y - (ay + u * dy)
        d2 = gx * gx + gy * gy
        if d2 < best_d2:
            best_d2 = d2
            best_seg = i
            best_u = u
    return best_d2, best_seg, best_u


@njit(cache=True)
def cleft_closest(packed, offset, x, y):
    """Closest point on a packed Cleft to the probe at (x, y) m.

    Returns ``(cx, cy, tx, ty, signed_distance, arclength)``: the closest
    point (m), the unit tangent there, the distance (m, positive on the left
    of the tangent) and the arclength of the closest point (m).
    """
    n = int(packed[offset])
    nchunks = int(packed[offset + 5])
    chunk = int(packed[offset + 6])
    px0 = offset + CLEFT_HEADER
    py0 = px0 + n
    s0 = py0 + n
    tx0 = s0 + n
    ty0 = tx0 + n
    cx0 = ty0 + n
    cy0 = cx0 + nchunks
    r0 = cy0 + nchunks
    nseg = n - 1

    first_chunk = 0
    first_bound = np.inf
    for c in range(nchunks):
        dx = x - packed[cx0 + c]
        dy = y - packed[cy0 + c]
        bound = np.sqrt(dx * dx + dy * dy) - packed[r0 + c]
        if bound < first_bound:
            first_bound = bound
            first_chunk = c
    start = first_chunk * chunk
    best_d2, seg, u = _search_chunk(packed, px0, py0, start, min(start + chunk, nseg), x, y,
                                    np.inf, 0, 0.0)
    for c in range(nchunks):
        if c == first_chunk:
            continue
        dx = x - packed[cx0 + c]
        dy = y - packed[cy0 + c]
        bound = np.sqrt(dx * dx + dy * dy) - packed[r0 + c]
        if bound <= 0.0 or bound * bound < best_d2:
            start = c * chunk
            best_d2, seg, u = _search_chunk(packed, px0, py0, start, min(start + chunk, nseg), x, y,
                                            best_d2, seg, u)

    ax = packed[px0 + seg]
    ay = packed[py0 + seg]
    dx = packed[px0 + seg + 1] - ax
    dy = packed[py0 + seg + 1] - ay
    seg_len = np.sqrt(dx * dx + dy * dy)
    cx = ax + u * dx
    cy = ay + u * dy
    tx = (1.0 - u) * packed[tx0 + seg] + u * packed[tx0 + seg + 1]
    ty = (1.0 - u) * packed[ty0 + seg] + u * packed[ty0 + seg + 1]
    tn = np.sqrt(tx * tx + ty * ty)
    if tn > 1e-12:
        tx /= tn
        ty /= tn
    else:
        tx = dx / seg_len
        ty = dy / seg_len
    gx = x - cx
    gy = y - cy
    dist = np.sqrt(gx * gx + gy * gy)
    if tx * gy - ty * gx < 0.0:
        dist = -dist
    return cx, cy, tx, ty, dist, packed[s0 + seg] + u * seg_len


@njit(cache=True)
def cleft_stiffness_at(packed, offset, x, y, out3x3):
    """Write the cleft's 3x3 stiffness tensor (N/m) at probe (x, y) m into out3x3.

    Returns the influence weight in [0, 1] (1 inside the cleft, 0 far away),
    so a caller can blend the cleft with a bulk stiffness field.
    """
    width = packed[offset + 1]
    wall = packed[offset + 2]
    along = packed[offset + 3]
    depth = packed[offset + 4]
    _, _, tx, ty, dist, _ = cleft_closest(packed, offset, x, y)
    s = (abs(dist) - 0.5 * width) / (0.5 * width)
    if s < 0.0:
        s = 0.0
    elif s > 1.0:
        s = 1.0
    weight = 1.0 - s * s * (3.0 - 2.0 * s)
    k_t = wall - (wall - along) * weight
    out3x3[0, 0] = k_t * tx * tx + wall * ty * ty
    out3x3[1, 1] = k_t * ty * ty + wall * tx * tx
    out3x3[0, 1] = (k_t - wall) * tx * ty
    out3x3[1, 0] = out3x3[0, 1]
    out3x3[0, 2] = 0.0
    out3x3[2, 0] = 0.0
    out3x3[1, 2] = 0.0
    out3x3[2, 1] = 0.0
    out3x3[2, 2] = depth
    return weight
