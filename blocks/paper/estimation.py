"""The 3-D impedance estimator (paper Sec. 4.3.1, Eqs. 13-15): weighted RLS of the
discrete impedance model's parameters from sensed position and force.

The RLS core (:func:`palpate.blocks.estimation.rls_update`), its eigenvalue floor,
forgetting, wind-up guard and overflow handling are documented in
``palpate.blocks.estimation``; this module holds :class:`ImpedanceEstimator`, which
runs that core on the regressor of ``palpate.blocks.paper.impedance`` in scaled
parameters. Units: m, N, s.
"""

from __future__ import annotations

import numbers

import numpy as np
from numba import njit

from .. import checks
from ..base import Block, as_float_array
from ..estimation import (
    RLS_OVERFLOW, RLS_SKIPPED_NONFINITE, RLSOverflowError, _forgetting, _on_overflow,
    _worst_scaled_variance, rls_update,
)
from ..layout import Fields
from .impedance import DEFAULT_BIAS_PRIOR_STD, DEFAULT_PRIOR_STD, VECH_INDEX, impedance_regressor_into

__all__ = ["ImpedanceEstimator"]

_Q_FIELDS = Fields("ImpedanceEstimator parameters q", ("K", 6), ("B", 6), ("M", 6), ("bias", 3))
_NQ = _Q_FIELDS.size
_HISTORY = Fields("ImpedanceEstimator history", ("previous", 3), ("before", 3))
_COUNTERS = Fields("ImpedanceEstimator counters", ("valid", 1), ("updates", 1), ("skipped", 1), ("since", 1),
                   ("overflow", 1))
_SCRATCH = Fields("ImpedanceEstimator scratch", ("h", 3 * _NQ), ("z", 3), ("g", _NQ), ("innovation", 3),
                  ("work", (_NQ + 3) * _NQ))
_STATE = Fields("ImpedanceEstimator state", ("q_scaled", _Q_FIELDS), ("P_scaled", _NQ * _NQ), ("floor_bounds", 3),
                ("p_history", _HISTORY), ("f_history", _HISTORY), ("counters", _COUNTERS), ("K_snapshot", 6),
                ("converged", 1), ("scratch", _SCRATCH))
_PARAMS = Fields("ImpedanceEstimator kernel parameters", ("T", 1), ("forgetting", 1), ("window", 1),
                 ("change_tol", 1), ("std_tol", 1), ("raise_on_overflow", 1), ("weights", 3),
                 ("covariance_cap", _NQ), ("q0", _NQ), ("P0", _NQ), ("sigma", _NQ), ("scale", _NQ))
_OUTPUTS = Fields("ImpedanceEstimator outputs", ("K", 9), ("B", 9), ("M", 9), ("K_std", 9), ("B_std", 9),
                  ("M_std", 9), ("P_diag", 18), ("converged", 1), ("skipped", 1), ("updates", 1), ("bias", 3),
                  ("bias_std", 3), ("overflow", 1))
_INPUTS = Fields("ImpedanceEstimator inputs", ("p", 3), ("f", 3), ("reset", 1))
_INPUTS_NO_RESET = Fields("ImpedanceEstimator inputs", *((n, w) for n, w in _INPUTS.sizes().items() if n != "reset"))

_QF = _Q_FIELDS.at
_EX = _STATE.at
_EP = _PARAMS.at
_EY = _OUTPUTS.at
_EU = _INPUTS.at
# Row-major 3x3 index -> index among the six unique entries (lower triangle by columns).
_VECH_OF_ROW_MAJOR = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5], dtype=np.int64)


@njit(cache=True)
def _put_symmetric(x, p, y, q0, y_value, y_std):
    """Write one symmetric 3x3 estimate (row-major) and its std, unscaled, from the entries at ``q0``."""
    for i in range(9):
        j = q0 + _VECH_OF_ROW_MAJOR[i]
        sigma = p[_EP.sigma + j]
        y[y_value + i] = sigma * x[_EX.q_scaled.start + j]
        y[y_std + i] = sigma * np.sqrt(x[_EX.P_scaled + (_NQ + 1) * j])


@njit(cache=True)
def _impedance_estimator_output(k, x, u, p, y):
    _put_symmetric(x, p, y, _QF.K, _EY.K, _EY.K_std)
    _put_symmetric(x, p, y, _QF.B, _EY.B, _EY.B_std)
    _put_symmetric(x, p, y, _QF.M, _EY.M, _EY.M_std)
    for j in range(_QF.bias):
        sigma = p[_EP.sigma + j]
        y[_EY.P_diag + j] = sigma * sigma * x[_EX.P_scaled + (_NQ + 1) * j]
    y[_EY.converged] = x[_EX.converged]
    y[_EY.skipped] = x[_EX.counters.skipped]
    y[_EY.updates] = x[_EX.counters.updates]
    for i in range(3):
        j = _QF.bias + i
        sigma = p[_EP.sigma + j]
        y[_EY.bias + i] = sigma * x[_EX.q_scaled.start + j]
        y[_EY.bias_std + i] = sigma * np.sqrt(x[_EX.P_scaled + (_NQ + 1) * j])
    y[_EY.overflow] = x[_EX.counters.overflow]


@njit(cache=True)
def _impedance_estimator_reset(x, p):
    for j in range(_NQ):
        x[_EX.q_scaled.start + j] = p[_EP.q0 + j]
    for j in range(_NQ * _NQ):
        x[_EX.P_scaled + j] = 0.0
    for j in range(_NQ):
        x[_EX.P_scaled + (_NQ + 1) * j] = p[_EP.P0 + j]
    x[_EX.floor_bounds] = 1.0
    x[_EX.floor_bounds + 1] = 1.0
    x[_EX.floor_bounds + 2] = 0.0
    for j in range(6):
        x[_EX.K_snapshot + j] = p[_EP.sigma + _QF.K + j] * p[_EP.q0 + _QF.K + j]
    x[_EX.counters.valid] = 0.0
    x[_EX.counters.updates] = 0.0
    x[_EX.counters.skipped] = 0.0
    x[_EX.counters.since] = 0.0
    x[_EX.counters.overflow] = 0.0
    x[_EX.converged] = 0.0


@njit(cache=True)
def _impedance_estimator_check_convergence(x, p):
    k_max = 0.0
    change = 0.0
    var_max = 0.0
    for j in range(_QF.K, _QF.K + 6):
        sigma = p[_EP.sigma + j]
        value = sigma * x[_EX.q_scaled.start + j]
        k_max = max(k_max, abs(value))
        change = max(change, abs(value - x[_EX.K_snapshot + j]))
        var_max = max(var_max, sigma * sigma * x[_EX.P_scaled + (_NQ + 1) * j])
        x[_EX.K_snapshot + j] = value
    settled = x[_EX.counters.updates] >= 2.0 * p[_EP.window] and k_max > 0.0
    settled = settled and change <= p[_EP.change_tol] * k_max and np.sqrt(var_max) <= p[_EP.std_tol] * k_max
    x[_EX.converged] = 1.0 if settled else 0.0
    x[_EX.counters.since] = 0.0


@njit(cache=True)
def _impedance_estimator_update(k, x, u, p):
    if u.size > _EU.reset and u[_EU.reset] > 0.5:
        _impedance_estimator_reset(x, p)
    for i in range(3):
        if not (np.isfinite(u[_EU.p + i]) and np.isfinite(u[_EU.f + i])):
            x[_EX.counters.skipped] += 1.0
            x[_EX.counters.valid] = 0.0
            return
    if x[_EX.counters.valid] >= 2.0:
        h = x[_EX.scratch.h:_EX.scratch.z].reshape((3, _NQ))
        z = x[_EX.scratch.z:_EX.scratch.z + 3]
        for i in range(3):
            z[i] = u[_EU.f + i] + 2.0 * x[_EX.f_history.previous + i] + x[_EX.f_history.before + i]
        impedance_regressor_into(u[_EU.p:_EU.p + 3], x[_EX.p_history.previous:_EX.p_history.previous + 3], x[_EX.p_history.before:_EX.p_history.before + 3], p[_EP.T], h)
        for i in range(3):
            for j in range(3):
                h[i, _QF.bias + j] = 4.0 if i == j else 0.0  # the bias passes z = f_k + 2 f_k-1 + f_k-2 as 4 f_0
        for i in range(3):
            for j in range(_NQ):
                h[i, j] *= p[_EP.sigma + j]
        P = x[_EX.P_scaled:_EX.P_scaled + _NQ * _NQ].reshape((_NQ, _NQ))
        scale = p[_EP.scale:_EP.scale + _NQ]
        flag = rls_update(x[_EX.q_scaled.start:_EX.q_scaled.start + _NQ], P, h, z, p[_EP.weights:_EP.weights + 3], p[_EP.forgetting], p[_EP.covariance_cap:_EP.covariance_cap + _NQ], scale,
                          x[_EX.floor_bounds:_EX.floor_bounds + 3], x[_EX.scratch.g:_EX.scratch.g + _NQ], x[_EX.scratch.innovation:_EX.scratch.innovation + 3],
                          x[_EX.scratch.work:_EX.scratch.work + (_NQ + 3) * _NQ].reshape((_NQ + 3, _NQ)))
        if flag == RLS_SKIPPED_NONFINITE:
            x[_EX.counters.skipped] += 1.0
        else:
            x[_EX.counters.updates] += 1.0
            x[_EX.counters.since] += 1.0
            if x[_EX.counters.since] >= p[_EP.window]:
                _impedance_estimator_check_convergence(x, p)
            if flag == RLS_OVERFLOW:
                x[_EX.counters.overflow] += 1.0
                if p[_EP.raise_on_overflow] > 0.5:
                    j, value = _worst_scaled_variance(P, scale)
                    raise RLSOverflowError(1, j, value, p[_EP.forgetting])
    else:
        x[_EX.counters.valid] += 1.0
    for i in range(3):
        x[_EX.p_history.before + i] = x[_EX.p_history.previous + i]
        x[_EX.p_history.previous + i] = u[_EU.p + i]
        x[_EX.f_history.before + i] = x[_EX.f_history.previous + i]
        x[_EX.f_history.previous + i] = u[_EU.f + i]


class ImpedanceEstimator(Block):
    """The paper's impedance estimator (Sec. 4.3.1) as one block: symmetric K, B, M by RLS.

    At every due tick (period ``T``) it takes the position ``p`` and force ``f``,
    forms ``z_k = f_k + 2 f_{k-1} + f_{k-2}`` and the regressor of Eq. (11)
    (corrected), and runs one step of :func:`rls_update`. The parameter vector is
    ``q = [vech K, vech B, vech M]`` (the six unique entries of each, lower triangle
    by columns), the invertible reparameterization ``x = J q`` (Eq. B3) of the
    paper's x of Eq. (9): RLS gives the same estimate in either, but q is far
    better conditioned and its covariance diagonal is directly the variance of the
    impedance entries.

    Force bias. With ``with_bias`` (default) the estimate includes a constant force
    ``f_0`` (N), ``f = K p + B p' + M p'' + f_0``: a constant force enters ``z_k`` as
    ``4 f_0``, so the regressor gains three columns ``4 I`` and q three entries
    (``q = [vech K, vech B, vech M, f_0]``, prior std ``bias_prior_std``, default 10 N).
    Given the position from an operating point and the force the probe applies, f_0 is
    the preload there. Without the bias its prior variance is 0 and the estimator is
    exactly the 18-parameter one of the paper.

    Statistics. Each row of z is weighted by ``1 / (16 force_noise_std^2)``: white
    force noise of std s enters z through the sum (1, 2, 1), whose error has
    autocovariances (6, 4, 1) s^2 and, for excitation well below the Nyquist rate,
    acts on the estimate like white noise of variance 16 s^2. With the right
    ``force_noise_std`` the covariance P is then the covariance of the estimate:
    measured over 100 noise draws in a compiled diagram (multi-sine, 0.01 N), the
    spread of every entry of K, B, M is 0.83-1.09 times the reported std. The
    prior is zero-mean (or ``initial``) with std ``prior_std`` on every entry of
    K, B and M; it only decides what the data leave open, and there the reported
    std stays at the prior std.

    Scaling (units out of the numerics). The block estimates the scaled parameters
    ``q_s = q / sigma`` (Eq. S1), ``sigma`` = :attr:`parameter_scales`: ``prior_std``
    for the K, B, M entries (N/m, N s/m, kg) and ``bias_prior_std`` for f_0 (N). Column
    j of the regressor is multiplied by ``sigma_j`` (Eq. S2): the position, velocity and
    acceleration columns ``s_k``, ``d_k``, ``a_k`` (m, m/s, m/s^2) and the bias columns
    become forces in N, the force one prior std of that parameter produces, and ``z``
    stays in N. The prior covariance of ``q_s`` is then the identity, the floor of
    :func:`rls_update` acts relative to the prior (scale ``c = 1``), and the scaled
    covariance keeps a condition number below 5e11 under any excitation (unscaled, the
    default prior alone spans 1e10 N^2/m^2 to 1e-2 kg^2, a condition number of 1e12,
    which data then push to 1e15 and beyond). Every output is unscaled:
    ``K = sigma_K q_s``, ``std = sigma sqrt(P_s,jj)``, ``P_diag = sigma^2 P_s,jj``;
    :meth:`covariance` gives the unscaled covariance of q from a state. The floor acts
    only where a scaled variance would fall below ``2 rho L`` (``L <= 1`` with the
    default cap): no K std below about ``sqrt(4e-12) 1e5 = 0.2`` N/m with the default
    prior, reached after about 2.5e5 samples of 0.05 mm at 1 Hz on one axis and far
    later on the shorter runs of palpation.

    Identifiability, measured with this block on continuous-model data (20 s at
    1 kHz, K 400-900 N/m, B 2-4 N s/m, M 15-30 g; error of the largest entry over
    the largest true entry, mean of 100 draws at 0.01 N force noise): under the
    paper's excitation (0.1 mm peak to peak at 0.8, 0.9, 1.0 Hz on x, y, z) K
    0.35 %, B 12 %, M not identified (M_std stays at the prior's 0.1 kg, and
    K_std includes ``w^2`` times it, about 2.5-4 N/m at these frequencies); under a
    multi-sine of five frequencies per axis from 0.7 to 50 Hz, K 0.27 %, B 1.0 %,
    M 1.5 % (the bilinear model's own warping at 50 Hz). The batch numbers at
    0.003 N and 0.01 N are in :func:`palpate.blocks.paper.impedance.estimate_impedance`.

    Convergence rule (``converged`` output): every ``convergence_window`` seconds of
    used samples, compare K with its value one window earlier;
    ``converged = 1`` when at least two windows have passed, the largest change of a
    K entry is at most ``change_tol`` times the largest |K entry|, and the largest
    std of a K entry is at most ``std_tol`` times the largest |K entry|; else 0.
    It is re-evaluated every window (so it can drop back to 0) and refers to K only.

    Inputs:
        p (3): position in m from the equilibrium point (or from an operating point,
            with the bias).
        f (3): measured force in N.
        reset (1, only with ``with_reset=True``): while > 0.5, the estimate, the
            covariance, the history and the counters return to their initial values
            (the sample of that tick starts the new history).
    Outputs (no direct feedthrough: at tick k they reflect samples before tick k):
        K, B, M (9 each): estimates, row-major symmetric 3x3, in N/m, N s/m, kg.
        K_std, B_std, M_std (9 each): their standard deviations from P.
        P_diag (18): the covariance diagonal of the K, B, M part of q (variances of the
            unique entries of K, then B, then M).
        converged (1): 1.0 or 0.0 by the rule above.
        skipped (1): samples skipped because p or f held a NaN or infinite value
            (the history restarts after each; the estimate is untouched).
        updates (1): samples used.
        bias (3), bias_std (3): the force bias f_0 and its standard deviations, N
            (zeros without the bias).
        overflow (1): updates that met the overflow limit of :func:`rls_update` (only
            possible with an infinite ``covariance_cap``; with ``on_overflow="raise"``
            the first stops the run with :class:`RLSOverflowError`).
    States: ``q_scaled`` (21) and ``P_scaled`` (21 x 21) are the scaled estimate and its
    covariance (Eq. S1).

    Args:
        T: sample period in s; the block runs every ``T`` (an integer multiple of the
            diagram's dt).
        force_noise_std: force noise std in N (default 0.01, the paper's resolution).
        prior_std: std of every entry of K (N/m), B (N s/m), M (kg) in the prior.
        initial: prior mean ``(K0, B0, M0)`` (symmetric 3x3 or scalars), default zeros.
        forgetting: lambda in (0, 1], 1 = none (the paper's).
        covariance_cap: caps on the diagonal of P for the wind-up guard, 21 values (K, B,
            M entries then the bias), 18 (the bias's cap is then its prior variance) or
            one (default: the prior variances; ``inf`` disables it, the overflow limit
            stays), in the units of the variances (unscaled).
        on_overflow: ``"raise"`` (default) or ``"hold"``, as for :class:`RLS`.
        with_bias: estimate the force bias f_0 (default True).
        bias_prior_std: prior std of each bias entry, N (> 0); initial_bias: its prior
            mean (3, N), default 0.
        convergence_window: s; change_tol, std_tol: fractions of the largest |K|.
        with_reset: add the ``reset`` input.
        offset: first tick, as for every block.
    """

    output = staticmethod(_impedance_estimator_output)
    update = staticmethod(_impedance_estimator_update)

    def __init__(self, T, force_noise_std=0.01, prior_std=DEFAULT_PRIOR_STD, initial=None, forgetting=1.0,
                 covariance_cap=None, convergence_window=1.0, change_tol=0.01, std_tol=0.02,
                 with_reset=False, with_bias=True, bias_prior_std=DEFAULT_BIAS_PRIOR_STD, initial_bias=None,
                 on_overflow="raise", **kw):
        owner = "ImpedanceEstimator"
        for clash in ("rate", "sample_time"):
            if clash in kw:
                raise ValueError(f"{owner} runs at its sample period T; give T, not {clash}=")
        T = checks.positive(f"{owner} T (sample period, s)", T)
        super().__init__(sample_time=T, **kw)
        self.T = T
        prior = np.asarray(prior_std, dtype=np.float64)
        if prior.shape != (3,) or not np.all(np.isfinite(prior)) or not np.all(prior > 0):
            raise ValueError(
                f"{owner} prior_std must be three positive finite numbers (K in N/m, B in N s/m, M in kg), "
                f"got {prior_std!r}"
            )
        self.prior_std = tuple(float(v) for v in prior)
        if initial is None:
            q0 = np.zeros(18)
        else:
            if len(initial) != 3:
                raise ValueError(f"{owner} initial must be (K0, B0, M0), got {len(initial)} items")
            matrices = [checks.symmetric_matrix(f"{owner} initial {n}", v, 3, tol=1e-9, scalar=True)
                        for n, v in zip("KBM", initial)]
            q0 = np.array([A[r, c] for A in matrices for r, c in VECH_INDEX])
        self.with_bias = bool(with_bias)
        b_std = checks.positive(f"{owner} bias_prior_std (N)", bias_prior_std)
        b0 = np.zeros(3) if initial_bias is None else checks.per_axis(f"{owner} initial_bias (N)", initial_bias, 3)
        self.bias_prior_std = b_std if self.with_bias else 0.0
        self._q0 = np.concatenate([q0, b0 if self.with_bias else np.zeros(3)])
        self._P0_diag = np.concatenate([np.repeat(prior**2, 6), np.full(3, self.bias_prior_std**2)])
        self.parameter_scales = np.concatenate([np.repeat(prior, 6), np.full(3, b_std)])
        """sigma of Eq. (S1): the scale of each entry of q (N/m, N s/m, kg, N)."""
        self._scale = np.where(self._P0_diag > 0.0, 1.0, 0.0)
        if covariance_cap is None:
            cap = self._P0_diag.copy()
        else:
            cap = np.atleast_1d(as_float_array(f"{owner} covariance_cap", covariance_cap)).ravel()
            if cap.size == 18:
                cap = np.concatenate([cap, np.full(3, self.bias_prior_std**2)])
            elif cap.size == 1:
                cap = np.full(_NQ, cap[0])
            elif cap.size != _NQ:
                raise ValueError(f"{owner} covariance_cap must have 1, 18 or 21 entries, got {cap.size}")
        cap = np.where(self._P0_diag == 0.0, np.inf, cap)  # an unestimated bias needs no cap
        if np.any(~(cap > 0)):
            raise ValueError(f"{owner} covariance_cap must be positive (inf for no cap), got {cap}")
        self._raise = _on_overflow(owner, on_overflow)
        self.on_overflow = on_overflow
        self.declare_param("force_noise_std", checks.positive(f"{owner} force_noise_std (N)", force_noise_std))
        self.declare_param("forgetting", _forgetting(owner, forgetting))
        self.declare_param("covariance_cap", cap)
        self.declare_param("convergence_window", checks.positive(f"{owner} convergence_window (s)", convergence_window))
        self.declare_param("change_tol", checks.positive(f"{owner} change_tol", change_tol))
        self.declare_param("std_tol", checks.positive(f"{owner} std_tol", std_tol))
        self.with_reset = bool(with_reset)
        (_INPUTS if self.with_reset else _INPUTS_NO_RESET).declare_inputs(self, units={"p": "m", "f": "N"})
        _OUTPUTS.declare_outputs(self, units={"K": "N/m", "B": "N s/m", "M": "kg", "K_std": "N/m", "B_std": "N s/m",
                                              "M_std": "kg", "bias": "N", "bias_std": "N"})
        self.declare_no_feedthrough()
        _STATE.declare_states(self, q_scaled=self._q0 / self.parameter_scales, P_scaled=np.diag(self._scale),
                              floor_bounds=np.array([1.0, 1.0, 0.0]), p_history=np.zeros(_HISTORY.size),
                              f_history=np.zeros(_HISTORY.size), counters=np.zeros(_COUNTERS.size),
                              K_snapshot=self._q0[:6].copy(), converged=np.zeros(1), scratch=np.zeros(_SCRATCH.size))

    def covariance(self, state) -> np.ndarray:
        """The unscaled 21 x 21 covariance of ``q = [vech K, vech B, vech M, f_0]`` from ``sim.get_state(<block>)``."""
        P_s = np.asarray(state["P_scaled"], dtype=np.float64).reshape(_NQ, _NQ)
        return P_s * np.outer(self.parameter_scales, self.parameter_scales)

    def configure(self, dt):
        period = self.period(dt)
        if abs(period - self.T) > 1e-9 * self.T:
            raise ValueError(f"T = {self.T:g} s is not an integer multiple of the diagram's dt = {dt:g} s")

    def pack_params(self, values, dt):
        sigma = float(values["force_noise_std"])
        lam = float(values["forgetting"])
        window = float(values["convergence_window"])
        if not (sigma > 0 and 0 < lam <= 1 and window > 0):
            raise ValueError("ImpedanceEstimator needs force_noise_std > 0, forgetting in (0, 1], convergence_window > 0")
        cap = np.broadcast_to(values["covariance_cap"], (_NQ,))
        scales = self.parameter_scales
        return _PARAMS.pack(T=self.T, forgetting=lam, window=max(1.0, round(window / self.T)),
                            change_tol=float(values["change_tol"]), std_tol=float(values["std_tol"]),
                            raise_on_overflow=self._raise, weights=np.full(3, 1.0 / (16.0 * sigma**2)),
                            covariance_cap=cap / scales**2, q0=self._q0 / scales, P0=self._scale, sigma=scales,
                            scale=self._scale)
