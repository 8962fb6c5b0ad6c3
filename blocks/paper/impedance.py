"""The bilinear-transform impedance model (paper Sec. 4.3.1, Eqs. 4-17, Appendix B).

Physics (Eq. 4), SI units throughout (m, N, s, kg): the force ``f`` (N) that a
linear environment returns for the position ``p`` (m) of the probe measured
from its equilibrium point is

    f(t) = K p(t) + B p'(t) + M p''(t)

with symmetric 3x3 stiffness ``K`` (N/m), damping ``B`` (N s/m) and mass ``M``
(kg). Substituting the bilinear transform ``s = (2/T)(1 - z^-1)/(1 + z^-1)`` in
Eq. (5) and multiplying by ``(1 + z^-1)^2`` gives the recursion of Eq. (6),

    z_k = f_k + 2 f_{k-1} + f_{k-2} = A1 p_k + A2 p_{k-1} + A3 p_{k-2}
    A1 = K + (2/T) B + (4/T^2) M,  A2 = 2 K - (8/T^2) M,  A3 = K - (2/T) B + (4/T^2) M

and its inverse (Eq. B4, corrected as in DESIGN.md)

    K = (A1 + A2 + A3)/4,  B = T (A1 - A3)/4,  M = T^2 (A1 - A2 + A3)/16.

The regression (Eqs. 7-11): ``theta = Vec([A1 A2 A3])`` has 27 entries of which 9
repeat (Eq. 8); the 18 that remain form ``x`` (Eq. 9), the six unique entries
of each symmetric matrix, lower triangle column by column::

    x = [A1(0,0) A1(1,0) A1(2,0) A1(1,1) A1(2,1) A1(2,2)  (same for A2)  (same for A3)]

Then ``z_k = h_k x`` with the 3x18 regressor (Eq. 11 with its third row
corrected: chi_k = [0 0 x_k], not [0 x_k])::

    h_k = [ chi0(p_k) chi0(p_{k-1}) chi0(p_{k-2}) ]         for p = (px, py, pz):
                                                          [px py pz  0  0  0]
            chi(p) = 3x6 block with rows                  [ 0 px  0 py pz  0]
                                                          [ 0  0 px  0 py pz]

Derivation: row 0 of ``A p`` is ``A00 px + A01 py + A02 pz = x1 px + x2 py + x3 pz``;
row 1 is ``A10 px + A11 py + A12 pz = x2 px + x4 py + x5 pz``; row 2 is
``A20 px + A21 py + A22 pz = x3 px + x5 py + x6 pz``.

Because ``h`` is linear in the positions, the same regression can be written for
the impedance entries themselves, ``q = [vech K, vech B, vech M]`` (vech: the six
unique entries in the order above): ``z_k = [chi(s_k) chi(d_k) chi(a_k)] q`` with
the filtered positions ``s_k = p_k + 2 p_{k-1} + p_{k-2}``,
``d_k = (2/T)(p_k - p_{k-2})`` and ``a_k = (4/T^2)(p_k - 2 p_{k-1} + p_{k-2})``.
``x = J q`` is Eq. (B3) entry by entry. Least squares in ``q`` and in ``x`` give
the same estimate; ``q`` is better conditioned (``x`` holds terms of size
``4 M / T^2``, about 10^5 for grams at 1 kHz, that cancel in K) and its
covariance is directly that of the impedance entries, so the estimators here
solve in ``q`` and report both.

Force bias (preload). Palpation measures forces about an operating point that
is itself loaded: the probe presses the tissue with a preload ``f_0``, so the
measured force is ``f = K p + B p' + M p'' + f_0`` with p measured from the
point where the force is ``f_0``. A constant force passes the sum
``f_k + 2 f_{k-1} + f_{k-2}`` as ``4 f_0``, so Eq. (6) becomes

    z_k = A1 p_k + A2 p_{k-1} + A3 p_{k-2} + 4 f_0

and the regression gains three columns ``4 I`` and three parameters
``f_0 = (f_0x, f_0y, f_0z)`` (N): ``q = [vech K, vech B, vech M, f_0]`` (21
entries). Estimating ``f_0`` jointly removes the error of subtracting a
preload measured from one noisy sample (which a model without bias can only
absorb by distorting K).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .. import checks
from ..base import Block, StateSpaceLTI
from ..layout import Fields

__all__ = [
    "ImpedanceModel",
    "bilinear_coefficients",
    "impedance_from_coefficients",
    "regressor",
    "regressor_into",
    "impedance_regressor",
    "impedance_regressor_into",
    "theta_from_x",
    "x_from_theta",
    "impedance_from_x",
    "x_from_impedance",
    "regression_data",
    "DEFAULT_PRIOR_STD",
    "DEFAULT_BIAS_PRIOR_STD",
    "ImpedanceEstimate",
    "estimate_impedance",
]

VECH_INDEX = ((0, 0), (1, 0), (2, 0), (1, 1), (2, 1), (2, 2))
"""(row, column) of the six unique entries of a symmetric 3x3 matrix, in x order (Eq. 9)."""

DEFAULT_PRIOR_STD = (1.0e5, 1.0e3, 0.1)
"""Default prior standard deviations of every entry of K (N/m), B (N s/m), M (kg).

Weak next to tissue (K ~ 10-5000 N/m, B ~ 0.1-10 N s/m, M ~ grams), so they only
decide the directions the data do not determine. The mass bound 0.1 kg matters:
under one sine per axis only K - w^2 M is seen, and the reported K uncertainty
then includes w^2 * 0.1 kg (about 4 N/m at 1 Hz).
"""


DEFAULT_BIAS_PRIOR_STD = 10.0
"""Default prior standard deviation of each entry of the force bias f_0, N (weak next to the
0.01-5 N preloads of palpation)."""


# -- validation helpers --------------------------------------------------------


_PERIOD = "T (sample period, s)"
_SYMMETRY = 1e-9
"""How far from symmetric (relative to the largest entry) a 3x3 K, B, M or A may be."""


def _same_shape_triplet(names, values):
    arrays = [checks.finite_array(n, v) for n, v in zip(names, values)]
    shapes = {a.shape for a in arrays}
    if len(shapes) != 1:
        desc = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrays))
        raise ValueError(f"{', '.join(names)} must have one common shape (scalars or 3x3), got {desc}")
    return arrays


def _out(arr: np.ndarray):
    return float(arr) if arr.ndim == 0 else arr


# -- Eq. (6) and (B4) ------------------------------------------------------------


def bilinear_coefficients(K, B, M, T):
    """(A1, A2, A3) of Eq. (6) from stiffness, damping and mass.

    Args:
        K: stiffness, N/m; B: damping, N s/m; M: mass, kg. Scalars (one axis) or
            arrays of one common shape (3x3 matrices for the 3-D impedance).
        T: sample period, s (> 0).

    Returns:
        ``A1 = K + 2B/T + 4M/T^2``, ``A2 = 2K - 8M/T^2``, ``A3 = K - 2B/T + 4M/T^2``
        (N/m), floats for scalar input, arrays otherwise. With them
        ``f_k + 2 f_{k-1} + f_{k-2} = A1 p_k + A2 p_{k-1} + A3 p_{k-2}`` is the bilinear
        (Tustin) discretization of ``f = K p + B p' + M p''``.
    """
    T = checks.positive(_PERIOD, T)
    K, B, M = _same_shape_triplet(("K", "B", "M"), (K, B, M))
    A1 = K + (2.0 / T) * B + (4.0 / T**2) * M
    A2 = 2.0 * K - (8.0 / T**2) * M
    A3 = K - (2.0 / T) * B + (4.0 / T**2) * M
    return _out(A1), _out(A2), _out(A3)


def impedance_from_coefficients(A1, A2, A3, T):
    """(K, B, M) from the coefficients of Eq. (6): Eq. (B4) with the DESIGN.md erratum.

    ``K = (A1 + A2 + A3)/4`` (N/m), ``B = T (A1 - A3)/4`` (N s/m),
    ``M = T^2 (A1 - A2 + A3)/16`` (kg). Scalars or arrays of one common shape;
    ``T`` the sample period in s.
    """
    T = checks.positive(_PERIOD, T)
    A1, A2, A3 = _same_shape_triplet(("A1", "A2", "A3"), (A1, A2, A3))
    K = (A1 + A2 + A3) / 4.0
    B = T * (A1 - A3) / 4.0
    M = T**2 * (A1 - A2 + A3) / 16.0
    return _out(K), _out(B), _out(M)


# -- the regressor (Eq. 11, corrected) and the parameter vector (Eq. 9, B1-B2) ------


@njit(cache=True)
def _symmetric_block_into(v0, v1, v2, h, col):
    h[0, col + 0] = v0
    h[0, col + 1] = v1
    h[0, col + 2] = v2
    h[0, col + 3] = 0.0
    h[0, col + 4] = 0.0
    h[0, col + 5] = 0.0
    h[1, col + 0] = 0.0
    h[1, col + 1] = v0
    h[1, col + 2] = 0.0
    h[1, col + 3] = v1
    h[1, col + 4] = v2
    h[1, col + 5] = 0.0
    h[2, col + 0] = 0.0
    h[2, col + 1] = 0.0
    h[2, col + 2] = v0
    h[2, col + 3] = 0.0
    h[2, col + 4] = v1
    h[2, col + 5] = v2


@njit(cache=True)
def regressor_into(p_k, p_km1, p_km2, h):
    """Write the 3x18 regressor of Eq. (11) (corrected) into ``h``; numba-compiled.

    ``p_k``, ``p_km1``, ``p_km2``: positions (m) at ticks k, k-1, k-2, 3 entries each
    (any 1-D float64 arrays of length >= 3, e.g. views of a kernel's input).
    ``h``: preallocated float64 array of shape (3, 18). Then ``h @ x`` equals
    ``A1 p_k + A2 p_{k-1} + A3 p_{k-2}`` for the x of Eq. (9).
    """
    _symmetric_block_into(p_k[0], p_k[1], p_k[2], h, 0)
    _symmetric_block_into(p_km1[0], p_km1[1], p_km1[2], h, 6)
    _symmetric_block_into(p_km2[0], p_km2[1], p_km2[2], h, 12)


@njit(cache=True)
def impedance_regressor_into(p_k, p_km1, p_km2, T, h):
    """Write the 3x18 regressor of ``q = [vech K, vech B, vech M]`` into ``h``; numba-compiled.

    ``h @ q`` equals ``A1 p_k + A2 p_{k-1} + A3 p_{k-2}`` (N) for positions in m and
    ``T`` in s: it is the Eq. (11) regressor times the map ``x = J q`` of Eq. (B3),
    i.e. the Eq. (11) blocks filled with ``s = p_k + 2 p_{k-1} + p_{k-2}``,
    ``d = (2/T)(p_k - p_{k-2})`` and ``a = (4/T^2)(p_k - 2 p_{k-1} + p_{k-2})``.
    """
    c_b = 2.0 / T
    c_m = 4.0 / (T * T)
    _symmetric_block_into(
        p_k[0] + 2.0 * p_km1[0] + p_km2[0],
        p_k[1] + 2.0 * p_km1[1] + p_km2[1],
        p_k[2] + 2.0 * p_km1[2] + p_km2[2],
        h,
        0,
    )
    _symmetric_block_into(
        c_b * (p_k[0] - p_km2[0]), c_b * (p_k[1] - p_km2[1]), c_b * (p_k[2] - p_km2[2]), h, 6
    )
    _symmetric_block_into(
        c_m * ((p_k[0] - p_km1[0]) - (p_km1[0] - p_km2[0])),
        c_m * ((p_k[1] - p_km1[1]) - (p_km1[1] - p_km2[1])),
        c_m * ((p_k[2] - p_km1[2]) - (p_km1[2] - p_km2[2])),
        h,
        12,
    )


def _position(name: str, value) -> np.ndarray:
    return np.ascontiguousarray(checks.finite_array(name, value, (3,)))


def regressor(p_k, p_km1, p_km2) -> np.ndarray:
    """The (3, 18) regressor h_k of Eq. (11), third row corrected.

    Args:
        p_k, p_km1, p_km2: positions (m, 3 entries each) at ticks k, k-1 and k-2.

    Returns:
        ``h`` with ``h @ x == A1 p_k + A2 p_km1 + A3 p_km2`` for symmetric A1, A2,
        A3 and ``x = x_from_theta(A1, A2, A3)``.
    """
    h = np.empty((3, 18))
    regressor_into(_position("p_k", p_k), _position("p_km1", p_km1), _position("p_km2", p_km2), h)
    return h


def impedance_regressor(p_k, p_km1, p_km2, T) -> np.ndarray:
    """The (3, 18) regressor of ``q = [vech K, vech B, vech M]``; see :func:`impedance_regressor_into`."""
    T = checks.positive(_PERIOD, T)
    h = np.empty((3, 18))
    impedance_regressor_into(
        _position("p_k", p_k), _position("p_km1", p_km1), _position("p_km2", p_km2), T, h
    )
    return h


def _vech(name: str, A) -> np.ndarray:
    A = checks.symmetric_matrix(name, A, 3, tol=_SYMMETRY)
    return np.array([A[r, c] for r, c in VECH_INDEX])


def _unvech(v) -> np.ndarray:
    A = np.empty((3, 3))
    for i, (r, c) in enumerate(VECH_INDEX):
        A[r, c] = A[c, r] = v[i]
    return A


def theta_from_x(x):
    """(A1, A2, A3), symmetric 3x3 (N/m), from the 18-parameter vector x of Eq. (9) (Eq. B1-B2)."""
    x = checks.finite_array("x", x, (18,))
    return _unvech(x[0:6]), _unvech(x[6:12]), _unvech(x[12:18])


def x_from_theta(A1, A2, A3) -> np.ndarray:
    """The 18-parameter vector x of Eq. (9) from symmetric A1, A2, A3 (3x3, N/m)."""
    return np.concatenate([_vech("A1", A1), _vech("A2", A2), _vech("A3", A3)])


def impedance_from_x(x, T):
    """(K, B, M), symmetric 3x3 in N/m, N s/m, kg, from x of Eq. (9): Eq. (16)-(17), corrected."""
    return impedance_from_coefficients(*theta_from_x(x), T)


def x_from_impedance(K, B, M, T) -> np.ndarray:
    """The 18-parameter vector x of Eq. (9) for symmetric K (N/m), B (N s/m), M (kg)."""
    K, B, M = (checks.symmetric_matrix(n, A, 3, tol=_SYMMETRY) for n, A in (("K", K), ("B", B), ("M", M)))
    return x_from_theta(*bilinear_coefficients(K, B, M, T))


def _x_from_q_matrix(T: float) -> np.ndarray:
    """J of ``x = J q`` (18x18): Eq. (B3) for each of the six unique entries."""
    J = np.zeros((18, 18))
    for i in range(6):
        k, b, m = i, 6 + i, 12 + i
        J[i, k], J[i, b], J[i, m] = 1.0, 2.0 / T, 4.0 / T**2
        J[6 + i, k], J[6 + i, m] = 2.0, -8.0 / T**2
        J[12 + i, k], J[12 + i, b], J[12 + i, m] = 1.0, -2.0 / T, 4.0 / T**2
    return J


def _kbm_from_q_matrix() -> np.ndarray:
    """(27, 18) map from q to [K row-major, B row-major, M row-major]."""
    G = np.zeros((27, 18))
    for which in range(3):
        for i, (r, c) in enumerate(VECH_INDEX):
            G[9 * which + 3 * r + c, 6 * which + i] = 1.0
            G[9 * which + 3 * c + r, 6 * which + i] = 1.0
    return G


# -- batch estimate (Eq. 12-14) --------------------------------------------------


def regression_data(positions, forces):
    """The stacked regression of Eq. (12): ``H`` (3(n-2), 18) of Eq. (11) rows and ``Z`` (3(n-2),).

    Args:
        positions: (n, 3) positions in m from the equilibrium point, one row per sample.
        forces: (n, 3) forces in N at the same samples.

    Returns:
        ``H`` and ``Z`` with rows ``3(k-2) + i`` holding row ``i`` of ``h_k`` and
        ``z_k = f_k + 2 f_{k-1} + f_{k-2}``, for k = 2 .. n-1; ``H x = Z`` for noise-free
        data of the bilinear model.
    """
    p = checks.finite_array("positions", positions)
    f = checks.finite_array("forces", forces)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3), got {p.shape}")
    if f.shape != p.shape:
        raise ValueError(f"forces must have the shape of positions {p.shape}, got {f.shape}")
    if p.shape[0] < 3:
        raise ValueError(f"positions must have at least 3 samples, got {p.shape[0]}")
    n = p.shape[0] - 2
    H = np.zeros((n, 3, 18))
    for lag, col in ((0, 0), (1, 6), (2, 12)):
        _stack_symmetric_blocks(H, col, p[2 - lag : p.shape[0] - lag])
    Z = f[2:] + 2.0 * f[1:-1] + f[:-2]
    return H.reshape(3 * n, 18), Z.reshape(3 * n)


def _stack_symmetric_blocks(H, col, v):
    H[:, 0, col : col + 3] = v
    H[:, 1, col + 1] = v[:, 0]
    H[:, 1, col + 3] = v[:, 1]
    H[:, 1, col + 4] = v[:, 2]
    H[:, 2, col + 2] = v[:, 0]
    H[:, 2, col + 4] = v[:, 1]
    H[:, 2, col + 5] = v[:, 2]


def _impedance_regression_matrix(p: np.ndarray, T: float) -> np.ndarray:
    """Stacked (3(n-2), 18) regressor of q, from the filtered positions s, d, a."""
    n = p.shape[0] - 2
    H = np.zeros((n, 3, 18))
    first_diff = np.diff(p, axis=0)
    _stack_symmetric_blocks(H, 0, p[2:] + 2.0 * p[1:-1] + p[:-2])
    _stack_symmetric_blocks(H, 6, (2.0 / T) * (p[2:] - p[:-2]))
    _stack_symmetric_blocks(H, 12, (4.0 / T**2) * (first_diff[1:] - first_diff[:-1]))
    return H.reshape(3 * n, 18)


@dataclass(frozen=True)
class ImpedanceEstimate:
    """Result of :func:`estimate_impedance`.

    Attributes:
        K, B, M: symmetric 3x3 estimates (N/m, N s/m, kg).
        K_std, B_std, M_std: standard errors of every entry, same units. An entry
            whose standard error is close to its prior standard deviation was not
            determined by the data (see :meth:`identified`).
        bias: (3,) the force bias f_0 (N): the force at p = 0, e.g. the preload of a
            palpation (zeros when not estimated).
        bias_std: (3,) its standard errors, N (zeros when not estimated).
        x: the 18-parameter vector of Eq. (9) (N/m).
        covariance: (18, 18) covariance of ``x``, ``sigma^2 (H^T W H)^-1`` where the
            data determine x (the prior fills in the rest; see estimate_impedance).
        impedance_covariance: covariance of ``q = [vech K, vech B, vech M]`` (18, 18), or
            of ``q = [vech K, vech B, vech M, f_0]`` (21, 21) when the bias is estimated.
        residual: (n-2, 3) equation error ``z_k - h_k x - 4 f_0`` (N), k = 2 .. n-1.
        equation_error_variance: the long-run variance sigma^2 of the weighted
            equation error used for the covariance (N^2 times the weight's unit).
        force_noise_std: force noise (N) that, if white, explains the residual
            (``sqrt(mean(residual^2) / 6)``, since z sums f with weights 1, 2, 1).
        rank: numerical rank of the data alone (18, or 21 with the bias: every direction excited).
        prior_std: the prior standard deviations of K, B, M entries used.
        T: sample period, s.
        bias_prior_std: the prior standard deviation of each bias entry, N (0: not estimated).
    """

    K: np.ndarray
    B: np.ndarray
    M: np.ndarray
    K_std: np.ndarray
    B_std: np.ndarray
    M_std: np.ndarray
    x: np.ndarray
    covariance: np.ndarray
    impedance_covariance: np.ndarray
    residual: np.ndarray
    equation_error_variance: float
    force_noise_std: float
    rank: int
    prior_std: tuple = field(default=DEFAULT_PRIOR_STD)
    T: float = 0.0
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias_std: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias_prior_std: float = 0.0

    def identified(self, rel_tol: float = 0.1) -> dict:
        """Which entries the data determine: std <= rel_tol * (largest |entry| of that matrix).

        Returns ``{"K": bool 3x3, "B": bool 3x3, "M": bool 3x3}``.
        """
        out = {}
        for name in ("K", "B", "M"):
            value, std = getattr(self, name), getattr(self, name + "_std")
            out[name] = std <= rel_tol * np.abs(value).max()
        return out

    def summary(self) -> str:
        """A short table of every K, B, M entry with its standard error."""
        lines = []
        for name, unit in (("K", "N/m"), ("B", "N s/m"), ("M", "kg")):
            value, std = getattr(self, name), getattr(self, name + "_std")
            entries = ", ".join(f"{value[r, c]:.4g}+-{std[r, c]:.2g}" for r, c in VECH_INDEX)
            lines.append(f"{name} [{unit}] (00,10,20,11,21,22): {entries}")
        if self.bias_prior_std > 0:
            entries = ", ".join(f"{v:.4g}+-{e:.2g}" for v, e in zip(self.bias, self.bias_std, strict=True))
            lines.append(f"f_0 [N] (x, y, z): {entries}")
        return "\n".join(lines)


def _prior_std(prior_std) -> np.ndarray:
    try:
        arr = np.asarray(prior_std, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or np.isnan(arr).any() or not np.all(arr > 0):
        raise ValueError(
            "prior_std must be three positive numbers (std of K in N/m, B in N s/m, M in kg; "
            f"inf for no prior), got {prior_std!r}"
        )
    return arr


def estimate_impedance(positions, forces, T, weights=None, prior_std=DEFAULT_PRIOR_STD, noise_lags=2,
                       bias=True, bias_prior_std=DEFAULT_BIAS_PRIOR_STD):
    """Batch weighted least-squares estimate of symmetric K, B, M and a force bias (Eq. 12-14).

    Solves ``argmin (Z - H x - 4 f_0)^T W (Z - H x - 4 f_0)`` over the 18-parameter
    x of Eq. (9) and, with ``bias`` (default), the constant force bias ``f_0`` (the
    preload; module docstring), with ``z_k = f_k + 2 f_{k-1} + f_{k-2}`` and ``h_k``
    of Eq. (11), k = 2 .. n-1, regularized by a weak zero-mean Gaussian prior on every
    entry of K, B, M (std ``prior_std``) and of f_0 (std ``bias_prior_std``, N). Where the data determine x, the prior changes nothing and the
    covariance is ``sigma^2 (H^T W H)^-1``; where they do not (e.g. K and M on an
    axis excited at one frequency, where only ``K - w^2 M`` is seen), the estimate
    stays at the prior mean 0 and the reported standard error equals the prior
    std: the estimator says "not identified" instead of returning noise.

    ``sigma^2`` is the long-run variance of the weighted equation error,
    ``gamma_0 + 2 (gamma_1 + ... + gamma_L)`` with ``L = noise_lags``: white force
    noise of variance s^2 makes the error of z the moving sum (1, 2, 1) of it, with
    autocovariances (6, 4, 1) s^2, and for excitation well below the Nyquist rate
    the parameter error sees 6 + 8 + 2 = 16 s^2, not 6 s^2 (the textbook formula
    would understate the standard errors by a factor 1.6). Raise ``noise_lags``
    for filtered (correlated) force noise. Measured over 100 noise draws (the
    multi-sine below, 0.01 N): the spread of every entry of K, B and M is 0.83 to
    1.09 times its reported standard error. Under the paper's excitation the
    spread of B is 0.91-1.05 times its std, while the reported std of K is about
    twice its spread, because it includes ``w^2`` times the prior std of M: the
    part of K the data cannot separate from M.

    Measured identifiability (``python -m benchmarks.bench_impedance``; K 400-900
    N/m with off-diagonals 30-80 N/m, B 2-4 N s/m, M 15-30 g; 20 s at 1 kHz;
    continuous-model data from analytic derivatives; error = largest entry error
    over the largest true entry, mean / worst of 20 noise draws):

        excitation                  noise    K              B             M
        paper: 0.1 mm p-p at 0.8,   0.003 N  0.27 / 0.43 %  3.9 / 6.5 %   not identified:
        0.9, 1.0 Hz on x, y, z      0.01 N   0.38 / 0.70 %  13 / 22 %     std = prior 0.1 kg
        multi-sine, 5 frequencies   0.003 N  0.09 / 0.15 %  0.6 / 0.8 %   1.5 / 1.7 %
        per axis, 0.7-50 Hz         0.01 N   0.24 / 0.46 %  1.1 / 1.7 %   1.6 / 2.0 %

    With the paper's excitation K is recovered, B roughly (its reported std is
    3 % / 10 % of the largest B), M not at all, and :meth:`ImpedanceEstimate.identified`
    says so. The 1.5 % in M under the multi-sine is the bias of the bilinear model
    itself against the continuous one at 50 Hz (frequency warping,
    ``tan(wT/2)/(wT/2)``), not noise, and is not part of the reported covariance.

    Args:
        positions: (n, 3) positions in m from the equilibrium point, n >= 8.
        forces: (n, 3) measured forces in N at the same samples.
        T: sample period, s (> 0).
        weights: None (all 1), (n,) per sample or (n, 3) per sample and axis, >= 0:
            the weight of the equation of ``z_k`` is ``weights[k]``.
        prior_std: std of every entry of K (N/m), B (N s/m), M (kg) in the prior;
            ``inf`` entries remove the prior on that part (pure least squares; then
            an undetermined direction shows as a huge or infinite variance).
        noise_lags: number of lags of the equation error's autocovariance in sigma^2.
        bias: estimate the force bias f_0 jointly (True) or assume it is 0 (False: the
            18-parameter regression of Eq. 12-14 exactly).
        bias_prior_std: prior std of each entry of f_0, N (> 0).

    Returns:
        An :class:`ImpedanceEstimate` (``bias``, ``bias_std``: f_0 and its standard errors).

    Raises:
        ValueError: wrong shapes, NaN or infinite samples or weights, negative
            weights, T not positive, fewer than 8 samples (or fewer than 18 weighted
            equations), a bad prior_std or noise_lags.
    """
    T = checks.positive(_PERIOD, T)
    p = checks.finite_array("positions", positions)
    f = checks.finite_array("forces", forces)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3) (m), got {p.shape}")
    if f.shape != p.shape:
        raise ValueError(f"forces must have the shape of positions {p.shape} (N), got {f.shape}")
    n = p.shape[0]
    if n < 8:
        raise ValueError(f"positions must have at least 8 samples (6 equations of 3 rows for 18 parameters), got {n}")
    prior = _prior_std(prior_std)
    if isinstance(noise_lags, bool) or not isinstance(noise_lags, numbers.Integral) or noise_lags < 0:
        raise ValueError(f"noise_lags must be a non-negative integer, got {noise_lags!r}")
    if weights is None:
        w = np.ones((n - 2, 3))
    else:
        w_in = checks.finite_array("weights", weights)
        if w_in.shape == (n,):
            w_in = np.repeat(w_in[:, None], 3, axis=1)
        elif w_in.shape != (n, 3):
            raise ValueError(f"weights must have shape ({n},) or ({n}, 3), got {w_in.shape}")
        if (w_in < 0).any():
            raise ValueError("weights must be non-negative")
        w = w_in[2:]
    bias = bool(bias)
    if bias:
        b_std = float(bias_prior_std)
        if not (np.isfinite(b_std) and b_std > 0):
            raise ValueError(f"bias_prior_std must be a positive finite force in N, got {bias_prior_std!r}")
    n_q = 21 if bias else 18
    if np.count_nonzero(w) < n_q:
        raise ValueError(f"weights leave {np.count_nonzero(w)} equations with positive weight; {n_q} are needed")

    H_x, Z = regression_data(p, f)
    J = _x_from_q_matrix(T)
    H_q = _impedance_regression_matrix(p, T)
    if bias:
        H_q = np.hstack([H_q, np.tile(4.0 * np.eye(3), (n - 2, 1))])
    sqrt_w = np.sqrt(w.reshape(-1))
    A = H_q * sqrt_w[:, None]
    b = Z * sqrt_w

    col_norm = np.linalg.norm(A, axis=0)
    col_norm[col_norm == 0.0] = 1.0
    A_n = A / col_norm
    R_aug = np.linalg.qr(np.column_stack([A_n, b]), mode="r")
    R, Qtb = R_aug[:n_q, :n_q], R_aug[:n_q, n_q]
    q_ls_n, _, rank, _ = np.linalg.lstsq(R, Qtb, rcond=1e-8)
    r_w = (b - A_n @ q_ls_n).reshape(n - 2, 3)
    dof = max(r_w.size - rank, 1)
    gamma = [np.sum(r_w[: r_w.shape[0] - lag] * r_w[lag:]) / dof for lag in range(noise_lags + 1)]
    sigma2 = gamma[0] + 2.0 * sum(gamma[1:])
    floor = max(1e-6 * gamma[0], (1e-15 * np.sqrt(np.mean(b**2))) ** 2, np.finfo(float).tiny)
    sigma2 = max(sigma2, floor)

    prior_diag = np.repeat(1.0 / prior, 6)
    if bias:
        prior_diag = np.concatenate([prior_diag, np.full(3, 1.0 / b_std)])
    prior_rows = np.diag(prior_diag / col_norm)
    A_post = np.vstack([R / np.sqrt(sigma2), prior_rows])
    b_post = np.concatenate([Qtb / np.sqrt(sigma2), np.zeros(n_q)])
    U, s_val, Vt = np.linalg.svd(A_post, full_matrices=False)
    with np.errstate(divide="ignore"):
        inv_s = np.where(s_val > 0.0, 1.0 / s_val, np.inf)
    q = (Vt.T @ ((U.T @ b_post) * np.where(np.isfinite(inv_s), inv_s, 0.0))) / col_norm
    scaled_V = (Vt.T * inv_s) / col_norm[:, None]
    with np.errstate(invalid="ignore"):
        C_q = scaled_V @ scaled_V.T
        V18 = scaled_V[:18]
        C_x = (J @ V18) @ (J @ V18).T
        kbm_std = np.sqrt(np.sum((_kbm_from_q_matrix() @ V18) ** 2, axis=1)).reshape(3, 3, 3)

    x = J @ q[:18]
    f0 = q[18:21].copy() if bias else np.zeros(3)
    f0_std = np.sqrt(np.diag(C_q)[18:21]) if bias else np.zeros(3)
    residual = (Z - H_x @ x - np.tile(4.0 * f0, n - 2)).reshape(n - 2, 3)
    K, B, M = _unvech(q[0:6]), _unvech(q[6:12]), _unvech(q[12:18])
    return ImpedanceEstimate(
        K=K,
        B=B,
        M=M,
        K_std=kbm_std[0],
        B_std=kbm_std[1],
        M_std=kbm_std[2],
        x=x,
        covariance=C_x,
        impedance_covariance=C_q,
        residual=residual,
        equation_error_variance=float(sigma2),
        force_noise_std=float(np.sqrt(np.mean(residual**2) / 6.0)),
        rank=int(rank),
        prior_std=tuple(float(v) for v in prior),
        T=T,
        bias=f0,
        bias_std=f0_std,
        bias_prior_std=b_std if bias else 0.0,
    )


# -- the block ----------------------------------------------------------------------


_MODEL_STATE = Fields("ImpedanceModel state", ("p_km1", 3), ("p_km2", 3), ("f_km1", 3), ("f_km2", 3))
_MODEL_PARAMS = Fields("ImpedanceModel kernel parameters", ("A1", (3, 3)), ("A2", (3, 3)), ("A3", (3, 3)))
_X = _MODEL_STATE.at
_P = _MODEL_PARAMS.at
_ROW = _MODEL_PARAMS.strides


@njit(cache=True)
def _impedance_model_force(u, x, p, i):
    """Row i of f_k = A1 p_k + A2 p_{k-1} + A3 p_{k-2} - 2 f_{k-1} - f_{k-2} (A row-major)."""
    acc = -2.0 * x[_X.f_km1 + i] - x[_X.f_km2 + i]
    for j in range(3):
        acc += (p[_P.A1 + _ROW.A1 * i + j] * u[j] + p[_P.A2 + _ROW.A2 * i + j] * x[_X.p_km1 + j]
                + p[_P.A3 + _ROW.A3 * i + j] * x[_X.p_km2 + j])
    return acc


@njit(cache=True)
def _impedance_model_output(k, x, u, p, y):
    for i in range(3):
        y[i] = _impedance_model_force(u, x, p, i)


@njit(cache=True)
def _impedance_model_update(k, x, u, p):
    f0 = _impedance_model_force(u, x, p, 0)
    f1 = _impedance_model_force(u, x, p, 1)
    f2 = _impedance_model_force(u, x, p, 2)
    for i in range(3):
        x[_X.p_km2 + i] = x[_X.p_km1 + i]
        x[_X.p_km1 + i] = u[i]
        x[_X.f_km2 + i] = x[_X.f_km1 + i]
    x[_X.f_km1] = f0
    x[_X.f_km1 + 1] = f1
    x[_X.f_km1 + 2] = f2


class ImpedanceModel(Block):
    """A linear environment: position in, force out, by the bilinear recursion of Eq. (6).

    ``f_k = A1 p_k + A2 p_{k-1} + A3 p_{k-2} - 2 f_{k-1} - f_{k-2}`` with (A1, A2, A3)
    from :func:`bilinear_coefficients` for the block's own period T (the diagram's
    dt times the block's rate): the Tustin discretization of
    ``f = K p + B p' + M p''``. Its frequency response is exactly
    ``K + j w_d B - w_d^2 M`` at the prewarped ``w_d = (2/T) tan(w T/2)``.

    Input ``p`` (3): position in m from the equilibrium point.
    Output ``f`` (3): force in N (direct feedthrough from ``p`` through A1).
    Parameters ``K`` (N/m), ``B`` (N s/m), ``M`` (kg): 3x3 matrices (a scalar means
    that value times the identity); changeable between runs. Symmetric for a
    physical environment, though the recursion does not require it.
    State: ``p_km1``, ``p_km2`` (m), ``f_km1``, ``f_km2`` (N).

    The recursion has a double pole at z = -1 (the bilinear image of the
    improper Z(s)): a jump of the position, including a first sample away from the
    initial history, starts an oscillation at the Nyquist frequency that never
    decays. The history starts at rest at ``initial_position`` (default 0) with
    the static force ``K initial_position``; start the input there and move it
    smoothly.
    """

    output = staticmethod(_impedance_model_output)
    update = staticmethod(_impedance_model_update)

    def __init__(self, K, B=0.0, M=0.0, initial_position=0.0, **kw):
        super().__init__(**kw)
        owner = "ImpedanceModel"
        K, B, M = (checks.matrix(f"{owner} {n}", v, 3, scalar=True) for n, v in (("K", K), ("B", B), ("M", M)))
        p0 = checks.per_axis(f"{owner} initial_position (m)", initial_position, 3)
        self.declare_param("K", K)
        self.declare_param("B", B)
        self.declare_param("M", M)
        self.declare_input("p", 3, unit="m")
        self.declare_output("f", 3, unit="N")
        self.declare_direct_feedthrough(("p", "f"))
        _MODEL_STATE.declare_states(self, p_km1=p0, p_km2=p0, f_km1=K @ p0, f_km2=K @ p0)

    def pack_params(self, values, dt):
        A1, A2, A3 = bilinear_coefficients(values["K"], values["B"], values["M"], self.period(dt))
        return _MODEL_PARAMS.pack(A1=A1, A2=A2, A3=A3)

    def lti(self, dt: float | None = None):
        """(A, B, C, D, T) over the state ``[p_km1, p_km2, f_km1, f_km2]``, input ``p``, output ``f``.

        ``dt`` is the diagram's base period (default: the one of the last compile).
        """
        try:
            T = self.period(dt)
        except ValueError:
            raise ValueError("ImpedanceModel.lti() needs the sample period: compile the diagram first or pass dt=") from None
        A1, A2, A3 = bilinear_coefficients(self.params["K"], self.params["B"], self.params["M"], T)
        I, Z = np.eye(3), np.zeros((3, 3))
        C = np.hstack([A2, A3, -2 * I, -I])
        A = np.vstack([np.hstack([Z, Z, Z, Z]), np.hstack([I, Z, Z, Z]), C, np.hstack([Z, Z, I, Z])])
        Bm = np.vstack([I, Z, A1, Z])
        return StateSpaceLTI(A, Bm, C, A1, T)
