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

from . import checks
from .base import Block, StateSpaceLTI, as_float_array
from .filters import require_period
from .layout import Fields

__all__ = ["PID", "DiscreteIntegrator", "default_tracking_gain"]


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


# -- PID ----------------------------------------------------------------------------------
# The kernel's p is one row of _PID_CHANNEL per coefficient, w entries each (field f of channel
# c at f * w + c); a bumpless PID (track= or reset=) has the _BUMPLESS_HEADER in front and the
# extra per-channel field "tracking". For Nf = inf: kd Nf -> kd / T, a = 0, 1 / (1 + Nf T) -> 1.

_PID_CHANNEL = Fields("PID coefficients (one row of w per field)", ("kp", 1), ("ki_T", 1), ("kd_Nf", 1),
                      ("a", 1), ("inverse", 1), ("lower", 1), ("upper", 1))
_C = _PID_CHANNEL.at
# The PID kernels index p with these ints, not with _C's fields: in W1 the specialized loop ran 1.24x
# slower reading the namedtuple's fields (numba did not fold them there); plain int globals it folds.
_KP = int(_C.kp)
_KIT = int(_C.ki_T)
_KDNF = int(_C.kd_Nf)
_A = int(_C.a)
_INV = int(_C.inverse)
_LO = int(_C.lower)
_HI = int(_C.upper)
_PID_STATE = Fields("PID state (one row of w per field)", ("i", 1), ("e_prev", 1), ("d_prev", 1))
_S = _PID_STATE.at
_S_ROWS = _PID_STATE.size

_BUMPLESS_HEADER = Fields("bumpless PID header", ("has_track", 1), ("has_reset", 1))
_B = _BUMPLESS_HEADER.at
_BUMPLESS_CHANNEL = Fields("bumpless PID coefficients (one row of w per field)", *(
    (name, 1) for name in _PID_CHANNEL.names), ("tracking", 1))
_BC = _BUMPLESS_CHANNEL.at
_BH = _BUMPLESS_HEADER.size


@njit(cache=True)
def _pid_output(k, x, u, p, y):
    w = y.size
    for c in range(w):
        e = u[c]
        d = (p[_A * w + c] * x[_S.d_prev * w + c] + p[_KDNF * w + c] * (e - x[_S.e_prev * w + c])) * p[_INV * w + c]
        v = p[_KP * w + c] * e + x[_S.i * w + c] + d
        lo = p[_LO * w + c]
        hi = p[_HI * w + c]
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
        d = (p[_A * w + c] * x[_S.d_prev * w + c] + p[_KDNF * w + c] * (e - x[_S.e_prev * w + c])) * p[_INV * w + c]
        v = p[_KP * w + c] * e + x[_S.i * w + c] + d
        blocked = (v > p[_HI * w + c] and e > 0.0) or (v < p[_LO * w + c] and e < 0.0)
        if not blocked:
            x[_S.i * w + c] = x[_S.i * w + c] + p[_KIT * w + c] * e
        x[_S.e_prev * w + c] = e
        x[_S.d_prev * w + c] = d


@njit(cache=True)
def _bumpless_output(k, x, u, p, y):
    w = y.size
    has_track = p[_B.has_track] != 0.0
    at_reset = w + w if has_track else w
    reset = p[_B.has_reset] != 0.0 and u[at_reset] != 0.0
    for c in range(w):
        i = 0.0 if reset else x[_S.i * w + c]
        ep = 0.0 if reset else x[_S.e_prev * w + c]
        dp = 0.0 if reset else x[_S.d_prev * w + c]
        e = u[c]
        d = (p[_BH + _A * w + c] * dp + p[_BH + _KDNF * w + c] * (e - ep)) * p[_BH + _INV * w + c]
        v = p[_BH + _KP * w + c] * e + i + d
        lo = p[_BH + _LO * w + c]
        hi = p[_BH + _HI * w + c]
        if v > hi:
            v = hi
        elif v < lo:
            v = lo
        y[c] = v


@njit(cache=True)
def _bumpless_update(k, x, u, p):
    w = x.size // _S_ROWS
    has_track = p[_B.has_track] != 0.0
    at_reset = w + w if has_track else w
    reset = p[_B.has_reset] != 0.0 and u[at_reset] != 0.0
    for c in range(w):
        i = 0.0 if reset else x[_S.i * w + c]
        ep = 0.0 if reset else x[_S.e_prev * w + c]
        dp = 0.0 if reset else x[_S.d_prev * w + c]
        e = u[c]
        d = (p[_BH + _A * w + c] * dp + p[_BH + _KDNF * w + c] * (e - ep)) * p[_BH + _INV * w + c]
        v = p[_BH + _KP * w + c] * e + i + d
        if has_track:
            i = i + p[_BH + _KIT * w + c] * e + p[_BH + _BC.tracking * w + c] * (u[w + c] - v)
        elif not ((v > p[_BH + _HI * w + c] and e > 0.0) or (v < p[_BH + _LO * w + c] and e < 0.0)):
            i = i + p[_BH + _KIT * w + c] * e
        x[_S.i * w + c] = i
        x[_S.e_prev * w + c] = e
        x[_S.d_prev * w + c] = d


def _tracking_coefficient(kt: np.ndarray, T: float) -> np.ndarray:
    """``kt T / (1 + kt T)`` (backward Euler of ``di/dt = kt (track - v)``; 1 for kt = inf)."""
    kt = np.asarray(kt, dtype=np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(np.isinf(kt), 1.0, kt * T / (1.0 + kt * T))


def default_tracking_gain(kp, ki, kd) -> np.ndarray:
    """Astrom and Hagglund's back-calculation gain ``kt = 1 / Tt`` in 1/s, per channel.

    ``Tt = sqrt(Ti Td)`` with ``Ti = kp / ki``, ``Td = kd / kp``, i.e. ``kt = sqrt(ki / kd)``,
    when ``kd != 0``; ``Tt = Ti``, ``kt = ki / kp``, for a PI (inf when ``kp = 0``: the
    integrator follows the applied signal in one tick). Magnitudes, so reverse-acting
    gains work too. ValueError where ``ki = 0`` (no integral action to track).
    """
    kp, ki, kd = (np.abs(np.asarray(v, dtype=np.float64)) for v in (kp, ki, kd))
    if np.any(ki == 0.0):
        raise ValueError("PID kt: the default tracking gain 1/sqrt(Ti Td) (1/Ti for a PI) needs ki != 0 on every "
                         f"channel, got ki={np.asarray(ki).tolist()}; give kt= explicitly (1/s)")
    with np.errstate(divide="ignore"):
        return np.where(kd > 0.0, np.sqrt(ki / np.where(kd > 0.0, kd, 1.0)), ki / kp)


def _pid_coefficients(kp, ki, kd, nf, lower, upper, T: float) -> list[float] | None:
    """The PID's packed parameters from per-channel lists of floats; None if a value is out of range."""
    finite = math.isfinite
    out_kit, out_kdnf, out_a, out_inv = [], [], [], []
    for c in range(len(kp)):
        if not (finite(kp[c]) and finite(ki[c]) and finite(kd[c]) and nf[c] > 0.0):
            return None
        lo, hi = lower[c], upper[c]
        if not lo <= hi or lo == math.inf or hi == -math.inf:
            return None
        kit = ki[c] * T
        if finite(nf[c]):
            kdnf, a, inv = kd[c] * nf[c], 1.0, 1.0 / (1.0 + nf[c] * T)
        else:
            kdnf, a, inv = kd[c] / T, 0.0, 1.0
        if not (finite(kit) and finite(kdnf) and finite(inv)):
            return None
        out_kit.append(kit)
        out_kdnf.append(kdnf)
        out_a.append(a)
        out_inv.append(inv)
    return [*kp, *out_kit, *out_kdnf, *out_a, *out_inv, *lower, *upper]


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

    Bumpless transfer (for a controller that is switched in and out):

    * ``track=True`` declares the input ``track`` (width w): the signal actually
      applied to the plant. The integrator is then driven by back-calculation
      instead of conditional integration::

          i[k+1] = i[k] + ki T e[k] + g (track[k] - v[k]),   g = kt T / (1 + kt T)

      the backward-Euler step of ``di/dt = ki e + kt (track - v)`` (``g = 1`` for
      ``kt = inf``: ``v`` meets ``track`` after one tick). An idle PID so follows the
      applied signal and taking over makes no jump; while it is in the loop, with
      ``track`` = its own saturated output, the same term is its anti-windup.
      ``kt`` [1/s] is a parameter (``set_param``); default Astrom and Hagglund's
      ``1/sqrt(Ti Td) = sqrt(ki/kd)``, ``1/Ti = ki/kp`` for a PI
      (:func:`default_tracking_gain`, computed from the gains given here).
      ``track`` does not feed through to ``y``, so ``pid.y -> switch -> pid.track``
      is no algebraic loop.
    * ``reset=True`` declares the input ``reset`` (width 1): at every tick it is
      nonzero the states return to ``i = e_prev = d_prev = 0`` before that tick's
      output is computed (``reset`` feeds through to ``y``).

    Ports: input ``u`` (the error), output ``y`` (direct feedthrough), any width,
    element-wise; ``track`` and ``reset`` as above. Parameters, each a scalar or one
    value per channel: ``kp`` [output / error], ``ki`` [output / (error s)], ``kd``
    [output s / error], ``derivative_filter`` [rad/s, > 0 or inf], ``lower``,
    ``upper`` [output units, default -inf / +inf], ``kt`` [1/s, >= 0 or inf; with
    track]. All changeable by ``set_param``; coefficients that overflow (``ki T``,
    ``kd Nf``, ``kd / T``) are refused naming the parameters. States ``i``,
    ``e_prev``, ``d_prev`` (w each). ``lti()`` (both limits infinite, neither
    option) has exactly these states.
    """

    _FIELDS = ("kp", "ki", "kd", "derivative_filter", "lower", "upper")

    def __init__(self, kp=1.0, ki=0.0, kd=0.0, derivative_filter=math.inf, lower=-math.inf, upper=math.inf,
                 width: int | None = None, *, track: bool = False, kt=None, reset: bool = False, **kw):
        super().__init__(**kw)
        values = {
            "kp": kp, "ki": ki, "kd": kd, "derivative_filter": derivative_filter, "lower": lower, "upper": upper,
        }
        self.track = _flag("PID", "track", track)
        self.reset = _flag("PID", "reset", reset)
        if kt is not None and not self.track:
            raise ValueError(f"PID kt applies with track=True only, got kt={kt!r}")
        arrays = {name: _channel_values("PID", name, v) for name, v in values.items()}
        if self.track:
            arrays["kt"] = _kt("PID", default_tracking_gain(arrays["kp"], arrays["ki"], arrays["kd"])
                               if kt is None else kt)
        w = _common_width("PID", width, arrays)
        self._check(arrays, w or 1)
        for name, arr in arrays.items():
            self.declare_param(name, arr)
        self.declare_input("u", w)
        if self.track:
            self.declare_input("track", w)
        if self.reset:
            self.declare_input("reset", 1)
        self.declare_output("y", w)
        if self.track or self.reset:
            self.declare_direct_feedthrough(("u", "y"), *((("reset", "y"),) if self.reset else ()))

    @property
    def output(self):
        return _bumpless_output if (self.track or self.reset) else _pid_output

    @property
    def update(self):
        return _bumpless_update if (self.track or self.reset) else _pid_update

    @staticmethod
    def _check(values, w: int) -> None:
        for name in ("kp", "ki", "kd"):
            checks.finite_array(f"PID {name}", values[name])
        nf = np.asarray(values["derivative_filter"])
        if np.any(~(nf > 0)):
            raise ValueError(
                f"PID derivative_filter must be positive (rad/s) or inf (no filter), got {nf.tolist()}"
            )
        checks.limits("PID", values["lower"], values["upper"], w)
        if "kt" in values:
            _kt("PID", values["kt"])

    def configure(self, dt):
        w = self.output_width("y")
        for name in _PID_STATE.names:          # one row of w per field
            self.declare_state(name, np.zeros(w))

    def _coefficients(self, values, T):
        w = self.outputs["y"].width or 1
        self._check(values, w)
        kp, ki, kd, nf = (_broadcast(values[n], w) for n in ("kp", "ki", "kd", "derivative_filter"))
        filtered = np.isfinite(nf)
        with np.errstate(over="ignore", invalid="ignore"):
            kdnf = np.where(filtered, kd * np.where(filtered, nf, 0.0), kd / T)
            den = np.where(filtered, 1.0 + np.where(filtered, nf, 0.0) * T, 1.0)
            kit = ki * T
        a = np.where(filtered, 1.0, 0.0)
        if not np.isfinite(kit).all():
            raise ValueError(f"PID ki * T = {kit.tolist()} is not finite (ki={ki.tolist()}, T={T:g} s); "
                             "give a smaller ki")
        if not np.isfinite(kdnf).all() or not np.isfinite(den).all():
            what = "kd * derivative_filter" if np.any(filtered) else "kd / T"
            raise ValueError(f"PID {what} is not finite (kd={kd.tolist()}, derivative_filter={nf.tolist()}, "
                             f"T={T:g} s): the derivative coefficient overflows; give a smaller kd or "
                             "derivative_filter")
        return kp, kit, kdnf, a, den, _broadcast(values["lower"], w), _broadcast(values["upper"], w)

    def pack_params(self, values, dt):
        """The kernel's coefficients, computed with Python floats per channel (a few microseconds).

        Any value that is not a finite-where-required scalar or w-vector, limits out of
        order, or a derived coefficient that overflows goes through :meth:`_coefficients`,
        which raises the ValueError naming it.
        """
        T = self.period(dt)
        w = self.outputs["y"].width or 1
        if self.track or self.reset:
            kp, kit, kdnf, a, den, lo, hi = self._coefficients(values, T)
            kt = _broadcast(values["kt"], w) if self.track else np.zeros(w)
            header = _BUMPLESS_HEADER.pack(has_track=float(self.track), has_reset=float(self.reset))
            return np.concatenate([header, kp, kit, kdnf, a, 1.0 / den, lo, hi, _tracking_coefficient(kt, T)])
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
        """The unsaturated PID over states ``[i, e_prev, d_prev]``; None if a limit is finite or with track/reset."""
        if self.track or self.reset:
            return None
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


def _flag(owner: str, field: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{owner} {field} must be True or False, got {value!r}")
    return bool(value)


def _kt(owner: str, value) -> np.ndarray:
    arr = _channel_values(owner, "kt", value)
    if np.any(~(arr >= 0)):
        raise ValueError(f"{owner} kt must be >= 0 (1/s) or inf, got {np.asarray(arr).tolist()}")
    return arr


# -- discrete integrator ----------------------------------------------------------------
# p is the _INTEGRATOR_HEADER, then one row of w per field of _INTEGRATOR_CHANNEL
# (field f of channel c at header + f * w + c). y = clip(s + c_out u, lower, upper);
# s <- y + c_upd u (+ g (track - y) with track).

_INTEGRATOR_HEADER = Fields("DiscreteIntegrator header", ("feedthrough", 1), ("has_track", 1), ("has_reset", 1))
_IHD = _INTEGRATOR_HEADER.at
_IH = _INTEGRATOR_HEADER.size
_INTEGRATOR_CHANNEL = Fields("DiscreteIntegrator coefficients (one row of w per field)", ("c_out", 1),
                             ("c_upd", 1), ("lower", 1), ("upper", 1), ("tracking", 1), ("initial", 1))
_IC = _INTEGRATOR_CHANNEL.at


@njit(cache=True)
def _integrator_output(k, x, u, p, y):
    w = y.size
    ft = p[_IHD.feedthrough] != 0.0
    at_reset = w + w if p[_IHD.has_track] != 0.0 else w
    reset = p[_IHD.has_reset] != 0.0 and u[at_reset] != 0.0
    for c in range(w):
        v = p[_IH + _IC.initial * w + c] if reset else x[c]
        if ft:
            v = v + p[_IH + _IC.c_out * w + c] * u[c]
        lo = p[_IH + _IC.lower * w + c]
        hi = p[_IH + _IC.upper * w + c]
        if v > hi:
            v = hi
        elif v < lo:
            v = lo
        y[c] = v


@njit(cache=True)
def _integrator_update(k, x, u, p):
    w = x.size
    has_track = p[_IHD.has_track] != 0.0
    at_reset = w + w if has_track else w
    reset = p[_IHD.has_reset] != 0.0 and u[at_reset] != 0.0
    for c in range(w):
        s = p[_IH + _IC.initial * w + c] if reset else x[c]
        v = s + p[_IH + _IC.c_out * w + c] * u[c]
        lo = p[_IH + _IC.lower * w + c]
        hi = p[_IH + _IC.upper * w + c]
        if v > hi:
            v = hi
        elif v < lo:
            v = lo
        if has_track:
            v = v + p[_IH + _IC.tracking * w + c] * (u[w + c] - v)
        x[c] = v + p[_IH + _IC.c_upd * w + c] * u[c]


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

    Bumpless options, as :class:`PID`'s: ``track=True`` declares the input
    ``track`` (w; no feedthrough) and adds ``g (track[k] - y[k])`` to the state's
    update, ``g = kt T / (1 + kt T)``, ``kt`` [1/s] a parameter, default inf
    (``g = 1``: the integrator takes the applied value in one tick);
    ``reset=True`` declares the input ``reset`` (width 1; feeds through): at every
    tick it is nonzero the state returns to ``initial`` before the output is computed.

    Ports: input ``u``, output ``y``, any width (element-wise; inherited unless
    ``width``, a vector ``initial`` or vector limits/gain fix it). Parameters
    ``gain``, ``lower``, ``upper`` (scalars or per channel) and ``kt`` (with track).
    State ``s``: ``y[k-1]`` plus, for the trapezoidal rule, ``K T u[k-1] / 2`` (for
    forward Euler, the next output before clipping). ``lti()`` (limits infinite, no
    option): ``(I, K T I, I, c I, T)`` with ``c = 0, K T, K T / 2``.
    """

    output = staticmethod(_integrator_output)
    update = staticmethod(_integrator_update)

    METHODS = ("forward", "backward", "trapezoidal")

    def __init__(self, gain=1.0, method: str = "forward", initial=0.0, lower=-math.inf, upper=math.inf,
                 width: int | None = None, *, track: bool = False, kt=None, reset: bool = False, **kw):
        super().__init__(**kw)
        if method not in self.METHODS:
            raise ValueError(f"DiscreteIntegrator method must be one of {self.METHODS}, got {method!r}")
        self.method = method
        self.track = _flag("DiscreteIntegrator", "track", track)
        self.reset = _flag("DiscreteIntegrator", "reset", reset)
        if kt is not None and not self.track:
            raise ValueError(f"DiscreteIntegrator kt applies with track=True only, got kt={kt!r}")
        arrays = {name: _channel_values("DiscreteIntegrator", name, v)
                  for name, v in dict(gain=gain, lower=lower, upper=upper).items()}
        if self.track:
            arrays["kt"] = _kt("DiscreteIntegrator", math.inf if kt is None else kt)
        init = _channel_values("DiscreteIntegrator", "initial", initial)
        checks.finite_array("DiscreteIntegrator initial", init)
        w = _common_width("DiscreteIntegrator", width, {**arrays, "initial": init})
        self._check(arrays, w or 1)
        self._initial = init
        for name, arr in arrays.items():
            self.declare_param(name, arr)
        self.declare_input("u", w)
        if self.track:
            self.declare_input("track", w)
        if self.reset:
            self.declare_input("reset", 1)
        self.declare_output("y", w)
        if method == "forward":
            if self.reset:
                self.declare_direct_feedthrough(("reset", "y"))
            else:
                self.declare_no_feedthrough()
        elif self.track or self.reset:
            self.declare_direct_feedthrough(("u", "y"), *((("reset", "y"),) if self.reset else ()))

    @staticmethod
    def _check(values, w: int) -> None:
        checks.finite_array("DiscreteIntegrator gain", values["gain"])
        checks.limits("DiscreteIntegrator", values["lower"], values["upper"], w)
        if "kt" in values:
            _kt("DiscreteIntegrator", values["kt"])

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
        with np.errstate(over="ignore"):
            KT = _broadcast(values["gain"], w) * T
        if not np.isfinite(KT).all():
            raise ValueError(f"DiscreteIntegrator gain * T = {KT.tolist()} is not finite (T={T:g} s); "
                             "give a smaller gain")
        if self.method == "forward":
            c_out, c_upd = np.zeros(w), KT
        elif self.method == "backward":
            c_out, c_upd = KT, np.zeros(w)
        else:
            c_out, c_upd = 0.5 * KT, 0.5 * KT
        return c_out, c_upd, _broadcast(values["lower"], w), _broadcast(values["upper"], w)

    def pack_params(self, values, dt):
        T = self.period(dt)
        w = self.outputs["y"].width or 1
        c_out, c_upd, lo, hi = self._coefficients(values, T)
        g = _tracking_coefficient(_broadcast(values["kt"], w), T) if self.track else np.zeros(w)
        header = _INTEGRATOR_HEADER.pack(feedthrough=0.0 if self.method == "forward" else 1.0,
                                         has_track=float(self.track), has_reset=float(self.reset))
        return np.concatenate([header, c_out, c_upd, lo, hi, g, _broadcast(self._initial, w)])

    def lti(self, dt: float | None = None):
        """``s[k+1] = s + K T u``, ``y = s + c u``; None if a limit is finite or with track/reset."""
        if self.track or self.reset:
            return None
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
