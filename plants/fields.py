"""Gridded fields over the tissue plane: surface height and stiffness.

Both fields live on a rectilinear grid: an x axis of shape (nx,), a y axis of
shape (ny,), both strictly increasing (spacing may vary), and node values
indexed ``[j, i]`` for the node at ``(x[i], y[j])`` (row = y, column = x, the
layout of ``numpy.meshgrid(x, y)``). A point on a cell edge belongs to the
cell above it (``x[i] <= x < x[i+1]``); the last node belongs to the last cell.

Height: C1 bicubic Hermite interpolation
----------------------------------------
``HeightMap`` interpolates with a bicubic Hermite patch per cell, so height
and gradient are continuous across grid lines (C1; the second derivatives
jump). The patch of cell ``[x_i, x_i+1] x [y_j, y_j+1]`` with ``hx = x_i+1 -
x_i``, ``hy = y_j+1 - y_j``, ``t = (x - x_i) / hx``, ``u = (y - y_j) / hy``::

    z(t, u) = sum over the corners (a, b) in {0, 1}^2 of
              H_a(t) H_b(u) z_ab + hx G_a(t) H_b(u) zx_ab
              + hy H_a(t) G_b(u) zy_ab + hx hy G_a(t) G_b(u) zxy_ab

    H_0(t) = 2t^3 - 3t^2 + 1,  H_1(t) = 3t^2 - 2t^3,
    G_0(t) = t^3 - 2t^2 + t,   G_1(t) = t^3 - t^2

(corner (a, b) is node (i + a, j + b)). The node derivatives ``zx = dz/dx``,
``zy = dz/dy`` and ``zxy = d2z/dxdy`` are estimated once from the node heights
by second-order finite differences (``numpy.gradient(..., edge_order=2)``:
three-point central differences weighted for uneven spacing inside, one-sided
three-point differences on the edges; first order on an axis of only two
nodes). Every quadratic, and every ``x y`` term, is reproduced exactly (planes
in particular), and so is the separable product of two 1-D cubic Hermite
interpolants with those derivatives. On an edge ``x = x_i`` the height and
both slopes depend only on the data of that edge's nodes, which both
neighbouring cells share: that is the C1 continuity.

Outside the grid
----------------
The public queries (``HeightMap.height``, ``gradient``, ``normal``;
``StiffnessMap.tensor``, ``along``) refuse a point outside the grid's rectangle
(``bounds``, m) with a ValueError naming the point and the bounds; an array of
points is refused if any one is outside, naming the first (C order). A point
past an edge by at most :data:`EDGE_TOLERANCE` of the grid's extent along that
axis (rounding) counts as on the edge and is evaluated there (slopes included). ``outside="edge"`` asks for the edge
continuation instead, explicitly: the query is clamped to the nearest point of
the rectangle, so the field continues its edge values unchanged and the
gradient component across the crossed edge is zero there (the derivative of the
clamped field; C1 holds inside the rectangle). The packed kernels below always
continue the edge so: a probe that drifts past an edge inside a compiled run
keeps the edge's values.

Stiffness: bilinear
-------------------
``StiffnessMap`` values between nodes are bilinear in the cell: exact at the
nodes, continuous everywhere, a convex combination of the four nodes (so
interpolated tensors stay symmetric positive semidefinite).

Packed forms
------------
Each field has a Python side (numpy, vectorised over arrays of points) and a
packed side for numba kernels, which receive only flat float64 arrays:

- ``HeightMap.pack()``: ``[nx, ny, x[0..nx), y[0..ny), z, zx, zy, zxy]``, each
  of the four node arrays row-major (ny*nx), read by
  :func:`height_and_gradient`.
- ``StiffnessMap.pack()``: ``[nx, ny, ncomp, x[0..nx), y[0..ny),
  k row-major (ny*nx*ncomp)]`` with ``ncomp`` 1 (scalar, isotropic) or 6 (the
  unique entries of a symmetric tensor in Voigt order xx, yy, zz, yz, xz, xy),
  read by :func:`stiffness_at` and :func:`stiffness_along`.

A packed field may sit anywhere inside a larger parameter array; every kernel
takes the ``offset`` of its first element. Units: coordinates and heights in
m, slopes dimensionless, stiffness in N/m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Protocol, Sequence

import numpy as np
from numba import njit

from palpate.blocks import checks
from palpate.blocks.arguments import RecordsArguments
from palpate.blocks.layout import Fields

HEIGHT_FIELDS = Fields("HeightMap header", ("nx", 1), ("ny", 1))
HEIGHT_HEADER = HEIGHT_FIELDS.size
HM = HEIGHT_FIELDS.at
STIFFNESS_FIELDS = Fields("StiffnessMap header", ("nx", 1), ("ny", 1), ("n_components", 1))
STIFFNESS_HEADER = STIFFNESS_FIELDS.size
SM = STIFFNESS_FIELDS.at
VOIGT_INDEX = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


# ----------------------------------------------------------------------------
# validation

def _axis(name: str, values) -> np.ndarray:
    axis = np.array(values, dtype=np.float64)
    if axis.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D axis, got shape {axis.shape}")
    if axis.size < 2:
        raise ValueError(f"{name}: expected at least 2 grid nodes, got {axis.size}")
    if not np.all(np.isfinite(axis)):
        raise ValueError(f"{name}: axis contains NaN or inf; expected finite coordinates (m)")
    steps = np.diff(axis)
    if np.any(steps <= 0):
        bad = int(np.argmax(steps <= 0))
        raise ValueError(
            f"{name}: axis must be strictly increasing, but {name}[{bad}] = {float(axis[bad])!r}"
            f" >= {name}[{bad + 1}] = {float(axis[bad + 1])!r}"
        )
    return axis


def _symmetric_psd(name: str, tensors: np.ndarray) -> None:
    """Raise unless every 3x3 tensor in ``tensors`` (..., 3, 3) is symmetric PSD."""
    scale = max(float(np.max(np.abs(tensors))), 1e-300)
    asym = np.max(np.abs(tensors - np.swapaxes(tensors, -1, -2)), axis=(-1, -2))
    if np.any(asym > 1e-9 * scale):
        where = np.unravel_index(int(np.argmax(asym)), asym.shape)
        raise ValueError(
            f"{name}: stiffness tensor at index {tuple(int(w) for w in where)} is not symmetric"
            f" (|K - K^T| = {asym[where]:.3g} N/m); expected symmetric 3x3 tensors"
        )
    smallest = np.linalg.eigvalsh(0.5 * (tensors + np.swapaxes(tensors, -1, -2)))[..., 0]
    if np.any(smallest < -1e-12 * scale):
        where = np.unravel_index(int(np.argmin(smallest)), smallest.shape)
        raise ValueError(
            f"{name}: negative stiffness at index {tuple(int(w) for w in where)}"
            f" (smallest eigenvalue {smallest[where]:.6g} N/m); expected positive semidefinite tensors"
        )


def _stiffness_value(name: str, value) -> np.ndarray:
    """A region's or label's stiffness: a scalar >= 0 or a symmetric PSD 3x3 (N/m)."""
    k = np.asarray(value, dtype=np.float64)
    if k.shape not in ((), (3, 3)):
        raise ValueError(f"{name}: expected a scalar or a 3x3 tensor (N/m), got shape {k.shape}")
    checks.finite_array(name, k)
    if k.ndim == 0 and k < 0:
        raise ValueError(f"{name}: negative stiffness {float(k)!r} N/m; expected >= 0")
    if k.ndim == 2:
        _symmetric_psd(name, k)
    return k


def _as_tensor(k: np.ndarray) -> np.ndarray:
    return k * np.eye(3) if k.ndim == 0 else k


# ----------------------------------------------------------------------------
# queries: inside the grid, or the edge continued on request

EDGE_TOLERANCE = checks.RECTANGLE_TOLERANCE
"""How far past a grid's edge a query still counts as on it: this fraction of the grid's extent along that axis."""
OUTSIDE = ("raise", "edge")
"""What a query does with a point off the grid: refuse it (ValueError, the default) or continue the edge's values."""


def _query_points(owner: str, method: str, bounds, x, y, outside):
    """(shape, flat x, flat y) of the points of ``owner.method``, refused off the grid unless ``outside="edge"``."""
    query = f"{owner}.{method}"
    checks.one_of(f"{query} outside", outside, OUTSIDE)
    if outside == "raise":
        x, y = checks.within_rectangle(f"{query} point (x, y)", x, y, bounds, what=f"the {owner}'s grid",
                                       rel_tol=EDGE_TOLERANCE,
                                       note=f"{owner}.bounds; outside=\"edge\" continues the edge's values")
        x0, x1, y0, y1 = bounds
        x, y = np.clip(x, x0, x1), np.clip(y, y0, y1)
    return _broadcast_xy(x, y)


# ----------------------------------------------------------------------------
# bilinear interpolation (stiffness), numpy side

def _locate(axis: np.ndarray, v: np.ndarray):
    """Cell index, fractional position in the cell and 1/0 inside flag."""
    clamped = np.clip(v, axis[0], axis[-1])
    i = np.clip(np.searchsorted(axis, clamped, side="right") - 1, 0, axis.size - 2)
    t = (clamped - axis[i]) / (axis[i + 1] - axis[i])
    inside = ((v >= axis[0]) & (v <= axis[-1])).astype(np.float64)
    return i, t, inside


def _bilinear(xa, ya, values, x, y):
    """Bilinear interpolation of node ``values`` (ny, nx, ...) at flat points x, y."""
    i, tx, _ = _locate(xa, x)
    j, ty, _ = _locate(ya, y)
    extra = (slice(None),) + (None,) * (values.ndim - 2)
    wx, wy = tx[extra], ty[extra]
    v00 = values[j, i]
    v01 = values[j, i + 1]
    v10 = values[j + 1, i]
    v11 = values[j + 1, i + 1]
    return (1 - wy) * ((1 - wx) * v00 + wx * v01) + wy * ((1 - wx) * v10 + wx * v11)


def _broadcast_xy(x, y):
    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    return x.shape, x.reshape(-1), y.reshape(-1)


# ----------------------------------------------------------------------------
# bicubic Hermite interpolation of heights, numpy side


def node_derivatives(x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """(zx, zy, zxy): the node derivatives of the module docstring (second-order differences)."""
    ex = 2 if x.size > 2 else 1
    ey = 2 if y.size > 2 else 1
    zx = np.gradient(z, x, axis=1, edge_order=ex)
    zy = np.gradient(z, y, axis=0, edge_order=ey)
    zxy = np.gradient(zx, y, axis=0, edge_order=ey)
    return zx, zy, zxy


def _hermite(t):
    """The four 1-D Hermite basis functions (H0, H1, G0, G1) and their t-derivatives at t."""
    t2 = t * t
    t3 = t2 * t
    return ((2 * t3 - 3 * t2 + 1, 3 * t2 - 2 * t3, t3 - 2 * t2 + t, t3 - t2),
            (6 * t2 - 6 * t, 6 * t - 6 * t2, 3 * t2 - 4 * t + 1, 3 * t2 - 2 * t))


def _bicubic(xa, ya, nodes, x, y):
    """Height, dz/dx, dz/dy of the bicubic Hermite patches at flat points (clamped outside)."""
    z, zx, zy, zxy = nodes
    i, t, inx = _locate(xa, x)
    j, u, iny = _locate(ya, y)
    hx = xa[i + 1] - xa[i]
    hy = ya[j + 1] - ya[j]
    (H0t, H1t, G0t, G1t), (dH0t, dH1t, dG0t, dG1t) = _hermite(t)
    (H0u, H1u, G0u, G1u), (dH0u, dH1u, dG0u, dG1u) = _hermite(u)
    Ht, Gt, dHt, dGt = (H0t, H1t), (G0t, G1t), (dH0t, dH1t), (dG0t, dG1t)
    Hu, Gu, dHu, dGu = (H0u, H1u), (G0u, G1u), (dH0u, dH1u), (dG0u, dG1u)
    val = np.zeros_like(t)
    ddt = np.zeros_like(t)
    ddu = np.zeros_like(t)
    for a in (0, 1):
        for b in (0, 1):
            q = (j + b, i + a)
            c0, c1, c2, c3 = z[q], hx * zx[q], hy * zy[q], hx * hy * zxy[q]
            val += Ht[a] * Hu[b] * c0 + Gt[a] * Hu[b] * c1 + Ht[a] * Gu[b] * c2 + Gt[a] * Gu[b] * c3
            ddt += dHt[a] * Hu[b] * c0 + dGt[a] * Hu[b] * c1 + dHt[a] * Gu[b] * c2 + dGt[a] * Gu[b] * c3
            ddu += Ht[a] * dHu[b] * c0 + Gt[a] * dHu[b] * c1 + Ht[a] * dGu[b] * c2 + Gt[a] * dGu[b] * c3
    return val, inx * ddt / hx, iny * ddu / hy


# ----------------------------------------------------------------------------
# cell location and bilinear interpolation (stiffness), numba side

@njit(cache=True)
def _cell(packed, start, n, v):
    """(cell index, fraction in cell, 1.0 inside / 0.0 clamped) on a packed axis."""
    if v < packed[start]:
        return 0, 0.0, 0.0
    if v > packed[start + n - 1]:
        return n - 2, 1.0, 0.0
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if packed[start + mid] <= v:
            lo = mid
        else:
            hi = mid
    x0 = packed[start + lo]
    return lo, (v - x0) / (packed[start + lo + 1] - x0), 1.0


@njit(cache=True)
def _hermite_weights(t):
    t2 = t * t
    t3 = t2 * t
    return (2.0 * t3 - 3.0 * t2 + 1.0, 3.0 * t2 - 2.0 * t3, t3 - 2.0 * t2 + t, t3 - t2,
            6.0 * t2 - 6.0 * t, 6.0 * t - 6.0 * t2, 3.0 * t2 - 4.0 * t + 1.0, 3.0 * t2 - 2.0 * t)


@njit(cache=True)
def height_and_gradient(packed, offset, x, y):
    """Height z (m) and slopes dz/dx, dz/dy of a packed HeightMap at (x, y) m.

    ``packed[offset:]`` holds ``[nx, ny, x, y, z, zx, zy, zxy]`` as written by
    ``HeightMap.pack()``; the bicubic Hermite patch of the module docstring
    (C1 across grid lines). Outside the grid the point is clamped to the edge
    and the slope across that edge is zero. Allocation-free.
    """
    nx = int(packed[offset + HM.nx])
    ny = int(packed[offset + HM.ny])
    xs = offset + HEIGHT_HEADER
    ys = xs + nx
    n = nx * ny
    zs = ys + ny
    i, t, inx = _cell(packed, xs, nx, x)
    j, u, iny = _cell(packed, ys, ny, y)
    hx = packed[xs + i + 1] - packed[xs + i]
    hy = packed[ys + j + 1] - packed[ys + j]
    H0t, H1t, G0t, G1t, dH0t, dH1t, dG0t, dG1t = _hermite_weights(t)
    H0u, H1u, G0u, G1u, dH0u, dH1u, dG0u, dG1u = _hermite_weights(u)
    z = 0.0
    ddt = 0.0
    ddu = 0.0
    for a in range(2):
        Ha = H0t if a == 0 else H1t
        Ga = G0t if a == 0 else G1t
        dHa = dH0t if a == 0 else dH1t
        dGa = dG0t if a == 0 else dG1t
        for b in range(2):
            Hb = H0u if b == 0 else H1u
            Gb = G0u if b == 0 else G1u
            dHb = dH0u if b == 0 else dH1u
            dGb = dG0u if b == 0 else dG1u
            q = zs + (j + b) * nx + i + a
            c0 = packed[q]
            c1 = hx * packed[q + n]
            c2 = hy * packed[q + 2 * n]
            c3 = hx * hy * packed[q + 3 * n]
            z += Ha * Hb * c0 + Ga * Hb * c1 + Ha * Gb * c2 + Ga * Gb * c3
            ddt += dHa * Hb * c0 + dGa * Hb * c1 + dHa * Gb * c2 + dGa * Gb * c3
            ddu += Ha * dHb * c0 + Ga * dHb * c1 + Ha * dGb * c2 + Ga * dGb * c3
    return z, inx * ddt / hx, iny * ddu / hy


@njit(cache=True)
def surface_normal(dzdx, dzdy):
    """Unit upward normal (nx, ny, nz) of a surface with slopes dz/dx, dz/dy."""
    s = 1.0 / np.sqrt(1.0 + dzdx * dzdx + dzdy * dzdy)
    return -dzdx * s, -dzdy * s, s


@njit(cache=True)
def _stiffness_cell(packed, offset, x, y):
    """(ncomp, first index of the cell's lower and upper node rows, four bilinear weights)."""
    nx = int(packed[offset + SM.nx])
    ny = int(packed[offset + SM.ny])
    nc = int(packed[offset + SM.n_components])
    xs = offset + STIFFNESS_HEADER
    ys = xs + nx
    i, tx, _ = _cell(packed, xs, nx, x)
    j, ty, _ = _cell(packed, ys, ny, y)
    r0 = ys + ny + (j * nx + i) * nc
    return nc, r0, r0 + nx * nc, (1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty


@njit(cache=True)
def _component(packed, cell, c):
    nc, r0, r1, w00, w01, w10, w11 = cell
    return (w00 * packed[r0 + c] + w01 * packed[r0 + nc + c]
            + w10 * packed[r1 + c] + w11 * packed[r1 + nc + c])


@njit(cache=True)
def stiffness_at(packed, offset, x, y, out3x3):
    """Write the 3x3 stiffness tensor (N/m) of a packed StiffnessMap at (x, y) m.

    ``packed[offset:]`` holds ``[nx, ny, ncomp, x, y, k]`` as written by
    ``StiffnessMap.pack()``. A scalar map gives the isotropic tensor k*I.
    ``out3x3`` is a caller-owned (3, 3) float64 array; returns None.
    """
    cell = _stiffness_cell(packed, offset, x, y)
    if cell[0] == 1:
        k = _component(packed, cell, 0)
        for a in range(3):
            for b in range(3):
                out3x3[a, b] = k if a == b else 0.0
        return
    for c in range(6):
        a, b = VOIGT_INDEX[c]
        out3x3[a, b] = _component(packed, cell, c)
        out3x3[b, a] = out3x3[a, b]


@njit(cache=True)
def stiffness_along(packed, offset, x, y, ux, uy, uz):
    """Directional stiffness u^T K u (N/m) of a packed StiffnessMap at (x, y) m.

    (ux, uy, uz) is a unit vector, typically the surface normal; for a scalar
    map the result is k whatever the direction. Allocation-free.
    """
    cell = _stiffness_cell(packed, offset, x, y)
    if cell[0] == 1:
        return _component(packed, cell, 0) * (ux * ux + uy * uy + uz * uz)
    return (_component(packed, cell, 0) * ux * ux + _component(packed, cell, 1) * uy * uy
            + _component(packed, cell, 2) * uz * uz
            + 2.0 * (_component(packed, cell, 3) * uy * uz + _component(packed, cell, 4) * ux * uz
                     + _component(packed, cell, 5) * ux * uy))


# ----------------------------------------------------------------------------
# height map

class HeightMap(RecordsArguments):
    """Surface z(x, y) (m) on a rectilinear grid, C1 bicubic Hermite interpolation.

    Height and gradient are continuous across grid lines; the exact rule is in
    the module docstring (``palpate.plants.fields``).

    Parameters
    ----------
    x : (nx,) strictly increasing node x coordinates, m.
    y : (ny,) strictly increasing node y coordinates, m.
    z : (ny, nx) node heights, m; ``z[j, i]`` is the height at (x[i], y[j]).

    Attributes ``zx``, ``zy``, ``zxy``: the node derivatives the patches use.
    """

    def __init__(self, x, y, z):
        self.x = _axis("x", x)
        self.y = _axis("y", y)
        z = np.array(z, dtype=np.float64)
        expected = (self.y.size, self.x.size)
        if z.shape != expected:
            raise ValueError(f"z: expected shape (ny, nx) = {expected}, got {z.shape}")
        checks.finite_array("z", z)
        self.z = z
        self.zx, self.zy, self.zxy = node_derivatives(self.x, self.y, z)
        for a in (self.x, self.y, self.z, self.zx, self.zy, self.zxy):
            a.setflags(write=False)

    @classmethod
    def from_function(cls, f: Callable[[np.ndarray, np.ndarray], np.ndarray], x, y) -> "HeightMap":
        """Sample ``f(X, Y) -> Z`` (vectorised, m) at the nodes of the grid x, y."""
        xa, ya = _axis("x", x), _axis("y", y)
        gx, gy = np.meshgrid(xa, ya)
        z = np.broadcast_to(np.asarray(f(gx, gy), dtype=np.float64), gx.shape)
        return cls(xa, ya, np.array(z))

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx)."""
        return self.z.shape

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the grid, m."""
        return float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1])

    def height(self, x, y, outside: str = "raise") -> np.ndarray:
        """Surface height (m) at points (x, y) m, broadcast together.

        A point off the grid raises a ValueError naming it and :attr:`bounds`;
        ``outside="edge"`` continues the edge's heights there (module docstring).
        """
        shape, xf, yf = _query_points("HeightMap", "height", self.bounds, x, y, outside)
        return _bicubic(self.x, self.y, self._nodes, xf, yf)[0].reshape(shape)

    def gradient(self, x, y, outside: str = "raise") -> tuple[np.ndarray, np.ndarray]:
        """Slopes (dz/dx, dz/dy) (dimensionless) at points (x, y) m; ``outside`` as in :meth:`height`.

        Continued past an edge (``outside="edge"``), the slope across that edge is zero.
        """
        shape, xf, yf = _query_points("HeightMap", "gradient", self.bounds, x, y, outside)
        return self._gradient(shape, xf, yf)

    def _gradient(self, shape, xf, yf):
        _, dzdx, dzdy = _bicubic(self.x, self.y, self._nodes, xf, yf)
        return dzdx.reshape(shape), dzdy.reshape(shape)

    @property
    def _nodes(self):
        return self.z, self.zx, self.zy, self.zxy

    def normal(self, x, y, outside: str = "raise") -> np.ndarray:
        """Unit upward normals, shape (..., 3), at points (x, y) m; ``outside`` as in :meth:`height`."""
        gx, gy = self._gradient(*_query_points("HeightMap", "normal", self.bounds, x, y, outside))
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def pack(self) -> np.ndarray:
        """Flat float64 ``[nx, ny, x, y, z, zx, zy, zxy]`` (row-major) for :func:`height_and_gradient`."""
        ny, nx = self.z.shape
        return np.concatenate([HEIGHT_FIELDS.pack(nx=nx, ny=ny), self.x, self.y]
                              + [a.reshape(-1) for a in self._nodes]).astype(np.float64)

    def __repr__(self) -> str:
        xmin, xmax, ymin, ymax = self.bounds
        return (f"HeightMap({self.x.size}x{self.y.size} nodes, x {xmin:.4g}..{xmax:.4g} m,"
                f" y {ymin:.4g}..{ymax:.4g} m, z {self.z.min():.4g}..{self.z.max():.4g} m)")


# ----------------------------------------------------------------------------
# stiffness regions

class Region(Protocol):
    """A plane region with a stiffness: ``contains(x, y) -> bool array``, ``stiffness``."""

    stiffness: np.ndarray

    def contains(self, x, y) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Disc:
    """Disc of ``radius`` (m) around ``center`` (m, m) with ``stiffness`` (N/m or 3x3)."""

    center: tuple[float, float]
    radius: float
    stiffness: np.ndarray

    def __post_init__(self):
        c = np.asarray(self.center, dtype=np.float64)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"center: expected two finite coordinates (m), got {self.center!r}")
        radius = float(self.radius)
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"radius: expected a positive finite radius (m), got {radius!r}")
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "center", (float(c[0]), float(c[1])))
        object.__setattr__(self, "stiffness", _stiffness_value("stiffness", self.stiffness))

    def contains(self, x, y) -> np.ndarray:
        """True for points within the closed disc."""
        dx = np.asarray(x, dtype=np.float64) - self.center[0]
        dy = np.asarray(y, dtype=np.float64) - self.center[1]
        return dx * dx + dy * dy <= self.radius * self.radius

    @property
    def area(self) -> float:
        """Area, m^2."""
        return float(np.pi * self.radius ** 2)


@dataclass(frozen=True, eq=False)
class Polygon:
    """Simple polygon with ``vertices`` (n, 2) m (n >= 3, open ring) and ``stiffness``.

    Membership is the even-odd (ray crossing) rule; points exactly on an edge
    may fall on either side.
    """

    vertices: np.ndarray
    stiffness: np.ndarray

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2:
            raise ValueError(f"vertices: expected shape (n, 2), got {v.shape}")
        if v.shape[0] < 3:
            raise ValueError(f"vertices: a polygon needs at least 3 vertices, got {v.shape[0]}")
        checks.finite_array("vertices", v)
        v = v.copy()
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "stiffness", _stiffness_value("stiffness", self.stiffness))

    def contains(self, x, y) -> np.ndarray:
        """Even-odd point-in-polygon test, vectorised over points."""
        px, py = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        inside = np.zeros(px.shape, dtype=bool)
        a = self.vertices
        b = np.roll(a, -1, axis=0)
        for (ax, ay), (bx, by) in zip(a, b):
            straddles = (ay > py) != (by > py)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
            inside ^= straddles & (px < x_cross)
        return inside

    @property
    def area(self) -> float:
        """Enclosed area (shoelace formula), m^2."""
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


# ----------------------------------------------------------------------------
# stiffness map

class StiffnessMap(RecordsArguments):
    """Stiffness field (N/m) on a rectilinear grid with bilinear interpolation.

    Parameters
    ----------
    x : (nx,) strictly increasing node x coordinates, m.
    y : (ny,) strictly increasing node y coordinates, m.
    k : (ny, nx) scalar stiffness >= 0, read as the isotropic tensor k*I, so
        the stiffness along any unit direction u is u^T K u = k; or
        (ny, nx, 3, 3) symmetric positive semidefinite tensors. Components are
        interpolated one by one (a convex combination, so interpolated
        tensors stay symmetric PSD).
    """

    def __init__(self, x, y, k):
        self.x = _axis("x", x)
        self.y = _axis("y", y)
        k = np.array(k, dtype=np.float64)
        grid = (self.y.size, self.x.size)
        if k.shape not in (grid, grid + (3, 3)):
            raise ValueError(
                f"k: expected shape (ny, nx) = {grid} for scalars or {grid + (3, 3)} for tensors, got {k.shape}"
            )
        checks.finite_array("k", k)
        if k.ndim == 2 and np.any(k < 0):
            j, i = np.argwhere(k < 0)[0]
            raise ValueError(f"k: negative stiffness {float(k[j, i])!r} N/m at node (j={j}, i={i}); expected >= 0")
        if k.ndim == 4:
            _symmetric_psd("k", k)
            k = 0.5 * (k + np.swapaxes(k, -1, -2))
        self.k = k
        for a in (self.x, self.y, self.k):
            a.setflags(write=False)

    @property
    def is_tensor(self) -> bool:
        """True for a map of 3x3 tensors, False for scalars."""
        return self.k.ndim == 4

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the grid, m."""
        return float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1])

    @classmethod
    def uniform(cls, x, y, stiffness) -> "StiffnessMap":
        """The same stiffness (scalar N/m or 3x3) at every node of the grid x, y."""
        xa, ya = _axis("x", x), _axis("y", y)
        k = _stiffness_value("stiffness", stiffness)
        return cls(xa, ya, np.broadcast_to(k, (ya.size, xa.size) + k.shape).copy())

    @classmethod
    def from_regions(cls, x, y, background, regions: Sequence[Region]) -> "StiffnessMap":
        """Nodes take ``background`` unless inside a region; later regions win.

        ``background`` and each ``region.stiffness`` are scalars (N/m) or 3x3
        tensors; mixing them gives a tensor map (scalars become k*I). The map is
        sampled at nodes, so a region boundary is blurred over one cell by the
        bilinear interpolation.
        """
        xa, ya = _axis("x", x), _axis("y", y)
        values = [_stiffness_value("background", background)]
        values += [_stiffness_value(f"regions[{n}].stiffness", r.stiffness) for n, r in enumerate(regions)]
        tensor = any(v.ndim == 2 for v in values)
        gx, gy = np.meshgrid(xa, ya)
        labels = np.zeros(gx.shape, dtype=np.int64)
        for n, region in enumerate(regions, start=1):
            labels[np.asarray(region.contains(gx, gy), dtype=bool)] = n
        table = np.array([_as_tensor(v) if tensor else v for v in values])
        return cls(xa, ya, table[labels])

    @classmethod
    def from_label_image(cls, x, y, labels, stiffness: Sequence | Mapping) -> "StiffnessMap":
        """Map an image of material labels (ny, nx) to stiffness, ``labels[j, i]`` at (x[i], y[j]).

        ``labels`` is boolean (False = material 0, True = material 1) or of
        non-negative integers; ``stiffness[label]`` gives each material's
        stiffness (scalar N/m or 3x3), as a sequence or a mapping.
        """
        xa, ya = _axis("x", x), _axis("y", y)
        lab = np.asarray(labels)
        if lab.shape != (ya.size, xa.size):
            raise ValueError(f"labels: expected shape (ny, nx) = {(ya.size, xa.size)}, got {lab.shape}")
        if lab.dtype == bool:
            lab = lab.astype(np.int64)
        elif not np.issubdtype(lab.dtype, np.integer):
            raise ValueError(f"labels: expected a boolean or integer image, got dtype {lab.dtype}")
        keys = np.unique(lab)
        lookup = stiffness if isinstance(stiffness, Mapping) else dict(enumerate(stiffness))
        missing = [int(kk) for kk in keys if int(kk) not in lookup]
        if missing:
            raise ValueError(f"stiffness: no stiffness given for labels {missing}; known labels {sorted(lookup)}")
        values = {int(kk): _stiffness_value(f"stiffness[{int(kk)}]", lookup[int(kk)]) for kk in keys}
        tensor = any(v.ndim == 2 for v in values.values())
        shape = (3, 3) if tensor else ()
        k = np.empty(lab.shape + shape)
        for key, v in values.items():
            k[lab == key] = _as_tensor(v) if tensor else v
        return cls(xa, ya, k)

    def tensor(self, x, y, outside: str = "raise") -> np.ndarray:
        """Stiffness tensors (..., 3, 3), N/m, at points (x, y) m.

        A point off the grid raises a ValueError naming it and :attr:`bounds`;
        ``outside="edge"`` continues the edge's stiffness there (module docstring).
        """
        shape, xf, yf = _query_points("StiffnessMap", "tensor", self.bounds, x, y, outside)
        return self._tensor(shape, xf, yf)

    def _tensor(self, shape, xf, yf):
        k = _bilinear(self.x, self.y, self.k, xf, yf)
        if not self.is_tensor:
            k = k[:, None, None] * np.eye(3)
        return k.reshape(shape + (3, 3))

    def along(self, x, y, direction=(0.0, 0.0, 1.0), outside: str = "raise") -> np.ndarray:
        """Directional stiffness u^T K u (N/m) at (x, y) m for unit direction(s) u (..., 3).

        ``outside`` as in :meth:`tensor`.
        """
        u = np.asarray(direction, dtype=np.float64)
        K = self._tensor(*_query_points("StiffnessMap", "along", self.bounds, x, y, outside))
        return np.einsum("...a,...ab,...b->...", u, K, u)

    def pack(self) -> np.ndarray:
        """Flat float64 ``[nx, ny, ncomp, x, y, k]`` for :func:`stiffness_at` (see module doc)."""
        ny, nx = self.k.shape[:2]
        if self.is_tensor:
            comps = np.stack([self.k[..., a, b] for a, b in VOIGT_INDEX], axis=-1)
        else:
            comps = self.k[..., None]
        return np.concatenate([STIFFNESS_FIELDS.pack(nx=nx, ny=ny, n_components=comps.shape[-1]), self.x, self.y,
                               comps.reshape(-1)]).astype(np.float64)

    def __repr__(self) -> str:
        kind = "3x3 tensors" if self.is_tensor else "scalars"
        return f"StiffnessMap({self.x.size}x{self.y.size} nodes of {kind}, bounds {self.bounds} m)"
