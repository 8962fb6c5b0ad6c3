"""Hand-fused numba loops for W1 and W2: the speed yardstick.

Each workload (see :mod:`benchmarks.workloads`) is written as one ``@njit``
loop with every signal in a local scalar, no allocation per tick and no
indirection, i.e. as fast as a person would write it by hand while computing
exactly the workload's equations (IEEE arithmetic, no fastmath, so the results
agree with the references to rounding).  Deliberate hand optimizations, all
exact up to rounding:

* W1's moving average keeps a running sum over a 40-slot ring buffer
  (O(1) per tick) and multiplies by 1/40; the PID multiplies by the
  precomputed ``1/(1 + Nf T)``; ``C = [1, 0]`` is used as ``y = x0``.
* W1-generic keeps the DF2T delays ``z0, z1`` and the plant state in locals,
  with the moving average as in W1.
* W2 evaluates each block exactly as written, ``y = z + alpha (u - z)``.

Parameters are computed once at import (scipy's ZOH discretization) and
passed to the kernels as one float64 array, so a call times only the loop.

Public API:

* ``w1_hand_fused(n_ticks) -> y`` (plant position, shape ``(n_ticks,)``)
* ``w1_generic_hand_fused(n_ticks) -> y`` (W1-generic's plant position)
* ``w2_hand_fused(n_blocks, n_ticks) -> y`` (last block's output, ``(n_ticks,)``)
* ``w1_reference(n_ticks)``, ``w2_reference(n_blocks, n_ticks)``: plain
  Python / numpy / scipy references written for clarity, not speed.
* ``warmup()`` compiles (or loads from the disk cache) both kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.signal import lfilter

from benchmarks import workloads as W

__all__ = ["w1_hand_fused", "w1_generic_hand_fused", "w2_hand_fused", "w1_reference", "w2_reference",
           "w1_params", "w1_kernel", "w2_kernel", "warmup"]


# --------------------------------------------------------------------------- W1
def w1_params() -> np.ndarray:
    """Parameter vector of :func:`w1_kernel` (see the kernel for the layout)."""
    Ad, Bd, C, _ = W.plant_discrete()
    assert C[0, 0] == 1.0 and C[0, 1] == 0.0
    T = W.DT
    return np.array([
        Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1], Bd[0, 0], Bd[1, 0],   # 0-5
        W.OMEGA_REF, T,                                               # 6-7
        1.0 / W.MA_TAPS,                                              # 8
        W.KP, W.KI * T, W.KD * W.NF, 1.0 / (1.0 + W.NF * T),          # 9-12
        W.UMIN, W.UMAX,                                               # 13-14
    ])


_W1_P = w1_params()


@njit(cache=True, nogil=True)
def w1_kernel(n_ticks, p, n_taps):
    """W1 as one fused loop; returns the plant position y[0 .. n_ticks-1]."""
    a00 = p[0]; a01 = p[1]; a10 = p[2]; a11 = p[3]; b0 = p[4]; b1 = p[5]
    omega = p[6]; dt = p[7]; inv_n = p[8]
    kp = p[9]; kit = p[10]; kdnf = p[11]; dscale = p[12]
    umin = p[13]; umax = p[14]
    out = np.empty(n_ticks)
    buf = np.zeros(n_taps)
    j = 0
    s = 0.0                       # running sum of the last n_taps measurements
    x0 = 0.0; x1 = 0.0            # plant state
    integ = 0.0; e_prev = 0.0; d_prev = 0.0
    for k in range(n_ticks):
        r = np.sin(omega * (k * dt))
        y = x0
        out[k] = y
        s += y - buf[j]
        buf[j] = y
        j += 1
        if j == n_taps:
            j = 0
        e = r - s * inv_n
        d = (d_prev + kdnf * (e - e_prev)) * dscale
        u = kp * e + integ + d
        if u < umin:
            u = umin
        elif u > umax:
            u = umax
        integ += kit * e
        e_prev = e
        d_prev = d
        x0n = a00 * x0 + a01 * x1 + b0 * u
        x1 = a10 * x0 + a11 * x1 + b1 * u
        x0 = x0n
    return out


def w1_hand_fused(n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W1 plant position trajectory, shape ``(n_ticks,)`` (hand-fused numba)."""
    return w1_kernel(n_ticks, _W1_P, W.MA_TAPS)


# --------------------------------------------------------------------------- W1-generic
def w1_generic_params() -> np.ndarray:
    """Parameter vector of :func:`w1_generic_kernel` (see the kernel for the layout)."""
    Ad, Bd, C, D = W.plant_discrete()
    assert C[0, 0] == 1.0 and C[0, 1] == 0.0 and D[0, 0] == 0.0
    b, a = W.pid_transfer_function()
    return np.array([
        Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1], Bd[0, 0], Bd[1, 0],   # 0-5
        W.OMEGA_REF, W.DT,                                            # 6-7
        1.0 / W.MA_TAPS,                                              # 8
        b[0], b[1], b[2], a[1], a[2],                                 # 9-13
    ])


_W1G_P = w1_generic_params()


@njit(cache=True, nogil=True)
def w1_generic_kernel(n_ticks, p, n_taps):
    """W1-generic as one fused loop (DF2T PID, 2-state plant); returns y[0 .. n_ticks-1]."""
    a00 = p[0]; a01 = p[1]; a10 = p[2]; a11 = p[3]; b0 = p[4]; b1 = p[5]
    omega = p[6]; dt = p[7]; inv_n = p[8]
    n0 = p[9]; n1 = p[10]; n2 = p[11]; d1 = p[12]; d2 = p[13]
    out = np.empty(n_ticks)
    buf = np.zeros(n_taps)
    j = 0
    s = 0.0
    x0 = 0.0; x1 = 0.0
    z0 = 0.0; z1 = 0.0
    for k in range(n_ticks):
        r = np.sin(omega * (k * dt))
        y = x0
        out[k] = y
        s += y - buf[j]
        buf[j] = y
        j += 1
        if j == n_taps:
            j = 0
        e = r - s * inv_n
        u = n0 * e + z0
        z0 = z1 + n1 * e - d1 * u
        z1 = n2 * e - d2 * u
        x0n = a00 * x0 + a01 * x1 + b0 * u
        x1 = a10 * x0 + a11 * x1 + b1 * u
        x0 = x0n
    return out


def w1_generic_hand_fused(n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W1-generic plant position trajectory, shape ``(n_ticks,)`` (hand-fused numba)."""
    return w1_generic_kernel(n_ticks, _W1G_P, W.MA_TAPS)


# --------------------------------------------------------------------------- W2
@njit(cache=True, nogil=True)
def w2_kernel(n_blocks, n_ticks, alpha, omega, dt):
    """W2 as one fused loop; returns the last block's output per tick."""
    out = np.empty(n_ticks)
    z = np.zeros(n_blocks)
    for k in range(n_ticks):
        u = np.sin(omega * (k * dt))
        for i in range(n_blocks):
            zi = z[i]
            u = zi + alpha * (u - zi)
            z[i] = u
        out[k] = u
    return out


_W2_OMEGA = W.OMEGA_REF


def w2_hand_fused(n_blocks: int, n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W2 last-block output trajectory, shape ``(n_ticks,)`` (hand-fused numba)."""
    return w2_kernel(n_blocks, n_ticks, W.ALPHA, _W2_OMEGA, W.DT)


def warmup() -> None:
    """Compile (or load from cache) both kernels so timings exclude compilation."""
    w1_hand_fused(10)
    w1_generic_hand_fused(10)
    w2_hand_fused(2, 10)


# --------------------------------------------------------------------------- references
def w1_reference(n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W1 in plain Python/numpy, line by line from the workload's equations.

    Uses scipy's ZOH discretization, an explicit 40-sample history summed
    directly each tick, and the PID recurrences exactly as written (division
    by ``1 + Nf T``, clipping to ``[UMIN, UMAX]``).
    """
    Ad, Bd, C, D = W.plant_discrete()
    T = W.DT
    x = np.zeros(2)
    hist = [0.0] * W.MA_TAPS            # y[k], y[k-1], ..., y[k-39]
    integ, e_prev, d_prev = 0.0, 0.0, 0.0
    ys = np.empty(n_ticks)
    for k in range(n_ticks):
        r = np.sin(2.0 * np.pi * W.F_REF * (k * T))
        y = float(C[0] @ x)
        ys[k] = y
        hist = [y] + hist[:-1]
        ma = sum(hist) / W.MA_TAPS
        e = r - ma
        d = (d_prev + W.KD * W.NF * (e - e_prev)) / (1.0 + W.NF * T)
        v = W.KP * e + integ + d
        u = min(max(v, W.UMIN), W.UMAX)
        integ = integ + W.KI * T * e
        e_prev, d_prev = e, d
        x = Ad @ x + Bd[:, 0] * u
    return ys


def w1_reference_closed_loop(n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W1 from the 44-state closed-loop matrix of :func:`workloads.w1_closed_loop`."""
    Acl, Bcl, Ccl = W.w1_closed_loop()
    r = W.reference(n_ticks)
    z = np.zeros(len(Bcl))
    ys = np.empty(n_ticks)
    for k in range(n_ticks):
        ys[k] = Ccl @ z
        z = Acl @ z + Bcl * r[k]
    return ys


def w2_reference(n_blocks: int, n_ticks: int = W.N_TICKS) -> np.ndarray:
    """W2 by a chain of ``scipy.signal.lfilter`` calls.

    Each block is ``y[k] = (1 - alpha) y[k-1] + alpha u[k]`` with ``y[-1] = 0``,
    i.e. ``lfilter([alpha], [1, alpha - 1], u)``.
    """
    y = W.reference(n_ticks)
    for _ in range(n_blocks):
        y = lfilter([W.ALPHA], [1.0, W.ALPHA - 1.0], y)
    return y
