"""Ready-made environments of the paper's experiments, each with its ground truth.

All lengths in m, stiffness in N/m, angles reported in degrees. Each factory
returns a frozen dataclass holding the fields a Tissue block needs (surface,
stiffness, clefts) and the exact geometry they were sampled from, for
evaluating an exploration:

- :func:`kidney_lobe`: a smooth curved lobe for shape scanning (paper Sec. 5.1,
  Figs. 8-10), with an a-priori normal whose error to the true normals matches
  the paper (mean 19 deg, std 8 deg, max 38 deg).
- :func:`stiffness_phantom`: a flat two-material silicone phantom, Shore A 41
  and Shore A 27, with a curved boundary (Sec. 5.2, Fig. 11).
- :func:`foam_cleft`: a flat foam block with a sinusoidal cut (Sec. 5.3.1, Fig. 12).
- :func:`kidney_fissure`: a curved fissure in a kidney-like surface (Sec. 5.3.2, Fig. 13).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from palpate.blocks.checks import positive

from .cleft import Cleft
from .contact import MINDLIN_SHEAR_RATIO
from .fields import HeightMap, StiffnessMap

MM = 1e-3
PROBE_RADIUS = 3.25e-3
"""The paper's 6.5 mm diameter spherical probe, m."""
KIDNEY_STIFFNESS = 40.0
"""Soft-organ stiffness at the probe, N/m (0.04 N/mm; liver-like 0.01-0.05 N/mm)."""


def _grid(lo: float, hi: float, spacing: float) -> np.ndarray:
    return np.linspace(lo, hi, int(round((hi - lo) / spacing)) + 1)


def _angles_deg(normals: np.ndarray, direction: np.ndarray) -> np.ndarray:
    d = direction / np.linalg.norm(direction)
    return np.degrees(np.arccos(np.clip(normals @ d, -1.0, 1.0)))


# ----------------------------------------------------------------------------
# kidney lobe (shape scanning)

@dataclass(frozen=True, eq=False)
class KidneyLobe:
    """A curved kidney lobe: the upper half of an ellipsoid, apex at z = 0.

    ``bounds`` is the explored 20 x 20 mm patch; the surface grid extends
    2 mm beyond it. Normal statistics are over a uniform 201 x 201 sampling of
    the exact surface on the patch (like facets of a measured mesh).
    """

    surface: HeightMap
    stiffness: StiffnessMap
    bounds: tuple[float, float, float, float]
    semi_axes: tuple[float, float, float]
    apex: tuple[float, float]
    mean_normal: np.ndarray
    a_priori_normal: np.ndarray
    normal_deviation_mean_deg: float
    normal_deviation_max_deg: float
    a_priori_error_mean_deg: float
    a_priori_error_std_deg: float
    a_priori_error_max_deg: float

    def true_height(self, x, y) -> np.ndarray:
        """Exact surface height (m) at (x, y) m."""
        a, b, c = self.semi_axes
        q = ((np.asarray(x) - self.apex[0]) / a) ** 2 + ((np.asarray(y) - self.apex[1]) / b) ** 2
        return c * np.sqrt(1.0 - q) - c

    def true_normal(self, x, y) -> np.ndarray:
        """Exact unit upward normals (..., 3) at (x, y) m."""
        a, b, c = self.semi_axes
        u = (np.asarray(x, dtype=np.float64) - self.apex[0]) / a
        v = (np.asarray(y, dtype=np.float64) - self.apex[1]) / b
        root = np.sqrt(1.0 - u * u - v * v)
        n = np.stack(np.broadcast_arrays(c * u / (a * root), c * v / (b * root), np.ones_like(root)), axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def patch_normals(self, samples: int = 201) -> np.ndarray:
        """Exact normals (samples**2, 3) on a uniform grid over ``bounds``."""
        xmin, xmax, ymin, ymax = self.bounds
        gx, gy = np.meshgrid(np.linspace(xmin, xmax, samples), np.linspace(ymin, ymax, samples))
        return self.true_normal(gx, gy).reshape(-1, 3)


def kidney_lobe(spacing: float = 0.25 * MM, a_priori_tilt_deg: float = 1.5) -> KidneyLobe:
    """A 20 x 20 mm patch of a curved lobe for shape scanning.

    The lobe is an ellipsoid cap with semi-axes 28.2 x 21.2 x 23.5 mm (x, y, z),
    apex offset (4, -2) mm from the patch centre, so its normals deviate up to
    about 40 deg (39.6) from their mean. The a-priori normal, the plane a scan is
    planned in, is the mean normal tilted by ``a_priori_tilt_deg`` towards the
    steepest normal of the patch; the default reproduces the paper's a-priori
    error (mean 19 deg, std 8 deg, max 38 deg). ``spacing`` is the grid step (m).
    Stiffness is uniform, ``KIDNEY_STIFFNESS``.
    """
    spacing = positive("spacing (m)", spacing)
    radius = 23.5 * MM
    semi_axes = (1.2 * radius, 0.9 * radius, radius)
    apex = (4.0 * MM, -2.0 * MM)
    half = 10.0 * MM
    bounds = (-half, half, -half, half)
    axis = _grid(-half - 2 * MM, half + 2 * MM, spacing)
    a, b, c = semi_axes

    def height(x, y):
        return c * np.sqrt(1.0 - ((x - apex[0]) / a) ** 2 - ((y - apex[1]) / b) ** 2) - c

    surface = HeightMap.from_function(height, axis, axis)
    stiffness = StiffnessMap.uniform(axis, axis, KIDNEY_STIFFNESS)
    draft = KidneyLobe(surface, stiffness, bounds, semi_axes, apex, np.zeros(3), np.zeros(3),
                       0.0, 0.0, 0.0, 0.0, 0.0)
    normals = draft.patch_normals()
    mean = normals.mean(axis=0)
    mean /= np.linalg.norm(mean)
    deviation = _angles_deg(normals, mean)
    steepest = normals[np.argmax(deviation)]
    axis_of_tilt = np.cross(mean, steepest)
    axis_of_tilt /= np.linalg.norm(axis_of_tilt)
    tilt = np.radians(a_priori_tilt_deg)
    a_priori = mean * np.cos(tilt) + np.cross(axis_of_tilt, mean) * np.sin(tilt)
    error = _angles_deg(normals, a_priori)
    for v in (mean, a_priori):
        v.setflags(write=False)
    return KidneyLobe(surface, stiffness, bounds, semi_axes, apex, mean, a_priori,
                      float(deviation.mean()), float(deviation.max()),
                      float(error.mean()), float(error.std()), float(error.max()))


# ----------------------------------------------------------------------------
# two-material stiffness phantom

SHORE_RELATIONS = ("gent", "ruess", "mean")


def shore_a_to_youngs_modulus(shore_a: float, relation: str = "gent") -> float:
    """Young's modulus (Pa) of a rubber of Shore A hardness.

    ``relation``:

    - ``"gent"``: Gent (1958), ``E = 0.0981 (56 + 7.62336 S) / (0.137505 (254 - 2.54 S))`` MPa;
    - ``"ruess"``: ``log10 E = 0.0235 S - 0.6403`` (E in MPa), the relation Dow Corning's
      comparison of silicone elastomers recommends for Shore A 30-60;
    - ``"mean"``: the geometric mean of the two. For silicones the measured moduli fall
      between the two relations (Gent's runs low at the upper end, Ruess's high at the low
      end), so their geometric mean is the central estimate.
    """
    s = float(shore_a)
    gent = 1e6 * 0.0981 * (56.0 + 7.62336 * s) / (0.137505 * (254.0 - 2.54 * s))
    ruess = 1e6 * 10.0 ** (0.0235 * s - 0.6403)
    if relation == "gent":
        return gent
    if relation == "ruess":
        return ruess
    if relation == "mean":
        return float(np.sqrt(gent * ruess))
    raise ValueError(f"relation: expected one of {SHORE_RELATIONS}, got {relation!r}")


def hertz_contact_stiffness(youngs_modulus: float, indentation: float, probe_radius: float = PROBE_RADIUS,
                            poisson: float = 0.5) -> float:
    """Tangent normal stiffness dF/d(delta) = 2 E* sqrt(R delta) (N/m) of a sphere on a half-space."""
    e_star = youngs_modulus / (1.0 - poisson ** 2)
    return 2.0 * e_star * np.sqrt(probe_radius * indentation)


def _sine_boundary(x, offset: float, amplitude: float, wavelength: float) -> np.ndarray:
    return offset + amplitude * np.sin(2 * np.pi * np.asarray(x, dtype=np.float64) / wavelength)


def _below_sine(x, y, offset: float, amplitude: float, wavelength: float) -> np.ndarray:
    return np.asarray(y, dtype=np.float64) < _sine_boundary(x, offset, amplitude, wavelength)


def _two_materials(gx, gy, is_hard, indentation: float, tensor: bool, relation: str):
    """A flat (z = 0) HeightMap and a two-material StiffnessMap on the grid (gx, gy), m: Shore A 41 where
    ``is_hard(x, y)`` at a node, Shore A 27 elsewhere, each the Hertz tangent stiffness of the probe at
    ``indentation`` (m) with the modulus from Shore A by ``relation``; scalar, or diag(2/3 k, 2/3 k, k)
    (Mindlin) with ``tensor``. Also returns (hard E, soft E, hard k, soft k) in Pa and N/m."""
    hard_e, soft_e = shore_a_to_youngs_modulus(41, relation), shore_a_to_youngs_modulus(27, relation)
    hard_k = hertz_contact_stiffness(hard_e, indentation)
    soft_k = hertz_contact_stiffness(soft_e, indentation)

    def material(k):
        return np.diag([MINDLIN_SHEAR_RATIO * k, MINDLIN_SHEAR_RATIO * k, k]) if tensor else k

    node_x, node_y = np.meshgrid(gx, gy)
    stiffness = StiffnessMap.from_label_image(gx, gy, is_hard(node_x, node_y), [material(soft_k), material(hard_k)])
    surface = HeightMap(gx, gy, np.zeros((gy.size, gx.size)))
    return surface, stiffness, (hard_e, soft_e, hard_k, soft_k)


@dataclass(frozen=True, eq=False)
class _TwoMaterialPhantom:
    """What every two-material silicone phantom has: its surface and stiffness maps over ``bounds``
    (m), the two materials' Shore A hardness, Young's modulus (Pa) and normal stiffness (N/m)."""

    surface: HeightMap
    stiffness: StiffnessMap
    bounds: tuple[float, float, float, float]
    hard_shore_a: float
    soft_shore_a: float
    hard_youngs_modulus: float
    soft_youngs_modulus: float
    hard_stiffness: float
    soft_stiffness: float

    @property
    def stiffness_ratio(self) -> float:
        """Hard over soft normal stiffness."""
        return self.hard_stiffness / self.soft_stiffness


@dataclass(frozen=True, eq=False)
class StiffnessPhantom(_TwoMaterialPhantom):
    """Flat silicone phantom: Shore A 41 where ``is_hard``, Shore A 27 elsewhere.

    The hard region lies below the curved boundary
    y = boundary_offset + boundary_amplitude * sin(2 pi x / boundary_wavelength),
    which gives it exactly half of the 16 x 16 mm explored area ``bounds``.
    """

    boundary_offset: float
    boundary_amplitude: float
    boundary_wavelength: float
    friction: float = 0.3
    """Probe-phantom friction coefficient: a dry rubber-like photopolymer on a polished steel
    probe grips (rubber on steel 0.5-1); 0.3, the upper end of the instrument range."""

    def boundary_y(self, x) -> np.ndarray:
        """y (m) of the material boundary at x (m)."""
        return _sine_boundary(x, self.boundary_offset, self.boundary_amplitude, self.boundary_wavelength)

    def is_hard(self, x, y) -> np.ndarray:
        """True where (x, y) m lies in the Shore A 41 region."""
        return _below_sine(x, y, self.boundary_offset, self.boundary_amplitude, self.boundary_wavelength)

    @property
    def hard_area(self) -> float:
        """Exact area (m^2) of the hard region inside ``bounds``."""
        xmin, xmax, ymin, _ = self.bounds
        k = 2 * np.pi / self.boundary_wavelength
        integral = (self.boundary_offset - ymin) * (xmax - xmin) + self.boundary_amplitude / k * (
            np.cos(k * xmin) - np.cos(k * xmax))
        return float(integral)


def stiffness_phantom(spacing: float = 0.25 * MM, indentation: float = 0.2 * MM,
                      tensor: bool = False, relation: str = "mean") -> StiffnessPhantom:
    """The paper's 16 x 16 mm two-material phantom (Shore A 41 / Shore A 27).

    Normal stiffness is the Hertz tangent stiffness of the 6.5 mm probe at
    ``indentation`` (m) on each material, with Young's modulus from the Shore A
    hardness by ``relation`` (:func:`shore_a_to_youngs_modulus`; default the
    geometric mean of Gent's and Ruess's relations: 1.92 and 1.00 MPa, about
    4.1 N/mm (hard) and 2.1 N/mm (soft), ratio 1.93; Gent alone gives 1.74,
    Ruess alone 2.13). A scalar map is isotropic in a Tissue (tangential
    stiffness ``shear_ratio`` times the normal one); with ``tensor=True`` the
    map holds diag(kt, kt, kn) explicitly, with the Mindlin tangential
    stiffness kt = kn * 2(1 - nu)/(2 - nu) = 2/3 kn (nu = 0.5). Each grid node
    takes the material of the exact mask ``is_hard`` there, so the map blurs
    the boundary over one cell. The surface is flat at z = 0; the grid covers
    the explored area plus 4 mm on each side.
    """
    spacing = positive("spacing (m)", spacing)
    indentation = positive("indentation (m)", indentation)
    side = 16.0 * MM
    margin = 4.0 * MM
    offset, amplitude, wavelength = 8.0 * MM, 3.0 * MM, 16.0 * MM
    axis = _grid(-margin, side + margin, spacing)
    surface, stiffness, (hard_e, soft_e, hard_k, soft_k) = _two_materials(
        axis, axis, lambda x, y: _below_sine(x, y, offset, amplitude, wavelength), indentation, tensor, relation)
    return StiffnessPhantom(surface, stiffness, (0.0, side, 0.0, side), 41.0, 27.0, hard_e, soft_e,
                            float(hard_k), float(soft_k), offset, amplitude, wavelength)


# ----------------------------------------------------------------------------
# foam block with a sinusoidal cleft

@dataclass(frozen=True, eq=False)
class FoamCleft:
    """Packing foam with a sinusoidal cut y = amplitude sin(2 pi x / wavelength), 0 <= x <= length.

    ``stiffness`` is the equilibrium (relaxed) normal stiffness; the foam
    relaxes as a standard linear solid: a 1 mm step gives 0.22 N
    (``instantaneous_stiffness`` 220 N/m) relaxing to 0.15 N
    (``equilibrium_stiffness`` 150 N/m) with ``relaxation_time`` 0.5 s.
    """

    surface: HeightMap
    stiffness: StiffnessMap
    cleft: Cleft
    bounds: tuple[float, float, float, float]
    amplitude: float
    wavelength: float
    length: float
    instantaneous_stiffness: float
    equilibrium_stiffness: float
    relaxation_time: float
    density: float

    def centerline_y(self, x) -> np.ndarray:
        """Exact y (m) of the cut at x (m)."""
        return self.amplitude * np.sin(2 * np.pi * np.asarray(x, dtype=np.float64) / self.wavelength)

    def centerline_tangent(self, x) -> np.ndarray:
        """Exact unit tangents (..., 2) of the cut at x (m), pointing towards +x."""
        slope = self.amplitude * 2 * np.pi / self.wavelength * np.cos(
            2 * np.pi * np.asarray(x, dtype=np.float64) / self.wavelength)
        t = np.stack(np.broadcast_arrays(np.ones_like(slope), slope), axis=-1)
        return t / np.linalg.norm(t, axis=-1, keepdims=True)

    @property
    def start(self) -> np.ndarray:
        """The cut's first point (m), where a probe is inserted."""
        return np.array([0.0, 0.0])


def foam_cleft(amplitude: float = 5.0 * MM, wavelength: float = 40.0 * MM, length: float = 40.0 * MM,
               spacing: float = 0.25 * MM) -> FoamCleft:
    """A flat foam block (top at z = 0) with a sinusoidal cleft (paper Sec. 5.3.1).

    The cut is a polyline through the exact sine every 0.1 mm (or finer), a
    slot 2 mm wide (the seam opened by the probe) whose walls have the foam's
    equilibrium stiffness and relax as the foam does; their friction is the
    tissue's (``palpate.plants.cleft``). The grid (step ``spacing``) covers the
    cut with a 5 mm margin.
    """
    amplitude = positive("amplitude (m)", amplitude)
    wavelength = positive("wavelength (m)", wavelength)
    length = positive("length (m)", length)
    spacing = positive("spacing (m)", spacing)
    k_relaxed, k_peak, tau = 150.0, 220.0, 0.5
    n = max(int(np.ceil(length / (0.1 * MM))), int(np.ceil(40 * length / wavelength))) + 1
    x = np.linspace(0.0, length, n)
    cut = np.c_[x, amplitude * np.sin(2 * np.pi * x / wavelength)]
    cleft = Cleft(cut, width=2.0 * MM, wall_stiffness=k_relaxed)
    margin = 5.0 * MM
    gx = _grid(-margin, length + margin, spacing)
    gy = _grid(-amplitude - margin, amplitude + margin, spacing)
    surface = HeightMap(gx, gy, np.zeros((gy.size, gx.size)))
    stiffness = StiffnessMap.uniform(gx, gy, k_relaxed)
    return FoamCleft(surface, stiffness, cleft, (0.0, length, -amplitude, amplitude), amplitude, wavelength,
                     length, k_peak, k_relaxed, tau, 28.3)


# ----------------------------------------------------------------------------
# kidney fissure

@dataclass(frozen=True, eq=False)
class KidneyFissure:
    """A curved fissure between two kidney lobules, with the surface grooved along it.

    The surface is a gentle dome (sphere of ``dome_radius``) with a Gaussian
    groove of ``groove_depth`` and standard deviation ``groove_width`` across
    the fissure; ``cleft`` is the fissure's exact centreline, a slot whose wet
    walls have friction ``wall_friction`` except on ``sticky_x`` (x from 8 to
    10 mm, where the paper's Fig. 13 shows the follower cycling), where the
    tissue adheres with ``sticky_friction``.
    """

    surface: HeightMap
    stiffness: StiffnessMap
    cleft: Cleft
    bounds: tuple[float, float, float, float]
    dome_radius: float
    groove_depth: float
    groove_width: float
    wall_friction: float = 0.05
    sticky_friction: float = 0.3
    sticky_x: tuple[float, float] = (8.0 * MM, 10.0 * MM)

    def is_sticky(self, x) -> np.ndarray:
        """True where the fissure's walls have the sticky friction (``sticky_x[0] <= x <= sticky_x[1]``, m)."""
        x = np.asarray(x, dtype=np.float64)
        return (x >= self.sticky_x[0]) & (x <= self.sticky_x[1])

    @property
    def start(self) -> np.ndarray:
        """The fissure's first point (m)."""
        return np.array(self.cleft.points[0])


FISSURE_CONTROL_POINTS_MM = np.array([
    [0.0, 0.0], [4.0, 2.2], [8.0, 3.4], [12.0, 3.0], [16.0, 1.2],
    [20.0, -1.2], [24.0, -2.6], [27.0, -2.4], [30.0, -1.0],
])
"""Control points (mm) of the fissure's spline: an S-bend about 32 mm long."""


_FISSURE_WET, _FISSURE_STICKY, _FISSURE_STICKY_X = 0.05, 0.3, (8.0 * MM, 10.0 * MM)


def fissure_friction(x, y):
    """The fissure's wall friction at points (x, y) m of its curve: 0.3 for 8 <= x <= 10 mm, else 0.05
    (a module-level function, so a saved diagram names it)."""
    return np.where((x >= _FISSURE_STICKY_X[0]) & (x <= _FISSURE_STICKY_X[1]), _FISSURE_STICKY, _FISSURE_WET)


def kidney_fissure(spacing: float = 0.25 * MM) -> KidneyFissure:
    """A kidney-like curved fissure (paper Sec. 5.3.2) in a grooved curved surface.

    The fissure is an interpolating spline through ``FISSURE_CONTROL_POINTS_MM``,
    a slot 1.5 mm wide whose walls are kidney tissue (``KIDNEY_STIFFNESS``), wet
    (friction 0.05) except for 8 <= x <= 10 mm, where they adhere (0.3: the
    upper end of instrument-tissue friction); ``KidneyFissure.is_sticky``. The
    surface is a 60 mm radius dome centred
    over the fissure's middle with a 1.5 mm deep groove (sigma 1.5 mm) along
    it; the grid (step ``spacing``) covers the fissure with a 6 mm margin.
    """
    spacing = positive("spacing (m)", spacing)
    wet, sticky, sticky_x = _FISSURE_WET, _FISSURE_STICKY, _FISSURE_STICKY_X
    cleft = Cleft(FISSURE_CONTROL_POINTS_MM * MM, width=1.5 * MM, wall_stiffness=KIDNEY_STIFFNESS,
                  friction=fissure_friction, spline=True, samples=321)
    lo = cleft.points.min(axis=0)
    hi = cleft.points.max(axis=0)
    margin = 6.0 * MM
    gx = _grid(np.floor((lo[0] - margin) / spacing) * spacing, np.ceil((hi[0] + margin) / spacing) * spacing,
               spacing)
    gy = _grid(np.floor((lo[1] - margin) / spacing) * spacing, np.ceil((hi[1] + margin) / spacing) * spacing,
               spacing)
    dome_radius, groove_depth, groove_width = 60.0 * MM, 1.5 * MM, 1.5 * MM
    centre = 0.5 * (lo + hi)
    px, py = np.meshgrid(gx, gy)
    dome = np.sqrt(dome_radius ** 2 - (px - centre[0]) ** 2 - (py - centre[1]) ** 2) - dome_radius
    distance = cleft.distance_to_curve(np.stack([px, py], axis=-1))
    groove = groove_depth * np.exp(-0.5 * (distance / groove_width) ** 2)
    surface = HeightMap(gx, gy, dome - groove)
    stiffness = StiffnessMap.uniform(gx, gy, KIDNEY_STIFFNESS)
    return KidneyFissure(surface, stiffness, cleft, (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])),
                         dome_radius, groove_depth, groove_width, wet, sticky, sticky_x)


# ----------------------------------------------------------------------------
# stiff round inclusions in a soft matrix

@dataclass(frozen=True, eq=False)
class InclusionPhantom(_TwoMaterialPhantom):
    """Flat silicone phantom: Shore A 41 discs (the inclusions) in a Shore A 27 matrix.

    Usable wherever a :class:`StiffnessPhantom` is (``surface``, ``stiffness``,
    ``bounds``, ``is_hard``, ``hard_stiffness``, ``soft_stiffness``, ``friction``,
    ``hard_area``); the boundary is the set of circles of ``centres`` (m) and
    ``radii`` (m), which lie inside ``bounds`` and do not touch one another.
    """

    centres: tuple
    radii: tuple
    friction: float = 0.3
    """Probe-phantom friction coefficient, as :class:`StiffnessPhantom`'s."""

    def _radial(self, x, y) -> np.ndarray:
        """Distance (m) of (x, y) from each centre, shape (n_inclusions,) + broadcast shape."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return np.stack([np.hypot(x - cx, y - cy) for cx, cy in self.centres])

    def is_hard(self, x, y) -> np.ndarray:
        """True where (x, y) m lies strictly inside an inclusion (Shore A 41)."""
        return np.any(self._radial(x, y) < np.reshape(self.radii, (-1,) + (1,) * np.broadcast(x, y).ndim),
                      axis=0)

    def distance_to_boundary(self, x, y) -> np.ndarray:
        """Exact distance (m) from (x, y) m to the nearest inclusion's circle."""
        r = np.reshape(self.radii, (-1,) + (1,) * np.broadcast(x, y).ndim)
        return np.min(np.abs(self._radial(x, y) - r), axis=0)

    def boundary(self, samples: int = 361) -> list:
        """The circles as closed polylines, a list of (samples, 2) arrays, m."""
        t = np.linspace(0.0, 2 * np.pi, samples)
        return [np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
                for (cx, cy), r in zip(self.centres, self.radii, strict=True)]

    @property
    def hard_area(self) -> float:
        """Exact area (m^2) of the inclusions (all inside ``bounds``, disjoint)."""
        return float(np.pi * np.sum(np.square(self.radii)))


def inclusion_phantom(centres, radii, bounds=(0.0, 16.0 * MM, 0.0, 16.0 * MM), spacing: float = 0.25 * MM,
                      indentation: float = 0.2 * MM, tensor: bool = False, relation: str = "mean",
                      margin: float = 4.0 * MM) -> InclusionPhantom:
    """Stiff round inclusions (Shore A 41) in a soft flat phantom (Shore A 27), explored over ``bounds``.

    ``centres`` (n, 2) and ``radii`` (n,) in m (a single radius applies to every
    inclusion); each disc must lie inside ``bounds = (x_min, x_max, y_min, y_max)``
    (m) and the discs must not touch. Materials, probe and map as in
    :func:`stiffness_phantom`: Hertz tangent stiffness of the 6.5 mm probe at
    ``indentation`` (m), moduli from Shore A by ``relation``, a scalar map (or
    diag(2/3 k, 2/3 k, k) with ``tensor=True``) of step ``spacing`` (m) whose nodes
    take the material of the exact mask ``is_hard``, covering ``bounds`` plus
    ``margin`` (m) on each side; flat at z = 0.
    """
    spacing = positive("spacing (m)", spacing)
    indentation = positive("indentation (m)", indentation)
    margin = positive("margin (m)", margin)
    try:
        box = tuple(float(v) for v in bounds)
    except (TypeError, ValueError):
        raise ValueError(f"bounds: expected (x_min, x_max, y_min, y_max) in m, got {bounds!r}") from None
    if len(box) != 4 or not all(np.isfinite(box)) or not (box[1] > box[0] and box[3] > box[2]):
        raise ValueError(f"bounds: expected four finite numbers with x_max > x_min and y_max > y_min (m), "
                         f"got {bounds!r}")
    c = np.asarray(centres, dtype=np.float64)
    if c.ndim == 1 and c.size == 2:
        c = c.reshape(1, 2)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 1 or not np.all(np.isfinite(c)):
        raise ValueError(f"centres: expected finite (n, 2) coordinates in m, n >= 1, got {centres!r}")
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (c.shape[0],)) if np.ndim(radii) == 0 else \
        np.asarray(radii, dtype=np.float64)
    if r.shape != (c.shape[0],):
        raise ValueError(f"radii: expected one radius per centre ({c.shape[0]}), got {radii!r}")
    if not np.all(np.isfinite(r) & (r > 0)):
        raise ValueError(f"radii: expected positive finite radii (m), got {radii!r}")
    for n, ((cx, cy), rn) in enumerate(zip(c, r, strict=True)):
        if cx - rn < box[0] or cx + rn > box[1] or cy - rn < box[2] or cy + rn > box[3]:
            raise ValueError(f"centres[{n}], radii[{n}]: the inclusion at ({cx:g}, {cy:g}) m of radius {rn:g} m "
                             f"does not lie inside bounds {box}")
        for m in range(n):
            if np.hypot(*(c[n] - c[m])) <= rn + r[m]:
                raise ValueError(f"centres, radii: inclusions {m} and {n} touch or overlap; expected disjoint discs")
    gx = _grid(box[0] - margin, box[1] + margin, spacing)
    gy = _grid(box[2] - margin, box[3] + margin, spacing)
    centres_m, radii_m = tuple((float(a), float(b)) for a, b in c), tuple(float(v) for v in r)
    shape = InclusionPhantom(None, None, box, 41.0, 27.0, 0.0, 0.0, 0.0, 0.0, centres_m, radii_m)
    surface, stiffness, (hard_e, soft_e, hard_k, soft_k) = _two_materials(gx, gy, shape.is_hard, indentation, tensor,
                                                                          relation)
    return InclusionPhantom(surface, stiffness, box, 41.0, 27.0, hard_e, soft_e, float(hard_k), float(soft_k),
                            centres_m, radii_m)


ROUND_INCLUSION_MM = (((7.4, 8.6),), (4.3,))
"""(centres, radii) in mm of :func:`round_inclusion_phantom`: one disc, 23 % of the 16 x 16 mm area."""
TWO_INCLUSIONS_MM = (((4.6, 4.9), (11.1, 10.8)), (2.9, 3.4))
"""(centres, radii) in mm of :func:`two_inclusion_phantom`: two discs, 24 % of the 16 x 16 mm area."""


def round_inclusion_phantom(**options) -> InclusionPhantom:
    """A 16 x 16 mm phantom with one round stiff inclusion (``ROUND_INCLUSION_MM``); options of
    :func:`inclusion_phantom`."""
    centres, radii = ROUND_INCLUSION_MM
    return inclusion_phantom(np.multiply(centres, MM), np.multiply(radii, MM), **options)


def two_inclusion_phantom(**options) -> InclusionPhantom:
    """A 16 x 16 mm phantom with two round stiff inclusions (``TWO_INCLUSIONS_MM``); options of
    :func:`inclusion_phantom`."""
    centres, radii = TWO_INCLUSIONS_MM
    return inclusion_phantom(np.multiply(centres, MM), np.multiply(radii, MM), **options)
