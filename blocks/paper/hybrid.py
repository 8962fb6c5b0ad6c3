"""Hybrid force-motion control with inverse-dynamics compensation (paper Fig. 1, Eqs. 1-2).

:class:`HybridForceMotion` and its default gains (``FORCE_KP``, ``FORCE_KI``,
``FORCE_KV``, the force loop's PI and normal damping); SI units throughout.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..base import Block, as_float_array
from ..computed_torque import coulomb_sign
from ..layout import Fields
from .projections import _unit_normal, constraint_projection, motion_projection, surface_bases

__all__ = ["HybridForceMotion", "FORCE_KP", "FORCE_KI", "FORCE_KV", "HYBRID_MODES"]

FORCE_KP = 0.05
"""Proportional gain of the force loop, N of command per N of filtered force error."""
FORCE_KI = 2.0
"""Integral gain of the force loop, 1/s (N of command per N s of error)."""
FORCE_KV = 10.0
"""Velocity damping along the constrained direction, 1/s (times the mass: 5 N s/m at 0.5 kg)."""

APPROACH, FORCE_CONTROL, RETRACT = 0, 1, 2
HYBRID_MODES = {APPROACH: "approach", FORCE_CONTROL: "force control", RETRACT: "retract"}
"""The supervisor's modes, as the ``mode`` output reports them."""

_HYBRID_PARAMS = Fields(
    "HybridForceMotion kernel parameters", ("mass", 3), ("kp", 1), ("kd", 1), ("viscous", 3), ("coulomb", 3),
    ("coulomb_smoothing", 1), ("w", 3), ("w_bar", (3, 3)), ("force", 1), ("force_kp", 1), ("force_ki_T", 1),
    ("force_kv", 1), ("integral_limit", 1), ("force_limit", 1), ("approach_speed", 1), ("retract_speed", 1),
    ("contact_force", 1), ("release_force", 1), ("T", 1), ("has_force_offset", 1))
_HYBRID_INPUTS = Fields("HybridForceMotion inputs", ("p_d", 3), ("v_d", 3), ("a_d", 3), ("p", 3), ("v", 3),
                        ("f_sensed", 3))
_HYBRID_INPUTS_OFFSET = Fields("HybridForceMotion inputs (force_input=True)", *_HYBRID_INPUTS.sizes().items(),
                               ("force_offset", 1))
_HYBRID_OUTPUTS = Fields("HybridForceMotion outputs", ("f", 3), ("mode", 1), ("normal_force", 1),
                         ("motion_force", 3), ("scanning", 1))
_HYBRID_STATE = Fields("HybridForceMotion state", ("mode", 1), ("integral", 1), ("retractions", 1), ("w_ref", 1),
                       ("w_ref_valid", 1))
_HP = _HYBRID_PARAMS.at
_HP_ROW = _HYBRID_PARAMS.strides
_HU = _HYBRID_INPUTS.at
_HU_OFFSET = _HYBRID_INPUTS_OFFSET.at
_HY = _HYBRID_OUTPUTS.at
_HX = _HYBRID_STATE.at


@njit(cache=True)
def _hybrid_output(k, x, u, p, y):
    wf = 0.0
    vw = 0.0
    pw = 0.0
    mw = 0.0
    for i in range(3):
        w = p[_HP.w + i]
        wf += w * u[_HU.f_sensed + i]
        vw += w * u[_HU.v + i]
        pw += w * u[_HU.p + i]
        mw += p[_HP.mass + i] * w * w
    kp = p[_HP.kp]
    kd = p[_HP.kd]
    mode = int(x[_HX.mode])
    ref = x[_HX.w_ref] if x[_HX.w_ref_valid] != 0.0 else pw
    if mode == FORCE_CONTROL:
        fd = p[_HP.force] + u[_HU_OFFSET.force_offset] if p[_HP.has_force_offset] != 0.0 else p[_HP.force]
        e = fd - wf
        fw = -(fd + p[_HP.force_kp] * e + x[_HX.integral]) - mw * p[_HP.force_kv] * vw
    elif mode == APPROACH:
        fw = mw * (kp * (ref - pw) + kd * (-p[_HP.approach_speed] - vw))
    else:
        fw = mw * (kp * (ref - pw) + kd * (p[_HP.retract_speed] - vw))
    eps = p[_HP.coulomb_smoothing]
    for i in range(3):
        a_free = 0.0
        f_free = 0.0
        for j in range(3):
            om = p[_HP.w_bar + _HP_ROW.w_bar * i + j]
            a_free += om * (u[_HU.a_d + j] + kd * (u[_HU.v_d + j] - u[_HU.v + j]) + kp * (u[_HU.p_d + j] - u[_HU.p + j]))
            f_free += om * u[_HU.f_sensed + j]
        vi = u[_HU.v + i]
        s = coulomb_sign(vi, eps)
        y[_HY.f + i] = (p[_HP.mass + i] * a_free + fw * p[_HP.w + i]
                        + p[_HP.viscous + i] * vi + p[_HP.coulomb + i] * s)
        y[_HY.motion_force + i] = f_free
    y[_HY.mode] = x[_HX.mode]
    y[_HY.normal_force] = wf
    y[_HY.scanning] = 1.0 if mode == FORCE_CONTROL else 0.0


@njit(cache=True)
def _hybrid_update(k, x, u, p):
    wf = p[_HP.w] * u[_HU.f_sensed] + p[_HP.w + 1] * u[_HU.f_sensed + 1] + p[_HP.w + 2] * u[_HU.f_sensed + 2]
    pw = p[_HP.w] * u[_HU.p] + p[_HP.w + 1] * u[_HU.p + 1] + p[_HP.w + 2] * u[_HU.p + 2]
    if x[_HX.w_ref_valid] == 0.0:
        x[_HX.w_ref] = pw
        x[_HX.w_ref_valid] = 1.0
    mode = int(x[_HX.mode])
    if mode == FORCE_CONTROL:
        if wf > p[_HP.force_limit]:
            x[_HX.mode] = float(RETRACT)
            x[_HX.integral] = 0.0
            x[_HX.retractions] += 1.0
            x[_HX.w_ref] = pw
        else:
            fd = p[_HP.force] + u[_HU_OFFSET.force_offset] if p[_HP.has_force_offset] != 0.0 else p[_HP.force]
            i = x[_HX.integral] + p[_HP.force_ki_T] * (fd - wf)
            lim = p[_HP.integral_limit]
            if i > lim:
                i = lim
            elif i < -lim:
                i = -lim
            x[_HX.integral] = i
    elif mode == APPROACH:
        if wf >= p[_HP.contact_force]:
            x[_HX.mode] = float(FORCE_CONTROL)
            x[_HX.integral] = 0.0
        else:
            x[_HX.w_ref] -= p[_HP.approach_speed] * p[_HP.T]
    elif wf <= p[_HP.release_force]:
        x[_HX.mode] = float(APPROACH)
        x[_HX.w_ref] = pw
    else:
        x[_HX.w_ref] += p[_HP.retract_speed] * p[_HP.T]


class HybridForceMotion(Block):
    """Hybrid force-motion control with inverse-dynamics compensation (paper Fig. 1, Eqs. 1-2).

    A 3-axis Cartesian robot (``palpate.plants.CartesianRobot``) with an a-priori surface
    normal ``n``: ``(u, v, w) = tangent_frame(n)``, N and T of Eq. (2), and their
    translational projections ``W = Omega[:3, :3] = w w^T`` (force space) and
    ``W_bar = Omega_bar[:3, :3] = I - W`` (motion space). All SI: m, m/s, m/s^2, N, s.

    Exactly, at each of the block's ticks (1 kHz by default), with ``f`` the
    input ``f_sensed``, the filtered force sensor reading (the contact force *on* the probe),
    ``f_w = w . f`` (the normal force the probe applies, > 0 pressing),
    ``v_w = w . v`` and ``m_w = w^T M w``::

        a_m  = a_d + kd (v_d - v) + kp (p_d - p)                      motion law
        F_w  = -(F_d + kpf e + i) - m_w kvf v_w,  e = F_d - f_w       force control (PI, feedforward, damping)
             =  m_w (kp (r - p_w) + kd (-v_approach - v_w))           approach
             =  m_w (kp (r - p_w) + kd (+v_retract - v_w))            retract
        cmd  = M W_bar a_m + F_w w + b v + Fc sat(v / eps)            combined, inverse dynamics

    with ``p_w = w . p`` and ``r`` (state ``w_ref``) a reference along w that
    descends at ``approach_speed`` while approaching and rises at
    ``retract_speed`` while retracting (set to ``p_w`` when either starts, and
    at the first tick).
    ``M = diag(mass)``; ``b v + Fc sat(v / eps)`` cancels the robot's viscous
    and Coulomb friction like :class:`palpate.blocks.ComputedTorque` (on the measured
    velocity; ``sat`` is ``sgn`` for ``eps = 0``). The force in the motion space
    (the normal force's tangential part, friction) is not compensated: the
    motion loop rejects it as a disturbance, which is the effect of Fig. 2.

    Supervisor (state ``mode``, transitions in ``update``, on the filtered force
    of the same tick, so a new mode acts from the next tick):

    * approach (0): ``r <- r - approach_speed T``: the probe descends along -w under
      the motion law's stiffness while the motion space holds the path; -> force
      control when ``f_w >= contact_fraction F_d`` (integrator reset to 0).
    * force control (1): ``i <- clip(i + kif T e, -integral_limit, integral_limit)``
      (T the block period); -> retract when ``f_w > force_limit`` (integrator reset,
      ``retractions`` + 1).
    * retract (2): ``r <- r + retract_speed T``; -> approach when
      ``f_w <= release_fraction F_d`` (``r <- p_w``).

    Loss of contact in force control does not change the mode: the feedforward
    and the clamped integrator push the probe back down at no more than
    ``(F_d + kpf F_d + integral_limit) / (m_w kvf)``.

    Ports (inputs all width 3): ``p_d``, ``v_d``, ``a_d`` (the desired motion, only
    its motion-space part acts), ``p``, ``v`` (the robot state), ``f_sensed`` (N, the
    filtered force on the probe); with ``force_input=True`` also ``force_offset`` (width 1,
    N): then ``F_d`` in the force-control law and in the integrator's error above is
    ``force + force_offset`` (a time-varying set-point, e.g. a small excitation for
    estimating the contact while scanning), while the contact and release thresholds
    and ``force_limit`` stay on the parameter ``force``. Without it (the default) the
    block is exactly as before. Outputs: ``f`` (3, N, actuator command), ``mode`` (1),
    ``normal_force`` (1, N, ``f_w``), ``motion_force`` (3, N, ``W_bar f``: the
    force error in the motion space, whose desired value is 0), ``scanning``
    (1, 1.0 in force control: gates a path). ``mode`` and ``scanning`` come from
    the state (no feedthrough); every input feeds ``f``; ``f_sensed`` feeds
    ``normal_force`` and ``motion_force``.

    Parameters (all changeable with ``set_param`` between runs):
        mass (kg, 1 or 3 > 0), kp (1/s^2), kd (1/s): the motion law, like ComputedTorque;
        viscous (N s/m, 1 or 3), coulomb (N, 1 or 3), coulomb_smoothing (m/s): friction model;
        normal: the a-priori surface normal (3, any nonzero length; constant in the
            local frame, as in the paper);
        force: F_d, the desired normal force, N (> 0; the paper's 0.075);
        force_kp (N/N), force_ki (1/s), force_kv (1/s): the force loop
            (None: the module's ``FORCE_KP``, ``FORCE_KI``, ``FORCE_KV`` when the block is made);
        integral_limit: N (>= 0); force_limit: N (> force; the paper stayed under 0.15);
        approach_speed, retract_speed: m/s (> 0);
        contact_fraction (in (0, 1]) and release_fraction (in [0, contact_fraction)).
    State: ``mode`` (initial ``APPROACH`` or ``initial_mode``), ``integral`` (N),
    ``retractions`` (count), ``w_ref`` (m) and ``w_ref_valid`` (0 until the first tick).

    Default force gains (``FORCE_KP = 0.05``, ``FORCE_KI = 2 /s``, ``FORCE_KV = 10 /s``),
    chosen for 0.5 kg axes, 1 N s/m tissue damping and the paper's sensor chain
    (``palpate.diagrams.exploration.sensing``: 18.4 ms group delay, ~14 Hz low-pass, plus the 0.5 ms
    hold): over contact stiffness 10-5000 N/m the force loop ``(kpf + kif / s) G(s) H(s)``,
    ``G = (k + c s) / (m s^2 + (c + m kvf) s + k)``, ``H`` the chain's two moving
    averages and the hold, has a phase margin of at least about 50 degrees and a
    gain margin of about 11 dB (smallest at 5000 N/m, where the contact
    resonates at about 16 Hz; simulated through the whole chain, that loop turns
    unstable between 3 and 4 times these gains). The damping is kept low because
    it opposes the normal motion a scan needs on a curved surface (a force error
    ``m kvf v_w`` that only the integrator removes); the loop crosses over at
    about 1-3 rad/s: slow, but stable over the whole range. Change the three
    module-level defaults (or the parameters, per run) to retune.
    """

    output = staticmethod(_hybrid_output)
    update = staticmethod(_hybrid_update)

    INPUTS = _HYBRID_INPUTS.names

    def __init__(self, mass, kp, kd, normal=(0.0, 0.0, 1.0), force=0.075, force_kp=None, force_ki=None,
                 force_kv=None, integral_limit=0.15, force_limit=0.15, approach_speed=1e-3, retract_speed=2e-3,
                 contact_fraction=0.5, release_fraction=0.25, viscous=0.0, coulomb=0.0, coulomb_smoothing=1e-3,
                 initial_mode: int = APPROACH, *, force_input: bool = False, rate=None, offset=0, sample_time=None):
        if rate is None and sample_time is None:
            sample_time = 1e-3
        super().__init__(rate=1 if rate is None else rate, offset=offset, sample_time=sample_time)
        if initial_mode not in HYBRID_MODES:
            raise ValueError(f"HybridForceMotion initial_mode must be one of {HYBRID_MODES}, got {initial_mode!r}")
        values = dict(mass=mass, kp=kp, kd=kd, normal=normal, force=force,
                      force_kp=FORCE_KP if force_kp is None else force_kp,
                      force_ki=FORCE_KI if force_ki is None else force_ki,
                      force_kv=FORCE_KV if force_kv is None else force_kv,
                      integral_limit=integral_limit, force_limit=force_limit,
                      approach_speed=approach_speed, retract_speed=retract_speed, contact_fraction=contact_fraction,
                      release_fraction=release_fraction, viscous=viscous, coulomb=coulomb,
                      coulomb_smoothing=coulomb_smoothing)
        if not isinstance(force_input, bool):
            raise ValueError(f"HybridForceMotion force_input must be True or False, got {force_input!r}")
        self.force_input = force_input
        checked = self._check(values)
        for name, value in checked.items():
            self.declare_param(name, value)
        inputs = _HYBRID_INPUTS_OFFSET if force_input else _HYBRID_INPUTS
        inputs.declare_inputs(self, units={"p_d": "m", "v_d": "m/s", "a_d": "m/s^2", "p": "m", "v": "m/s",
                                           "f_sensed": "N", **({"force_offset": "N"} if force_input else {})})
        _HYBRID_OUTPUTS.declare_outputs(self, units={"f": "N", "normal_force": "N", "motion_force": "N"})
        self.declare_direct_feedthrough(*[(name, "f") for name in inputs.names],
                                        ("f_sensed", "normal_force"), ("f_sensed", "motion_force"))
        _HYBRID_STATE.declare_states(self, mode=float(initial_mode), integral=0.0, retractions=0.0, w_ref=0.0,
                                     w_ref_valid=0.0)

    @staticmethod
    def _check(values) -> dict[str, np.ndarray]:
        owner = "HybridForceMotion"

        def per_axis(field, positive=False):
            arr = np.atleast_1d(as_float_array(f"{owner} {field}", values[field])).reshape(-1)
            if arr.size not in (1, 3) or not np.isfinite(arr).all():
                raise ValueError(f"{owner} {field} must be one or 3 finite numbers (x, y, z), got {arr.tolist()}")
            arr = np.broadcast_to(arr, 3).astype(np.float64).copy()
            if (arr <= 0).any() if positive else (arr < 0).any():
                sign = "positive" if positive else "non-negative"
                raise ValueError(f"{owner} {field} must be {sign}, got {arr.tolist()}")
            return arr

        def scalar(field, lo=0.0, lo_open=False, hi=math.inf, hi_open=False):
            arr = as_float_array(f"{owner} {field}", values[field])
            if arr.size != 1:
                raise ValueError(f"{owner} {field} must be a scalar, got shape {arr.shape}")
            v = float(arr.reshape(-1)[0])
            low_bad = v <= lo if lo_open else v < lo
            high_bad = v >= hi if hi_open else v > hi
            if not math.isfinite(v) or low_bad or high_bad:
                interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
                raise ValueError(f"{owner} {field} must be a finite number in {interval}, got {v!r}")
            return np.array(v)

        out = {"mass": per_axis("mass", positive=True), "kp": scalar("kp"), "kd": scalar("kd")}
        try:
            _unit_normal(values["normal"])
        except ValueError as exc:
            raise ValueError(f"{owner} {exc}") from None
        out["normal"] = np.array(values["normal"], dtype=np.float64).reshape(3)
        out["force"] = scalar("force", lo_open=True)
        for field in ("force_kp", "force_ki", "force_kv", "integral_limit"):
            out[field] = scalar(field)
        out["force_limit"] = scalar("force_limit", lo=float(out["force"]), lo_open=True)
        out["approach_speed"] = scalar("approach_speed", lo_open=True)
        out["retract_speed"] = scalar("retract_speed", lo_open=True)
        out["contact_fraction"] = scalar("contact_fraction", lo_open=True, hi=1.0)
        out["release_fraction"] = scalar("release_fraction", hi=float(out["contact_fraction"]), hi_open=True)
        out["viscous"] = per_axis("viscous")
        out["coulomb"] = per_axis("coulomb")
        out["coulomb_smoothing"] = scalar("coulomb_smoothing")
        return out

    def projections(self, normal=None) -> tuple[np.ndarray, np.ndarray]:
        """``(W, W_bar)``: the translational 3 x 3 blocks of Omega and Omega_bar (default normal: the parameter)."""
        N, T = surface_bases(self.params["normal"] if normal is None else normal)
        return constraint_projection(N)[:3, :3], motion_projection(T)[:3, :3]

    def pack_params(self, values, dt):
        c = self._check(values)
        _, w_bar = self.projections(c["normal"])
        w = _unit_normal(c["normal"])
        F_d = float(c["force"])
        T = self.period(dt)
        return _HYBRID_PARAMS.pack(
            mass=c["mass"], kp=c["kp"], kd=c["kd"], viscous=c["viscous"], coulomb=c["coulomb"],
            coulomb_smoothing=c["coulomb_smoothing"], w=w, w_bar=w_bar, force=F_d, force_kp=c["force_kp"],
            force_ki_T=float(c["force_ki"]) * T, force_kv=c["force_kv"], integral_limit=c["integral_limit"],
            force_limit=c["force_limit"], approach_speed=c["approach_speed"], retract_speed=c["retract_speed"],
            contact_force=float(c["contact_fraction"]) * F_d, release_force=float(c["release_fraction"]) * F_d, T=T,
            has_force_offset=1.0 if self.force_input else 0.0)
