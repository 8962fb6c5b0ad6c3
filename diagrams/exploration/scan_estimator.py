"""The continuous estimator of a shape scan and its stiffness map (issue 15; beyond the paper: its future
work, and what concurrent geometry-and-stiffness palpation systems do). The study and its figures are in
:mod:`palpate.diagrams.exploration.continuous_scan`.

During the hybrid force-motion scan of :mod:`palpate.diagrams.exploration.shape` a small sine is added to
the normal force set-point (``HybridForceMotion(force_input=True)``, input ``force_offset``)::

    F_d(t) = force + amplitude sin(2 pi frequency t)                                     (E1)

and, inside the same compiled diagram at the controller's 1 kHz, :func:`estimator_diagram`::

    rig.p_filtered, rig.f_sensed, rig.scanning --> reg (NormalRegressor) --h, z--> rls (RLS, 2 parameters,
        forgetting lam = exp(-T / time_constant)) --theta, P_diag--> cor (IndentationCorrection) --> surface, ...

estimates the stiffness k (N/m) and damping c (N s/m) of the contact along the a-priori
normal w from the filtered position and force (regression model (C1)-(C3) of
:mod:`palpate.blocks.paper.scan_estimation`), and takes each point's indentation
``delta = (phi + c s') / k`` out along w (C4), with its standard deviation (C5). The RLS
weight is ``1 / sigma_eq^2`` with (:func:`equivalent_noise_std`)::

    sigma_eq^2 = sigma_raw^2 (T_raw / T) |H_chain(f_e)|^2 |H(f_e)|^2                      (E2)

sigma_raw the sensor's raw noise (Gaussian and quantization, 5 kHz, period T_raw), H_chain
the filter chain, H the regressor's high-pass and f_e the excitation frequency: white noise
at the estimator's period T with the chain noise's power density at f_e, so that
``P / (1 + lam)`` is the covariance of the estimate (C5).

What the scan then gives (:func:`palpate.diagrams.exploration.shape.shape_scan` with
``compensate=True``): the surface fitted to the corrected points (``ShapeScanResult.point_std``
their standard deviations), and from the same scan a stiffness map
(:class:`ScanStiffnessMap`, :func:`stiffness_map`): on a grid of step ``grid_step`` each
node's stiffness is the inverse-variance weighted mean of the estimates of the samples
within ``radius`` of it (each sample placed where the probe was ``lag`` s before, the
mean age of the forgetting window, default ``time_constant``), the nearest sample's
where none is that close; segmented as the kernel search's map is (two-means threshold
of the nodes' values, :func:`~palpate.diagrams.exploration.criteria.two_means_threshold`;
a point is stiff where its nearest node's value exceeds it).

Step response (the bound of the tests): with a stationary excitation of displacement
amplitude X_1 before and X_2 after a step of the stiffness from k_1 to k_2 at time 0, the
exponentially weighted estimate is ``(W_1 k_1 + W_2 k_2) / (W_1 + W_2)``, ``W_1 ~ lam^n X_1^2``,
``W_2 ~ (1 - lam^n) X_2^2`` after n samples, so it is half-way after::

    n_half = ln(1 + (X_1 / X_2)^2) / (-ln lam) samples,   X_1 / X_2 = k_2 / k_1 (a force excitation
    below the probe-tissue resonance),   d_half = v T n_half = v time_constant ln(1 + (k_2 / k_1)^2)   (E3)

(1.6 time constants from soft to hard for a ratio of 2 (ln 5), 0.22 from hard to soft
(ln 1.25); near the probe-tissue resonance X = amplitude / |k - m w^2 + j w (c + m k_v)|
with m the probe's mass and m k_v the controller's normal damping), plus, times v, the
high-pass's group delay at the excitation (during which (C2) does not yet hold on the new
material), the filter chain's length (37 ms: the filtered position and force blur the
step) and half the excitation's period (the information arrives at the excitation's
peaks, twice a period). The tests check this bound.

"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from palpate.blocks import RLS
from palpate.blocks.paper.scan_estimation import IndentationCorrection, NormalRegressor, highpass_sos
from palpate.diagrams.diagram import Diagram
from palpate.plants.sensor import output_noise_std

from .criteria import two_means_threshold
from .rig import CONTROL_PERIOD, RigSettings
from .sensing import SAMPLE_PERIOD, chain_impulse_response

__all__ = [
    "ContinuousSettings", "estimator_diagram", "equivalent_noise_std", "filtered_noise_std", "ScanStiffnessMap",
    "stiffness_map", "EST_LOGGED", "K_PRIOR", "K_PRIOR_STD", "C_PRIOR_STD",
]

K_PRIOR = 100.0
"""Initial stiffness estimate, N/m (the data outweigh it within a fraction of a time constant)."""
K_PRIOR_STD = 1e4
"""Prior standard deviation of k, N/m (also the RLS's wind-up cap, squared)."""
C_PRIOR_STD = 10.0
"""Prior standard deviation of c, N s/m."""
EST_LOGGED = ("est.surface", "est.indentation", "est.indentation_std", "est.stiffness", "est.stiffness_std",
              "est.damping", "est.damping_std", "est.valid", "est.position")
"""The estimator's signals :func:`~palpate.diagrams.exploration.shape.shape_scan` logs (1 kHz)."""


@dataclass(frozen=True)
class ContinuousSettings:
    """The excitation (E1) and the estimator of the module docstring; SI units.

    amplitude: N, of the force set-point's sine. frequency: Hz. time_constant: s, of the
    RLS's exponential forgetting (``lam = exp(-T / time_constant)``). cutoff: Hz, the
    high-pass of (C2) (None: ``frequency / 2``). settle: s after the gate opens before the
    regression is fed (None: ``1 / cutoff``: H's transient from the geometry at the opening).
    gate_fraction: the gate's force threshold
    over F_d. max_point_std: m, points whose indentation standard deviation exceeds it
    are left out of the fit (None: keep all valid points). lag: s, how far back a
    sample's stiffness is placed in the map (None: ``time_constant``). max_relative_std: samples whose
    stiffness standard deviation exceeds this fraction of their estimate (the RLS has not yet
    converged) are left out of the map.
    """

    amplitude: float = 0.025
    frequency: float = 1.0
    time_constant: float = 1.0
    cutoff: float | None = None
    settle: float | None = None
    gate_fraction: float = 0.25
    max_point_std: float | None = 1e-3
    lag: float | None = None
    max_relative_std: float = 0.25

    def __post_init__(self):
        for name in ("amplitude", "frequency", "time_constant", "cutoff", "settle", "gate_fraction", "max_point_std",
                     "lag", "max_relative_std"):
            v = getattr(self, name)
            if v is None and name in ("cutoff", "settle", "max_point_std", "lag"):
                continue
            ok = isinstance(v, (int, float, np.floating)) and not isinstance(v, bool) and math.isfinite(v)
            zero_ok = name in ("settle", "gate_fraction", "lag")
            if not ok or (v < 0 if zero_ok else v <= 0):
                raise ValueError(f"ContinuousSettings.{name} must be a {'non-negative' if zero_ok else 'positive'} "
                                 f"finite number, got {v!r}")
        if self.frequency >= 0.5 / CONTROL_PERIOD:
            raise ValueError(f"ContinuousSettings.frequency must be below {0.5 / CONTROL_PERIOD:g} Hz, "
                             f"got {self.frequency!r}")

    @property
    def highpass_cutoff(self) -> float:
        return 0.5 * self.frequency if self.cutoff is None else float(self.cutoff)

    @property
    def settle_time(self) -> float:
        return 1.0 / self.highpass_cutoff if self.settle is None else float(self.settle)

    @property
    def forgetting(self) -> float:
        return math.exp(-CONTROL_PERIOD / self.time_constant)

    @property
    def map_lag(self) -> float:
        return self.time_constant if self.lag is None else float(self.lag)


def _raw_std(rig: RigSettings) -> float:
    return float(np.max(output_noise_std(rig.raw_noise, rig.sensor_resolution)))


def filtered_noise_std(rig: RigSettings) -> float:
    """Standard deviation of one filtered force sample per axis (N): the raw noise through the chain."""
    h = chain_impulse_response()
    return _raw_std(rig) * float(np.sqrt(np.sum(h**2)))


def equivalent_noise_std(rig: RigSettings, frequency: float, cutoff: float) -> float:
    """sigma_eq of (E2), N: the white noise at 1 kHz with the filtered force noise's density at ``frequency`` Hz."""
    from scipy.signal import sosfreqz

    h = chain_impulse_response()
    chain = abs(np.sum(h * np.exp(-2j * np.pi * frequency * SAMPLE_PERIOD * np.arange(h.size))))
    _, hp = sosfreqz(highpass_sos(cutoff, CONTROL_PERIOD), worN=[frequency], fs=1.0 / CONTROL_PERIOD)
    return _raw_std(rig) * math.sqrt(SAMPLE_PERIOD / CONTROL_PERIOD) * chain * float(abs(hp[0]))


def estimator_diagram(normal, force: float, settings: ContinuousSettings | None = None,
                      rig: RigSettings | None = None) -> Diagram:
    """The estimator of the module docstring as a nested diagram (``dt=None``, blocks at 1 kHz).

    normal: the a-priori normal w (3). force: the nominal set-point F_d, N (the gate opens at
    ``gate_fraction F_d``). Exported inputs ``p`` (3, the rig's ``p_filtered``), ``f`` (3, its
    ``f_sensed``), ``gate`` (1, the controller's ``scanning``). Exported outputs: those of
    :class:`~palpate.blocks.paper.scan_estimation.IndentationCorrection` (``stiffness``,
    ``damping``, their ``_std``, ``indentation``, ``indentation_std``, ``surface``, ``valid``)
    and the regressor's aligned ``position``, ``phi``, ``s_dot``. Inner blocks ``reg``, ``rls``, ``cor``.
    """
    st = ContinuousSettings() if settings is None else settings
    rs = RigSettings() if rig is None else rig
    lam = st.forgetting
    sigma_eq = equivalent_noise_std(rs, st.frequency, st.highpass_cutoff)
    weight = 1.0 / sigma_eq**2 if sigma_eq > 0 else 1e12
    d = Diagram(dt=None, name="continuous_estimator")
    d.add("reg", NormalRegressor(normal, st.highpass_cutoff, gate_force=st.gate_fraction * float(force),
                                 settle=st.settle_time, sample_time=CONTROL_PERIOD))
    d.add("rls", RLS(2, 1, initial_covariance=np.array([K_PRIOR_STD**2, C_PRIOR_STD**2]),
                     initial_estimate=np.array([K_PRIOR, 0.0]), weights=weight, forgetting=lam,
                     sample_time=CONTROL_PERIOD))
    d.add("cor", IndentationCorrection(normal, lam, filtered_noise_std(rs), sample_time=CONTROL_PERIOD))
    d.connect("reg.h", "rls.h")
    d.connect("reg.z", "rls.z")
    d.connect("rls.theta", "cor.theta")
    d.connect("rls.P_diag", "cor.P_diag")
    d.connect("reg.s_dot", "cor.s_dot")
    d.connect("reg.phi", "cor.phi")
    d.connect("reg.position", "cor.p")
    d.connect("reg.valid", "cor.fed")
    d.export_input("p", "reg.p")
    d.export_input("f", "reg.f")
    d.export_input("gate", "reg.gate")
    for port in ("stiffness", "damping", "stiffness_std", "damping_std", "indentation", "indentation_std",
                 "surface", "valid"):
        d.export_output(port, f"cor.{port}")
    d.export_output("position", "reg.position")
    for port in ("phi", "s_dot"):
        d.export_output(port, f"reg.{port}")
    return d


# ----------------------------------------------------------------------------
# the stiffness map of one scan


@dataclass
class ScanStiffnessMap:
    """The stiffness map of one scan (module docstring). N/m, m.

    grid: (x_nodes, y_nodes); ``K[j, i]``, ``K_std[j, i]`` at (x_nodes[i], y_nodes[j]): the
    node's stiffness along w and its standard deviation (the weighted RMS of its samples'
    standard deviations: the estimates of one forgetting window are one measurement, so
    averaging them does not shrink it); ``count[j, i]`` the samples used
    (0: the nearest sample's value was taken). threshold: the two-means split of the
    nodes' values. samples: (n, 2) where the estimates were placed, ``values`` (n,), ``stds`` (n,).
    """

    grid: tuple[np.ndarray, np.ndarray]
    K: np.ndarray
    K_std: np.ndarray
    count: np.ndarray
    threshold: float
    samples: np.ndarray
    values: np.ndarray
    stds: np.ndarray
    settings: dict = field(default_factory=dict)

    def is_stiff(self, x, y) -> np.ndarray:
        """True where the stiffer material is at (x, y) m: the nearest node's K above ``threshold`` (vectorized)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        xn, yn = self.grid
        i = np.clip(np.rint((x - xn[0]) / (xn[1] - xn[0])).astype(int), 0, xn.size - 1)
        j = np.clip(np.rint((y - yn[0]) / (yn[1] - yn[0])).astype(int), 0, yn.size - 1)
        return self.K[j, i] > self.threshold

    def misclassified_rate(self, truth) -> float:
        """Fraction of the map's nodes whose class differs from ``truth(x, y) -> bool`` (e.g. ``phantom.is_hard``)."""
        gx, gy = np.meshgrid(*self.grid)
        return float(np.mean((self.K > self.threshold) != np.asarray(truth(gx, gy), dtype=bool)))


def stiffness_map(positions, values, stds, area, grid_step: float = 1e-3, radius: float | None = None
                  ) -> ScanStiffnessMap:
    """The map of :class:`ScanStiffnessMap` from sample positions (n, 2 or 3, m), estimates (n,) N/m and
    their standard deviations (n,) N/m, over ``area`` (x_min, x_max, y_min, y_max) m at ``grid_step``
    (m); radius: m, the samples averaged into a node (default ``0.5 grid_step``).
    """
    from scipy.spatial import cKDTree

    pos = np.asarray(positions, dtype=np.float64)[:, :2]
    vals = np.asarray(values, dtype=np.float64).reshape(-1)
    sd = np.asarray(stds, dtype=np.float64).reshape(-1)
    ok = np.isfinite(vals) & np.isfinite(sd) & (sd > 0) & np.isfinite(pos).all(axis=1)
    if ok.sum() < 1:
        raise ValueError("stiffness_map needs at least one sample with a finite estimate and standard deviation")
    pos, vals, sd = pos[ok], vals[ok], sd[ok]
    r = 0.5 * grid_step if radius is None else float(radius)
    nx = max(2, int(round((area[1] - area[0]) / grid_step)) + 1)
    ny = max(2, int(round((area[3] - area[2]) / grid_step)) + 1)
    xn = np.linspace(area[0], area[1], nx)
    yn = np.linspace(area[2], area[3], ny)
    gx, gy = np.meshgrid(xn, yn)
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    tree = cKDTree(pos)
    w = 1.0 / sd**2
    K = np.empty(nodes.shape[0])
    K_std = np.empty(nodes.shape[0])
    count = np.zeros(nodes.shape[0], dtype=int)
    _, nearest = tree.query(nodes)
    for n, idx in enumerate(tree.query_ball_point(nodes, r)):
        if idx:
            idx = np.asarray(idx)
            ws = w[idx]
            K[n] = float(np.sum(ws * vals[idx]) / np.sum(ws))
            K_std[n] = float(np.sqrt(np.sum(ws * sd[idx] ** 2) / np.sum(ws)))
            count[n] = idx.size
        else:
            K[n] = vals[nearest[n]]
            K_std[n] = sd[nearest[n]]
    K = K.reshape(ny, nx)
    return ScanStiffnessMap((xn, yn), K, K_std.reshape(ny, nx), count.reshape(ny, nx), two_means_threshold(K),
                            pos, vals, sd, dict(grid_step=grid_step, radius=r))
