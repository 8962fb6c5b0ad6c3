"""Filters and delays: unit delay, first-order low-pass, moving average, decimation.

All blocks here work element-wise on a vector signal of any width (inherited
from the driver unless fixed). "Tick" in a docstring means one sample of the
block, i.e. one base tick unless the block is given ``rate=`` or ``sample_time=``;
``T`` is the block's period in seconds (:meth:`Block.period`: the base period
times the rate the loop runs the block at, nesting and ``sample_time`` included).

``lti()`` of a block returns ``(A, B, C, D, dt)`` with ``dt`` the block's
period in seconds, known once the block has been compiled in a diagram (or
passed as ``lti(dt=base_period)``); before that, a discrete block reports
``dt=True`` (python-control's "discrete, period unspecified").
"""

from __future__ import annotations

import numbers

import numpy as np
from numba import njit

from .base import Block, StateSpaceLTI, as_float_array

__all__ = ["UnitDelay", "FirstOrderLowPass", "MovingAverage", "Decimate"]


# -- period helpers (shared with blocks.lti and blocks.control) ---------------------


def block_period(block: Block, dt: float | None = None) -> float:
    """The block's own period in seconds: :meth:`Block.period` (kept for callers of this helper)."""
    return block.period(dt)


def lti_period(block: Block, dt: float | None = None):
    """``dt`` for ``lti()``: :meth:`Block.period` in seconds, or True while it is unknown.

    ``dt`` is the diagram's base period; by default the one of the block's last compile.
    """
    try:
        return block.period(dt)
    except ValueError:
        return True


def require_period(block: Block, dt: float | None = None) -> float:
    """:meth:`Block.period`, or a ValueError saying how to make it known."""
    try:
        return block.period(dt)
    except ValueError:
        raise ValueError(
            f"{type(block).__name__}: the sample period is not known; compile the diagram first "
            "or pass dt=<base period>"
        ) from None


def _known_width(block: Block, port: str = "y") -> int:
    ports = block.outputs if port in block.outputs else block.inputs
    w = ports[port].width
    if w is None:
        raise ValueError(
            f"{type(block).__name__}.lti(): the width of {port!r} is inherited and not known yet; "
            "compile the diagram first or give width="
        )
    return w


# -- unit delay -------------------------------------------------------------------------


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

    Ports: input ``u``, output ``y`` (same width). ``width`` (or the size of a
    vector ``initial``) fixes the width; otherwise inherited. At ``rate=r`` the
    delay is one block period (``r`` base ticks). State ``x`` = the stored input.
    """

    output = staticmethod(_state_output)
    passes_units = True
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
        self.declare_no_feedthrough()

    def configure(self, dt):
        w = self.output_width("y")
        if self._initial.size not in (1, w):
            raise ValueError(f"UnitDelay initial has {self._initial.size} entries; expected 1 or width={w}")
        self.declare_state("x", np.broadcast_to(self._initial, w).copy())

    def lti(self, dt: float | None = None):
        """``x[k+1] = u[k]``, ``y[k] = x[k]``: ``(0, I, I, 0, T)``."""
        n = _known_width(self)
        return StateSpaceLTI(np.zeros((n, n)), np.eye(n), np.eye(n), np.zeros((n, n)), lti_period(self, dt))


# -- first-order low-pass ------------------------------------------------------------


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

    ``alpha = 1 - exp(-2 pi cutoff T)`` with T the block's period in seconds
    (the exact pole of a continuous first-order lag of that cutoff, in Hz).
    Ports: input ``u``, output ``y``, any width (inherited). Parameter ``cutoff``
    [Hz]. State ``x`` = ``y[k-1]``. Transfer function ``alpha z / (z - (1 - alpha))``.
    """

    output = staticmethod(_lowpass_output)
    passes_units = True
    update = staticmethod(_lowpass_update)

    def __init__(self, cutoff: float, initial=0.0, **kw):
        super().__init__(**kw)
        if not isinstance(cutoff, numbers.Real) or not np.isfinite(cutoff) or cutoff <= 0:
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
        cutoff = float(values["cutoff"])
        if not np.isfinite(cutoff) or cutoff <= 0:
            raise ValueError(f"FirstOrderLowPass cutoff must be a positive frequency in Hz, got {cutoff!r}")
        return np.array([1.0 - np.exp(-2.0 * np.pi * cutoff * self.period(dt))])

    def alpha(self, dt: float) -> float:
        """The smoothing factor for a diagram of base period ``dt``."""
        return float(self.pack_params(self.params, dt)[0])

    def lti(self, dt: float | None = None):
        """Per channel ``x[k+1] = (1-alpha) x + alpha u``, ``y = (1-alpha) x + alpha u``."""
        T = require_period(self, dt)
        w = _known_width(self)
        a = 1.0 - np.exp(-2.0 * np.pi * float(self.params["cutoff"]) * T)
        eye = np.eye(w)
        return StateSpaceLTI((1 - a) * eye, a * eye, (1 - a) * eye, a * eye, T)


# -- moving average ----------------------------------------------------------------------
# p = [n, 1 / n]; x = [ring (n w), running sum (w), ring position].


@njit(cache=True)
def _moving_average_output(k, x, u, p, y):
    n = int(p[0])
    w = y.size
    pos = int(x[n * w + w])
    for i in range(w):
        y[i] = (x[n * w + i] - x[pos * w + i] + u[i]) * p[1]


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
    rounding never accumulates: amortized O(1)). Ports: input ``u``, output
    ``y``, any width (inherited). Parameter ``n`` (fixed once built). State
    ``history``: the ring of the last ``n`` inputs, the running sum, the ring position.

    ``lti()`` is a delay-line realization (states ``u[k-1] .. u[k-n+1]``), not the ring.
    """

    output = staticmethod(_moving_average_output)
    passes_units = True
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

    def pack_params(self, values, dt):
        if int(values["n"]) != self.n:
            raise ValueError(f"MovingAverage n cannot change from {self.n} to {values['n']}: it sizes the "
                             "state; make a new block instead")
        return np.array([float(self.n), 1.0 / self.n])

    def lti(self, dt: float | None = None):
        w, n = _known_width(self), self.n
        m = (n - 1) * w
        A = np.zeros((m, m))
        if n > 2:
            A[w:, :-w] = np.eye(m - w)
        B = np.zeros((m, w))
        if n > 1:
            B[:w] = np.eye(w)
        C = np.hstack([np.eye(w)] * (n - 1)) / n if n > 1 else np.zeros((w, 0))
        D = np.eye(w) / n
        return StateSpaceLTI(A, B, C, D, lti_period(self, dt))


# -- decimation ------------------------------------------------------------------------


@njit(cache=True)
def _decimate_output(k, x, u, p, y):
    w = y.size
    if x[0] == 0.0:
        if p[1] != 0.0:
            for i in range(w):
                y[i] = u[i]
        else:
            f = p[0]
            for i in range(w):
                y[i] = (x[1 + i] + u[i]) / f
    else:
        for i in range(w):
            y[i] = x[1 + w + i]


@njit(cache=True)
def _decimate_update(k, x, u, p):
    w = u.size
    f = p[0]
    if x[0] == 0.0:
        if p[1] != 0.0:
            for i in range(w):
                x[1 + w + i] = u[i]
        else:
            for i in range(w):
                x[1 + w + i] = (x[1 + i] + u[i]) / f
        for i in range(w):
            x[1 + i] = 0.0
    else:
        for i in range(w):
            x[1 + i] += u[i]
    c = x[0] + 1.0
    if c >= f:
        c = 0.0
    x[0] = c


class Decimate(Block):
    """Downsample by ``factor``: average (or sample) over a window, then hold.

    The block reads its input every tick ``j = 0, 1, 2, ...`` (every base tick by
    default, so ``j = k``). At the *emission* ticks, ``(j - offset) % factor == 0``,
    the output becomes

    * ``mode="average"``: the mean of the last ``factor`` inputs, the current one
      included, ``y[j] = (u[j] + u[j-1] + ... + u[j-factor+1]) / factor`` with
      ``u[j] = 0`` for ``j < 0`` (so an emission before ``factor`` inputs have been
      read averages zeros in, like :class:`MovingAverage`);
    * ``mode="sample"``: the current input, ``y[j] = u[j]``;

    and it holds that value until the next emission (``initial`` before the first
    one, when ``offset > 0``). So ``y[offset + m factor]`` equals
    ``u.reshape(-1, factor).mean(axis=1)[m]`` for ``offset = factor - 1``, and
    ``u[offset::factor]`` in sample mode. A block downstream at ``rate=factor``
    (with its offset equal to this ``offset``) sees exactly the decimated sequence.

    Ports: input ``u``, output ``y`` (direct feedthrough), any width (inherited
    unless ``width`` or a vector ``initial`` fixes it). Parameter ``factor``
    (fixed once built). ``offset`` here is the emission phase in the block's own
    ticks, ``0 <= offset < factor``; the block itself always starts at tick 0 of
    its rate. O(1) work per tick: the state is the phase counter, the sum of the
    inputs since the last emission, and the held output. Not LTI (it is
    periodically time-varying), so ``lti()`` is None.
    """

    output = staticmethod(_decimate_output)
    passes_units = True
    update = staticmethod(_decimate_update)

    MODES = ("average", "sample")

    def __init__(self, factor: int, mode: str = "average", offset: int = 0, initial=0.0,
                 width: int | None = None, **kw):
        if isinstance(factor, bool) or not isinstance(factor, numbers.Integral) or factor < 1:
            raise ValueError(f"Decimate factor must be an integer >= 1, got {factor!r}")
        if mode not in self.MODES:
            raise ValueError(f"Decimate mode must be one of {self.MODES}, got {mode!r}")
        if isinstance(offset, bool) or not isinstance(offset, numbers.Integral) or not 0 <= offset < factor:
            raise ValueError(f"Decimate offset must be an integer in [0, factor={factor}), got {offset!r}")
        super().__init__(**kw)
        self.factor = int(factor)
        self.mode = mode
        self.phase = int(offset)
        init = np.atleast_1d(as_float_array("Decimate initial", initial)).ravel()
        if width is None and init.size > 1:
            width = init.size
        if width is not None and init.size not in (1, width):
            raise ValueError(f"Decimate initial has {init.size} entries; expected 1 or width={width}")
        self._initial = init
        self.declare_param("factor", float(factor))
        self.declare_input("u", width)
        self.declare_output("y", width)

    def configure(self, dt):
        w = self.output_width("y")
        if self._initial.size not in (1, w):
            raise ValueError(f"Decimate initial has {self._initial.size} entries; expected 1 or width={w}")
        self.declare_state("phase", [float((self.factor - self.phase) % self.factor)])
        self.declare_state("sum", np.zeros(w))
        self.declare_state("held", np.broadcast_to(self._initial, w).copy())

    def pack_params(self, values, dt):
        if float(values["factor"]) != self.factor:
            raise ValueError("Decimate factor is fixed once the block is built; make a new block instead")
        return np.array([float(self.factor), 1.0 if self.mode == "sample" else 0.0])
