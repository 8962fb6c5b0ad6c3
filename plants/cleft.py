"""A cleft: a slot through the tissue along a planar curve, whose two walls are tissue.

Geometry. The cleft is a planar curve (a polyline, or an interpolating cubic
spline resampled into a dense polyline) that runs through the depth of the
medium from its top surface down. Its two walls are vertical sheets parallel to
the curve at ``+- g`` from it (``g = width / 2``, the undeformed half-opening;
``width = 0`` is a closed cut). A probe whose tip is at ``p = (x, y, z)`` sees:

- the closest point ``c`` of the curve, its unit tangent ``t`` (increasing
  arclength), the in-plane normal ``m = e_z x t = (-t_y, t_x)``, the lateral
  offset ``s`` (the signed distance to the curve, positive on the ``+m`` side,
  the left of the tangent; beyond an end, the offset ``(p - c) . m`` from the
  end's tangent line) and the excess ``e`` beyond an end (``(p - c) . t`` past
  the last point, ``-(p - c) . t`` before the first; 0 in between);
- its reach ``a``: the sphere's half-width at the level of the top surface,
  ``a = sqrt(h (2 r - h))`` for a tip ``0 < h < r`` below the surface, ``r``
  deeper (``palpate.plants.contact.probe_reach``; ``r`` the probe radius,
  ``h = z_surface(x, y) - z``).

The probe is *in the slot* when ``h > 0``, ``e < a`` (the walls run straight
on along the end tangent for one reach beyond each end: the ends are open) and
``|s| < a + g`` (its sphere overlaps the slot). There the top surface is not
touched; the walls are: the sphere penetrates the left wall (at ``s = +g``) by
``delta_L = a + s - g`` and the right wall (at ``s = -g``) by ``delta_R = a - s
- g`` where positive. The left wall pushes the probe along ``-m``, the right
one along ``+m``; each is a stick-slip contact of ``palpate.plants.tissue``
with stiffness ``K_w = k_wall (n n^T + r_s (I - n n^T))`` (n its push
direction, ``r_s`` the shear ratio) and the walls' friction coefficient. Both
walls in contact give ``2 k_wall`` across the cleft and, while the walls stick,
``2 r_s k_wall`` along it and vertically: the direction of least stiffness in
the plane is the tangent, and the smaller the friction, the earlier the walls
slide and the softer the cleft feels along it. A probe out of the slot (beyond
an end by a reach or more, or laterally out of the sphere's overlap) is in the
bulk, on the top surface; that switch is discontinuous (the model is meant for
a probe inside the slot, as Algorithm 2 keeps it).

Tangents are continuous along the curve: each vertex has a unit tangent (the
spline derivative, or the bisector of its two segments for a polyline), and a
point inside a segment takes the normalised linear blend of its two vertex
tangents. The walls' friction coefficient is a number, None (the tissue's own),
or a function of the position along the curve, sampled at the vertices and
interpolated linearly along each segment.

Packed layout for numba kernels (``Cleft.pack()``), all float64:

    [n, half_gap, wall, has_friction, nchunks, chunk, 0,      header (7)
     px[n], py[n], s[n], tx[n], ty[n], mu[n],                 vertices, arclength, tangents, friction
     cx[nchunks], cy[nchunks], r[nchunks]]                    bounding circles

Chunk c covers vertices c*chunk .. min((c+1)*chunk, n-1); its bounding circle
(centre cx, cy, radius r) lets the kernel skip chunks that cannot hold the
closest point. Units: m and N/m.
"""

from __future__ import annotations

from typing import NamedTuple

import warnings

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

from palpate.blocks.arguments import RecordsArguments
from palpate.blocks.checks import non_negative, positive
from palpate.blocks.layout import Fields

from .contact import MINDLIN_SHEAR_RATIO, probe_reach_array

CLEFT_FIELDS = Fields("Cleft header", ("n_vertices", 1), ("half_gap", 1), ("wall_stiffness", 1), ("has_friction", 1),
                      ("n_chunks", 1), ("chunk", 1), ("spare", 1))
CLEFT_HEADER = CLEFT_FIELDS.size
CLEFT = CLEFT_FIELDS.at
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


class CleftFrame(NamedTuple):
    """The slot's frame at query points (leading shape of the query); see the module docstring."""

    point: np.ndarray
    """(..., 2) closest point on the curve, m."""
    tangent: np.ndarray
    """(..., 2) unit tangent t there."""
    lateral: np.ndarray
    """(...) lateral offset s along m = e_z x t, m."""
    excess: np.ndarray
    """(...) distance beyond the nearer end along its tangent, m (0 between the ends)."""
    arclength: np.ndarray
    """(...) arclength of the closest point, m."""


class Cleft(RecordsArguments):
    """A slot along a planar curve through the medium; its two walls are tissue (module docstring).

    Parameters
    ----------
    points : (n, 2) curve points in the plane, m, n >= 2, consecutive points distinct.
    width : the slot's undeformed opening ``2 g``, m (>= 0; 0 is a closed cut).
    wall_stiffness : k_wall, the walls' normal contact stiffness, N/m (> 0); along the
        walls (shear) they have the tissue's shear ratio times it.
    along_stiffness, depth_stiffness : deprecated and ignored (the stiffness along the
        cleft and vertically is now the walls' shear stiffness); a DeprecationWarning
        when given.
    friction : the walls' friction coefficient: None (the tissue's ``friction``), a number
        in [0, 1], or a function ``mu(x, y)`` of positions on the curve (m, arrays)
        returning values in [0, 1], sampled at the vertices.
    spline : if True, pass an interpolating cubic spline (not-a-knot ends,
        chord-length parameter) through ``points`` and resample it into
        ``samples`` vertices uniformly in the parameter; otherwise the points
        are the polyline.
    samples : number of vertices of the resampled spline; default
        ``max(256, 16 * (n - 1) + 1)``.
    """

    def __init__(self, points, width, wall_stiffness, along_stiffness=None, depth_stiffness=None,
                 *, friction=None, spline: bool = False, samples: int | None = None):
        control = _control_points(points)
        self.width = non_negative("width (m)", width)
        self.wall_stiffness = positive("wall_stiffness (N/m)", wall_stiffness)
        for name, value in (("along_stiffness", along_stiffness), ("depth_stiffness", depth_stiffness)):
            if value is not None:
                non_negative(f"{name} (N/m)", value)
                warnings.warn(f"Cleft({name}=...) is deprecated and ignored: along the cleft and vertically the "
                              "probe feels the walls' shear stiffness (the tissue's shear ratio times "
                              "wall_stiffness) while they stick, and their friction when they slide",
                              DeprecationWarning, stacklevel=2)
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
        self.friction = _friction(friction, vertices)
        """Per-vertex friction coefficients (n,), or None (the tissue's)."""
        for a in (self.control_points, self.points, self.tangents, self.arclengths):
            a.setflags(write=False)
        if self.friction is not None:
            self.friction.setflags(write=False)

    @property
    def half_gap(self) -> float:
        """g = width / 2, m."""
        return 0.5 * self.width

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

    def frame(self, xy) -> CleftFrame:
        """Closest point, tangent, lateral offset, excess beyond an end and arclength for points (..., 2) m."""
        c = self.closest(xy)
        q = np.asarray(xy, dtype=np.float64)
        gap = q - c.point
        t = c.tangent
        along = np.einsum("...i,...i->...", gap, t)
        across = t[..., 0] * gap[..., 1] - t[..., 1] * gap[..., 0]
        at_start = c.arclength <= 0.0
        at_end = c.arclength >= self.length
        excess = np.where(at_end, np.maximum(along, 0.0), np.where(at_start, np.maximum(-along, 0.0), 0.0))
        beyond = excess > 0
        lateral = np.where(beyond, across, c.signed_distance)
        return CleftFrame(c.point, t, lateral, excess, c.arclength)

    def in_slot(self, xy, reach) -> np.ndarray:
        """True where a probe of reach ``a`` (m, >= 0; ``probe_reach``) at (..., 2) m is in the slot."""
        f = self.frame(xy)
        a = np.asarray(reach, dtype=np.float64)
        return (a > 0) & (f.excess < a) & (np.abs(f.lateral) < a + self.half_gap)

    def wall_penetrations(self, xy, reach) -> tuple[np.ndarray, np.ndarray]:
        """(delta_left, delta_right), m: the sphere's penetration into each wall (0 out of contact or the slot)."""
        f = self.frame(xy)
        a = np.asarray(reach, dtype=np.float64)
        inside = self.in_slot(xy, reach)
        left = np.where(inside, np.maximum(a + f.lateral - self.half_gap, 0.0), 0.0)
        right = np.where(inside, np.maximum(a - f.lateral - self.half_gap, 0.0), 0.0)
        return left, right

    def stiffness(self, xy, reach, shear_ratio: float = MINDLIN_SHEAR_RATIO) -> np.ndarray:
        """Stiffness tensors (..., 3, 3), N/m, of the walls that touch a probe of ``reach`` (m), while they stick.

        Each wall in contact adds ``k_wall (m m^T + shear_ratio (I - m m^T))`` (m = e_z x t); 0 out of
        the slot. Ground truth for scoring: what palpation inside the slot should estimate.
        """
        f = self.frame(xy)
        left, right = self.wall_penetrations(xy, reach)
        walls = (left > 0).astype(float) + (right > 0).astype(float)
        t = f.tangent
        m = np.stack([-t[..., 1], t[..., 0], np.zeros_like(t[..., 0])], axis=-1)
        mm = m[..., :, None] * m[..., None, :]
        unit = self.wall_stiffness * (mm + shear_ratio * (np.eye(3) - mm))
        return walls[..., None, None] * unit

    def friction_at(self, xy) -> np.ndarray:
        """The walls' friction coefficient at the closest point of points (..., 2) m (NaN: the tissue's)."""
        c = self.closest(xy)
        if self.friction is None:
            return np.full(np.shape(c.arclength), np.nan)
        return np.interp(c.arclength, self.arclengths, self.friction)

    @staticmethod
    def reach(depth, probe_radius: float) -> np.ndarray:
        """The probe's reach a (m) at tip ``depth`` (m) below the top surface (module docstring)."""
        return probe_reach_array(depth, probe_radius)

    def pack(self) -> np.ndarray:
        """Flat float64 array for :func:`cleft_locate` and :func:`cleft_closest` (module doc)."""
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
        has_mu = self.friction is not None
        mu = self.friction if has_mu else np.full(n, -1.0)
        header = CLEFT_FIELDS.pack(n_vertices=n, half_gap=self.half_gap, wall_stiffness=self.wall_stiffness,
                                   has_friction=1.0 if has_mu else 0.0, n_chunks=nchunks, chunk=CHUNK, spare=0.0)
        return np.concatenate([header, self.points[:, 0], self.points[:, 1], self.arclengths,
                               self.tangents[:, 0], self.tangents[:, 1], mu,
                               centres[:, 0], centres[:, 1], radii]).astype(np.float64)

    def __repr__(self) -> str:
        mu = ("tissue's" if self.friction is None else
              f"{self.friction.min():.3g}" if np.ptp(self.friction) == 0 else
              f"{self.friction.min():.3g}..{self.friction.max():.3g}")
        return (f"Cleft({len(self.points)} vertices, length {self.length:.4g} m, width {self.width:.3g} m,"
                f" wall {self.wall_stiffness:.4g} N/m, friction {mu})")


def _friction(value, vertices: np.ndarray) -> np.ndarray | None:
    if value is None:
        return None
    if callable(value):
        mu = np.asarray(value(vertices[:, 0], vertices[:, 1]), dtype=np.float64)
        mu = np.broadcast_to(mu, (len(vertices),)).copy()
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ValueError(f"friction: expected None, a number in [0, 1] or a function mu(x, y), got {value!r}")
        mu = np.full(len(vertices), float(value))
    if not np.all(np.isfinite(mu)) or np.any(mu < 0) or np.any(mu > 1):
        bad = mu[~(np.isfinite(mu) & (mu >= 0) & (mu <= 1))][0]
        raise ValueError(f"friction: expected coefficients in [0, 1], got {bad!r}")
    return mu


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
def _closest_segment(packed, offset, x, y):
    """(segment index, fraction u in it) of the closest point of a packed Cleft to (x, y) m."""
    n = int(packed[offset + CLEFT.n_vertices])
    nchunks = int(packed[offset + CLEFT.n_chunks])
    chunk = int(packed[offset + CLEFT.chunk])
    px0 = offset + CLEFT_HEADER
    py0 = px0 + n
    s0 = py0 + n
    tx0 = s0 + n
    ty0 = tx0 + n
    mu0 = ty0 + n
    cx0 = mu0 + n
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

    return seg, u


@njit(cache=True)
def _closest_on(packed, offset, x, y):
    """(cx, cy, tx, ty, signed distance, arclength, segment, u) of the closest point (see cleft_closest)."""
    n = int(packed[offset + CLEFT.n_vertices])
    px0 = offset + CLEFT_HEADER
    py0 = px0 + n
    s0 = py0 + n
    tx0 = s0 + n
    ty0 = tx0 + n
    seg, u = _closest_segment(packed, offset, x, y)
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
    return cx, cy, tx, ty, dist, packed[s0 + seg] + u * seg_len, seg, u


@njit(cache=True)
def cleft_closest(packed, offset, x, y):
    """Closest point on a packed Cleft to the probe at (x, y) m.

    Returns ``(cx, cy, tx, ty, signed_distance, arclength)``: the closest
    point (m), the unit tangent there, the distance (m, positive on the left
    of the tangent) and the arclength of the closest point (m).
    """
    cx, cy, tx, ty, dist, arc, _, _ = _closest_on(packed, offset, x, y)
    return cx, cy, tx, ty, dist, arc


@njit(cache=True)
def cleft_locate(packed, offset, x, y):
    """The slot's frame at a probe at (x, y) m (module docstring).

    Returns ``(tx, ty, lateral, excess, mu)``: the unit tangent at the closest
    point, the lateral offset s (m, along m = e_z x t), the excess beyond an
    end (m, 0 between the ends) and the walls' friction coefficient there
    (-1 when the cleft has none of its own).
    """
    n = int(packed[offset + CLEFT.n_vertices])
    cx, cy, tx, ty, dist, _, seg, u = _closest_on(packed, offset, x, y)
    excess = 0.0
    lateral = dist
    along = (x - cx) * tx + (y - cy) * ty
    if seg == n - 2 and u >= 1.0 and along > 0.0:
        excess = along
    elif seg == 0 and u <= 0.0 and along < 0.0:
        excess = -along
    if excess > 0.0:
        lateral = tx * (y - cy) - ty * (x - cx)
    mu = -1.0
    if packed[offset + CLEFT.has_friction] > 0.5:
        mu0 = offset + CLEFT_HEADER + 5 * n
        mu = (1.0 - u) * packed[mu0 + seg] + u * packed[mu0 + seg + 1]
    return tx, ty, lateral, excess, mu
