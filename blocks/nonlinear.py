"""Small element-wise nonlinear blocks: rate limiter, dead zone, quantizer, relay with hysteresis.

Each has input ``u`` and output ``y`` of any width (inherited unless ``width``
or a per-channel parameter vector fixes it), works channel by channel, and
feeds ``u`` through to ``y``. Every parameter is a scalar or one value per
channel and changeable by ``set_param``. The kernels see one row of ``w``
entries per coefficient (field ``f`` of channel ``c`` at ``f * w + c``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import checks
from .base import Block
from .control import _broadcast, _channel_values, _common_width
from .layout import Fields

__all__ = ["RateLimiter", "DeadZone", "Quantizer", "Relay"]


def _finite(owner: str, field: str, value) -> np.ndarray:
    """A finite scalar or one finite value per channel (0-d for a scalar)."""
    return checks.finite_array(f"{owner} {field}", _channel_values(owner, field, value))


class _ElementWise(Block):
    """Ports ``u`` -> ``y`` of one width; per-channel parameters broadcast to it."""

    passes_units = True

    def _declare_ports(self, owner: str, width, arrays: dict[str, np.ndarray], **sizing: np.ndarray) -> None:
        """Declare ``arrays`` as parameters and the ports; ``sizing``: further per-channel values that fix the width."""
        self._owner = owner
        w = _common_width(owner, width, {**arrays, **sizing})
        for name, arr in arrays.items():
            self.declare_param(name, arr)
        self.declare_input("u", w)
        self.declare_output("y", w)

    def _rows(self, values, names) -> list[np.ndarray]:
        w = self.outputs["y"].width or 1
        rows = []
        for name in names:
            arr = np.asarray(values[name], dtype=np.float64)
            if arr.ndim > 1 or (arr.ndim == 1 and arr.size not in (1, w)):
                raise ValueError(f"{self._owner} {name} must be a scalar or {w} values (one per channel), "
                                 f"got shape {arr.shape}")
            rows.append(_broadcast(arr.reshape(-1)[0] if arr.size == 1 else arr, w))
        return rows


# -- rate limiter ------------------------------------------------------------------------------

_RATE_CHANNEL = Fields("RateLimiter coefficients (one row of w per field)", ("rise", 1), ("fall", 1))
_R = _RATE_CHANNEL.at
_RATE_STATE = Fields("RateLimiter state", ("started", 1), ("y_prev", None))
_RX = _RATE_STATE.at


@njit(cache=True)
def _rate_output(k, x, u, p, y):
    w = y.size
    started = x[_RX.started] != 0.0
    for c in range(w):
        if not started:
            y[c] = u[c]
            continue
        prev = x[_RX.y_prev + c]
        step = u[c] - prev
        hi = p[_R.rise * w + c]
        lo = p[_R.fall * w + c]
        if step > hi:
            step = hi
        elif step < lo:
            step = lo
        y[c] = prev + step


@njit(cache=True)
def _rate_update(k, x, u, p):
    w = u.size
    started = x[_RX.started] != 0.0
    for c in range(w):
        if not started:
            x[_RX.y_prev + c] = u[c]
            continue
        prev = x[_RX.y_prev + c]
        step = u[c] - prev
        hi = p[_R.rise * w + c]
        lo = p[_R.fall * w + c]
        if step > hi:
            step = hi
        elif step < lo:
            step = lo
        x[_RX.y_prev + c] = prev + step
    x[_RX.started] = 1.0


class RateLimiter(_ElementWise):
    """``y[k] = y[k-1] + clip(u[k] - y[k-1], falling T, rising T)``, ``y[-1] = initial`` (or ``u[0]`` when None).

    ``T`` is the block period in s; ``rising`` (>= 0) and ``falling`` (<= 0) are
    the largest rates of rise and fall in units of ``u`` per second (``inf`` /
    ``-inf``: unlimited). With ``initial=None`` the first output is ``u[0]``.
    States ``started`` (0 until the first tick) and ``y_prev`` (w).
    """

    output = staticmethod(_rate_output)
    update = staticmethod(_rate_update)

    def __init__(self, rising, falling, initial=None, width: int | None = None, **kw):
        super().__init__(**kw)
        owner = "RateLimiter"
        arrays = {"rising": _channel_values(owner, "rising", rising),
                  "falling": _channel_values(owner, "falling", falling)}
        self._check(arrays)
        self._initial = None if initial is None else _finite(owner, "initial", initial)
        self._declare_ports(owner, width, arrays, **({} if initial is None else {"initial": self._initial}))

    @staticmethod
    def _check(values) -> None:
        if np.any(~(np.asarray(values["rising"]) >= 0)):
            raise ValueError(f"RateLimiter rising must be >= 0 (units/s; inf: unlimited), got "
                             f"{np.asarray(values['rising']).tolist()}")
        if np.any(~(np.asarray(values["falling"]) <= 0)):
            raise ValueError(f"RateLimiter falling must be <= 0 (units/s; -inf: unlimited), got "
                             f"{np.asarray(values['falling']).tolist()}")

    def configure(self, dt):
        w = self.output_width("y")
        started = 0.0 if self._initial is None else 1.0
        y0 = np.zeros(w) if self._initial is None else _broadcast(self._initial, w)
        self.declare_state("started", started)
        self.declare_state("y_prev", y0)
        _RATE_STATE.check(self, "state", y_prev=w)

    def pack_params(self, values, dt):
        self._check(values)
        rising, falling = self._rows(values, ("rising", "falling"))
        T = self.period(dt)
        return np.concatenate([rising * T, falling * T])


# -- dead zone ---------------------------------------------------------------------------------

_DEAD_CHANNEL = Fields("DeadZone coefficients (one row of w per field)", ("lower", 1), ("upper", 1))
_D = _DEAD_CHANNEL.at


@njit(cache=True)
def _dead_output(k, x, u, p, y):
    w = y.size
    for c in range(w):
        v = u[c]
        hi = p[_D.upper * w + c]
        lo = p[_D.lower * w + c]
        if v > hi:
            y[c] = v - hi
        elif v < lo:
            y[c] = v - lo
        else:
            y[c] = 0.0


class DeadZone(_ElementWise):
    """``y = u - upper`` above ``upper``, ``u - lower`` below ``lower``, 0 between (shifted, as Simulink's).

    ``lower <= upper``, both finite. Stateless.
    """

    output = staticmethod(_dead_output)

    def __init__(self, lower, upper, width: int | None = None, **kw):
        super().__init__(**kw)
        owner = "DeadZone"
        arrays = {"lower": _finite(owner, "lower", lower), "upper": _finite(owner, "upper", upper)}
        _ordered(owner, arrays["lower"], arrays["upper"], "lower", "upper")
        self._declare_ports(owner, width, arrays)

    def pack_params(self, values, dt):
        lower, upper = self._rows(values, ("lower", "upper"))
        for name, arr in (("lower", lower), ("upper", upper)):
            checks.finite_array(f"DeadZone {name}", arr)
        _ordered("DeadZone", lower, upper, "lower", "upper")
        return np.concatenate([lower, upper])


def _ordered(owner: str, lo, hi, lo_name: str, hi_name: str) -> None:
    lo, hi = np.broadcast_arrays(np.asarray(lo), np.asarray(hi))
    if np.any(lo > hi):
        raise ValueError(f"{owner} {lo_name} must not exceed {hi_name}, got {lo_name}={lo.tolist()}, "
                         f"{hi_name}={hi.tolist()}")


# -- quantizer ---------------------------------------------------------------------------------

_QUANT_CHANNEL = Fields("Quantizer coefficients (one row of w per field)", ("step", 1))
_Q = _QUANT_CHANNEL.at


@njit(cache=True)
def _quant_output(k, x, u, p, y):
    w = y.size
    for c in range(w):
        q = p[_Q.step * w + c]
        y[c] = q * np.rint(u[c] / q)


class Quantizer(_ElementWise):
    """``y = step * round(u / step)``, halves to even as ``numpy.round`` (``step`` > 0, finite). Stateless."""

    output = staticmethod(_quant_output)

    def __init__(self, step, width: int | None = None, **kw):
        super().__init__(**kw)
        arrays = {"step": checks.positive_array("Quantizer step", _channel_values("Quantizer", "step", step))}
        self._declare_ports("Quantizer", width, arrays)

    def pack_params(self, values, dt):
        (step,) = self._rows(values, ("step",))
        return checks.positive_array("Quantizer step", step)


# -- relay -------------------------------------------------------------------------------------

_RELAY_CHANNEL = Fields("Relay coefficients (one row of w per field)", ("on", 1), ("off", 1), ("on_value", 1),
                        ("off_value", 1))
_L = _RELAY_CHANNEL.at


@njit(cache=True)
def _relay_output(k, x, u, p, y):
    w = y.size
    for c in range(w):
        s = x[c] != 0.0
        if u[c] >= p[_L.on * w + c]:
            s = True
        elif u[c] <= p[_L.off * w + c]:
            s = False
        y[c] = p[_L.on_value * w + c] if s else p[_L.off_value * w + c]


@njit(cache=True)
def _relay_update(k, x, u, p):
    w = u.size
    for c in range(w):
        if u[c] >= p[_L.on * w + c]:
            x[c] = 1.0
        elif u[c] <= p[_L.off * w + c]:
            x[c] = 0.0


class Relay(_ElementWise):
    """A relay with hysteresis: on when ``u >= on``, off when ``u <= off``, holding between; starts off.

    At tick k: ``s[k] = 1`` if ``u[k] >= on``, else ``0`` if ``u[k] <= off``, else
    ``s[k-1]`` (``s[-1] = 0``); ``y[k] = on_value`` if ``s[k]`` else ``off_value``.
    ``off <= on`` (equal: a plain comparator, ``u >= on`` wins). A NaN ``u`` holds.
    State ``on`` (w, 0 or 1). The output's unit is the values', not ``u``'s.
    """

    output = staticmethod(_relay_output)
    update = staticmethod(_relay_update)
    passes_units = False

    def __init__(self, on, off, on_value=1.0, off_value=0.0, width: int | None = None, **kw):
        super().__init__(**kw)
        owner = "Relay"
        arrays = {name: _finite(owner, name, v) for name, v in
                  (("on", on), ("off", off), ("on_value", on_value), ("off_value", off_value))}
        _ordered(owner, arrays["off"], arrays["on"], "off", "on")
        self._declare_ports(owner, width, arrays)

    def configure(self, dt):
        self.declare_state("on", np.zeros(self.output_width("y")))

    def pack_params(self, values, dt):
        rows = self._rows(values, ("on", "off", "on_value", "off_value"))
        for name, arr in zip(("on", "off", "on_value", "off_value"), rows):
            checks.finite_array(f"Relay {name}", arr)
        _ordered("Relay", rows[1], rows[0], "off", "on")
        return np.concatenate(rows)
