"""Continuous estimation of the normal contact while scanning: the regressor and the indentation correction
around a generic :class:`palpate.blocks.RLS` (beyond the paper: its future work, concurrent shape and stiffness).

Units: m, N, s, N/m, N s/m. Both blocks run at the controller's rate (1 kHz by default)
and read the filtered position ``p`` and the filtered force ``f`` of the rig (the robot
position and the sensor reading through the same 40-tap / decimate / 30-tap chain, so
the chain's delay is common to both and drops out of the regression).

The contact model along the a-priori normal w (unit, 3), exactly what is fitted::

    phi(t) = k (s0(t) - s(t)) - c s'(t)                                              (C1)

with ``s = w . p`` (m, the filtered probe position along w), ``phi = w . f`` (N, the
filtered normal force the probe applies, > 0 pressing), ``s0`` (m) the position along w
at which the force would vanish (the undeformed surface along w), ``k`` (N/m) the
stiffness and ``c`` (N s/m) the damping seen along w. For the Kelvin-Voigt tissue of
``palpate.plants.tissue`` with normal stiffness k_n and true normal n, and a contact
sliding along the tangent t with friction mu, (C1) holds with
``k = k_n (n . w)(n . w + mu t . w)`` (= k_n on a flat surface scanned along w = n) and
``s0 - s = delta / (n . w)``, delta the penetration along n: the indentation along w
is ``s0 - s = (phi + c s') / k`` whatever the contact's friction and tilt, which is
what the correction needs. ``s0`` changes as the probe moves over the surface; it is
removed, not fitted: the same high-pass H (4th-order Butterworth, cutoff f_c, zero
state at the gate's opening) applied to both sides of (C1) gives::

    H phi = -k H s - c H s' + k H s0,     H s0 ~ 0 (slow geometry: H annihilates polynomials of degree < 4)   (C2)

and :class:`NormalRegressor` feeds (C2) without the last term to the RLS, centred
on the previous tick so that s' is a central difference::

    h_k = [-(H s)_{k-1}, -((H s)_k - (H s)_{k-2}) / (2 T)],   z_k = (H phi)_{k-1},   theta = [k, c]   (C3)

An excitation in the force set-point (a sine well above the geometry's frequencies,
see ``palpate.diagrams.exploration.continuous_scan``) gives (C3) its information.
:class:`IndentationCorrection` then takes the indentation out of every point::

    delta_k = (phi_{k-1} + c^ s'_{k-1}) / k^,        surface point = p_{k-1} + delta_k w            (C4)

with ``k^, c^`` the RLS estimate. Its standard deviation, from the RLS covariance::

    var(delta) = (delta^2 var(k^) + s'^2 var(c^) + sigma_phi^2) / k^2,    var(theta^) = P_diag / (1 + lam)   (C5)

where P is the RLS covariance with measurement weight 1 / sigma_eq^2 (sigma_eq: the
white noise at the estimator's rate with the force noise's power density at the
excitation frequency), ``1 / (1 + lam)`` turns the exponentially weighted
information into the variance of the exponentially weighted estimate
(``var = P (sum lam^2a) / (sum lam^a) = P / (1 + lam)`` for a stationary regressor),
the k-c covariance is neglected (s and s' are in quadrature at the excitation's
frequency), and sigma_phi is the filtered force noise of the single sample phi_{k-1}.
The k^ error is common to the points of one forgetting window, the sigma_phi part
is correlated over the chain's ~30 ms.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import checks
from ..base import Block
from ..layout import Fields
from .projections import _unit_normal

__all__ = ["NormalRegressor", "IndentationCorrection", "highpass_sos", "HIGHPASS_ORDER"]

HIGHPASS_ORDER = 4
"""Order of the Butterworth high-pass H of (C2)."""
_SECTIONS = HIGHPASS_ORDER // 2

_SOS_FIELDS = Fields("second-order section", ("b0", 1), ("b1", 1), ("b2", 1), ("a1", 1), ("a2", 1))
"""A section as the kernel stores it: scipy's (b0, b1, b2, 1, a1, a2) without the leading 1 of a."""
_REG_PARAMS = Fields("NormalRegressor kernel parameters", ("w", 3), ("sos", (_SECTIONS, _SOS_FIELDS.size)), ("T", 1),
                     ("gate_force", 1), ("settle", 1))
_REG_INPUTS = Fields("NormalRegressor inputs", ("p", 3), ("f", 3), ("gate", 1))
_REG_OUTPUTS = Fields("NormalRegressor outputs", ("h", 2), ("z", 1), ("s", 1), ("phi", 1), ("s_dot", 1),
                      ("position", 3), ("valid", 1))
_REG_STATE = Fields("NormalRegressor state", ("hs", (_SECTIONS, 2)), ("hf", (_SECTIONS, 2)), ("s_ref", 1),
                    ("phi_ref", 1), ("open", 1), ("hs_1", 1), ("hs_2", 1), ("hf_1", 1), ("s_1", 1), ("s_2", 1),
                    ("phi_1", 1), ("p_1", 3), ("count", 1))
_RP = _REG_PARAMS.at
_RU = _REG_INPUTS.at
_RY = _REG_OUTPUTS.at
_RX = _REG_STATE.at
_RP_ROW = _REG_PARAMS.strides
_RX_ROW = _REG_STATE.strides
_SOS = _SOS_FIELDS.at


def highpass_sos(cutoff: float, sample_time: float) -> np.ndarray:
    """The second-order sections (``_SECTIONS`` x 6, scipy's layout) of H: Butterworth, order
    :data:`HIGHPASS_ORDER`, ``cutoff`` Hz, bilinear at ``sample_time`` s."""
    from scipy.signal import butter

    return butter(HIGHPASS_ORDER, cutoff, btype="highpass", fs=1.0 / sample_time, output="sos")


@njit(cache=True)
def _sos_step(p, off, x, xo, u, commit):
    """One sample through the cascaded sections (direct form II transposed); states committed if ``commit``."""
    y = u
    for j in range(_SECTIONS):
        s = off + _SOS.b0 + _RP_ROW.sos * j
        b0 = p[s]
        b1 = p[s + _SOS.b1]
        b2 = p[s + _SOS.b2]
        a1 = p[s + _SOS.a1]
        a2 = p[s + _SOS.a2]
        z = xo + _RX_ROW.hs * j
        z1 = x[z]
        z2 = x[z + 1]
        out = b0 * y + z1
        if commit:
            x[z] = b1 * y - a1 * out + z2
            x[z + 1] = b2 * y - a2 * out
        y = out
    return y


@njit(cache=True)
def _reg_now(x, u, p):
    """(s, phi, open, H s, H phi) at this tick, without changing the state."""
    s = 0.0
    phi = 0.0
    for i in range(3):
        s += p[_RP.w + i] * u[_RU.p + i]
        phi += p[_RP.w + i] * u[_RU.f + i]
    is_open = u[_RU.gate] >= 0.5
    if not is_open:
        return s, phi, False, 0.0, 0.0
    if x[_RX.open] == 0.0:
        return s, phi, True, 0.0, 0.0
    hs = _sos_step(p, _RP.sos, x, _RX.hs, s - x[_RX.s_ref], False)
    hf = _sos_step(p, _RP.sos, x, _RX.hf, phi - x[_RX.phi_ref], False)
    return s, phi, True, hs, hf


@njit(cache=True)
def _regressor_output(k, x, u, p, y):
    s, phi, is_open, hs, hf = _reg_now(x, u, p)
    T = p[_RP.T]
    count = x[_RX.count] + 1.0 if is_open else 0.0
    valid = is_open and count >= p[_RP.settle] and count >= 3.0 and x[_RX.phi_1] >= p[_RP.gate_force]
    if valid:
        y[_RY.h] = -x[_RX.hs_1]
        y[_RY.h + 1] = -(hs - x[_RX.hs_2]) / (2.0 * T)
        y[_RY.z] = x[_RX.hf_1]
    else:
        y[_RY.h] = np.nan
        y[_RY.h + 1] = np.nan
        y[_RY.z] = np.nan
    y[_RY.s] = x[_RX.s_1]
    y[_RY.phi] = x[_RX.phi_1]
    y[_RY.s_dot] = (s - x[_RX.s_2]) / (2.0 * T)
    for i in range(3):
        y[_RY.position + i] = x[_RX.p_1 + i]
    y[_RY.valid] = 1.0 if valid else 0.0


@njit(cache=True)
def _regressor_update(k, x, u, p):
    s, phi, is_open, _, _ = _reg_now(x, u, p)
    if is_open:
        if x[_RX.open] == 0.0:
            for i in range(4 * _SECTIONS):
                x[_RX.hs + i] = 0.0
            x[_RX.s_ref] = s
            x[_RX.phi_ref] = phi
            x[_RX.open] = 1.0
        hs = _sos_step(p, _RP.sos, x, _RX.hs, s - x[_RX.s_ref], True)
        hf = _sos_step(p, _RP.sos, x, _RX.hf, phi - x[_RX.phi_ref], True)
        x[_RX.count] += 1.0
    else:
        hs = 0.0
        hf = 0.0
        x[_RX.open] = 0.0
        x[_RX.count] = 0.0
    x[_RX.hs_2] = x[_RX.hs_1]
    x[_RX.hs_1] = hs
    x[_RX.hf_1] = hf
    x[_RX.s_2] = x[_RX.s_1]
    x[_RX.s_1] = s
    x[_RX.phi_1] = phi
    for i in range(3):
        x[_RX.p_1 + i] = u[_RU.p + i]


class NormalRegressor(Block):
    """The regressor (C3) of the module docstring for a 2-parameter :class:`palpate.blocks.RLS` (theta = [k, c]).

    Inputs: ``p`` (3, m: the filtered probe position), ``f`` (3, N: the filtered force on the
    probe), ``gate`` (1: 1.0 while the controller is in force control, e.g. its ``scanning``).
    The gate is open while ``gate >= 0.5``; at each opening H restarts from zero state on
    ``s - s_open`` and ``phi - phi_open`` (the values at the opening: H is linear, so
    (C2) is unchanged). A tick's regression is fed once the gate has been open for
    ``settle`` s (H's transient) and where ``phi_{k-1} >= gate_force`` (in contact);
    otherwise h and z are NaN (the RLS skips NaN rows without forgetting).

    Outputs (all for the previous tick k-1, the centre of the central difference):
    ``h`` (2: [-(H s), -(H s)'] in m and m/s), ``z`` (1, N: H phi), ``s`` (1, m), ``phi`` (1, N),
    ``s_dot`` (1, m/s: the central difference of s), ``position`` (3, m: p), ``valid`` (1: 1.0 when h and
    z are fed). Every input feeds every output directly.

    Parameters: ``normal`` (3, the a-priori normal w, any nonzero length), ``cutoff`` (Hz,
    the high-pass of (C2); below the excitation, above the geometry), ``gate_force`` (N,
    >= 0), ``settle`` (s, >= 0).
    """

    output = staticmethod(_regressor_output)
    update = staticmethod(_regressor_update)

    def __init__(self, normal, cutoff: float, gate_force: float = 0.0, settle: float = 1.0, *, sample_time=None,
                 rate=None, offset=0):
        if rate is None and sample_time is None:
            sample_time = 1e-3
        super().__init__(rate=1 if rate is None else rate, offset=offset, sample_time=sample_time)
        try:
            _unit_normal(normal)
        except ValueError as exc:
            raise ValueError(f"NormalRegressor {exc}") from None
        self.declare_param("normal", np.array(normal, dtype=np.float64).reshape(3))
        self.declare_param("cutoff", checks.positive("NormalRegressor cutoff", cutoff))
        self.declare_param("gate_force", checks.non_negative("NormalRegressor gate_force", gate_force))
        self.declare_param("settle", checks.non_negative("NormalRegressor settle", settle))
        _REG_INPUTS.declare_inputs(self, units={"p": "m", "f": "N"})
        _REG_OUTPUTS.declare_outputs(self, nonfinite=("h", "z"))
        self.declare_direct_feedthrough(*[(i, o) for i in _REG_INPUTS.names for o in _REG_OUTPUTS.names])
        _REG_STATE.declare_states(self, hs=np.zeros(2 * _SECTIONS), hf=np.zeros(2 * _SECTIONS), s_ref=0.0,
                                  phi_ref=0.0, open=0.0, hs_1=0.0, hs_2=0.0, hf_1=0.0, s_1=0.0, s_2=0.0, phi_1=0.0,
                                  p_1=np.zeros(3), count=0.0)

    def pack_params(self, values, dt):
        T = self.period(dt)
        cutoff = float(values["cutoff"])
        if not 0.0 < cutoff < 0.5 / T:
            raise ValueError(f"NormalRegressor cutoff must be in (0, {0.5 / T:g}) Hz at period {T:g} s, got {cutoff!r}")
        sos = highpass_sos(cutoff, T)
        coefficients = np.concatenate([[r[0], r[1], r[2], r[4], r[5]] for r in sos])
        return _REG_PARAMS.pack(w=_unit_normal(values["normal"]), sos=coefficients, T=T,
                                gate_force=float(values["gate_force"]),
                                settle=math.ceil(float(values["settle"]) / T - 1e-9))


_COR_PARAMS = Fields("IndentationCorrection kernel parameters", ("w", 3), ("variance_factor", 1),
                     ("force_noise_var", 1), ("min_stiffness", 1))
_COR_INPUTS = Fields("IndentationCorrection inputs", ("theta", 2), ("P_diag", 2), ("s_dot", 1), ("phi", 1), ("p", 3),
                     ("fed", 1))
_COR_OUTPUTS = Fields("IndentationCorrection outputs", ("stiffness", 1), ("damping", 1), ("stiffness_std", 1),
                      ("damping_std", 1), ("indentation", 1), ("indentation_std", 1), ("surface", 3), ("valid", 1))
_CP = _COR_PARAMS.at
_CU = _COR_INPUTS.at
_CY = _COR_OUTPUTS.at


@njit(cache=True)
def _correction_output(k, x, u, p, y):
    kk = u[_CU.theta]
    c = u[_CU.theta + 1]
    vf = p[_CP.variance_factor]
    var_k = vf * u[_CU.P_diag]
    var_c = vf * u[_CU.P_diag + 1]
    y[_CY.stiffness] = kk
    y[_CY.damping] = c
    y[_CY.stiffness_std] = math.sqrt(var_k) if var_k > 0.0 else 0.0
    y[_CY.damping_std] = math.sqrt(var_c) if var_c > 0.0 else 0.0
    sd = u[_CU.s_dot]
    if kk > p[_CP.min_stiffness]:
        d = (u[_CU.phi] + c * sd) / kk
        var_d = (d * d * var_k + sd * sd * var_c + p[_CP.force_noise_var]) / (kk * kk)
        ok = u[_CU.fed] >= 0.5
    else:
        d = np.nan
        var_d = np.inf
        ok = False
    y[_CY.indentation] = d
    y[_CY.indentation_std] = math.sqrt(var_d)
    for i in range(3):
        y[_CY.surface + i] = u[_CU.p + i] + d * p[_CP.w + i]
    y[_CY.valid] = 1.0 if ok else 0.0


class IndentationCorrection(Block):
    """The indentation (C4) and its standard deviation (C5) from the RLS estimate, per tick.

    Inputs: ``theta`` (2: the RLS estimate [k N/m, c N s/m]), ``P_diag`` (2: its covariance
    diagonal), ``s_dot`` (1, m/s), ``phi`` (1, N), ``p`` (3, m), ``fed`` (1), the last four
    from :class:`NormalRegressor` (``p`` its ``position``, ``fed`` its ``valid``). Outputs:
    ``stiffness``, ``damping`` (the estimate),
    ``stiffness_std``, ``damping_std`` (sqrt of ``P_diag / (1 + lam)``), ``indentation``
    (m, along w, > 0 into the tissue), ``indentation_std`` (m), ``surface`` (3, m: the
    corrected point ``p + indentation w``), ``valid`` (1: the regressor's, and ``k^ >
    min_stiffness``; where k^ is not above it the indentation is NaN); ``valid`` is ``fed``
    and ``k^ > min_stiffness``.

    Parameters: ``normal`` (3, w), ``forgetting`` (the RLS's lam, for (C5)),
    ``force_noise_std`` (N, sigma_phi), ``min_stiffness`` (N/m, > 0).
    """

    output = staticmethod(_correction_output)

    def __init__(self, normal, forgetting: float, force_noise_std: float, min_stiffness: float = 1.0, *,
                 sample_time=None, rate=None, offset=0):
        if rate is None and sample_time is None:
            sample_time = 1e-3
        super().__init__(rate=1 if rate is None else rate, offset=offset, sample_time=sample_time)
        try:
            _unit_normal(normal)
        except ValueError as exc:
            raise ValueError(f"IndentationCorrection {exc}") from None
        lam = checks.positive("IndentationCorrection forgetting", forgetting)
        if lam > 1.0:
            raise ValueError(f"IndentationCorrection forgetting must be in (0, 1], got {forgetting!r}")
        self.declare_param("normal", np.array(normal, dtype=np.float64).reshape(3))
        self.declare_param("forgetting", lam)
        self.declare_param("force_noise_std", checks.non_negative("IndentationCorrection force_noise_std",
                                                                  force_noise_std))
        self.declare_param("min_stiffness", checks.positive("IndentationCorrection min_stiffness", min_stiffness))
        _COR_INPUTS.declare_inputs(self, units={"p": "m"})
        _COR_OUTPUTS.declare_outputs(self, nonfinite=("indentation", "indentation_std", "surface"),
                                     units={"stiffness": "N/m", "damping": "N s/m", "stiffness_std": "N/m",
                                            "damping_std": "N s/m", "indentation": "m", "indentation_std": "m",
                                            "surface": "m"})
        self.declare_direct_feedthrough(*[(i, o) for i in _COR_INPUTS.names for o in _COR_OUTPUTS.names])

    def pack_params(self, values, dt):
        return _COR_PARAMS.pack(w=_unit_normal(values["normal"]),
                                variance_factor=1.0 / (1.0 + float(values["forgetting"])),
                                force_noise_var=float(values["force_noise_std"]) ** 2,
                                min_stiffness=float(values["min_stiffness"]))
