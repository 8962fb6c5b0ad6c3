"""Contact laws as small numba functions (SI units: m, m/s, N, N/m, s).

Every function here is scalar, allocation-free and ``@njit(cache=True)``, so a
block kernel can call it per tick. Notation: ``d`` penetration along the
surface normal (m, > 0 in contact), ``d_dot`` its rate (m/s, > 0 while
pressing in), ``k`` normal stiffness (N/m).

Normal laws return the *raw* normal force (N, positive pushes the probe out of
the tissue); the caller adds any other normal terms (inertia, relaxation) and
clamps the sum with :func:`no_pull`, because tissue pushes but never pulls:

- Kelvin-Voigt:     ``f = k d + c d_dot``            c in N s/m
- Hunt-Crossley:    ``f = k d + lam d d_dot``        lam in N s/m^2
  (Hunt & Crossley 1975 with exponent n = 1, so that ``k`` keeps the meaning
  "force per penetration" of a stiffness map: the damping grows with the
  penetration and the force is continuous, 0, at contact onset.)

Tangential law, Coulomb friction regularised viscously:

    f_t = -mu N v_t / max(|v_t|, v_eps)

``N >= 0`` the magnitude of the normal (non-frictional) contact force, ``v_t``
the sliding velocity (tangential to the surface). Above ``v_eps`` its magnitude
is ``mu N``, below it is linear in ``v_t`` (a viscous coefficient
``mu N / v_eps``, N s/m), so it never chatters around zero velocity. An
explicit integrator of a mass ``m`` at step ``T`` stays stable with it when
``mu N T / (m v_eps) < 2`` (keep it well below 1 for accuracy).

Standard linear solid (Zener) relaxation: an equilibrium spring ``k_e`` in
parallel with a Maxwell arm (spring ``k_1 = k_i - k_e`` in series with a
dashpot ``eta = k_1 tau``). With ``e`` the dashpot's displacement (m), the
arm's force is ``k_1 (d - e)`` and ``de/dt = (d - e) / tau``; integrated
exactly over a period ``T`` with ``d`` held (zero-order hold):

    e[k+1] = d[k] + (e[k] - d[k]) exp(-T / tau)

so a step of depth d0 at t = 0 gives exactly
``f(t) = (k_e + k_1 exp(-t / tau)) d0`` at every sample (0.22 N relaxing to
0.15 N with tau = 0.5 s for the paper's foam: k_i = 220, k_e = 150 N/m).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from palpate.blocks.layout import Fields

__all__ = [
    "kelvin_voigt", "hunt_crossley", "no_pull", "regularized_coulomb",
    "sls_arm_force", "sls_relax", "sls_decay", "KELVIN_VOIGT", "HUNT_CROSSLEY", "normal_law",
    "MINDLIN_SHEAR_RATIO", "probe_reach", "probe_reach_array", "ELEMENT", "ELEMENT_SIZE", "element_anchor",
    "element_release", "element_force",
]

KELVIN_VOIGT = 0
HUNT_CROSSLEY = 1


@njit(cache=True)
def kelvin_voigt(k, c, d, d_dot):
    """Raw Kelvin-Voigt normal force ``k d + c d_dot`` (N); c in N s/m."""
    return k * d + c * d_dot


@njit(cache=True)
def hunt_crossley(k, lam, d, d_dot):
    """Raw Hunt-Crossley normal force ``k d + lam d d_dot`` (N); lam in N s/m^2."""
    return k * d + lam * d * d_dot


@njit(cache=True)
def normal_law(law, k, damping, d, d_dot):
    """The raw normal force of law ``KELVIN_VOIGT`` (0) or ``HUNT_CROSSLEY`` (1)."""
    if law == HUNT_CROSSLEY:
        return hunt_crossley(k, damping, d, d_dot)
    return kelvin_voigt(k, damping, d, d_dot)


@njit(cache=True)
def no_pull(f):
    """``max(f, 0)``: tissue pushes the probe out, never pulls it in."""
    return f if f > 0.0 else 0.0


@njit(cache=True)
def regularized_coulomb(mu, normal, vx, vy, vz, v_eps):
    """Friction force (fx, fy, fz) N opposing the sliding velocity (vx, vy, vz) m/s.

    ``f = -mu normal v / max(|v|, v_eps)``; ``normal`` is the normal force
    magnitude (N, its absolute value is used); ``v_eps > 0`` (m/s).
    """
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    scale = -mu * abs(normal) / (speed if speed > v_eps else v_eps)
    return scale * vx, scale * vy, scale * vz


@njit(cache=True)
def sls_arm_force(k_arm, d, e):
    """Force (N) of the Maxwell arm of stiffness ``k_arm`` (N/m): ``k_arm (d - e)``."""
    return k_arm * (d - e)


@njit(cache=True)
def sls_relax(e, d, decay):
    """Exact ZOH step of the dashpot displacement: ``d + (e - d) decay``, ``decay = exp(-T/tau)``."""
    return d + (e - d) * decay


def sls_decay(period: float, tau: float) -> float:
    """``exp(-period / tau)`` (tau = inf gives 1: nothing relaxes)."""
    return float(np.exp(-float(period) / float(tau)))


# ----------------------------------------------------------------------------
# the probe's reach into a slot's walls, and the shear-to-normal ratio

MINDLIN_SHEAR_RATIO = 2.0 / 3.0
"""Tangential over normal contact stiffness of a rigid sphere on an elastic half-space,
``k_t / k_n = 2 (1 - nu) / (2 - nu)`` (Mindlin 1949; Johnson, *Contact Mechanics*, 1985,
Sec. 7.2), for an incompressible rubber-like material (nu = 0.5): 2/3."""


@njit(cache=True)
def probe_reach(depth, radius):
    """Half-width (m) of a sphere of ``radius`` (m) at the level of a surface its tip is ``depth`` (m) below.

    ``sqrt(depth (2 radius - depth))`` for ``0 < depth < radius``, ``radius`` for deeper tips
    (the sphere's widest section is then below the surface), 0 for ``depth <= 0``.
    """
    if depth <= 0.0:
        return 0.0
    if depth >= radius:
        return radius
    return math.sqrt(depth * (2.0 * radius - depth))


def probe_reach_array(depth, radius: float) -> np.ndarray:
    """:func:`probe_reach` on arrays (numpy)."""
    h = np.asarray(depth, dtype=np.float64)
    inner = np.sqrt(np.clip(h * (2.0 * radius - h), 0.0, None))
    return np.where(h <= 0.0, 0.0, np.where(h >= radius, radius, inner))


# ----------------------------------------------------------------------------
# one stick-slip contact: elastic (presliding) while |f_t| <= mu f_n, sliding at mu f_n beyond
#
# A contact element's state is 7 numbers [ax, ay, az, attached, ex, ey, ez]: the anchor a (m, world),
# the point of the undeformed surface that stuck to the probe; 1.0 once attached; the Maxwell arm's
# dashpot displacement e (m, world). The element functions below read a state at ``so`` and write
# its next value at ``xo`` (a scratch copy that the block's update commits).

ELEMENT = Fields("contact element", ("anchor", 3), ("attached", 1), ("arm", 3))
ELEMENT_SIZE = ELEMENT.size
E = ELEMENT.at


@njit(cache=True)
def element_anchor(x, so, attached_ok, px, py, pz, nx, ny, nz, delta):
    """The anchor (m): the stored one if attached (and ``attached_ok``), else the contact point ``p + delta n``."""
    if attached_ok and x[so + E.attached] > 0.5:
        return x[so + E.anchor], x[so + E.anchor + 1], x[so + E.anchor + 2]
    return px + delta * nx, py + delta * ny, pz + delta * nz


@njit(cache=True)
def element_release(x, so, xo, decay):
    """Next state of an element out of contact: detached, its arm relaxing towards 0."""
    x[xo + E.anchor] = 0.0
    x[xo + E.anchor + 1] = 0.0
    x[xo + E.anchor + 2] = 0.0
    x[xo + E.attached] = 0.0
    for i in range(3):
        x[xo + E.arm + i] = x[so + E.arm + i] * decay


@njit(cache=True)
def _tangent_basis(nx, ny, nz):
    if abs(nx) < 0.9:
        rx, ry, rz = 1.0, 0.0, 0.0
    else:
        rx, ry, rz = 0.0, 1.0, 0.0
    dot = rx * nx + ry * ny + rz * nz
    t1x = rx - dot * nx
    t1y = ry - dot * ny
    t1z = rz - dot * nz
    norm = math.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
    t1x /= norm
    t1y /= norm
    t1z /= norm
    return t1x, t1y, t1z, ny * t1z - nz * t1y, nz * t1x - nx * t1z, nx * t1y - ny * t1x


@njit(cache=True)
def _quad(K, ax, ay, az, bx, by, bz):
    """a^T K b for a row-major 3x3 K."""
    return (ax * (K[0, 0] * bx + K[0, 1] * by + K[0, 2] * bz)
            + ay * (K[1, 0] * bx + K[1, 1] * by + K[1, 2] * bz)
            + az * (K[2, 0] * bx + K[2, 1] * by + K[2, 2] * bz))


@njit(cache=True)
def _trial_row(K, i, dx, dy, dz, ex, ey, ez, vx, vy, vz, rho, c):
    """Row i of ``-(1 + rho) K d + rho K e - c K v``."""
    kd = K[i, 0] * dx + K[i, 1] * dy + K[i, 2] * dz
    ke = K[i, 0] * ex + K[i, 1] * ey + K[i, 2] * ez
    kv = K[i, 0] * vx + K[i, 1] * vy + K[i, 2] * vz
    return -(1.0 + rho) * kd + rho * ke - c * kv


@njit(cache=True)
def _slip_row(K, i, nx, ny, nz, ex, ey, ez, delta, rho):
    """Row i of ``(1 + rho) delta K n + rho K e``."""
    return ((1.0 + rho) * delta * (K[i, 0] * nx + K[i, 1] * ny + K[i, 2] * nz)
            + rho * (K[i, 0] * ex + K[i, 1] * ey + K[i, 2] * ez))


@njit(cache=True)
def element_force(x, so, xo, attached_ok, px, py, pz, vx, vy, vz, nx, ny, nz, delta, K, damping, mu, rho, decay,
                  extra_normal):
    """Force (N) of one stick-slip contact on the probe; writes the next state at ``xo``.

    The contact has unit normal n (out of the material, the direction it pushes the probe),
    penetration ``delta > 0`` (m), stiffness tensor K (3x3, N/m, symmetric), damping coefficient
    ``damping`` (N s/m, acting as ``(damping / n^T K n) K`` on the probe velocity), friction
    coefficient ``mu``, relaxation ratio ``rho`` and decay ``exp(-T / tau)``; ``extra_normal`` (N)
    is added along n (the apparent mass). With a the anchor (:func:`element_anchor`), the elastic
    displacement is ``d = -delta n + s``, ``s = P (p - a)``, ``P = I - n n^T``, and the trial force

        f = -K d - rho K (d - e) - C v + extra_normal n,     f_n = n . f,   f_t = P f.

    ``f_n <= 0`` (the tissue would pull): no force, the contact lets go (anchor reset to the
    contact point). ``|f_t| <= mu f_n``: it sticks, the force is f. Else it slides: the force is
    ``f_n n + mu f_n f_t / |f_t|`` and the anchor moves so that the elastic and arm forces alone
    give exactly that tangential force (return mapping: ``(1 + rho) K_tt s' = P((1 + rho) delta K n
    + rho K e) - f_t'`` solved in the tangent plane). The arm relaxes, ``e' = d' + (e - d') decay``
    with the displacement d' after the slip. Returns ``(fx, fy, fz, sliding)``: the force and 1.0
    when sliding (or letting go), else 0.0.
    """
    ax, ay, az = element_anchor(x, so, attached_ok, px, py, pz, nx, ny, nz, delta)
    ex = x[so + E.arm]
    ey = x[so + E.arm + 1]
    ez = x[so + E.arm + 2]
    # tangential displacement and the elastic displacement d
    sx = px - ax
    sy = py - ay
    sz = pz - az
    sn = sx * nx + sy * ny + sz * nz
    sx -= sn * nx
    sy -= sn * ny
    sz -= sn * nz
    dx = sx - delta * nx
    dy = sy - delta * ny
    dz = sz - delta * nz
    k_nn = _quad(K, nx, ny, nz, nx, ny, nz)
    c = damping / k_nn if k_nn > 0.0 else 0.0
    f0 = _trial_row(K, 0, dx, dy, dz, ex, ey, ez, vx, vy, vz, rho, c)
    f1 = _trial_row(K, 1, dx, dy, dz, ex, ey, ez, vx, vy, vz, rho, c)
    f2 = _trial_row(K, 2, dx, dy, dz, ex, ey, ez, vx, vy, vz, rho, c)
    if not k_nn > 0.0:
        vn = vx * nx + vy * ny + vz * nz
        f0 -= damping * vn * nx
        f1 -= damping * vn * ny
        f2 -= damping * vn * nz
    f0 += extra_normal * nx
    f1 += extra_normal * ny
    f2 += extra_normal * nz
    fn = f0 * nx + f1 * ny + f2 * nz
    if not fn > 0.0:
        # no pull: the contact carries nothing and lets go of its shear
        x[xo + E.anchor] = px + delta * nx
        x[xo + E.anchor + 1] = py + delta * ny
        x[xo + E.anchor + 2] = pz + delta * nz
        x[xo + E.attached] = 1.0
        x[xo + E.arm] = -delta * nx + (ex + delta * nx) * decay
        x[xo + E.arm + 1] = -delta * ny + (ey + delta * ny) * decay
        x[xo + E.arm + 2] = -delta * nz + (ez + delta * nz) * decay
        return 0.0, 0.0, 0.0, 1.0
    ftx = f0 - fn * nx
    fty = f1 - fn * ny
    ftz = f2 - fn * nz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    limit = mu * fn
    sliding = 0.0
    if ft > limit:
        sliding = 1.0
        scale = limit / ft
        ftx *= scale
        fty *= scale
        ftz *= scale
        # return mapping in the tangent plane
        t1x, t1y, t1z, t2x, t2y, t2z = _tangent_basis(nx, ny, nz)
        gx = _slip_row(K, 0, nx, ny, nz, ex, ey, ez, delta, rho) - ftx
        gy = _slip_row(K, 1, nx, ny, nz, ex, ey, ez, delta, rho) - fty
        gz = _slip_row(K, 2, nx, ny, nz, ex, ey, ez, delta, rho) - ftz
        r1 = t1x * gx + t1y * gy + t1z * gz
        r2 = t2x * gx + t2y * gy + t2z * gz
        m11 = (1.0 + rho) * _quad(K, t1x, t1y, t1z, t1x, t1y, t1z)
        m12 = (1.0 + rho) * _quad(K, t1x, t1y, t1z, t2x, t2y, t2z)
        m21 = (1.0 + rho) * _quad(K, t2x, t2y, t2z, t1x, t1y, t1z)
        m22 = (1.0 + rho) * _quad(K, t2x, t2y, t2z, t2x, t2y, t2z)
        det = m11 * m22 - m12 * m21
        scale_m = abs(m11) + abs(m22)
        if abs(det) > 1e-12 * scale_m * scale_m and scale_m > 0.0:
            alpha = (m22 * r1 - m12 * r2) / det
            beta = (m11 * r2 - m21 * r1) / det
        else:
            alpha = 0.0
            beta = 0.0
        sx = alpha * t1x + beta * t2x
        sy = alpha * t1y + beta * t2y
        sz = alpha * t1z + beta * t2z
        ax = px - sx + delta * nx
        ay = py - sy + delta * ny
        az = pz - sz + delta * nz
        dx = sx - delta * nx
        dy = sy - delta * ny
        dz = sz - delta * nz
    x[xo + E.anchor] = ax
    x[xo + E.anchor + 1] = ay
    x[xo + E.anchor + 2] = az
    x[xo + E.attached] = 1.0
    x[xo + E.arm] = dx + (ex - dx) * decay
    x[xo + E.arm + 1] = dy + (ey - dy) * decay
    x[xo + E.arm + 2] = dz + (ez - dz) * decay
    return fn * nx + ftx, fn * ny + fty, fn * nz + ftz, sliding
