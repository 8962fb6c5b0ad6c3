"""Scan paths in the tangent plane of an a-priori normal: a boustrophedon raster and the
prolate cycloid of Eq. (3) superimposed on it (paper Sec. 4.2, Figs. 3 and 9).

Units: m, s. Both paths live in the plane through ``origin`` (3, m)
perpendicular to ``normal``, with in-plane coordinates ``(u, v)`` along the
axes of ``palpate.blocks.control.tangent_frame(normal)``: a point is
``origin + u e_u + v e_v``. The area is given in those coordinates,
``area = (u_min, u_max, v_min, v_max)``; :func:`plane_area` finds the one
whose vertical projection covers a rectangle of the world x-y plane (the
paper's A_E).

Raster (exactly): ``n = floor((v_max - v_min) / spacing + 1e-9) + 1`` lines at
``v_j = v_min + c + j spacing``, ``c = (v_max - v_min - (n - 1) spacing) / 2``
(the lines centred in the v range); line j runs from ``u_min`` to ``u_max`` for
even j and back for odd j, and a connector along v joins the end of line j to
the start of line j + 1.

Cycloid (exactly): on line j the tracer of Eq. (3) rolls along the line's
direction ``d_j = +1`` (even) or ``-1`` (odd), with its rolling line at
``v_j - a`` so that the circle's centre runs along the raster line::

    u = u_start,j + d_j (a phi - b sin phi),   v = v_j - b cos phi,    0 <= phi <= (u_max - u_min) / a

(Eq. (3) ``u = a phi - b sin phi, v = a - b cos phi``, shifted by ``-a`` in v and
mirrored in u on odd lines). The centre advances ``2 pi a`` per loop (2 mm for
the paper's ``a = 1/pi mm``) and the tracer sweeps ``|v - v_j| <= b``. A straight
connector joins the end of line j to the start of line j + 1 (length
``spacing`` when the line holds a whole number of loops).

Timing (both): every segment (line or connector) is travelled from rest to
rest with a trapezoidal profile of its arc length ``s(t)``: acceleration
``accel`` up to ``speed``, cruise, deceleration ``accel`` (a triangle, peak
``sqrt(L accel)``, when the segment is shorter than ``speed^2 / accel``). Its
duration is ``L / peak + peak / accel``. On a trochoid ``phi(s)`` inverts the arc
length ``s(phi) = int_0^phi sqrt(a^2 + b^2 - 2 a b cos t) dt`` (tabulated per loop
by 5-point Gauss-Legendre quadrature on ``TABLE_CELLS`` cells, inverted by a
cubic Hermite guess and two Newton steps), so the tracer moves at the
tangential speed ``ds/dt``; the velocity is ``r'(phi) phi_dot`` and the
acceleration ``r''(phi) phi_dot^2 + r'(phi) phi_ddot`` with
``phi_dot = s_dot / |r'|``, ``phi_ddot = (s_ddot - (r' . r'' / |r'|) phi_dot^2) / |r'|``.

The blocks keep a path clock (state ``clock``, s), advanced by the block period
at each of its ticks, or, when built with ``gated=True``, only at ticks whose
input ``go`` exceeds 0.5 (a controller holds the path while it approaches or
retracts). Outputs at a tick are the path at the clock before the tick's
update (no feedthrough). When the clock has reached the total duration the
output holds the last point with zero velocity and, with ``stop=True``
(default), the block ends the run after that tick (``can_stop``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import checks
from ..base import Block, as_float_array
from .projections import tangent_frame
from ..layout import Fields

__all__ = [
    "RasterPath", "CycloidPath", "plane_area", "raster_levels", "trapezoid_duration", "trochoid",
    "trochoid_arc_length", "cycloid_crossings_per_point", "DEFAULT_ACCEL", "TABLE_CELLS",
]

DEFAULT_ACCEL = 0.05
"""Acceleration at the ends of every segment, m/s^2 (0.04 s to reach 2 mm/s)."""
TABLE_CELLS = 64
"""Cells per loop of the trochoid's arc-length table."""

STRAIGHT, TROCHOID = 0.0, 1.0

_GL_NODES = np.array([-0.9061798459386640, -0.5384693101056831, 0.0, 0.5384693101056831, 0.9061798459386640])
_GL_WEIGHTS = np.array([0.2369268850561891, 0.4786286704993665, 0.5688888888888889, 0.4786286704993665,
                        0.2369268850561891])

# kernel parameters: the header, then TABLE_CELLS + 1 arc lengths, then the segments
_PATH_HEADER = Fields("ScanPath kernel header", ("n_segments", 1), ("stop", 1), ("gated", 1), ("T", 1), ("total", 1),
                      ("origin", 3), ("e_u", 3), ("e_v", 3), ("a", 1), ("b", 1), ("cells", 1))
_H = _PATH_HEADER.at
_HEADER = _PATH_HEADER.size
SEGMENT = Fields("ScanPath segment", ("kind", 1), ("t_start", 1), ("duration", 1), ("length", 1), ("u0", 1),
                 ("v0", 1), ("du", 1), ("dv", 1), ("line", 1), ("peak_speed", 1), ("accel", 1))
_S = SEGMENT.at
_STRIDE = SEGMENT.size
_PATH_OUTPUTS = Fields("ScanPath outputs", ("p", 3), ("v", 3), ("a", 3), ("line", 1), ("phase", 1))
_Y = _PATH_OUTPUTS.at
_PATH_STATE = Fields("ScanPath state", ("clock", 1))
_X = _PATH_STATE.at
_PATH_INPUTS = Fields("ScanPath inputs (gated)", ("go", 1))
_U = _PATH_INPUTS.at


# -- closed forms and helpers (numpy) --------------------------------------------------


def trochoid(phi, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (3): ``u = a phi - b sin phi``, ``v = a - b cos phi`` (m), phi in rad."""
    phi = np.asarray(phi, dtype=np.float64)
    return a * phi - b * np.sin(phi), a - b * np.cos(phi)


def _trochoid_speed(phi, a, b):
    return np.sqrt(a * a + b * b - 2.0 * a * b * np.cos(phi))


def trochoid_arc_length(phi, a: float, b: float, cells: int = 256) -> np.ndarray:
    """Arc length (m) of the trochoid from 0 to ``phi``: Gauss-Legendre on ``cells`` cells per loop."""
    phi = np.asarray(phi, dtype=np.float64)
    loop, table = _arc_table(a, b, cells)
    m = np.floor(phi / (2 * np.pi))
    rest = phi - 2 * np.pi * m
    i = np.minimum((rest / (2 * np.pi / cells)).astype(int), cells - 1)
    lo = i * (2 * np.pi / cells)
    half = 0.5 * (rest - lo)
    mid = lo + half
    partial = sum(wt * _trochoid_speed(mid + half * x, a, b) for x, wt in zip(_GL_NODES, _GL_WEIGHTS)) * half
    return m * loop + table[i] + partial


def _arc_table(a: float, b: float, cells: int) -> tuple[float, np.ndarray]:
    h = 2 * np.pi / cells
    mids = (np.arange(cells) + 0.5) * h
    per_cell = sum(wt * _trochoid_speed(mids[:, None] + 0.5 * h * x, a, b) for x, wt in zip(_GL_NODES, _GL_WEIGHTS))
    per_cell = 0.5 * h * per_cell.reshape(-1)
    table = np.concatenate([[0.0], np.cumsum(per_cell)])
    return float(table[-1]), table


def cycloid_crossings_per_point(a: float, b: float) -> float:
    """Mean number of times the cycloid passes over a point of its centre line's direction (coverage).

    The number of solutions of ``a phi - b sin phi = c`` per unit of c, averaged over c, is the
    total variation of u over a loop over the advance per loop:
    ``(2 pi a + 4 (b sin phi0 - a phi0)) / (2 pi a)`` with ``phi0 = arccos(a / b)`` (b > a);
    1 for b <= a (u is monotonic).
    """
    if b <= a:
        return 1.0
    phi0 = math.acos(a / b)
    return 1.0 + 2.0 * (b * math.sin(phi0) - a * phi0) / (math.pi * a)


def raster_levels(v_min: float, v_max: float, spacing: float) -> np.ndarray:
    """The raster lines' v (m), centred in ``[v_min, v_max]`` (see the module docstring)."""
    n = int(math.floor((v_max - v_min) / spacing + 1e-9)) + 1
    c = 0.5 * (v_max - v_min - (n - 1) * spacing)
    return v_min + c + spacing * np.arange(n)


def trapezoid_duration(length: float, speed: float, accel: float) -> float:
    """Time (s) to travel ``length`` (m) from rest to rest at up to ``speed`` with ``accel``."""
    peak = min(speed, math.sqrt(length * accel))
    return 0.0 if length <= 0 else length / peak + peak / accel


def plane_area(area_xy, normal, origin) -> tuple[float, float, float, float]:
    """``(u_min, u_max, v_min, v_max)`` in the plane of ``normal`` through ``origin`` covering a world rectangle.

    ``area_xy = (x_min, x_max, y_min, y_max)`` (m). Each corner is mapped to the
    plane point straight above or below it (same world x, y); the result is the
    bounding box of the four (u, v). Raises ValueError for a vertical plane.
    """
    x0, x1, y0, y1 = _area("area_xy", area_xy)
    u, v, _ = tangent_frame(normal)
    o = checks.vector3("origin", origin)
    J = np.array([[u[0], v[0]], [u[1], v[1]]])
    if abs(np.linalg.det(J)) < 1e-9:
        raise ValueError(f"normal {np.asarray(normal).tolist()} gives a vertical scan plane, which covers no x-y area")
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]]) - o[:2]
    uv = np.linalg.solve(J, corners.T)
    return float(uv[0].min()), float(uv[0].max()), float(uv[1].min()), float(uv[1].max())


def _area(field: str, area) -> tuple[float, float, float, float]:
    arr = np.atleast_1d(as_float_array(field, area)).reshape(-1)
    if arr.size != 4 or not np.isfinite(arr).all():
        raise ValueError(f"{field} must be 4 finite numbers (min, max, min, max) in m, got {np.asarray(area).tolist()}")
    if not (arr[0] < arr[1] and arr[2] <= arr[3]):
        raise ValueError(f"{field} must have min < max along the first axis and min <= max along the second, "
                         f"got {arr.tolist()}")
    return tuple(float(v) for v in arr)


# -- kernels -----------------------------------------------------------------------------


@njit(cache=True)
def _trapezoid(t, duration, length, peak, accel):
    """(s, s_dot, s_ddot) of the rest-to-rest profile at local time t."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return length, 0.0, 0.0
    t_acc = peak / accel
    if t < t_acc:
        return 0.5 * accel * t * t, accel * t, accel
    left = duration - t
    if left < t_acc:
        return length - 0.5 * accel * left * left, accel * left, -accel
    return 0.5 * accel * t_acc * t_acc + peak * (t - t_acc), peak, 0.0


@njit(cache=True)
def _speed(phi, a, b):
    return math.sqrt(a * a + b * b - 2.0 * a * b * math.cos(phi))


@njit(cache=True)
def _arc_from(lo, phi, a, b):
    half = 0.5 * (phi - lo)
    mid = lo + half
    return half * (0.2369268850561891 * (_speed(mid - 0.9061798459386640 * half, a, b)
                                         + _speed(mid + 0.9061798459386640 * half, a, b))
                   + 0.4786286704993665 * (_speed(mid - 0.5384693101056831 * half, a, b)
                                           + _speed(mid + 0.5384693101056831 * half, a, b))
                   + 0.5688888888888889 * _speed(mid, a, b))


@njit(cache=True)
def _phi_of_arc(s, p, table, cells, a, b):
    """phi (rad) at arc length s (m) on the trochoid, from the per-loop table at p[table:]."""
    loop = p[table + cells]
    m = math.floor(s / loop)
    rest = s - m * loop
    lo = 0
    hi = cells
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if p[table + mid] <= rest:
            lo = mid
        else:
            hi = mid
    h = 2.0 * math.pi / cells
    s0 = p[table + lo]
    s1 = p[table + lo + 1]
    phi0 = lo * h
    ds = s1 - s0
    x = (rest - s0) / ds
    m0 = ds / _speed(phi0, a, b)
    m1 = ds / _speed(phi0 + h, a, b)
    x2 = x * x
    x3 = x2 * x
    phi = (phi0 * (2 * x3 - 3 * x2 + 1) + m0 * (x3 - 2 * x2 + x)
           + (phi0 + h) * (-2 * x3 + 3 * x2) + m1 * (x3 - x2))
    for _ in range(2):
        phi -= (s0 + _arc_from(phi0, phi, a, b) - rest) / _speed(phi, a, b)
    return 2.0 * math.pi * m + phi


@njit(cache=True)
def _scan_path_output(k, x, u, p, y):
    n_seg = int(p[_H.n_segments])
    cells = int(p[_H.cells])
    table = _HEADER
    seg0 = table + cells + 1
    clock = x[_X.clock]
    lo = 0
    hi = n_seg
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if p[seg0 + mid * _STRIDE + _S.t_start] <= clock:
            lo = mid
        else:
            hi = mid
    s_off = seg0 + lo * _STRIDE
    t = clock - p[s_off + _S.t_start]
    s, sd, sdd = _trapezoid(t, p[s_off + _S.duration], p[s_off + _S.length], p[s_off + _S.peak_speed], p[s_off + _S.accel])
    u0 = p[s_off + _S.u0]
    v0 = p[s_off + _S.v0]
    du = p[s_off + _S.du]
    dv = p[s_off + _S.dv]
    phase = 0.0
    if p[s_off + _S.kind] == TROCHOID:
        a = p[_H.a]
        b = p[_H.b]
        phi = _phi_of_arc(s, p, table, cells, a, b)
        c = math.cos(phi)
        sn = math.sin(phi)
        r1u = du * (a - b * c)
        r1v = b * sn
        r2u = du * b * sn
        r2v = b * c
        speed = _speed(phi, a, b)
        phid = sd / speed
        phidd = (sdd - (r1u * r2u + r1v * r2v) / speed * phid * phid) / speed
        pu = u0 + du * (a * phi - b * sn)
        pv = v0 - b * c
        vu = r1u * phid
        vv = r1v * phid
        au = r2u * phid * phid + r1u * phidd
        av = r2v * phid * phid + r1v * phidd
        phase = phi
    else:
        pu = u0 + s * du
        pv = v0 + s * dv
        vu = sd * du
        vv = sd * dv
        au = sdd * du
        av = sdd * dv
    for i in range(3):
        eu = p[_H.e_u + i]
        ev = p[_H.e_v + i]
        y[_Y.p + i] = p[_H.origin + i] + pu * eu + pv * ev
        y[_Y.v + i] = vu * eu + vv * ev
        y[_Y.a + i] = au * eu + av * ev
    y[_Y.line] = p[s_off + _S.line]
    y[_Y.phase] = phase


@njit(cache=True)
def _scan_path_update(k, x, u, p):
    if x[_X.clock] >= p[_H.total]:
        return 1 if p[_H.stop] != 0.0 else 0
    if p[_H.gated] == 0.0 or u[_U.go] > 0.5:
        x[_X.clock] += p[_H.T]
    return 0


# -- blocks ---------------------------------------------------------------------------------


class _ScanPath(Block):
    """Shared machinery of RasterPath and CycloidPath (one block kind: the same kernels)."""

    output = staticmethod(_scan_path_output)
    update = staticmethod(_scan_path_update)
    can_stop = True
    _name = "ScanPath"

    def __init__(self, area, spacing, speed, normal, origin, accel, gated, stop, extra, *, rate, offset, sample_time):
        if rate is None and sample_time is None:
            sample_time = 1e-3
        super().__init__(rate=1 if rate is None else rate, offset=offset, sample_time=sample_time)
        self.gated = bool(gated)
        self.stop = bool(stop)
        values = dict(area=area, spacing=spacing, speed=speed, accel=accel, normal=normal, origin=origin, **extra)
        checked = self._check(values)
        for name, value in checked.items():
            self.declare_param(name, value)
        if self.gated:
            _PATH_INPUTS.declare_inputs(self)
        _PATH_OUTPUTS.declare_outputs(self, units={"p": "m", "v": "m/s", "a": "m/s^2"})
        self.declare_no_feedthrough()
        _PATH_STATE.declare_states(self, clock=0.0)

    def _check(self, values) -> dict[str, np.ndarray]:
        n = self._name
        out = {
            "area": np.array(_area(f"{n} area", values["area"])),
            "spacing": np.array(checks.positive(f"{n} spacing", values["spacing"])),
            "speed": np.array(checks.positive(f"{n} speed", values["speed"])),
            "accel": np.array(checks.positive(f"{n} accel", values["accel"])),
            "origin": checks.vector3(f"{n} origin", values["origin"]),
        }
        try:
            tangent_frame(values["normal"])
        except ValueError as exc:
            raise ValueError(f"{n} {exc}") from None
        out["normal"] = np.array(values["normal"], dtype=np.float64).reshape(3)
        return out

    def _segments(self, values) -> list[tuple]:
        raise NotImplementedError

    def segments(self) -> list[dict]:
        """The segments with their geometry and timing (kind, t_start, duration, length, line, ...)."""
        return self._timed(self._check(self.params))

    def _timed(self, values) -> list[dict]:
        speed, accel = float(values["speed"]), float(values["accel"])
        rows, t = [], 0.0
        for kind, length, u0, v0, du, dv, line in self._segments(values):
            if not length > 0:
                continue
            peak = min(speed, math.sqrt(length * accel))
            duration = trapezoid_duration(length, speed, accel)
            rows.append(dict(kind=kind, t_start=t, duration=duration, length=length, u0=u0, v0=v0, du=du, dv=dv,
                             line=line, peak_speed=peak, accel=accel))
            t += duration
        return rows

    def duration(self) -> float:
        """Total time of the path (s) at the declared speed, not counting gated pauses."""
        seg = self.segments()[-1]
        return seg["t_start"] + seg["duration"]

    def lines(self) -> np.ndarray:
        """The raster lines' v (m) in the scan plane."""
        area = self.params["area"]
        return raster_levels(float(area[2]), float(area[3]), float(self.params["spacing"]))

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(e_u, e_v, e_w)`` of the scan plane (``tangent_frame(normal)``)."""
        return tangent_frame(self.params["normal"])

    def pack_params(self, values, dt):
        c = self._check(values)
        rows = self._timed(c)
        e_u, e_v, _ = tangent_frame(c["normal"])
        a, b = (float(c["a"]), float(c["b"])) if "a" in c else (1.0, 2.0)
        loop, table = _arc_table(a, b, TABLE_CELLS)
        total = rows[-1]["t_start"] + rows[-1]["duration"]
        header = _PATH_HEADER.pack(n_segments=len(rows), stop=1.0 if self.stop else 0.0,
                                   gated=1.0 if self.gated else 0.0, T=self.period(dt), total=total, origin=c["origin"],
                                   e_u=e_u, e_v=e_v, a=a, b=b, cells=TABLE_CELLS)
        return np.concatenate([header, table] + [SEGMENT.pack(**row) for row in rows]).astype(np.float64)


class RasterPath(_ScanPath):
    """A boustrophedon raster in the tangent plane of ``normal`` (see the module docstring).

    Parameters (m, m/s, m/s^2; changeable by ``set_param`` as long as the number
    of segments stays the same): ``area = (u_min, u_max, v_min, v_max)`` in the
    plane's coordinates (use :func:`plane_area` for a world x-y rectangle),
    ``spacing`` between lines, ``speed`` (tangential), ``accel``, ``normal`` (3),
    ``origin`` (3). Fixed at construction: ``gated`` (declares the input ``go``),
    ``stop`` (end the run when done).

    Outputs: ``p``, ``v``, ``a`` (3 each, world frame: the desired position,
    velocity, acceleration), ``line`` (j on line j, j + 0.5 on the connector
    after it), ``phase`` (0). Runs at 1 kHz unless ``rate``/``sample_time`` says otherwise.
    """

    _name = "RasterPath"

    def __init__(self, area, spacing=2e-3, speed=2e-3, normal=(0.0, 0.0, 1.0), origin=(0.0, 0.0, 0.0),
                 accel=DEFAULT_ACCEL, gated=False, stop=True, *, rate=None, offset=0, sample_time=None):
        super().__init__(area, spacing, speed, normal, origin, accel, gated, stop, {},
                         rate=rate, offset=offset, sample_time=sample_time)

    def _segments(self, values):
        u_min, u_max, v_min, v_max = (float(v) for v in values["area"])
        levels = raster_levels(v_min, v_max, float(values["spacing"]))
        out = []
        for j, vj in enumerate(levels):
            d = 1.0 if j % 2 == 0 else -1.0
            start = u_min if d > 0 else u_max
            out.append((STRAIGHT, u_max - u_min, start, vj, d, 0.0, float(j)))
            if j + 1 < levels.size:
                end = u_max if d > 0 else u_min
                out.append((STRAIGHT, levels[j + 1] - vj, end, vj, 0.0, 1.0, j + 0.5))
        return out


class CycloidPath(_ScanPath):
    """The prolate cycloid of Eq. (3) superimposed on a boustrophedon raster (see the module docstring).

    Parameters: those of :class:`RasterPath` and the trochoid's ``a`` (circle
    radius, m, > 0; the centre advances ``2 pi a`` per loop) and ``b`` (tracer
    offset, m, > a: prolate). The paper's ``a = 1/pi mm``, ``b = 2 mm``.
    ``speed`` is the tracer's tangential speed. Output ``phase`` is phi (rad)
    on the lines, 0 on the connectors.
    """

    _name = "CycloidPath"

    def __init__(self, area, spacing=2e-3, speed=2e-3, a=1e-3 / math.pi, b=2e-3, normal=(0.0, 0.0, 1.0),
                 origin=(0.0, 0.0, 0.0), accel=DEFAULT_ACCEL, gated=False, stop=True, *, rate=None, offset=0,
                 sample_time=None):
        super().__init__(area, spacing, speed, normal, origin, accel, gated, stop, {"a": a, "b": b},
                         rate=rate, offset=offset, sample_time=sample_time)

    def _check(self, values):
        out = super()._check(values)
        for field in ("a", "b"):
            out[field] = np.array(checks.positive(f"CycloidPath {field}", values[field]))
        if not out["b"] > out["a"]:
            raise ValueError(f"CycloidPath b must exceed a (a prolate cycloid), got a={float(out['a'])!r}, "
                             f"b={float(out['b'])!r}")
        return out

    def _segments(self, values):
        u_min, u_max, v_min, v_max = (float(v) for v in values["area"])
        a, b = float(values["a"]), float(values["b"])
        levels = raster_levels(v_min, v_max, float(values["spacing"]))
        phi_end = (u_max - u_min) / a
        line_length = float(trochoid_arc_length(phi_end, a, b, TABLE_CELLS))
        out = []
        for j, vj in enumerate(levels):
            d = 1.0 if j % 2 == 0 else -1.0
            start = u_min if d > 0 else u_max
            out.append((TROCHOID, line_length, start, vj, d, 0.0, float(j)))
            if j + 1 < levels.size:
                end = np.array([start + d * (a * phi_end - b * math.sin(phi_end)), vj - b * math.cos(phi_end)])
                nxt = np.array([u_max if d > 0 else u_min, levels[j + 1] - b])
                delta = nxt - end
                length = float(np.linalg.norm(delta))
                if length > 0:
                    out.append((STRAIGHT, length, end[0], end[1], delta[0] / length, delta[1] / length, j + 0.5))
        return out
