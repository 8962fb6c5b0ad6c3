"""Controllers: discrete PID with derivative filter and anti-windup, and a discrete integrator.

Both work element-wise on a signal of any width; every gain and limit is a
scalar or one value per channel (a vector fixes the width, otherwise it is
inherited). ``T`` is the block's period in seconds: the base period times the
block's rate (or its ``sample_time``), recomputed into the kernel coefficients
on compile and on every ``set_param``.

Layout of this module: shared helpers, then one section per block (kernels,
then the class): PID, then the discrete integrator. The paper's hybrid
force-motion controller is in ``palpate.blocks.paper.hybrid``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numba import njit

from .base import Block, StateSpaceLTI, as_float_array
from .filters import require_period

__all__ = ["PID", "DiscreteIntegrator"]


# -- shared helpers ------------------------------------------------------------------------


def _channel_values(owner: str, field: str, value) -> np.ndarray:
    """A scalar or 1-D per-channel parameter, as a float64 array (0-d for a scalar)."""
    arr = as_float_array(f"{owner} {field}", value)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.size == 0):
        raise ValueError(f"{owner} {field} must be a scalar or a 1-D vector (one per channel), got shape {arr.shape}")
    if arr.ndim == 1 and arr.size == 1:
        arr = arr.reshape(())
    return arr


def _common_width(owner: str, width, fields: dict[str, np.ndarray]) -> int | None:
    """The width fixed by ``width`` or by the per-channel vectors, or None (inherited)."""
    sizes = {name: a.size for name, a in fields.items() if a.ndim == 1}
    if width is not None:
        if isinstance(width, bool) or not isinstance(width, numbers.Integral) or width < 1:
            raise ValueError(f"{owner} width must be a positive integer or None (inherit), got {width!r}")
        sizes["width"] = int(width)
    if len(set(sizes.values())) > 1:
        raise ValueError(f"{owner}: per-channel vectors disagree on the width: {sizes}")
    return next(iter(sizes.values())) if sizes else None


def _broadcast(value: np.ndarray, w: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (w,)).astype(np.float64)


def _check_finite(owner: str, field: str, value: np.ndarray) -> None:
    if not np.isfinite(value).all():
        raise ValueError(f"{owner} {field} must be finite, got {np.asarray(value).tolist()}")


def _check_limits(owner: str, lower: np.ndarray, upper: np.ndarray, w: int) -> None:
    lo, hi = _broadcast(lower, w), _broadcast(upper, w)
    if np.any(lo > hi):
        raise ValueError(f"{owner} lower must not exceed upper, got lower={lo.tolist()}, upper={hi.tolist()}")
    if np.any(lo == np.inf) or np.any(hi == -np.inf):
        raise ValueError(f"{owner} lower must be < +inf and upper > -inf, got lower={lo.tolist()}, upper={hi.tolist()}")


# -- PID ----------------------------------------------------------------------------------
# p = [kp, ki T, kd Nf, a, 1 / (1 + Nf T), lower, upper], each w entries (a = 1; for Nf = inf:
# kd Nf -> kd / T, a = 0, 1 / (1 + Nf T) -> 1, the unfiltered backward difference).
# x = [i (w), e[k-1] (w), d[k-1] (w)].


@njit(cache=True)
def _pid_output(k, x, u, p, y):
    w = y.size
    for c in range(w):
        e = u[c]
        d = (p[3 * w + c] * x[2 * w + c] + p[2 * w + c] * (e - x[w + c])) * p[4 * w + c]
        v = p[c] * e + x[c] + d
        lo = p[5 * w + c]
        hi = p[6 * w + c]
        if v > hi:
            v = hi
        elif v < lo:
            v = lo
        y[c] = v


@njit(cache=True)
def _pid_update(k, x, u, p):
    w = u.size
    for c in range(w):
        e = u[c]
        d = (p[3 * w + c] * x[2 * w + c] + p[2 * w + c] * (e - x[w + c])) * p[4 * w + c]
        v = p[c] * e + x[c] + d
        blocked = (v > p[6 * w + c] and e > 0.0) or (v < p[5 * w + c] and e < 0.0)
        if not blocked:
            x[c] = x[c] + p[w + c] * e
        x[w + c] = e
        x[2 * w + c] = d


def _pid_coefficients(kp, ki, kd, nf, lower, upper, T: float) -> list[float] | None:
    """The PID's packed parameters from per-channel lists of floats; None if a value is out of range."""
    finite = math.isfinite
    out_kdnf, out_a, out_inv = [], [], []
    for c in range(len(kp)):
        if not (finite(kp[c]) and finite(ki[c]) and finite(kd[c]) and nf[c] > 0.0):
            return None
        lo, hi = lower[c], upper[c]
        if not lo <= hi or lo == math.inf or hi == -math.inf:
            return None
        if finite(nf[c]):
            out_kdnf.append(kd[c] * nf[c])
            out_a.append(1.0)
            out_inv.append(1.0 / (1.0 + nf[c] * T))
        else:
            out_kdnf.append(kd[c] / T)
            out_a.append(0.0)
            out_inv.append(1.0)
    return [*kp, *(v * T for v in ki), *out_kdnf, *out_a, *out_inv, *lower, *upper]


class PID(Block):
    """Discrete PID on the error ``u = e`` with a filtered derivative, output limits and anti-windup.

    Exactly, per channel, with ``T`` the block period in seconds::

        d[k]   = (d[k-1] + kd Nf (e[k] - e[k-1])) / (1 + Nf T)
        v[k]   = kp e[k] + i[k] + d[k]
        y[k]   = clip(v[k], lower, upper)
        i[k+1] = i[k] + ki T e[k]   unless (v[k] > upper and e[k] > 0) or (v[k] < lower and e[k] < 0)

    with ``e[-1] = 0``, ``d[-1] = 0``, ``i[0] = 0`` (conditional integration: the
    integrator holds while the output is saturated and the error would push it
    further). ``Nf = derivative_filter`` [rad/s] is the derivative's low-pass
    bandwidth (backward-Euler ``kd Nf s / (s + Nf)``); ``derivative_filter=inf``
    (the default) gives the unfiltered ``d[k] = kd (e[k] - e[k-1]) / T``.
    Unsaturated, the transfer function from e to y is
    ``kp + ki T / (z - 1) + kd Nf (z - 1) / ((1 + Nf T) z - 1)``.

    Ports: input ``u`` (the error), output ``y`` (direct feedthrough), any width,
    element-wise. Parameters, each a scalar or one value per channel: ``kp``
    [output / error], ``ki`` [output / (error s)], ``kd`` [output s / error],
    ``derivative_filter`` [rad/s, > 0 or inf], ``lower``, ``upper`` [output units,
    default -inf / +inf]. All changeable by ``set_param``. States ``i``,
    ``e_prev``, ``d_prev`` (w each). ``lti()`` (when both limits are infinite) has
    exactly these states.
    """

    output = staticmethod(_pid_output)
    update = staticmethod(_pid_update)

    def __init__(self, kp=1.0, ki=0.0, kd=0.0, derivative_filter=math.inf, lower=-math.inf, upper=math.inf,
                 width: int | None = None, **kw):
        super().__init__(**kw)
        values = {
            "kp": kp, "ki": ki, "kd": kd, "derivative_filter": derivative_filter, "lower": lower, "upper": upper,
        }
        arrays = {name: _channel_values("PID", name, v) for name, v in values.items()}
        w = _common_width("PID", width, arrays)
        self._check(arrays, w or 1)
        for name, arr in arrays.items():
            self.declare_param(name, arr)
        self.declare_input("u", w)
        self.declare_output("y", w)

    @staticmethod
    def _check(values, w: int) -> None:
        for name in ("kp", "ki", "kd"):
            _check_finite("PID", name, values[name])
        nf = np.asarray(values["derivative_filter"])
        if np.any(~(nf > 0)):
            raise ValueError(
                f"PID derivative_filter must be positive (rad/s) or inf (no filter), got {nf.tolist()}"
            )
        _check_limits("PID", values["lower"], values["upper"], w)

    def configure(self, dt):
        w = self.output_width("y")
        self.declare_state("i", np.zeros(w))
        self.declare_state("e_prev", np.zeros(w))
        self.declare_state("d_prev", np.zeros(w))

    def _coefficients(self, values, T):
        w = self.outputs["y"].width or 1
        self._check(values, w)
        kp, ki, kd, nf = (_broadcast(values[n], w) for n in ("kp", "ki", "kd", "derivative_filter"))
        filtered = np.isfinite(nf)
        kdnf = np.where(filtered, kd * np.where(filtered, nf, 0.0), kd / T)
        a = np.where(filtered, 1.0, 0.0)
        den = np.where(filtered, 1.0 + np.where(filtered, nf, 0.0) * T, 1.0)
        return kp, ki * T, kdnf, a, den, _broadcast(values["lower"], w), _broadcast(values["upper"], w)

    _FIELDS = ("kp", "ki", "kd", "derivative_filter", "lower", "upper")

    def pack_params(self, values, dt):
        """The kernel's coefficients, computed with Python floats per channel (a few microseconds).

        Any value that is not a finite-where-required scalar or w-vector, or limits out of
        order, goes through :meth:`_coefficients`, which raises the ValueError naming it.
        """
        T = self.period(dt)
        w = self.outputs["y"].width or 1
        channels = []
        for name in self._FIELDS:
            v = values[name]
            flat = v.tolist() if type(v) is np.ndarray and v.ndim < 2 else None
            if type(flat) is float:
                flat = [flat] * w
            elif type(flat) is not list or len(flat) != w or (flat and type(flat[0]) is not float):
                channels = None
                break
            channels.append(flat)
        if channels is not None:
            packed = _pid_coefficients(*channels, T)
            if packed is not None:
                return np.array(packed)
        kp, kit, kdnf, a, den, lo, hi = self._coefficients(values, T)
        return np.concatenate([kp, kit, kdnf, a, 1.0 / den, lo, hi])

    def lti(self, dt: float | None = None):
        """The unsaturated PID over states ``[i, e_prev, d_prev]``; None if a limit is finite."""
        if np.any(np.isfinite(self.params["lower"])) or np.any(np.isfinite(self.params["upper"])):
            return None
        T = require_period(self, dt)
        w = self.outputs["y"].width
        if w is None:
            raise ValueError("PID.lti(): the width is inherited and not known yet; compile first or give width=")
        kp, kit, g, a, den, _, _ = self._coefficients(self.params, T)
        eye = np.eye(w)
        z = np.zeros((w, w))
        ga, aa = np.diag(g / den), np.diag(a / den)
        A = np.block([[eye, z, z], [z, z, z], [z, -ga, aa]])
        B = np.vstack([np.diag(kit), eye, ga])
        C = np.hstack([eye, -ga, aa])
        D = np.diag(kp) + ga
        return StateSpaceLTI(A, B, C, D, T)


# -- discrete integrator ----------------------------------------------------------------
# p = [feedthrough, c_out (w), c_upd (w), lower (w), upper (w)]; x = [s (w)].
# y = clip(s + c_out u, lower, upper); s <- y + c_upd u.


@njit(cache=True)
def _integrator_output(k, x, u, p, y):
    w = y.size
    ft = p[0] != 0.0
    for c in range(w):
        v = x[c]
        if ft:
            v = v + p[1 + c] * u[c]
        lo = p[1 + 2 * w + c]
        hi = p[1 + 3 * w + c]
        if v > hi:
            v = hi
        elif v < lo:
            v = lo
        y[c] = v


@njit(cache=True)
def _integrator_update(k, x, u, p):
    w = u.size
    for c in range(w):
        v = x[c] + p[1 + c] * u[c]
        lo = p[1 + 2 * w + c]
        hi = p[1 + 3 * w + c]
        if v > hi:
            v = hi
        elif v < lo:
            v = lo
        x[c] = v + p[1 + w + c] * u[c]


class DiscreteIntegrator(Block):
    """Discrete-time integrator ``y ~ gain * integral of u dt``, optionally saturated.

    With ``T`` the block period, ``K = gain``, ``y[-1] = initial``, ``u[-1] = 0``::

        forward:      y[k] = y[k-1] + K T u[k-1]               K T / (z - 1), no feedthrough
        backward:     y[k] = y[k-1] + K T u[k]                 K T z / (z - 1)
        trapezoidal:  y[k] = y[k-1] + K T (u[k] + u[k-1]) / 2   (K T / 2)(z + 1)/(z - 1)

    so forward gives ``y[0] = initial``, backward ``y[0] = initial + K T u[0]``.
    With limits, each right-hand side is clipped to ``[lower, upper]`` before it
    becomes ``y[k]`` (a saturating integrator: it never winds up beyond the
    limits, and leaves a limit as soon as ``u`` changes sign).

    Ports: input ``u``, output ``y``, any width (element-wise; inherited unless
    ``width``, a vector ``initial`` or vector limits/gain fix it). Parameters
    ``gain``, ``lower``, ``upper`` (scalars or per channel). State ``s``: ``y[k-1]``
    plus, for the trapezoidal rule, ``K T u[k-1] / 2`` (for forward Euler, the
    next output before clipping). ``lti()`` (limits infinite): ``(I, K T I, I, c I, T)``
    with ``c = 0, K T, K T / 2``.
    """

    output = staticmethod(_integrator_output)
    update = staticmethod(_integrator_update)

    METHODS = ("forward", "backward", "trapezoidal")

    def __init__(self, gain=1.0, method: str = "forward", initial=0.0, lower=-math.inf, upper=math.inf,
                 width: int | None = None, **kw):
        super().__init__(**kw)
        if method not in self.METHODS:
            raise ValueError(f"DiscreteIntegrator method must be one of {self.METHODS}, got {method!r}")
        self.method = method
        arrays = {name: _channel_values("DiscreteIntegrator", name, v)
                  for name, v in dict(gain=gain, lower=lower, upper=upper).items()}
        init = _channel_values("DiscreteIntegrator", "initial", initial)
        _check_finite("DiscreteIntegrator", "initial", init)
        w = _common_width("DiscreteIntegrator", width, {**arrays, "initial": init})
        self._check(arrays, w or 1)
        self._initial = init
        for name, arr in arrays.items():
            self.declare_param(name, arr)
        self.declare_input("u", w)
        self.declare_output("y", w)
        if method == "forward":
            self.declare_no_feedthrough()

    @staticmethod
    def _check(values, w: int) -> None:
        _check_finite("DiscreteIntegrator", "gain", values["gain"])
        _check_limits("DiscreteIntegrator", values["lower"], values["upper"], w)

    def configure(self, dt):
        w = self.output_width("y")
        init = _broadcast(self._initial, w)
        lo, hi = _broadcast(self.params["lower"], w), _broadcast(self.params["upper"], w)
        if np.any(init < lo) or np.any(init > hi):
            raise ValueError(
                f"DiscreteIntegrator initial {init.tolist()} lies outside [lower, upper] = [{lo.tolist()}, {hi.tolist()}]"
            )
        self.declare_state("s", init)

    def _coefficients(self, values, T):
        w = self.outputs["y"].width or 1
        self._check(values, w)
        KT = _broadcast(values["gain"], w) * T
        if self.method == "forward":
            c_out, c_upd = np.zeros(w), KT
        elif self.method == "backward":
            c_out, c_upd = KT, np.zeros(w)
        else:
            c_out, c_upd = 0.5 * KT, 0.5 * KT
        return c_out, c_upd, _broadcast(values["lower"], w), _broadcast(values["upper"], w)

    def pack_params(self, values, dt):
        ft = 0.0 if self.method == "forward" else 1.0
        return np.concatenate([[ft], *self._coefficients(values, self.period(dt))])

    def lti(self, dt: float | None = None):
        """``s[k+1] = s + K T u``, ``y = s + c u``; None if a limit is finite."""
        if np.any(np.isfinite(self.params["lower"])) or np.any(np.isfinite(self.params["upper"])):
            return None
        T = require_period(self, dt)
        w = self.outputs["y"].width
        if w is None:
            raise ValueError("DiscreteIntegrator.lti(): the width is inherited and not known yet; compile first or give width=")
        KT = _broadcast(self.params["gain"], w) * T
        c = {"forward": 0.0, "backward": 1.0, "trapezoidal": 0.5}[self.method] * KT
        eye = np.eye(w)
        return StateSpaceLTI(eye.copy(), np.diag(KT), eye.copy(), np.diag(c), T)
