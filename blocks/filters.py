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

from . import checks
from .base import Block, StateSpaceLTI, as_float_array
from .layout import Fields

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


_DELAY_STATE = Fields("UnitDelay state", ("x", "w"))
_DELAY_X = _DELAY_STATE.at


@njit(cache=True)
def _state_output(k, x, u, p, y):
    for i in range(y.size):
        y[i] = x[_DELAY_X.x + i]


@njit(cache=True)
def _store_input_update(k, x, u, p):
    for i in range(x.size):
        x[_DELAY_X.x + i] = u[i]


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
        _DELAY_STATE.declare_states(self, dims={"w": width or 1}, x=np.broadcast_to(init, width or 1).copy())
        self.declare_no_feedthrough()

    def configure(self, dt):
        w = self.output_width("y")
        if self._initial.size not in (1, w):
            raise ValueError(f"UnitDelay initial has {self._initial.size} entries; expected 1 or width={w}")
        _DELAY_STATE.declare_states(self, dims={"w": w}, x=np.broadcast_to(self._initial, w).copy())

    def lti(self, dt: float | None = None):
        """``x[k+1] = u[k]``, ``y[k] = x[k]``: ``(0, I, I, 0, T)``."""
        n = _known_width(self)
        return StateSpaceLTI(np.zeros((n, n)), np.eye(n), np.eye(n), np.zeros((n, n)), lti_period(self, dt))


# -- first-order low-pass ------------------------------------------------------------


_LP_PARAMS = Fields("FirstOrderLowPass kernel parameters", ("alpha", 1))
_LP_STATE = Fields("FirstOrderLowPass state", ("x", "w"))
_LP = _LP_PARAMS.at
_LP_X = _LP_STATE.at


@njit(cache=True)
def _lowpass_output(k, x, u, p, y):
    a = p[_LP.alpha]
    for i in range(y.size):
        y[i] = x[_LP_X.x + i] + a * (u[i] - x[_LP_X.x + i])


@njit(cache=True)
def _lowpass_update(k, x, u, p):
    a = p[_LP.alpha]
    for i in range(x.size):
        x[_LP_X.x + i] = x[_LP_X.x + i] + a * (u[i] - x[_LP_X.x + i])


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
        _LP_STATE.declare_states(self, dims={"w": w}, x=np.broadcast_to(self._initial, w).copy())

    def pack_params(self, values, dt):
        cutoff = float(values["cutoff"])
        if not np.isfinite(cutoff) or cutoff <= 0:
            raise ValueError(f"FirstOrderLowPass cutoff must be a positive frequency in Hz, got {cutoff!r}")
        return _LP_PARAMS.pack(alpha=1.0 - np.exp(-2.0 * np.pi * cutoff * self.period(dt)))

    def alpha(self, dt: float) -> float:
        """The smoothing factor for a diagram of base period ``dt``."""
        return float(self.pack_params(self.params, dt)[_LP.alpha])

    def lti(self, dt: float | None = None):
        """Per channel ``x[k+1] = (1-alpha) x + alpha u``, ``y = (1-alpha) x + alpha u``."""
        T = require_period(self, dt)
        w = _known_width(self)
        a = 1.0 - np.exp(-2.0 * np.pi * float(self.params["cutoff"]) * T)
        eye = np.eye(w)
        return StateSpaceLTI((1 - a) * eye, a * eye, (1 - a) * eye, a * eye, T)


# -- moving average ----------------------------------------------------------------------

MAX_TAPS = 2**24
"""The longest MovingAverage (its history holds this many values per channel: 128 MiB of float64)."""

_MA_HISTORY = Fields("MovingAverage history", ("position", 1), ("sum", "w"), ("ring", ("n", "w")))
"""The ring's next row, the running sum of the w channels, the ring of the last n inputs (row j: w channels)."""
_MA_STATE = Fields("MovingAverage state", ("history", _MA_HISTORY))
_MA_PARAMS = Fields("MovingAverage kernel parameters", ("n", 1), ("inv_n", 1))
_MA = _MA_PARAMS.at
_MA_X = _MA_STATE.at
_MA_BASE, _MA_PER_W = _MA_HISTORY.linear("w")
"""Field f of the history of a width-w block starts at ``_MA_BASE.f + _MA_PER_W.f * w`` (compile-time constants)."""


@njit(cache=True)
def _moving_average_output(k, x, u, p, y):
    w = y.size
    at = _MA_X.history.start
    ring = at + _MA_BASE.ring + _MA_PER_W.ring * w
    pos = int(x[at + _MA_BASE.position])
    for i in range(w):
        y[i] = (x[at + _MA_BASE.sum + i] - x[ring + pos * w + i] + u[i]) * p[_MA.inv_n]


@njit(cache=True)
def _moving_average_update(k, x, u, p):
    n = int(p[_MA.n])
    w = u.size
    at = _MA_X.history.start
    ring = at + _MA_BASE.ring + _MA_PER_W.ring * w
    total = at + _MA_BASE.sum
    pos = int(x[at + _MA_BASE.position])
    for i in range(w):
        x[total + i] += u[i] - x[ring + pos * w + i]
        x[ring + pos * w + i] = u[i]
    pos += 1
    if pos == n:
        pos = 0
        for i in range(w):
            acc = 0.0
            for j in range(n):
                acc += x[ring + j * w + i]
            x[total + i] = acc
    x[at + _MA_BASE.position] = pos


class MovingAverage(Block):
    """Mean of the last ``n`` inputs, ``y[k] = (u[k] + ... + u[k-n+1]) / n``, zero initial history.

    Equals ``numpy.convolve(u, ones(n) / n)[:len(u)]`` per channel. O(1) work per
    tick for any ``n`` (a running sum, recomputed exactly every ``n`` ticks so
    rounding never accumulates: amortized O(1)). Ports: input ``u``, output
    ``y``, any width (inherited). Parameter ``n`` (fixed once built, at most
    :data:`MAX_TAPS`). State ``history``: the ring position, the running sum, the
    ring of the last ``n`` inputs.

    ``lti()`` is a delay-line realization (states ``u[k-1] .. u[k-n+1]``), not the ring.
    """

    output = staticmethod(_moving_average_output)
    passes_units = True
    update = staticmethod(_moving_average_update)

    def __init__(self, n: int, **kw):
        super().__init__(**kw)
        self.n = checks.count("MovingAverage n", n, 1, MAX_TAPS)
        self.declare_param("n", float(n))
        self.declare_input("u")
        self.declare_output("y")

    def configure(self, dt):
        w = self.output_width("y")
        _MA_STATE.declare_states(self, dims={"n": self.n, "w": w}, history=0.0)

    def pack_params(self, values, dt):
        if int(values["n"]) != self.n:
            raise ValueError(f"MovingAverage n cannot change from {self.n} to {values['n']}: it sizes the "
                             "state; make a new block instead")
        return _MA_PARAMS.pack(n=float(self.n), inv_n=1.0 / self.n)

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


_DEC_STATE = Fields("Decimate state", ("phase", 1), ("sum", "w"), ("held", "w"))
_DEC_PARAMS = Fields("Decimate kernel parameters", ("factor", 1), ("sample", 1), ("x", _DEC_STATE.header()))
_DEC = _DEC_PARAMS.at
_DEC_X = _DEC_STATE.at


@njit(cache=True)
def _decimate_output(k, x, u, p, y):
    w = y.size
    if x[_DEC_X.phase] == 0.0:
        if p[_DEC.sample] != 0.0:
            for i in range(w):
                y[i] = u[i]
        else:
            f = p[_DEC.factor]
            for i in range(w):
                y[i] = (x[_DEC_X.sum + i] + u[i]) / f
    else:
        held = int(p[_DEC.x.held])
        for i in range(w):
            y[i] = x[held + i]


@njit(cache=True)
def _decimate_update(k, x, u, p):
    w = u.size
    f = p[_DEC.factor]
    held = int(p[_DEC.x.held])
    if x[_DEC_X.phase] == 0.0:
        if p[_DEC.sample] != 0.0:
            for i in range(w):
                x[held + i] = u[i]
        else:
            for i in range(w):
                x[held + i] = (x[_DEC_X.sum + i] + u[i]) / f
        for i in range(w):
            x[_DEC_X.sum + i] = 0.0
    else:
        for i in range(w):
            x[_DEC_X.sum + i] += u[i]
    c = x[_DEC_X.phase] + 1.0
    if c >= f:
        c = 0.0
    x[_DEC_X.phase] = c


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
        _DEC_STATE.declare_states(self, dims={"w": w}, phase=float((self.factor - self.phase) % self.factor),
                                  sum=0.0, held=np.broadcast_to(self._initial, w).copy())

    def pack_params(self, values, dt):
        if float(values["factor"]) != self.factor:
            raise ValueError("Decimate factor is fixed once the block is built; make a new block instead")
        return _DEC_PARAMS.pack(factor=float(self.factor), sample=1.0 if self.mode == "sample" else 0.0,
                                x=_DEC_STATE.bases(w=self.output_width("y")))
