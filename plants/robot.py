"""The Cartesian robot: three decoupled prismatic axes with mass and friction, driven by force.

Each axis ``i`` (x, y, z) is a point mass on a rail::

    m_i dv_i/dt = sat(f_i) + f_ext,i - b_i v_i - Fc_i sgn(v_i)        dp_i/dt = v_i

with ``sat`` the actuator limit ``|f_i| <= force_limit_i``, ``b_i`` viscous
friction (N s/m), ``Fc_i`` Coulomb friction (N) and ``sgn`` set-valued at zero
(static friction holds anything up to ``Fc_i``). SI units: m, m/s, N, kg.

Integration scheme (one block period ``h = Block.period()``: the diagram's
base period by default; ``dt * rate`` in general, nesting and ``sample_time``
included): semi-implicit ("symplectic") Euler with the friction forces taken
implicitly, i.e. at the *new* velocity. Per axis, with
``F = sat(f) + f_ext`` held over the step::

    w      = m v_n + h F                       (momentum before friction)
    v_n+1  = 0                                 if |w| <= h Fc     (stick)
    v_n+1  = (w - h Fc sgn(w)) / (m + h b)     otherwise          (slip)
    p_n+1  = p_n + h v_n+1

This is the exact solution of ``m (v_n+1 - v_n) = h (F - b v_n+1 - Fc s)``,
``s in sgn(v_n+1)``, the standard time-stepping (Moreau-type) treatment of
Coulomb friction: no regularisation and no chatter. A sliding mass decelerates
by exactly ``h Fc / m`` per step and stops (``v = 0`` exactly) on the step
that would reverse it; a mass at rest stays at rest while ``|F| <= Fc``
(static friction equals kinetic friction). The viscous part is implicit,
hence stable for any ``h b / m``. Accuracy (first order in ``h``):

* constant force, no friction: ``v_n = F t / m`` exactly and
  ``p_n = F h^2 n (n + 1) / (2 m) = F t^2 / (2 m) + F h t / (2 m)``,
  i.e. a relative position error ``h / t``;
* viscous decay: ``v_n = v_0 (1 + h b / m)^-n`` versus ``v_0 exp(-b t / m)``,
  relative error about ``t h b^2 / (2 m^2)``;
* Coulomb stop from ``v_0``: ``v = 0`` reached at ``ceil(m |v_0| / (h Fc))``
  steps, i.e. within one step of ``m |v_0| / Fc``;
* a contact force computed from the robot's outputs at the same tick (a
  tissue ``f_ext = -k p - c v``) enters explicitly: for the spring this is
  symplectic Euler, stable for ``h sqrt(k / m) < 2`` (at ``h = 0.2 ms`` and
  ``m = 0.5 kg`` up to ``k = 5e7 N/m``, far above tissue at 1e3-5e3 N/m); the
  contact damping needs roughly ``h c / m < 2``.

Outputs come from the state only (no direct feedthrough), so the robot closes
loops through a controller or a tissue without a unit delay. The output at
tick ``k`` is the state after ``k`` steps (time ``k h``); the inputs read at
tick ``k`` drive the step from ``k h`` to ``(k + 1) h``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from palpate.blocks import checks
from palpate.blocks.base import Block, StateSpaceLTI, as_float_array
from palpate.blocks.filters import lti_period
from palpate.blocks.layout import Fields

__all__ = ["CartesianRobot"]


_PARAMS = Fields("CartesianRobot kernel parameters", ("h", 1), ("mass", 3), ("h_coulomb", 3), ("inv_mass_h_b", 3),
                 ("force_limit", 3))
_INPUTS = Fields("CartesianRobot inputs", ("f", 3), ("f_ext", 3))
_OUTPUTS = Fields("CartesianRobot outputs", ("p", 3), ("v", 3))
_STATE = Fields("CartesianRobot state", ("p", 3), ("v", 3))
_P = _PARAMS.at
_U = _INPUTS.at
_Y = _OUTPUTS.at
_X = _STATE.at


@njit(cache=True)
def _robot_output(k, x, u, p, y):
    for i in range(3):
        y[_Y.p + i] = x[_X.p + i]
        y[_Y.v + i] = x[_X.v + i]


@njit(cache=True)
def _robot_update(k, x, u, p):
    h = p[_P.h]
    for i in range(3):
        lim = p[_P.force_limit + i]
        f = u[_U.f + i]
        if f > lim:
            f = lim
        elif f < -lim:
            f = -lim
        w = p[_P.mass + i] * x[_X.v + i] + h * (f + u[_U.f_ext + i])
        hfc = p[_P.h_coulomb + i]
        if w > hfc:
            v = (w - hfc) * p[_P.inv_mass_h_b + i]
        elif w < -hfc:
            v = (w + hfc) * p[_P.inv_mass_h_b + i]
        else:
            v = 0.0
        x[_X.v + i] = v
        x[_X.p + i] += h * v


class CartesianRobot(Block):
    """Three decoupled force-driven axes with mass, viscous and Coulomb friction, and a force limit.

    Ports:
        inputs ``f`` (3, N): actuator force command, saturated at ``force_limit``;
        ``f_ext`` (3, N): external force on the end effector (e.g. the tissue contact force).
        outputs ``p`` (3, m) and ``v`` (3, m/s): the state (no direct feedthrough).

    Parameters (each a scalar, shared by the axes, or 3 per-axis values; changeable
    with ``sim.set_param("robot.mass", ...)`` without recompiling):
        mass: moving mass per axis, kg (> 0).
        viscous: viscous friction, N s/m (>= 0; default 0).
        coulomb: Coulomb (dry) friction force, N (>= 0; default 0).
        force_limit: actuator saturation, N (> 0; default inf).

    State (initial values, not parameters): ``p`` = ``x0`` (m, default 0) and
    ``v`` = ``v0`` (m/s, default 0).

    Runs at the base rate by default (``rate=1``); its integration step is the
    block's period. Scheme and accuracy: see the module docstring.
    """

    output = staticmethod(_robot_output)
    update = staticmethod(_robot_update)

    def __init__(self, mass, viscous=0.0, coulomb=0.0, force_limit=np.inf, x0=None, v0=None, **kw):
        super().__init__(**kw)
        name = "CartesianRobot"
        self.declare_param("mass", checks.per_axis(f"{name} mass", mass, minimum=0))
        self.declare_param("viscous", checks.per_axis(f"{name} viscous", viscous, minimum=0, strict=False))
        self.declare_param("coulomb", checks.per_axis(f"{name} coulomb", coulomb, minimum=0, strict=False))
        self.declare_param("force_limit", checks.per_axis(f"{name} force_limit", force_limit, minimum=0, allow_inf=True))
        _INPUTS.declare_inputs(self, units={"f": "N", "f_ext": "N"})
        _OUTPUTS.declare_outputs(self, units={"p": "m", "v": "m/s"})
        _STATE.declare_states(self, p=self._initial("x0", x0), v=self._initial("v0", v0))
        self.declare_no_feedthrough()

    @staticmethod
    def _initial(field: str, value) -> np.ndarray:
        if value is None:
            return np.zeros(3)
        arr = np.atleast_1d(as_float_array(f"CartesianRobot {field}", value)).ravel()
        if arr.size not in (1, 3) or not np.isfinite(arr).all():
            raise ValueError(f"CartesianRobot {field} must be 3 finite numbers (or one), got {value!r}")
        return np.broadcast_to(arr, 3).copy()

    def pack_params(self, values, dt):
        name = "CartesianRobot"
        m = checks.per_axis(f"{name} mass", values["mass"], minimum=0)
        b = checks.per_axis(f"{name} viscous", values["viscous"], minimum=0, strict=False)
        fc = checks.per_axis(f"{name} coulomb", values["coulomb"], minimum=0, strict=False)
        lim = checks.per_axis(f"{name} force_limit", values["force_limit"], minimum=0, allow_inf=True)
        h = self.period(dt)
        return _PARAMS.pack(h=h, mass=m, h_coulomb=h * fc, inv_mass_h_b=1.0 / (m + h * b), force_limit=lim)

    def lti(self, dt: float | None = None):
        """The friction-free / viscous-only scheme as ``(A, B, C, D, h)`` over x = [p, v], u = [f, f_ext], y = [p, v].

        Per axis ``v+ = a v + c (f + f_ext)``, ``p+ = p + h v+`` with ``a = m / (m + h b)``,
        ``c = h / (m + h b)``. None when Coulomb friction is nonzero or the force
        limit is finite (the block is then not linear).
        """
        if (self.params["coulomb"] > 0).any() or np.isfinite(self.params["force_limit"]).any():
            return None
        h = lti_period(self, dt)
        if h is True:
            raise ValueError("CartesianRobot.lti() needs the step: compile the diagram first or pass dt=")
        m, b = self.params["mass"], self.params["viscous"]
        a = np.diag(m / (m + h * b))
        c = np.diag(h / (m + h * b))
        eye, zero = np.eye(3), np.zeros((3, 3))
        A = np.block([[eye, h * a], [zero, a]])
        B = np.block([[h * c, h * c], [c, c]])
        return StateSpaceLTI(A, B, np.eye(6), np.zeros((6, 6)), h)
