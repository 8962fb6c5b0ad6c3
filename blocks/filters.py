"""Filters and delays: unit delay, first-order low-pass, moving average."""

from __future__ import annotations

import numpy as np
from numba import njit

from .base import Block, StateSpaceLTI, as_float_array

__all__ = ["UnitDelay", "FirstOrderLowPass", "MovingAverage"]


@njit(cache=True)
def _state_output(k, x, u, p, y):
    for i in range(y.size):
        y[i] = x[i]


@njit(cache=True)
def _store_input_update(k, x, u, p):
    for i in range(x.size):
        x[i] = u[i]


class UnitDelay(Block):
    """``y[k] = u[k-1]``, ``y[0] = initial``; no direct feedthrough, so it breaks loops.

    ``width`` (or the size of a vector ``initial``) fixes the width; otherwise inherited.
    """

    output = staticmethod(_state_output)
    update = staticmethod(_store_input_update)

    def __init__(self, initial=0.0, width: int | None = None, **kw):
        super().__init__(**kw)
        init = np.atleast_1d(as_float_array("UnitDelay initial", initial)).ravel()
        if width is None and init.size > 1:
            width = init.size
        if width is not None and init.size not in (1, width):
            raise ValueError(f"UnitDelay initial has {init.size} entries; expected 1 or width={width}")
        self._initial = init
        self.declare_input("u", width)
        self.declare_output("y", width)
        self.declare_state("x", np.broadcast_to(init, width or 1).copy())
        self.declare_feedthrough()

    def configure(self, dt):
        self.declare_state("x", np.broadcast_to(self._initial, self.output_width("y")).copy())

    def lti(self):
        n = self.output_width("y")
        return StateSpaceLTI(np.zeros((n, n)), np.eye(n), np.eye(n), np.zeros((n, n)), self.rate)


@njit(cache=True)
def _lowpass_output(k, x, u, p, y):
    a = p[0]
    for i in range(y.size):
        y[i] = x[i] + a * (u[i] - x[i])


@njit(cache=True)
def _lowpass_update(k, x, u, p):
    a = p[0]
    for i in range(x.size):
        x[i] = x[i] + a * (u[i] - x[i])


class FirstOrderLowPass(Block):
    """Discrete first-order low-pass: ``y[k] = y[k-1] + alpha (u[k] - y[k-1])``, ``y[-1] = initial``.

    ``alpha = 1 - exp(-2 pi cutoff T)`` with T the block's period (the exact
    pole of a continuous first-order lag of that cutoff, in Hz). Any width.
    """

    output = staticmethod(_lowpass_output)
    update = staticmethod(_lowpass_update)

    def __init__(self, cutoff: float, initial=0.0, **kw):
        super().__init__(**kw)
        if not np.isfinite(cutoff) or cutoff <= 0:
            raise ValueError(f"FirstOrderLowPass cutoff must be a positive frequency in Hz, got {cutoff!r}")
        self._initial = np.atleast_1d(as_float_array("FirstOrderLowPass initial", initial)).ravel()
        self.declare_param("cutoff", cutoff)
        self.declare_input("u")
        self.declare_output("y")

    def configure(self, dt):
        w = self.output_width("y")
        if self._initial.size not in (1, w):
            raise ValueError(f"FirstOrderLowPass initial has {self._initial.size} entries; expected 1 or {w}")
        self.declare_state("x", np.broadcast_to(self._initial, w).copy())

    def pack_params(self, values, dt):
        return np.array([1.0 - np.exp(-2.0 * np.pi * float(values["cutoff"]) * dt * self.rate)])

    def alpha(self, dt: float) -> float:
        return float(self.pack_params(self.params, dt)[0])


@njit(cache=True)
def _moving_average_output(k, x, u, p, y):
    n = int(p[0])
    w = y.size
    pos = int(x[n * w + w])
    for i in range(w):
        y[i] = (x[n * w + i] - x[pos * w + i] + u[i]) / n


@njit(cache=True)
def _moving_average_update(k, x, u, p):
    n = int(p[0])
    w = u.size
    pos = int(x[n * w + w])
    for i in range(w):
        x[n * w + i] += u[i] - x[pos * w + i]
        x[pos * w + i] = u[i]
    pos += 1
    if pos == n:
        pos = 0
        for i in range(w):
            acc = 0.0
            for j in range(n):
                acc += x[j * w + i]
            x[n * w + i] = acc
    x[n * w + w] = pos


class MovingAverage(Block):
    """Mean of the last ``n`` inputs, ``y[k] = (u[k] + ... + u[k-n+1]) / n``, zero initial history.

    Equals ``numpy.convolve(u, ones(n) / n)[:len(u)]`` per channel. O(1) work per
    tick for any ``n`` (a running sum, recomputed exactly every ``n`` ticks so
    rounding never accumulates). Any width. State: the ring of the last ``n``
    inputs, the running sum, the ring position.
    """

    output = staticmethod(_moving_average_output)
    update = staticmethod(_moving_average_update)

    def __init__(self, n: int, **kw):
        super().__init__(**kw)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"MovingAverage n must be a positive integer number of taps, got {n!r}")
        self.n = int(n)
        self.declare_param("n", float(n))
        self.declare_input("u")
        self.declare_output("y")

    def configure(self, dt):
        w = self.output_width("y")
        self.declare_state("history", np.zeros(self.n * w + w + 1))

    def set_n_error(self):
        return ValueError("MovingAverage n changes the state size; make a new block instead")

    def pack_params(self, values, dt):
        if int(values["n"]) != self.n:
            raise self.set_n_error()
        return np.array([float(self.n)])

    def lti(self):
        w, n = self.output_width("y"), self.n
        m = (n - 1) * w
        A = np.zeros((m, m))
        if n > 2:
            A[w:, :-w] = np.eye(m - w)
        B = np.zeros((m, w))
        if n > 1:
            B[:w] = np.eye(w)
        C = np.hstack([np.eye(w)] * (n - 1)) / n if n > 1 else np.zeros((w, 0))
        D = np.eye(w) / n
        return StateSpaceLTI(A, B, C, D, self.rate)
