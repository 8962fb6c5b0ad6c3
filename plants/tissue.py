"""Compliant tissue as a block: a 3-D elastic contact with stick-slip friction, damping, mass,
stress relaxation and clefts whose walls are tissue.

Units are SI throughout: m, m/s, N, N/m, N s/m, kg, s.

The model, per block tick (T = the block's period, ``Block.period()``), for a
probe tip at ``p = (px, py, pz)`` moving at ``v``:

Geometry
    ``z_s, gx, gy = surface(px, py)`` (height and slopes of the HeightMap, C1
    bicubic), unit upward normal ``n = (-gx, -gy, 1) / sqrt(1 + gx^2 + gy^2)``,
    penetration ``delta = (z_s - pz) n_z``: the distance of the probe below the
    tangent plane of the surface at (px, py) -- exact for a plane, a
    closest-point approximation on a curved surface. Tip depth below the
    surface ``h = z_s - pz``.

Clefts (``palpate.plants.cleft``)
    A probe whose sphere (radius ``probe_radius``, reach ``a(h)``) overlaps a
    cleft's slot touches that cleft's two walls instead of the top surface:
    wall penetrations ``delta_L = a + s - g``, ``delta_R = a - s - g`` (s the
    lateral offset, g the half-opening), push directions ``-m`` and ``+m``
    (horizontal), stiffness ``K_w = k_wall (n_w n_w^T + r_s (I - n_w n_w^T))``,
    friction the cleft's own (or this tissue's ``friction``). Each wall is a
    contact element as below (no mass term); the force comes from the
    penetration into the walls, there is no spring to the centre line. The
    first cleft (in order) whose slot holds the probe is the one felt.

The contact element (the top surface, or each wall), Eqs. of ``palpate.plants.contact.element_force``
    The anchor ``a`` is the point of the undeformed surface that stuck to the
    probe: where it touched first, moved only when the contact slides. The
    elastic displacement is ``d = -delta n + s`` with ``s = P (p - a)``, ``P =
    I - n n^T``: for a plane exactly ``d = p - a``. With K the local stiffness
    tensor *at the anchor*:

    - top surface, scalar map k: the isotropic tensor ``K = k (n n^T + r_s P)``,
      ``r_s = shear_ratio`` (default 2/3, Mindlin's ratio for a sphere on an
      incompressible half-space); tensor map: the 3x3 tensor exactly, its
      off-diagonal entries included (world axes);
    - trial force ``f = -K d - rho K (d - e) - C v + F_mass n``:
      the equilibrium spring, the standard-linear-solid arm on every axis
      (``rho = k_instant / k_equilibrium - 1``, dashpot displacement e (3),
      ``e[k+1] = d + (e[k] - d) exp(-T / tau)``, relaxing to 0 out of contact),
      damping proportional to the stiffness ``C = (c_n / n^T K n) K`` with
      ``c_n = damping`` (Kelvin-Voigt, N s/m) or ``damping * delta``
      (Hunt-Crossley, N s/m^2; continuous force at contact onset), and the
      apparent mass along the normal ``F_mass = -mass n . (v[k] - v[k-1]) / T``
      (top surface only, 0 at the first tick);
    - normal force ``f_n = n . f``; ``f_n <= 0``: the tissue does not pull, the
      force is 0 and the contact lets go of its shear (anchor reset);
    - stick: ``|P f| <= mu f_n``: the force is f (presliding: elastic
      tangentially, ``-K d`` for small displacements);
    - slide: otherwise the force is ``f_n n + mu f_n P f / |P f|`` (the sliding
      force is exactly mu f_n, along the trial direction, i.e. against the
      elastic drag) and the anchor moves so that the elastic and arm forces give
      exactly that tangential force.

    Small displacements from where the contact stuck on a flat surface thus
    give ``f = -K (p - a)`` exactly, for every axis and every SPD tensor, as
    long as ``|f_t| <= mu f_n``. K is taken at the anchor (the material point
    under the contact) so that the elastic force derives from an energy (its
    Jacobian is symmetric); for small displacements it equals K at p to first
    order.

Output force: the sum of the active contacts' forces; 0 out of contact.

Ground truth (``stiffness`` output, N/m): the elastic tangent stiffness of
the contact under the probe while it sticks -- the top surface's K (at the
anchor in contact, under the probe out of contact) or, in a slot, the sum of
the touching walls' K_w -- what a palpation should estimate. Exploration code
reads only sensed data; this output is for scoring.

State per contact element (7): anchor (3), attached (1), arm displacement (3):
``surface_contact`` and ``wall_contacts`` (left, right); ``active_cleft`` (1,
the cleft index + 1 whose walls the probe touches, 0 none),
``previous_velocity`` (3), ``has_previous`` (1), and ``scratch`` (the next
values of the contacts and of active_cleft, written by the output kernel and
committed by the update of the same tick: the element's slip is computed once
per tick).
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit

from palpate.blocks import checks
from palpate.blocks.base import Block
from palpate.blocks.layout import Fields

from .cleft import CLEFT, Cleft, cleft_locate
from .contact import (
    ELEMENT,
    ELEMENT_SIZE,
    HUNT_CROSSLEY,
    KELVIN_VOIGT,
    MINDLIN_SHEAR_RATIO,
    element_anchor,
    element_force,
    element_release,
    probe_reach,
    sls_decay,
)
from .fields import SM, HeightMap, StiffnessMap, height_and_gradient, stiffness_at, surface_normal

__all__ = ["Tissue", "Relaxation", "CONTACT_LAWS", "DEFAULT_DAMPING", "MINDLIN_SHEAR_RATIO", "PROBE_RADIUS"]

CONTACT_LAWS = {"kelvin-voigt": KELVIN_VOIGT, "hunt-crossley": HUNT_CROSSLEY}
DEFAULT_DAMPING = {"kelvin-voigt": 1.0, "hunt-crossley": 1000.0}
"""Default damping: 1 N s/m (Kelvin-Voigt); 1000 N s/m^2 (Hunt-Crossley, 1 N s/m at 1 mm)."""
PROBE_RADIUS = 3.25e-3
"""The paper's 6.5 mm diameter spherical probe, m (the default reach into cleft walls)."""

NO_RELAXATION = (1.0, 1.0, math.inf)

# kernel parameters: a header (structural integers stored as floats), the offsets of the clefts, the maps
PARAMS_HEADER = Fields("Tissue kernel header", ("law", 1), ("damping", 1), ("mu", 1), ("shear", 1), ("mass", 1),
                       ("inv_T", 1), ("rho", 1), ("decay", 1), ("radius", 1), ("height_map", 1),
                       ("stiffness_map", 1), ("n_clefts", 1))
P = PARAMS_HEADER.at
P_CLEFTS = PARAMS_HEADER.size
# the state: the contacts and the active cleft (committed by the update from the scratch, which mirrors them)
_COMMITTED_FIELDS = (("surface_contact", ELEMENT), ("wall_contacts", 2 * ELEMENT_SIZE), ("active_cleft", 1))
_COMMITTED = Fields("Tissue committed state", *_COMMITTED_FIELDS)
_SCRATCH = Fields("Tissue scratch", ("committed", _COMMITTED), ("work", 9))
STATE = Fields("Tissue state", *_COMMITTED_FIELDS, ("previous_velocity", 3), ("has_previous", 1),
               ("scratch", _SCRATCH))
X = STATE.at
N_COMMITTED = _COMMITTED.size
INPUTS = Fields("Tissue inputs", ("p", 3), ("v", 3))
U = INPUTS.at
OUTPUTS = Fields("Tissue outputs", ("f", 3), ("height", 1), ("penetration", 1), ("stiffness", 9), ("in_contact", 1),
                 ("sliding", 1))
Y = OUTPUTS.at


@dataclass(frozen=True)
class Relaxation:
    """Standard-linear-solid stress relaxation: a step of depth d0 gives
    ``k_instant d0`` relaxing to ``k_equilibrium d0`` with time constant ``tau``.

    k_instant, k_equilibrium: N/m, ``k_instant >= k_equilibrium > 0``; in a
    Tissue only their ratio is used (the stiffness map holds the equilibrium
    stiffness), on every axis of every contact. tau: s, > 0 (inf: the arm never relaxes).
    The paper's foam: ``Relaxation(220.0, 150.0, 0.5)``.
    """

    k_instant: float
    k_equilibrium: float
    tau: float

    def __post_init__(self):
        for name in ("k_instant", "k_equilibrium", "tau"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(value):
                raise ValueError(f"relaxation.{name}: expected a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not (math.isfinite(self.k_equilibrium) and self.k_equilibrium > 0):
            raise ValueError(f"relaxation.k_equilibrium: expected a finite stiffness > 0 N/m, got {self.k_equilibrium!r}")
        if not math.isfinite(self.k_instant) or self.k_instant < self.k_equilibrium:
            raise ValueError(
                f"relaxation.k_instant: expected a finite stiffness >= k_equilibrium ({self.k_equilibrium!r} N/m),"
                f" got {self.k_instant!r} N/m"
            )
        if not self.tau > 0:
            raise ValueError(f"relaxation.tau: expected a time constant > 0 s, got {self.tau!r}")

    @property
    def ratio(self) -> float:
        """``rho = k_instant / k_equilibrium - 1``: the Maxwell arm's stiffness over the equilibrium one."""
        return self.k_instant / self.k_equilibrium - 1.0

    def force(self, t, depth: float = 1.0) -> np.ndarray:
        """Closed-form force (N) at times t (s) after a step of ``depth`` (m) on a spring k_equilibrium."""
        t = np.asarray(t, dtype=np.float64)
        return depth * (self.k_equilibrium + (self.k_instant - self.k_equilibrium) * np.exp(-t / self.tau))


def _relaxation(value) -> Relaxation | None:
    if value is None:
        return None
    if isinstance(value, Relaxation):
        return value
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(
            f"relaxation: expected None, a Relaxation or (k_instant, k_equilibrium, tau), got {value!r}"
        ) from None
    if len(items) != 3:
        raise ValueError(f"relaxation: expected (k_instant, k_equilibrium, tau), got {len(items)} values")
    return Relaxation(*items)


def _number(field: str, value, lo: float = 0.0, hi: float = math.inf, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.ndarray, np.generic)):
        raise ValueError(f"{field}: expected a number, got {value!r}")
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != 1:
        raise ValueError(f"{field}: expected a scalar, got shape {arr.shape}")
    v = float(arr.reshape(-1)[0])
    bad = not math.isfinite(v) or v > hi or (v <= lo if lo_open else v < lo)
    if bad:
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise ValueError(f"{field}: expected a finite value in {interval}, got {v!r}")
    return v


def _relaxation_constants(arr) -> tuple[float, float]:
    """(rho, tau) from the declared ``relaxation`` parameter [k_instant, k_equilibrium, tau]."""
    a = np.asarray(arr, dtype=np.float64).reshape(-1)
    if a.size != 3:
        raise ValueError(f"relaxation: expected (k_instant, k_equilibrium, tau), got {a.size} values")
    r = Relaxation(float(a[0]), float(a[1]), float(a[2]))
    return r.ratio, r.tau


# ----------------------------------------------------------------------------
# kernels


@njit(cache=True)
def _surface_tensor(p, off, x, y, nx, ny, nz, shear, K):
    """K at (x, y): a tensor map's tensor, or a scalar map's ``k (n n^T + shear (I - n n^T))``."""
    stiffness_at(p, off, x, y, K)
    if int(p[off + SM.n_components]) == 1:
        k = K[0, 0]
        n = (nx, ny, nz)
        for i in range(3):
            for j in range(3):
                nn = n[i] * n[j]
                K[i, j] = k * (nn + shear * ((1.0 if i == j else 0.0) - nn))


@njit(cache=True)
def _wall_tensor(k_wall, shear, wx, wy, K):
    """``k_wall (w w^T + shear (I - w w^T))`` for the horizontal unit push direction w = (wx, wy, 0)."""
    w = (wx, wy, 0.0)
    for i in range(3):
        for j in range(3):
            ww = w[i] * w[j]
            K[i, j] = k_wall * (ww + shear * ((1.0 if i == j else 0.0) - ww))


@njit(cache=True)
def _normal_damping(law, damping, delta):
    return damping * delta if law == HUNT_CROSSLEY else damping


@njit(cache=True)
def _tissue_output(k, x, u, p, y):
    px = u[U.p]
    py = u[U.p + 1]
    pz = u[U.p + 2]
    vx = u[U.v]
    vy = u[U.v + 1]
    vz = u[U.v + 2]
    law = int(p[P.law])
    shear = p[P.shear]
    rho = p[P.rho]
    decay = p[P.decay]
    z_s, gx, gy = height_and_gradient(p, int(p[P.height_map]), px, py)
    nx, ny, nz = surface_normal(gx, gy)
    h = z_s - pz
    delta = h * nz
    y[Y.height] = z_s
    y[Y.penetration] = delta if delta > 0.0 else 0.0
    K = y[Y.stiffness:Y.stiffness + 9].reshape((3, 3))
    S = X.scratch.start

    # the slot of the first cleft that holds the probe
    reach = probe_reach(h, p[P.radius])
    slot = -1
    tx = 1.0
    ty = 0.0
    lateral = 0.0
    mu_wall = -1.0
    c_off = 0
    if reach > 0.0:
        for j in range(int(p[P.n_clefts])):
            off = int(p[P_CLEFTS + j])
            qtx, qty, qs, qe, qmu = cleft_locate(p, off, px, py)
            if qe < reach and abs(qs) < reach + p[off + CLEFT.half_gap]:
                slot = j
                tx = qtx
                ty = qty
                lateral = qs
                mu_wall = qmu
                c_off = off
                break

    fx = 0.0
    fy = 0.0
    fz = 0.0
    sliding = 0.0
    contact = 0.0
    if slot >= 0:
        element_release(x, X.surface_contact.start, S + X.surface_contact.start, decay)
        same = x[X.active_cleft] == slot + 1.0
        x[S + X.active_cleft] = slot + 1.0
        g = p[c_off + CLEFT.half_gap]
        k_wall = p[c_off + CLEFT.wall_stiffness]
        mu = mu_wall if mu_wall >= 0.0 else p[P.mu]
        mx = -ty
        my = tx
        for i in range(9):
            y[Y.stiffness + i] = 0.0
        Kw = x[X.scratch.work:X.scratch.work + 9].reshape((3, 3))
        for side in range(2):
            so = X.wall_contacts + side * ELEMENT_SIZE
            sign = 1.0 if side == 0 else -1.0  # left wall at +g, pushing along -m; right at -g, along +m
            pen = reach + sign * lateral - g
            if pen > 0.0:
                wx = -sign * mx
                wy = -sign * my
                _wall_tensor(k_wall, shear, wx, wy, Kw)
                for i in range(3):
                    for j2 in range(3):
                        K[i, j2] += Kw[i, j2]
                ex_, ey_, ez_, sl = element_force(
                    x, so, S + so, same, px, py, pz, vx, vy, vz, wx, wy, 0.0, pen, Kw,
                    _normal_damping(law, p[P.damping], pen), mu, rho, decay, 0.0)
                fx += ex_
                fy += ey_
                fz += ez_
                sliding = max(sliding, sl)
                contact = 1.0
            else:
                element_release(x, so, S + so, decay)
    else:
        x[S + X.active_cleft] = 0.0
        element_release(x, X.wall_contacts, S + X.wall_contacts, decay)
        element_release(x, X.wall_contacts + ELEMENT_SIZE, S + X.wall_contacts + ELEMENT_SIZE, decay)
        if delta > 0.0:
            ax, ay, _ = element_anchor(x, X.surface_contact.start, True, px, py, pz, nx, ny, nz, delta)
            _surface_tensor(p, int(p[P.stiffness_map]), ax, ay, nx, ny, nz, shear, K)
            extra = 0.0
            if x[X.has_previous] > 0.0:
                dv_n = nx * (vx - x[X.previous_velocity]) + ny * (vy - x[X.previous_velocity + 1]) + nz * (vz - x[X.previous_velocity + 2])
                extra = -p[P.mass] * dv_n * p[P.inv_T]
            fx, fy, fz, sliding = element_force(x, X.surface_contact.start, S + X.surface_contact.start, True, px, py, pz, vx, vy, vz,
                                                nx, ny, nz, delta, K, _normal_damping(law, p[P.damping], delta),
                                                p[P.mu], rho, decay, extra)
            contact = 1.0
        else:
            element_release(x, X.surface_contact.start, S + X.surface_contact.start, decay)
            _surface_tensor(p, int(p[P.stiffness_map]), px, py, nx, ny, nz, shear, K)
    y[Y.f] = fx
    y[Y.f + 1] = fy
    y[Y.f + 2] = fz
    y[Y.in_contact] = contact
    y[Y.sliding] = sliding


@njit(cache=True)
def _tissue_update(k, x, u, p):
    # the scratch holds this tick's next contact states, written by the output kernel, which always
    # runs before the update of the same tick
    for i in range(N_COMMITTED):
        x[i] = x[X.scratch.start + i]
    x[X.previous_velocity] = u[U.v]
    x[X.previous_velocity + 1] = u[U.v + 1]
    x[X.previous_velocity + 2] = u[U.v + 2]
    x[X.has_previous] = 1.0


# ----------------------------------------------------------------------------
# the block


class Tissue(Block):
    """Compliant tissue touched by a probe: contact force and ground truth.

    The exact equations are in the module docstring (``palpate.plants.tissue``):
    in contact the response is elastic in 3-D, ``f = -K d`` from where the
    contact stuck (K the local SPD tensor of the map; a scalar map is isotropic
    with ``shear_ratio``), with stick-slip friction (sliding at ``mu f_n``),
    damping, apparent mass and standard-linear-solid relaxation on every axis;
    clefts are slots whose walls are tissue.

    Parameters
    ----------
    surface : HeightMap, the undeformed surface z(x, y), m.
    stiffness : StiffnessMap, scalar (isotropic) or 3x3 tensors, N/m; with
        ``relaxation`` it is the equilibrium stiffness.
    damping : normal damping, >= 0; N s/m for Kelvin-Voigt (default 1.0),
        N s/m^2 for Hunt-Crossley (``c_n = damping * delta``, default 1000);
        the damping tensor is ``(c_n / n^T K n) K``.
    friction : coefficient mu in [0, 1] of the top surface, and of cleft walls
        without their own (default 0.1; instruments on tissue 0.02-0.3).
    shear_ratio : tangential over normal stiffness of a scalar map and of cleft
        walls, in (0, 1] (default 2/3, Mindlin; ``MINDLIN_SHEAR_RATIO``).
    relaxation : None, a :class:`Relaxation` or (k_instant, k_equilibrium, tau)
        in (N/m, N/m, s), ``k_instant >= k_equilibrium > 0``, ``tau > 0``.
    clefts : a Cleft or a sequence of Clefts (non-overlapping).
    contact : "kelvin-voigt" (default) or "hunt-crossley".
    mass : apparent tissue mass moving with the probe along n, kg, >= 0 (default 0).
    probe_radius : radius of the spherical probe, m (> 0; default 3.25 mm, the
        paper's): its reach into cleft walls.
    friction_velocity : deprecated and ignored (friction is no longer
        regularized by a velocity: it sticks elastically).
    rate, offset, sample_time : as for every block.

    Ports
    -----
    inputs: ``p`` (3) probe tip position, m; ``v`` (3) probe velocity, m/s.
    outputs: ``f`` (3) contact force on the probe, N; ``height`` (1) surface
    height under the probe, m; ``penetration`` (1) depth below the top surface
    along its normal, delta >= 0, m; ``stiffness`` (9) the ground-truth contact
    stiffness K row-major, N/m; ``in_contact`` (1) 1.0 or 0.0; ``sliding`` (1)
    1.0 while a contact slides.

    Declared parameters (changeable between runs): ``damping``, ``friction``,
    ``shear_ratio``, ``mass``, ``probe_radius``, ``relaxation`` ([k_instant,
    k_equilibrium, tau]; [1, 1, inf] means none). The maps and clefts are fixed
    at construction. State: see the module docstring.
    """

    output = staticmethod(_tissue_output)
    update = staticmethod(_tissue_update)

    def __init__(self, surface, stiffness, damping=None, friction=0.1, friction_velocity=None,
                 relaxation=None, clefts=(), contact="kelvin-voigt", mass=0.0, shear_ratio=MINDLIN_SHEAR_RATIO,
                 probe_radius=PROBE_RADIUS, **kw):
        super().__init__(**kw)
        if not isinstance(surface, HeightMap):
            raise ValueError(f"surface: expected a plants.fields.HeightMap, got {type(surface).__name__}")
        if not isinstance(stiffness, StiffnessMap):
            raise ValueError(f"stiffness: expected a plants.fields.StiffnessMap, got {type(stiffness).__name__}")
        if not isinstance(contact, str) or contact not in CONTACT_LAWS:
            raise ValueError(f"contact: expected one of {sorted(CONTACT_LAWS)}, got {contact!r}")
        if isinstance(clefts, Cleft):
            clefts = (clefts,)
        try:
            clefts = tuple(clefts)
        except TypeError:
            raise ValueError(f"clefts: expected a Cleft or a sequence of Clefts, got {clefts!r}") from None
        for i, c in enumerate(clefts):
            if not isinstance(c, Cleft):
                raise ValueError(f"clefts[{i}]: expected a plants.cleft.Cleft, got {type(c).__name__}")
        if friction_velocity is not None:
            _number("friction_velocity", friction_velocity, lo_open=True)
            warnings.warn("Tissue(friction_velocity=...) is deprecated and ignored: friction sticks elastically "
                          "(presliding) and slides at mu f_n", DeprecationWarning, stacklevel=2)
        if damping is None:
            damping = DEFAULT_DAMPING[contact]
        self.surface = surface
        self.stiffness = stiffness
        self.clefts = clefts
        self.contact = contact
        relax = _relaxation(relaxation)
        values = {
            "damping": _number("damping", damping),
            "friction": _number("friction", friction, 0.0, 1.0),
            "shear_ratio": _number("shear_ratio", shear_ratio, 0.0, 1.0, lo_open=True),
            "mass": _number("mass", mass),
            "probe_radius": _number("probe_radius", probe_radius, lo_open=True),
        }
        for name, v in values.items():
            self.declare_param(name, v)
        self.declare_param("relaxation", NO_RELAXATION if relax is None else
                           (relax.k_instant, relax.k_equilibrium, relax.tau))
        self._maps = [surface.pack(), stiffness.pack()] + [c.pack() for c in clefts]
        INPUTS.declare_inputs(self, units={"p": "m", "v": "m/s"})
        OUTPUTS.declare_outputs(self, units={"f": "N", "height": "m", "penetration": "m", "stiffness": "N/m"})
        STATE.declare_states(self, surface_contact=np.zeros(ELEMENT_SIZE), wall_contacts=np.zeros(2 * ELEMENT_SIZE),
                             active_cleft=0.0, previous_velocity=np.zeros(3), has_previous=0.0,
                             scratch=np.zeros(_SCRATCH.size))
        self.declare_direct_feedthrough(("p", "f"), ("v", "f"), ("p", "height"), ("p", "penetration"),
                                        ("p", "stiffness"), ("p", "in_contact"), ("p", "sliding"),
                                        ("v", "sliding"))

    def pack_params(self, values, dt):
        damping = _number("damping", values["damping"])
        mu = _number("friction", values["friction"], 0.0, 1.0)
        shear = _number("shear_ratio", values["shear_ratio"], 0.0, 1.0, lo_open=True)
        mass = _number("mass", values["mass"])
        radius = _number("probe_radius", values["probe_radius"], lo_open=True)
        rho, tau = _relaxation_constants(values["relaxation"])
        T = self.period(dt)
        n_clefts = len(self.clefts)
        offsets = np.cumsum([P_CLEFTS + n_clefts] + [m.size for m in self._maps])[:-1]
        head = PARAMS_HEADER.pack(law=CONTACT_LAWS[self.contact], damping=damping, mu=mu, shear=shear, mass=mass,
                                  inv_T=1.0 / T, rho=rho, decay=sls_decay(T, tau), radius=radius,
                                  height_map=offsets[0], stiffness_map=offsets[1], n_clefts=n_clefts)
        return np.concatenate([head, offsets[2:]] + self._maps)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)``, m: the rectangle both maps (surface and stiffness) cover.

        Outside it the maps only repeat their edge values, so every request outside it is refused
        (:meth:`check_inside`); a compiled run whose probe drifts past an edge keeps the edge's values.
        """
        sx0, sx1, sy0, sy1 = self.surface.bounds
        kx0, kx1, ky0, ky1 = self.stiffness.bounds
        return float(max(sx0, kx0)), float(min(sx1, kx1)), float(max(sy0, ky0)), float(min(sy1, ky1))

    def contains(self, x, y, tol: float = 1e-12) -> np.ndarray:
        """True where (x, y) m lies inside :attr:`bounds` (vectorized)."""
        x0, x1, y0, y1 = self.bounds
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        return (x >= x0 - tol) & (x <= x1 + tol) & (y >= y0 - tol) & (y <= y1 + tol)

    def check_inside(self, x, y, what: str = "point") -> None:
        """ValueError naming the first point (m) outside :attr:`bounds`, and the bounds, if any is.

        :func:`palpate.blocks.checks.within_rectangle`: a point past an edge by at most
        ``RECTANGLE_TOLERANCE`` of the extent counts as on it.
        """
        checks.within_rectangle(what, x, y, self.bounds, what="the tissue's maps (Tissue.bounds)")

    def contact_stiffness(self, x, y) -> np.ndarray:
        """The top surface's stiffness tensor K (3x3, N/m) at (x, y) m, as the contact uses it.

        A scalar map gives ``k (n n^T + shear_ratio (I - n n^T))`` with n the surface normal there;
        a tensor map its tensor. Ground truth for scoring. ValueError naming the point and
        :attr:`bounds` when (x, y) lies outside them.
        """
        self.check_inside(x, y)
        n = np.asarray(self.surface.normal(x, y), dtype=np.float64).reshape(3)
        K = np.asarray(self.stiffness.tensor(x, y), dtype=np.float64).reshape(3, 3)
        if self.stiffness.is_tensor:
            return K
        r = float(self.params["shear_ratio"])
        nn = np.outer(n, n)
        return K[0, 0] * (nn + r * (np.eye(3) - nn))

    def __repr__(self) -> str:
        k_i, k_e, tau = (float(v) for v in self.params["relaxation"])
        relax = "none" if k_i == k_e else f"({k_i:g}, {k_e:g}, {tau:g})"
        return f"Tissue({self.contact}, {len(self.clefts)} cleft(s), relaxation={relax}, rate={self.rate})"
