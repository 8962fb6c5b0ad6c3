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

__all__ = [
    "kelvin_voigt", "hunt_crossley", "no_pull", "regularized_coulomb",
    "sls_arm_force", "sls_relax", "sls_decay", "KELVIN_VOIGT", "HUNT_CROSSLEY", "normal_law",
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
