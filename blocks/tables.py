"""Lookup tables: 1-D (element-wise, as ``numpy.interp``) and 2-D (bilinear, clamped)."""

from __future__ import annotations

import numpy as np
from numba import njit

from . import checks
from .base import Block
from .layout import Fields

__all__ = ["LookupTable", "LookupTable2D"]

EXTRAPOLATIONS = ("clamp", "linear")

_HEADER_1D = Fields("LookupTable header", ("n", 1), ("linear", 1))
_PARAMS_1D = Fields("LookupTable parameters", ("header", _HEADER_1D), ("x", None), ("y", None))
_T = _PARAMS_1D.at

_HEADER_2D = Fields("LookupTable2D header", ("nx", 1), ("ny", 1))
_PARAMS_2D = Fields("LookupTable2D parameters", ("header", _HEADER_2D), ("x", None), ("y", None), ("z", None))
_G = _PARAMS_2D.at


@njit(cache=True)
def _segment(p, at, n, v):
    """The index j of the segment ``[x[j], x[j+1]]`` holding v (0 <= j <= n - 2), by bisection."""
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if p[at + mid] <= v:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True)
def _table_output(k, x, u, p, y):
    n = int(p[_T.header.n])
    linear = p[_T.header.linear] != 0.0
    xs = _T.x
    ys = _T.x + n
    for c in range(y.size):
        v = u[c]
        if not v == v:
            y[c] = np.nan
            continue
        if v <= p[xs] or v >= p[xs + n - 1]:
            if not linear:
                y[c] = p[ys] if v <= p[xs] else p[ys + n - 1]
                continue
            j = 0 if v <= p[xs] else n - 2
            if v == p[xs + j]:
                y[c] = p[ys + j]
                continue
            if v == p[xs + j + 1]:
                y[c] = p[ys + j + 1]
                continue
        else:
            j = _segment(p, xs, n, v)
            if v == p[xs + j]:
                y[c] = p[ys + j]
                continue
        slope = (p[ys + j + 1] - p[ys + j]) / (p[xs + j + 1] - p[xs + j])
        r = slope * (v - p[xs + j]) + p[ys + j]
        if not r == r:
            r = slope * (v - p[xs + j + 1]) + p[ys + j + 1]
            if not r == r and p[ys + j] == p[ys + j + 1]:
                r = p[ys + j]
        y[c] = r


def _grid(field: str, value) -> np.ndarray:
    arr = checks.finite_array(field, value)
    if arr.ndim != 1 or arr.size < 2:
        raise ValueError(f"{field} must be a 1-D sequence of at least 2 breakpoints, got {checks.show(arr)}")
    if np.any(np.diff(arr) <= 0):
        raise ValueError(f"{field} must be strictly increasing, got {checks.show(arr)}")
    return arr


class LookupTable(Block):
    """``y = numpy.interp(u, x, y)`` element-wise; ``extrapolate="linear"`` extends the end segments instead.

    ``x``: the breakpoints, strictly increasing, at least 2, finite; ``y`` (the
    table's values, same length, finite). ``"clamp"`` (default) holds ``y[0]`` below
    ``x[0]`` and ``y[-1]`` above ``x[-1]`` (numpy.interp); ``"linear"`` continues the
    first and last segments' slopes. A NaN input gives NaN.

    Ports: input ``u``, output ``y``, any width (inherited unless ``width``); direct
    feedthrough. Parameters ``x`` and ``y`` (changeable by ``set_param`` with the same
    length). Stateless.
    """

    output = staticmethod(_table_output)

    def __init__(self, x, y, extrapolate: str = "clamp", width: int | None = None, **kw):
        super().__init__(**kw)
        self.extrapolate = checks.one_of("LookupTable extrapolate", extrapolate, EXTRAPOLATIONS)
        xs, ys = self._check(x, y)
        self.declare_param("x", xs)
        self.declare_param("y", ys)
        w = checks.width("LookupTable width", width)
        self.declare_input("u", w)
        self.declare_output("y", w)

    @staticmethod
    def _check(x, y):
        xs = _grid("LookupTable x", x)
        ys = checks.finite_array("LookupTable y", y)
        if ys.shape != xs.shape:
            raise ValueError(f"LookupTable y must have the {xs.size} entries of x, got shape {ys.shape}")
        return xs, ys

    def pack_params(self, values, dt):
        xs, ys = self._check(values["x"], values["y"])
        return _PARAMS_1D.pack(header=_HEADER_1D.pack(n=float(xs.size), linear=float(self.extrapolate == "linear")),
                               x=xs, y=ys)


@njit(cache=True)
def _table2d_output(k, x, u, p, y):
    nx = int(p[_G.header.nx])
    ny = int(p[_G.header.ny])
    xs = _G.x
    ys = xs + nx
    zs = ys + ny
    a = u[0]
    b = u[1]
    if not (a == a and b == b):
        y[0] = np.nan
        return
    if a < p[xs]:
        a = p[xs]
    elif a > p[xs + nx - 1]:
        a = p[xs + nx - 1]
    if b < p[ys]:
        b = p[ys]
    elif b > p[ys + ny - 1]:
        b = p[ys + ny - 1]
    i = _segment(p, xs, nx, a)
    j = _segment(p, ys, ny, b)
    tx = (a - p[xs + i]) / (p[xs + i + 1] - p[xs + i])
    ty = (b - p[ys + j]) / (p[ys + j + 1] - p[ys + j])
    z00 = p[zs + i * ny + j]
    z01 = p[zs + i * ny + j + 1]
    z10 = p[zs + (i + 1) * ny + j]
    z11 = p[zs + (i + 1) * ny + j + 1]
    y[0] = (z00 * (1.0 - tx) * (1.0 - ty) + z01 * (1.0 - tx) * ty + z10 * tx * (1.0 - ty) + z11 * tx * ty)


class LookupTable2D(Block):
    """``y = z(u[0], u[1])``: bilinear interpolation of ``z[i, j]`` at ``(x[i], y[j])``, clamped at the edges.

    Equals ``scipy.interpolate.RegularGridInterpolator((x, y), z)`` at the input
    clipped to ``[x[0], x[-1]] x [y[0], y[-1]]`` (outside the grid the edge values
    hold). ``x`` (nx) and ``y`` (ny): strictly increasing breakpoints, at least 2
    each; ``z``: (nx, ny), finite. A NaN coordinate gives NaN.

    Ports: input ``u`` (width 2: the two coordinates), output ``y`` (width 1);
    direct feedthrough. Parameters ``x``, ``y``, ``z`` (changeable with the same
    shapes). Stateless.
    """

    output = staticmethod(_table2d_output)

    def __init__(self, x, y, z, **kw):
        super().__init__(**kw)
        xs, ys, zs = self._check(x, y, z)
        self.declare_param("x", xs)
        self.declare_param("y", ys)
        self.declare_param("z", zs)
        self.declare_input("u", 2)
        self.declare_output("y", 1)

    @staticmethod
    def _check(x, y, z):
        xs = _grid("LookupTable2D x", x)
        ys = _grid("LookupTable2D y", y)
        zs = checks.finite_array("LookupTable2D z", z)
        if zs.shape != (xs.size, ys.size):
            raise ValueError(f"LookupTable2D z must have shape {(xs.size, ys.size)} (len x, len y), got {zs.shape}")
        return xs, ys, zs

    def pack_params(self, values, dt):
        xs, ys, zs = self._check(values["x"], values["y"], values["z"])
        return _PARAMS_2D.pack(header=_HEADER_2D.pack(nx=float(xs.size), ny=float(ys.size)), x=xs, y=ys, z=zs)
