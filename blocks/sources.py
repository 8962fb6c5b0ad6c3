"""Signal sources: blocks with outputs and no inputs.

Every source here is a function of the global tick ``k`` (time ``t = k dt``,
``dt`` the diagram's base period in seconds) except :class:`Playback`, which
counts the ticks at which it is due. A source with ``rate > 1`` is evaluated
at its due ticks and holds its output in between, like every block; before
its first due tick (``offset > 0``) its output is the framework's initial
signal value, 0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import checks
from .base import Block, as_float_array
from .layout import Fields

__all__ = ["Constant", "Step", "Sine", "Chirp", "Playback"]


def _broadcast(owner: str, arrays: dict[str, np.ndarray]) -> tuple[int, dict[str, np.ndarray]]:
    """The common width of 1-D parameter arrays (each of size 1 or that width) and the broadcast copies."""
    width = max(a.size for a in arrays.values())
    if width == 0:
        raise ValueError(f"{owner}: {', '.join(arrays)} are empty; give at least one value")
    out = {}
    for name, a in arrays.items():
        if a.size not in (1, width):
            sizes = ", ".join(f"{n}: {v.size}" for n, v in arrays.items())
            raise ValueError(f"{owner} {name} has {a.size} entries; expected 1 or {width} ({sizes})")
        out[name] = np.broadcast_to(a, width).copy()
    return width, out


# -- Constant ---------------------------------------------------------------------


_CONSTANT = Fields("Constant kernel parameters", ("value", "w")).at


@njit(cache=True)
def _copy_params_output(k, x, u, p, y):
    for i in range(y.size):
        y[i] = p[_CONSTANT.value + i]


class Constant(Block):
    """A constant vector.

    Output ``y`` (width = number of entries of ``value``, flattened row-major):
    ``y = value``. Parameter ``value`` (any unit; changeable with ``set_param``).
    """

    output = staticmethod(_copy_params_output)

    def __init__(self, value, **kw):
        super().__init__(**kw)
        value = checks.finite_or_inf("Constant value", value).reshape(-1)
        self.declare_param("value", value)
        self.declare_output("y", value.size)


# -- Step ---------------------------------------------------------------------------


_STEP_PARAMS = Fields.headed("Step kernel parameters", ("tick", 1), ("initial", "w"), ("final", "w"))
_STEP = _STEP_PARAMS.at


@njit(cache=True)
def _step_output(k, x, u, p, y):
    n = y.size
    after = k >= p[_STEP.tick]
    final = int(p[_STEP.at.final])
    for i in range(n):
        y[i] = p[final + i] if after else p[_STEP.initial + i]


class Step(Block):
    """A step from ``initial`` to ``final`` at ``time`` seconds.

    Output ``y``: ``y[k] = initial`` for ``k dt < time`` and ``y[k] = final`` for
    ``k dt >= time``, i.e. the step is taken at tick ``ceil(time / dt)`` (the
    ratio rounded with a relative tolerance of 1e-9, so ``time = 0.3`` with
    ``dt = 0.1`` steps at tick 3 despite floating-point rounding). A block with
    ``rate > 1`` shows the step at its first due tick at or after that tick.

    Parameters:
        time: step time in seconds (scalar; default 0, negative means "already stepped").
        final: value after the step (scalar or vector; default 1).
        initial: value before the step (scalar or vector; default 0).
    ``final`` and ``initial`` broadcast to a common width (each of size 1 or that width).
    """

    output = staticmethod(_step_output)

    def __init__(self, time: float = 0.0, final=1.0, initial=0.0, **kw):
        super().__init__(**kw)
        width, values = _broadcast("Step", {"initial": checks.finite_or_inf("Step initial", initial).reshape(-1),
                                          "final": checks.finite_or_inf("Step final", final).reshape(-1)})
        self.declare_param("initial", values["initial"])
        self.declare_param("final", values["final"])
        self.declare_param("time", checks.real("Step time", checks.finite_or_inf("Step time", time)), finite=True)
        self.declare_output("y", width)

    def pack_params(self, values, dt):
        ratio = float(values["time"]) / dt
        if np.isfinite(ratio):
            tick = math.ceil(ratio - 1e-9 * max(1.0, abs(ratio)))
        else:
            tick = ratio
        w = values["initial"].size
        return _STEP_PARAMS.pack(dims={"w": w}, at=_STEP_PARAMS.bases(w=w), tick=float(tick),
                                 initial=values["initial"], final=values["final"])


# -- Sine ---------------------------------------------------------------------------


_SINE_PARAMS = Fields("Sine kernel parameters", ("dt", 1), ("amplitude", "w"), ("frequency", "w"), ("phase", "w"),
                     ("offset", "w"))
_SINE, _SINE_PER_W = _SINE_PARAMS.linear("w")
"""Field f of a Sine of width n starts at ``_SINE.f + _SINE_PER_W.f * n`` (compile-time constants)."""


@njit(cache=True)
def _sine_output(k, x, u, p, y):
    n = y.size
    t = k * p[_SINE.dt]
    amplitude = _SINE.amplitude + _SINE_PER_W.amplitude * n
    frequency = _SINE.frequency + _SINE_PER_W.frequency * n
    phase = _SINE.phase + _SINE_PER_W.phase * n
    offset = _SINE.offset + _SINE_PER_W.offset * n
    for i in range(n):
        y[i] = p[amplitude + i] * np.sin(2.0 * np.pi * p[frequency + i] * t + p[phase + i]) + p[offset + i]


class Sine(Block):
    """A sine wave, one amplitude, frequency, phase and offset per axis.

    Output ``y``: ``y_i = amplitude_i sin(2 pi frequency_i t + phase_i) + offset_i``, ``t = k dt``.

    Parameters (each a scalar or a vector; all broadcast to the common width):
        amplitude: peak amplitude (signal units; default 1).
        frequency: frequency in Hz (default 1).
        phase: phase in rad at t = 0 (default 0).
        offset: added constant (signal units; default 0).
    """

    output = staticmethod(_sine_output)

    def __init__(self, amplitude=1.0, frequency=1.0, phase=0.0, offset=0.0, **kw):
        super().__init__(**kw)
        raw = dict(amplitude=amplitude, frequency=frequency, phase=phase, offset=offset)
        _, values = _broadcast("Sine", {name: checks.finite_or_inf(f"Sine {name}", v).reshape(-1)
                                        for name, v in raw.items()})
        for name, a in values.items():
            self.declare_param(name, a, finite=True)
        self.declare_output("y", values["amplitude"].size)
        self.pack_params(self.params, 1.0)  # refuse overflowing coefficients now, not only at compile

    def pack_params(self, values, dt):
        w = values["amplitude"].size
        with np.errstate(over="ignore"):
            omega = 2.0 * np.pi * np.asarray(values["frequency"], dtype=np.float64)
        checks.derived_finite("Sine frequency", "2 pi frequency (rad/s)", omega)
        return _SINE_PARAMS.pack(dims={"w": w}, dt=dt, **values)


# -- Chirp --------------------------------------------------------------------------


_CHIRP_PARAMS = Fields.headed("Chirp kernel parameters", ("T", 1), ("dt", 1), ("amplitude", "w"), ("c1", "w"),
                              ("c2", "w"), ("phi_T", "w"), ("omega1", "w"), ("phase", "w"), ("offset", "w"),
                              ("mode", "w"))
"""c1, c2: the sweep's phase coefficients; phi_T: the phase at T; omega1 = 2 pi f1; mode 1: logarithmic."""
_CHIRP = _CHIRP_PARAMS.at


@njit(cache=True)
def _chirp_output(k, x, u, p, y):
    n = y.size
    T = p[_CHIRP.T]
    t = k * p[_CHIRP.dt]
    c1, c2, phi_T = int(p[_CHIRP.at.c1]), int(p[_CHIRP.at.c2]), int(p[_CHIRP.at.phi_T])
    omega1, phase, offset = int(p[_CHIRP.at.omega1]), int(p[_CHIRP.at.phase]), int(p[_CHIRP.at.offset])
    mode = int(p[_CHIRP.at.mode])
    for i in range(n):
        if t <= T:
            if p[mode + i] == 0.0:
                ph = p[c1 + i] * t + p[c2 + i] * t * t
            else:
                ph = p[c1 + i] * math.expm1(p[c2 + i] * t)
        else:
            ph = p[phi_T + i] + p[omega1 + i] * (t - T)
        y[i] = p[_CHIRP.amplitude + i] * math.sin(ph + p[phase + i]) + p[offset + i]


class Chirp(Block):
    """A sine sweep from ``f0`` to ``f1`` Hz over ``duration`` seconds, then a sine at ``f1``.

    Output ``y``: ``y = amplitude sin(phi(t) + phase) + offset``, ``t = k dt``, with
    ``phi(0) = 0`` and instantaneous frequency ``phi'(t) / (2 pi) = f(t)``:

    - ``method="linear"``: ``f(t) = f0 + (f1 - f0) t / T`` and
      ``phi(t) = 2 pi (f0 t + (f1 - f0) t^2 / (2 T))``;
    - ``method="logarithmic"`` (exponential sweep, ``f0, f1 > 0``):
      ``f(t) = f0 (f1/f0)^(t/T)`` and ``phi(t) = 2 pi f0 T (r^(t/T) - 1) / ln r``, ``r = f1/f0``
      (``phi = 2 pi f0 t`` when ``f0 == f1``);
    - for ``t > T`` the frequency stays at ``f1`` with a continuous phase:
      ``phi(t) = phi(T) + 2 pi f1 (t - T)``.

    ``T`` is ``duration``. Phase convention: a sine (the sweep starts at ``offset``
    for ``phase = 0``), whereas ``scipy.signal.chirp`` is a cosine with ``phi`` in
    degrees: for ``t <= T``, ``y = amplitude * chirp(t, f0, T, f1, method,
    phi=degrees(phase) - 90) + offset``.

    Parameters (amplitude, f0, f1, phase, offset: scalars or vectors, broadcast to a
    common width, one sweep per axis):
        amplitude: peak amplitude (signal units; default 1).
        f0, f1: start and end frequencies in Hz.
        duration: sweep time T in seconds (scalar, > 0).
        method: ``"linear"`` (default) or ``"logarithmic"`` (fixed at construction).
        phase: phase in rad added to phi (default 0).
        offset: added constant (default 0).
    """

    output = staticmethod(_chirp_output)
    METHODS = ("linear", "logarithmic")

    def __init__(self, amplitude=1.0, f0=0.1, f1=10.0, duration=10.0, method: str = "linear",
                 phase=0.0, offset=0.0, **kw):
        super().__init__(**kw)
        if method not in self.METHODS:
            raise ValueError(f"Chirp method must be one of {self.METHODS}, got {method!r}")
        self.method = method
        raw = dict(amplitude=amplitude, f0=f0, f1=f1, phase=phase, offset=offset)
        _, values = _broadcast("Chirp", {name: checks.finite_or_inf(f"Chirp {name}", v).reshape(-1)
                                         for name, v in raw.items()})
        for name, a in values.items():
            self.declare_param(name, a, finite=True)
        duration = checks.real("Chirp duration", checks.finite_or_inf("Chirp duration", duration))
        self.declare_param("duration", duration, finite=True)
        self.declare_output("y", values["amplitude"].size)
        self.pack_params(self.params, 1.0)  # validate now, not only at compile

    def pack_params(self, values, dt):
        T = float(values["duration"])
        if not (np.isfinite(T) and T > 0):
            raise ValueError(f"Chirp duration must be a positive number of seconds, got {T!r}")
        f0 = np.asarray(values["f0"], dtype=np.float64)
        f1 = np.asarray(values["f1"], dtype=np.float64)
        for name, f in (("f0", f0), ("f1", f1)):
            if not np.isfinite(f).all():
                raise ValueError(f"Chirp {name} must be finite frequencies in Hz, got {f}")
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            c1, c2, phi_T, mode = self._coefficients(f0, f1, T)
            omega1 = 2 * np.pi * f1
        for name, value in (("c1", c1), ("c2", c2), ("phi_T", phi_T), ("omega1", omega1)):
            checks.derived_finite("Chirp f0, f1, duration", f"phase coefficient {name}", value)
        w = f0.size
        return _CHIRP_PARAMS.pack(dims={"w": w}, at=_CHIRP_PARAMS.bases(w=w), T=T, dt=dt,
                                  amplitude=values["amplitude"], c1=c1, c2=c2, phi_T=phi_T, omega1=omega1,
                                  phase=values["phase"], offset=values["offset"], mode=mode)

    def _coefficients(self, f0, f1, T):
        """(c1, c2, phi_T, mode) of the sweep (see the kernel)."""
        if self.method == "logarithmic":
            bad = np.flatnonzero((f0 <= 0) | (f1 <= 0))
            if bad.size:
                raise ValueError(
                    f"Chirp f0 and f1 must be positive for method='logarithmic'; axes {bad.tolist()} have "
                    f"f0={f0[bad].tolist()}, f1={f1[bad].tolist()}"
                )
            ratio = f1 / f0
            same = ratio == 1.0
            log_r = np.log(np.where(same, 2.0, ratio))
            c1 = np.where(same, 2 * np.pi * f0, 2 * np.pi * f0 * T / log_r)
            c2 = np.where(same, 0.0, log_r / T)
            phi_T = np.where(same, 2 * np.pi * f0 * T, 2 * np.pi * T * (f1 - f0) / log_r)
            mode = np.where(same, 0.0, 1.0)
        else:
            c1 = 2 * np.pi * f0
            c2 = np.pi * (f1 - f0) / T
            phi_T = np.pi * T * (f0 + f1)
            mode = np.zeros_like(f0)
        return c1, c2, phi_T, mode


# -- Playback -------------------------------------------------------------------


_PLAY_PARAMS = Fields("Playback kernel parameters", ("stop", 1), ("n_rows", 1), ("data", ("rows", "w")))
_PLAY_STATE = Fields("Playback state", ("row", 1))
_PLAY = _PLAY_PARAMS.at
_PLAY_X = _PLAY_STATE.at


@njit(cache=True)
def _playback_output(k, x, u, p, y):
    w = y.size
    j = int(x[_PLAY_X.row])
    last = int(p[_PLAY.n_rows]) - 1
    if j > last:
        j = last
    base = _PLAY.data + j * w
    for i in range(w):
        y[i] = p[base + i]


@njit(cache=True)
def _playback_update(k, x, u, p):
    n_rows = p[_PLAY.n_rows]
    j = x[_PLAY_X.row] + 1.0
    if j >= n_rows:
        x[_PLAY_X.row] = n_rows
        if p[_PLAY.stop] != 0.0:
            return 1
        return 0
    x[_PLAY_X.row] = j
    return 0


class Playback(Block):
    """Plays a recorded array, one row per due tick, then holds its last row or stops the run.

    Output ``y`` (width = number of columns of ``data``): at the ``j``-th tick at which
    the block is due (ticks ``offset + j rate``, ``j = 0, 1, ...``), ``y = data[j]``,
    held in between. After the last row (``j >= n``, ``n`` rows):

    - ``at_end="hold"`` (default): ``y`` stays ``data[n - 1]``;
    - ``at_end="stop"``: the run ends right after the tick that played ``data[n - 1]``
      (``res.stopped_by`` names this block; with ``log_every=1`` and no other
      offset, ``len(res) == offset + (n - 1) rate + 1``). Ticks run after that
      (a further ``run`` or ``step``) hold ``data[n - 1]`` and stop again.

    Parameters:
        data: the recording, shape (n, width) with n >= 1 rows; a 1-D array is one
            channel, shape (n, 1). Finite or infinite values (parameters refuse NaN).
            Changeable with ``set_param`` to another array of the same shape.
        at_end: ``"hold"`` or ``"stop"`` (fixed at construction).
    State ``row``: the index of the next row to play (capped at ``n``).
    """

    output = staticmethod(_playback_output)
    update = staticmethod(_playback_update)
    can_stop = True
    AT_END = ("hold", "stop")

    def __init__(self, data, at_end: str = "hold", **kw):
        super().__init__(**kw)
        if at_end not in self.AT_END:
            raise ValueError(f"Playback at_end must be one of {self.AT_END}, got {at_end!r}")
        self.at_end = at_end
        arr = as_float_array("Playback data", data)
        if arr.ndim == 1:
            arr = arr.reshape(-1, 1)
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(
                f"Playback data must have shape (n, width) with n >= 1 rows and width >= 1, got shape {arr.shape}"
            )
        self.declare_param("data", arr)
        _PLAY_STATE.declare_states(self, row=0.0)
        self.declare_output("y", arr.shape[1])

    def pack_params(self, values, dt):
        data = values["data"]
        stop = 1.0 if self.at_end == "stop" else 0.0
        return _PLAY_PARAMS.pack(dims={"rows": data.shape[0], "w": data.shape[1]}, stop=stop,
                                 n_rows=float(data.shape[0]), data=data)
