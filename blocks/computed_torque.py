"""Computed-torque (inverse-dynamics) control of decoupled Cartesian axes (paper Sec. 5, Spong et al.).

Per axis, for a plant ``m dv/dt = f - b v - Fc sgn(v) + f_ext`` (see
``palpate.plants.robot.CartesianRobot``)::

    f = m (a_d + kd (v_d - v) + kp (p_d - p)) + b v + Fc sat(v_c / eps) + f_extra

``a_d + kd (v_d - v) + kp (p_d - p)`` is the commanded acceleration; the model
terms ``b v`` (viscous, on the measured velocity: exact cancellation) and
``Fc sat(v_c / eps)`` (Coulomb) cancel the plant's friction, so with a perfect
model, continuous time and ``f_extra = f_ext = 0`` the error ``e = p_d - p``
obeys ``e'' + kd e' + kp e = 0``: a second-order system with natural frequency
``omega_n = sqrt(kp)`` (rad/s) and damping ratio ``zeta = kd / (2 sqrt(kp))``.
``kp`` is in 1/s^2 and ``kd`` in 1/s (they multiply the mass); use
:meth:`ComputedTorque.gains` / :meth:`ComputedTorque.critically_damped` to set them
from a bandwidth.

Coulomb compensation: ``sat(z) = clip(z, -1, 1)`` (``sgn`` when ``eps = 0``) of
``v_c``, the *desired* velocity by default (``coulomb_velocity="desired"``): a
feedforward that does not chatter when the measured velocity dithers around
zero (stiction, sensor noise), and that equals the plant's ``Fc sgn(v)``
whenever the robot moves in the commanded direction faster than ``eps``.
``coulomb_velocity="measured"`` uses ``v`` instead.

``f_extra`` is added unchanged: the force term of a hybrid force/motion
controller (e.g. the force-space command along the constraint normal).

The block is stateless and runs at 1 kHz by default (``sample_time=1e-3`` when
neither ``rate`` nor ``sample_time`` is given: ``rate=5`` on a 0.2 ms base
tick); its output is held between its ticks (zero-order hold), which is what
:func:`tracking_error_bound` and :func:`tracking_error_estimate` account for.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .base import Block
from .layout import Fields

__all__ = ["ComputedTorque", "tracking_error_bound", "tracking_error_estimate", "error_impulse_norms"]

_NAME = "ComputedTorque"
COULOMB_VELOCITIES = ("desired", "measured")


def _per_axis(field: str, value, *, positive: bool = False) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.array(value, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{_NAME} {field} must be a number or 3 numbers, got {value!r}") from exc
    if arr.ndim != 1 or arr.size not in (1, 3):
        raise ValueError(f"{_NAME} {field} must be a scalar or have 3 entries (x, y, z), got shape {arr.shape}")
    arr = np.broadcast_to(arr, 3).astype(np.float64).copy()
    if not np.isfinite(arr).all():
        raise ValueError(f"{_NAME} {field} must be finite, got {arr.tolist()}")
    if positive and (arr <= 0).any():
        raise ValueError(f"{_NAME} {field} must be positive, got {arr.tolist()}")
    if not positive and (arr < 0).any():
        raise ValueError(f"{_NAME} {field} must be non-negative, got {arr.tolist()}")
    return arr


@njit(cache=True, inline="always")
def coulomb_sign(v, eps):
    """The sign of velocity ``v`` (m/s) for Coulomb friction, linear within ``eps`` (m/s; 0: the plain sign)."""
    if eps > 0.0:
        return min(1.0, max(-1.0, v / eps))
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    return 0.0


_CT_INPUTS = Fields("ComputedTorque inputs", ("p_d", 3), ("v_d", 3), ("a_d", 3), ("p", 3), ("v", 3), ("f_extra", 3))
_CT_PARAMS = Fields("ComputedTorque kernel parameters", ("mass", 3), ("kp", 3), ("kd", 3), ("viscous", 3),
                    ("coulomb", 3), ("coulomb_smoothing", 1), ("measured", 1))
_U = _CT_INPUTS.at
_P = _CT_PARAMS.at


@njit(cache=True)
def _computed_torque_output(k, x, u, p, y):
    eps = p[_P.coulomb_smoothing]
    measured = p[_P.measured] != 0.0
    for i in range(3):
        acc = (u[_U.a_d + i] + p[_P.kd + i] * (u[_U.v_d + i] - u[_U.v + i])
               + p[_P.kp + i] * (u[_U.p_d + i] - u[_U.p + i]))
        vc = u[_U.v + i] if measured else u[_U.v_d + i]
        s = coulomb_sign(vc, eps)
        y[i] = p[_P.mass + i] * acc + p[_P.viscous + i] * u[_U.v + i] + p[_P.coulomb + i] * s + u[_U.f_extra + i]


class ComputedTorque(Block):
    """Computed-torque control of three decoupled axes with friction compensation and a hybrid force term.

    Ports (all width 3, SI units):
        inputs ``p_d`` (m), ``v_d`` (m/s), ``a_d`` (m/s^2): the desired motion;
        ``p`` (m), ``v`` (m/s): the measured robot state;
        ``f_extra`` (N): added to the output (hybrid force/motion control; connect a
        zero ``Constant`` when unused).
        output ``f`` (N): the actuator force command. Every input feeds through to it.

    Parameters (scalars or 3 per-axis values, changeable with ``set_param``):
        mass: model mass, kg (> 0).
        kp: position gain, 1/s^2 (>= 0); ``omega_n^2``.
        kd: velocity gain, 1/s (>= 0); ``2 zeta omega_n``.
        viscous: model viscous friction, N s/m (default 0).
        coulomb: model Coulomb friction, N (default 0).
        coulomb_smoothing: ``eps`` of the Coulomb compensation, m/s (scalar >= 0, default 1e-3).
    Fixed at construction: ``coulomb_velocity`` ``"desired"`` (default) or ``"measured"``.
    """

    output = staticmethod(_computed_torque_output)

    INPUTS = _CT_INPUTS.names

    def __init__(self, mass, kp, kd, viscous=0.0, coulomb=0.0, coulomb_smoothing=1e-3,
                 coulomb_velocity: str = "desired", *, rate=None, offset=0, sample_time=None):
        if rate is None and sample_time is None:
            sample_time = 1e-3
        super().__init__(rate=1 if rate is None else rate, offset=offset, sample_time=sample_time)
        if coulomb_velocity not in COULOMB_VELOCITIES:
            raise ValueError(f"{_NAME} coulomb_velocity must be one of {COULOMB_VELOCITIES}, got {coulomb_velocity!r}")
        self.coulomb_velocity = coulomb_velocity
        for field, value, positive in (("mass", mass, True), ("kp", kp, False), ("kd", kd, False),
                                       ("viscous", viscous, False), ("coulomb", coulomb, False)):
            self.declare_param(field, _per_axis(field, value, positive=positive))
        self.declare_param("coulomb_smoothing", self._smoothing(coulomb_smoothing))
        _CT_INPUTS.declare_inputs(self, units={"p_d": "m", "v_d": "m/s", "a_d": "m/s^2", "p": "m", "v": "m/s",
                                               "f_extra": "N"})
        self.declare_output("f", 3, unit="N")
        self.declare_direct_feedthrough(*[(name, "f") for name in self.INPUTS])

    @staticmethod
    def _smoothing(value) -> float:
        arr = np.array(value, dtype=np.float64)
        if arr.size != 1 or not np.isfinite(arr).all() or float(arr.reshape(-1)[0]) < 0:
            raise ValueError(f"{_NAME} coulomb_smoothing must be a non-negative velocity in m/s, got {value!r}")
        return float(arr.reshape(-1)[0])

    def pack_params(self, values, dt):
        parts = {f: _per_axis(f, values[f], positive=(f == "mass")) for f in ("mass", "kp", "kd", "viscous", "coulomb")}
        return _CT_PARAMS.pack(**parts, coulomb_smoothing=self._smoothing(values["coulomb_smoothing"]),
                               measured=1.0 if self.coulomb_velocity == "measured" else 0.0)

    # -- gains from a bandwidth ---------------------------------------------------------

    @staticmethod
    def gains(natural_frequency_hz, damping=1.0) -> tuple[np.ndarray, np.ndarray]:
        """``(kp, kd) = (omega_n^2, 2 zeta omega_n)`` with ``omega_n = 2 pi natural_frequency_hz``."""
        fn = np.asarray(natural_frequency_hz, dtype=np.float64)
        zeta = np.asarray(damping, dtype=np.float64)
        if not np.isfinite(fn).all() or (fn <= 0).any():
            raise ValueError(f"{_NAME} natural_frequency_hz must be positive, got {natural_frequency_hz!r}")
        if not np.isfinite(zeta).all() or (zeta < 0).any():
            raise ValueError(f"{_NAME} damping must be non-negative, got {damping!r}")
        wn = 2.0 * np.pi * fn
        return wn**2, 2.0 * zeta * wn

    @classmethod
    def critically_damped(cls, mass, natural_frequency_hz, damping=1.0, **kw) -> "ComputedTorque":
        """A controller whose error dynamics have ``natural_frequency_hz`` and ``damping`` (1: critical)."""
        kp, kd = cls.gains(natural_frequency_hz, damping)
        return cls(mass, kp, kd, **kw)


# -- the tracking-error bound ------------------------------------------------------------


def _trapezoid(f: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def error_impulse_norms(kp: float, kd: float) -> tuple[float, float]:
    """``(||g||_1, ||g'||_1)`` of the impulse response g of ``1 / (s^2 + kd s + kp)``.

    Closed forms at critical damping (``kd = 2 sqrt(kp)``, ``omega = sqrt(kp)``):
    ``g = t exp(-omega t)``, ``||g||_1 = 1 / omega^2 = 1 / kp``, ``||g'||_1 = 2 / (e omega)``;
    otherwise integrated numerically.
    """
    kp, kd = float(kp), float(kd)
    if kp <= 0 or kd <= 0:
        raise ValueError(f"error dynamics need kp > 0 and kd > 0 to be stable, got kp={kp}, kd={kd}")
    w = np.sqrt(kp)
    zeta = kd / (2.0 * w)
    if abs(zeta - 1.0) < 1e-12:
        return 1.0 / kp, 2.0 / (np.e * w)
    if zeta < 1.0:
        wd = w * np.sqrt(1.0 - zeta**2)
        t = np.linspace(0.0, 50.0 / (zeta * w), 400_001)
        decay = np.exp(-zeta * w * t)
        g = decay * np.sin(wd * t) / wd
        dg = decay * (np.cos(wd * t) - zeta * w * np.sin(wd * t) / wd)
    else:
        r1 = -w * (zeta - np.sqrt(zeta**2 - 1.0))
        r2 = -w * (zeta + np.sqrt(zeta**2 - 1.0))
        t = np.linspace(0.0, 50.0 / -r1, 400_001)
        g = (np.exp(r1 * t) - np.exp(r2 * t)) / (r1 - r2)
        dg = (r1 * np.exp(r1 * t) - r2 * np.exp(r2 * t)) / (r1 - r2)
    return _trapezoid(np.abs(g), t), _trapezoid(np.abs(dg), t)


def tracking_error_bound(amplitude: float, frequency: float, kp: float, kd: float, control_period: float,
                         robot_step: float, viscous_over_mass: float = 0.0) -> float:
    """Upper bound (m) on ``|p_d - p|`` for a sine ``p_d = A sin(Omega t)`` tracked from rest on the reference.

    Setting: one axis of :class:`palpate.plants.robot.CartesianRobot` (semi-implicit Euler
    at ``robot_step`` h) under this controller at ``control_period`` T with an
    exact model (mass and viscous friction compensated, no Coulomb friction, no
    external force), started on the reference (``p(0) = p_d(0)``, ``v(0) = v_d(0)``).

    Derivation, to first order in T and h. With continuous control the error
    ``e = p_d - p`` would stay 0. The sampled controller holds its force over T,
    which puts a disturbance ``d`` into ``e'' + kd e' + kp e = d``:

    * the held feedforward: ``|a_d(t) - a_d(t_k)| <= A Omega^3 T``;
    * the held viscous compensation: ``(b/m) |v(t) - v(t_k)| <= (b/m) T (A Omega^2 + ||e''||)``;
    * the held feedback: ``kp |e(t) - e(t_k)| + kd |e'(t) - e'(t_k)| <= T (kp ||e'|| + kd ||e''||)``.

    With g the impulse response of ``1 / (s^2 + kd s + kp)``, ``||e|| <= ||g||_1 ||d||``,
    ``||e'|| <= ||g'||_1 ||d||`` and ``||e''|| <= (1 + kd ||g'||_1 + kp ||g||_1) ||d||``
    (sup norms), so the terms in e give ``||d|| <= d0 + gamma ||d||`` with
    ``d0 = A Omega^3 T + (b/m) A Omega^2 T`` and
    ``gamma = T (kp ||g'||_1 + (kd + b/m)(1 + kd ||g'||_1 + kp ||g||_1))``; for gamma < 1
    (small gain) ``||d|| <= d0 / (1 - gamma)``.

    The Euler robot: with the acceleration constant over a step, Euler's position is
    the exact one plus ``(h/2)(v - v0)`` (``sum h^2 a_j / 2``), so the controller sees
    a position offset ``w = (h/2)(v - v0)``; the error on Euler's position becomes
    ``-(h/2) (g' + kd g) * v'`` (convolution), bounded by
    ``(h/2) (||g'||_1 + kd ||g||_1) A Omega^2`` (the plant's acceleration is about a_d's).

    Bound: ``||g||_1 d0 / (1 - gamma) + (h/2)(||g'||_1 + kd ||g||_1) A Omega^2 / (1 - gamma)``.
    Raises ValueError when gamma >= 1 (the gains are too high for the control rate to
    bound this way).
    """
    A, Om = abs(float(amplitude)), 2.0 * np.pi * float(frequency)
    T, h, bm = float(control_period), float(robot_step), float(viscous_over_mass)
    g1, dg1 = error_impulse_norms(kp, kd)
    acc_gain = 1.0 + kd * dg1 + kp * g1
    gamma = T * (kp * dg1 + (kd + bm) * acc_gain)
    if gamma >= 1.0:
        raise ValueError(f"small-gain factor {gamma:.3f} >= 1: kp, kd too high for a control period of {T} s")
    d0 = A * Om**3 * T + bm * A * Om**2 * T
    euler = 0.5 * h * (dg1 + kd * g1) * A * Om**2
    return (g1 * d0 + euler) / (1.0 - gamma)


def tracking_error_estimate(amplitude: float, frequency: float, kp: float, kd: float, control_period: float,
                            robot_step: float, viscous_over_mass: float = 0.0) -> float:
    """Steady-state amplitude (m) of ``p_d - p`` for ``p_d = A sin(Omega t)``, to first order in T and h.

    Same setting as :func:`tracking_error_bound`. Each discretization effect is an
    equivalent disturbance in ``e'' + kd e' + kp e = D``, evaluated on the reference
    (``v ~ v_d``, ``v' ~ a_d``, ``b/m = viscous_over_mass``):

    * the force held over the control period T acts on average T/2 late:
      ``D1 = (T/2) (j_d + (b/m) a_d)`` (the time derivative of the ideal force, over m);
    * the implicit viscous friction is evaluated at the end of each robot step h,
      half a step later than the step's mean velocity: ``D2 = (h/2) (b/m) a_d``;
    * Euler's position leads the exact one by ``(h/2)(v - v0)``:
      ``D3 = -(h/2) (kd a_d + j_d)`` (see :func:`tracking_error_bound`).

    With phasors ``a_d = -Omega^2 A``, ``j_d = -i Omega^3 A``, the estimate is
    ``|D1 + D2 + D3| / |kp - Omega^2 + i kd Omega|``. The ZOH delay and the Euler lead
    partly cancel (the jerk terms have weights ``(T - h)/2``), so running the
    controller faster than 1 kHz does not always shrink the error.
    """
    A, Om = abs(float(amplitude)), 2.0 * np.pi * float(frequency)
    T, h, bm = float(control_period), float(robot_step), float(viscous_over_mass)
    ad = -Om**2 * A
    jd = -1j * Om**3 * A
    D = 0.5 * T * (jd + bm * ad) + 0.5 * h * bm * ad - 0.5 * h * (kd * ad + jd)
    return float(abs(D / (kp - Om**2 + 1j * kd * Om)))
