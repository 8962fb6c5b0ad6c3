"""The benchmark workloads W1 and W2, defined exactly.

Every implementation in ``benchmarks/`` (the hand-fused numba loops, the plain
reference, the peers bdsim / PathSim / python-control, and palpate's own
diagrams) computes exactly the equations below, so that their trajectories can
be compared sample for sample.  Time is an integer tick ``k = 0, 1, ...``;
seconds are ``t = k * DT``.  Within one tick every signal is computed from the
state *before* the tick (outputs first), then every state is updated
(synchronous two-phase tick).

W1: PID position loop on a mass-spring-damper (1 kHz, 10,000 ticks)
---------------------------------------------------------------------
Plant (continuous): ``m q'' + b q' + k q = f``, ``m = 0.5 kg``, ``b = 2 N s/m``,
``k = 100 N/m``, state ``x = [q, q']``, input force ``f``, output position
(``C = [1, 0]``, ``D = 0``), discretized at ``DT`` by zero-order hold
(``scipy.signal.cont2discrete(..., method="zoh")``) into ``(Ad, Bd)``.

At tick k::

    r[k]  = sin(2 pi F_REF (k DT))                      reference, F_REF = 1 Hz
    y[k]  = C x[k]                                      measured position
    ma[k] = (y[k] + y[k-1] + ... + y[k-39]) / 40        40-tap moving average,
                                                        y[j] = 0 for j < 0
    e[k]  = r[k] - ma[k]
    d[k]  = (d[k-1] + Kd Nf (e[k] - e[k-1])) / (1 + Nf T)     T = DT
    v[k]  = Kp e[k] + i[k] + d[k]
    u[k]  = clip(v[k], UMIN, UMAX)                      UMIN = -inf, UMAX = +inf
    i[k+1] = i[k] + Ki T e[k]                           (anti-windup inactive)
    x[k+1] = Ad x[k] + Bd u[k]

with ``x[0] = 0``, ``e[-1] = 0``, ``d[-1] = 0``, ``i[0] = 0``.  The recorded
trajectory is the plant position ``y[k]``, ``k = 0 .. n_ticks-1``.

The PID gains (``KP, KI, KD, NF``) were chosen so that the closed loop,
including the 39-sample moving-average delay line, is stable (all eigenvalues
of :func:`w1_closed_loop` inside the unit circle, spectral radius about 0.992)
and tracks the 1 Hz sine to about 1 % of its amplitude in position after the
first second.  (The moving average lags ~20 ms, so ``e = r - ma`` itself stays
near 0.11; the controller makes the *filtered* measurement follow ``r``.)

Linear-system forms used by the peers (all exact, no approximation):

* PID as a 2-state discrete state space with states ``[i, w]`` where
  ``w[k] = a d[k-1] - g e[k-1]``, ``a = 1/(1 + Nf T)``, ``g = Kd Nf a``:
  ``d[k] = w[k] + g e[k]``, ``u[k] = i[k] + w[k] + (Kp + g) e[k]``,
  ``i[k+1] = i[k] + Ki T e[k]``, ``w[k+1] = a w[k] + g (a - 1) e[k]``
  (see :func:`pid_ss`).
* Moving average as a 39-state delay line (see :func:`moving_average_ss`).

W1-generic: W1 built from the generic LTI blocks (1 kHz, 10,000 ticks)
-----------------------------------------------------------------------
The same loop, gains and plant as W1, with the PID as a transfer function
second order in ``z^-1`` (:func:`pid_transfer_function`) and the plant as a
two-state discrete state space of any ``(Ad, Bd, C, D)`` (here W1's ZOH
mass-spring-damper). At tick k::

    r[k]  = sin(2 pi F_REF (k DT))
    y[k]  = C x[k] + D u[k]                    (D = 0: no feedthrough)
    ma[k] = (y[k] + ... + y[k-39]) / 40        as in W1
    e[k]  = r[k] - ma[k]
    u[k]  = b0 e[k] + z0[k]                    direct form II transposed (lfilter's)
    z0[k+1] = z1[k] + b1 e[k] - a1 u[k]
    z1[k+1] =         b2 e[k] - a2 u[k]
    x[k+1] = Ad x[k] + Bd u[k]

with ``x[0] = 0``, ``z[0] = 0`` and ``(b, a)`` of :func:`pid_transfer_function`.
The transfer function is exactly W1's PID, ``U(z)/E(z) = Kp + Ki T z^-1 / (1 - z^-1)
+ g (1 - z^-1) / (1 - a z^-1)`` (``a = 1/(1 + Nf T)``, ``g = Kd Nf a``; Eq. W1g-1),
so the trajectory is W1's up to rounding. The recorded trajectory is ``y[k]``.

W2: chain of first-order low-pass blocks (1 kHz, 10,000 ticks)
---------------------------------------------------------------
``s[k] = sin(2 pi F_REF (k DT))`` feeds a chain of ``N`` blocks, block i::

    y_i[k] = z_i + ALPHA (u_i[k] - z_i);   z_i <- y_i[k];   z_i[0] = 0
    u_0 = s,  u_i = y_{i-1}
    ALPHA = 1 - exp(-2 pi FC DT),  FC = 50 Hz

``N`` in ``W2_BLOCKS = (10, 100, 1000)``.  The recorded trajectory is the last
block's output ``y_{N-1}[k]``.  As a state space per block:
``A = 1 - ALPHA, B = ALPHA, C = 1 - ALPHA, D = ALPHA`` (:func:`lowpass_ss`).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import cont2discrete

# --------------------------------------------------------------------------- common
DT = 1e-3                 # s, base tick (1 kHz)
N_TICKS = 10_000          # ticks per run (10 s)
F_REF = 1.0               # Hz, reference / source sine frequency
OMEGA_REF = 2.0 * np.pi * F_REF

# --------------------------------------------------------------------------- W1
MASS = 0.5                # kg
DAMPING = 2.0             # N s/m
STIFFNESS = 100.0         # N/m
MA_TAPS = 40              # moving-average length (zero initial history)

KP = 200.0                # N/m
KI = 5000.0               # N/(m s)
KD = 15.0                 # N s/m
NF = 200.0                # 1/s, derivative filter coefficient
UMIN = -np.inf            # N, output limits (inactive)
UMAX = np.inf

# --------------------------------------------------------------------------- W2
FC = 50.0                                   # Hz, low-pass corner
ALPHA = 1.0 - np.exp(-2.0 * np.pi * FC * DT)
W2_BLOCKS = (10, 100, 1000)


def reference(n_ticks: int) -> np.ndarray:
    """``r[k] = sin(2 pi F_REF k DT)``, k = 0 .. n_ticks-1 (also W2's source)."""
    return np.sin(OMEGA_REF * (np.arange(n_ticks) * DT))


def plant_continuous():
    """Continuous mass-spring-damper ``(A, B, C, D)``; state [position, velocity]."""
    A = np.array([[0.0, 1.0], [-STIFFNESS / MASS, -DAMPING / MASS]])
    B = np.array([[0.0], [1.0 / MASS]])
    C = np.array([[1.0, 0.0]])
    D = np.zeros((1, 1))
    return A, B, C, D


def plant_discrete():
    """ZOH discretization at DT: ``(Ad (2,2), Bd (2,1), C (1,2), D (1,1))``."""
    Ad, Bd, C, D, _ = cont2discrete(plant_continuous(), DT, method="zoh")
    return Ad, Bd, C, D


def pid_ss():
    """The W1 PID (no limits) as a 2-state discrete state space ``(A, B, C, D)``.

    States ``[i, w]``; input e; output u.  Exact rewrite of the recurrences in the
    module docstring (``w[k] = d[k-1]/(1+Nf T) - g e[k-1]``).
    """
    T = DT
    a = 1.0 / (1.0 + NF * T)
    g = KD * NF * a
    A = np.array([[1.0, 0.0], [0.0, a]])
    B = np.array([[KI * T], [g * (a - 1.0)]])
    C = np.array([[1.0, 1.0]])
    D = np.array([[KP + g]])
    return A, B, C, D


def moving_average_ss(n_taps: int = MA_TAPS):
    """``n_taps``-tap moving average as a discrete state space ``(A, B, C, D)``.

    States are the previous ``n_taps-1`` inputs, newest first (shift register).
    """
    n = n_taps - 1
    A = np.zeros((n, n))
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = np.full((1, n), 1.0 / n_taps)
    D = np.array([[1.0 / n_taps]])
    return A, B, C, D


def pid_transfer_function():
    """W1's PID (no limits) as ``(num, den)`` in powers of ``z^-1``, ``den[0] = 1`` (Eq. W1g-1).

    Over the common denominator ``(1 - z^-1)(1 - a z^-1) = 1 - (1 + a) z^-1 + a z^-2``::

        num = [Kp + g,  Ki T - (1 + a) Kp - 2 g,  a Kp - a Ki T + g]

    ``a = 1/(1 + Nf T)`` (dimensionless), ``g = Kd Nf a`` [N s/m / s]; ``u`` in N for ``e`` in m.
    """
    T = DT
    a = 1.0 / (1.0 + NF * T)
    g = KD * NF * a
    kit = KI * T
    num = np.array([KP + g, kit - (1.0 + a) * KP - 2.0 * g, a * KP - a * kit + g])
    den = np.array([1.0, -(1.0 + a), a])
    return num, den


def lowpass_ss():
    """One W2 low-pass block as a 1-state discrete state space ``(A, B, C, D)``."""
    return (np.array([[1.0 - ALPHA]]), np.array([[ALPHA]]),
            np.array([[1.0 - ALPHA]]), np.array([[ALPHA]]))


def w1_closed_loop():
    """Closed-loop W1 as ``z[k+1] = Acl z[k] + Bcl r[k]``, ``y[k] = Ccl z[k]``.

    ``z = [x (2), y[k-1..k-39] (39), i, e[k-1], d[k-1]]`` (44 states), built
    directly from the recurrences in the module docstring (not from
    :func:`pid_ss`), so it doubles as an independent check of that rewrite.
    Returns ``(Acl, Bcl, Ccl)``.
    """
    Ad, Bd, C, _ = plant_discrete()
    nh = MA_TAPS - 1
    n = 2 + nh + 3
    ih, ii, ie, idd = 2, 2 + nh, 3 + nh, 4 + nh
    I = np.eye(n + 1)                 # rows select z entries; column n is r
    y = np.zeros(n + 1)
    y[:2] = C[0]
    ma = y.copy()
    ma[ih:ih + nh] += 1.0
    ma /= MA_TAPS
    e = I[n] - ma
    d = (I[idd] + KD * NF * (e - I[ie])) / (1.0 + NF * DT)
    u = KP * e + I[ii] + d
    M = np.zeros((n, n + 1))
    M[:2] = Ad @ I[:2] + Bd @ u[None, :]
    M[ih] = y
    for j in range(1, nh):
        M[ih + j] = I[ih + j - 1]
    M[ii] = I[ii] + KI * DT * e
    M[ie] = e
    M[idd] = d
    Ccl = np.zeros(n)
    Ccl[:2] = C[0]
    return M[:, :n], M[:, n].copy(), Ccl


def w1_spectral_radius() -> float:
    """Largest eigenvalue magnitude of the W1 closed loop (< 1: stable)."""
    Acl, _, _ = w1_closed_loop()
    return float(np.max(np.abs(np.linalg.eigvals(Acl))))
