"""Recursive least squares (paper Sec. 4.3.1, Eq. 15) as a numba core and as blocks.

The core, :func:`rls_update`, is weighted recursive least squares for a vector
measurement ``z = h theta + v`` with ``h`` of shape (n_outputs, n_params) and a
diagonal measurement weight ``w`` (ideally ``w_i = 1 / var(v_i)``, in which case
``P`` is the covariance of the estimate). It is Eq. (15) of the paper with the
erratum of DESIGN.md: the regressor in the innovation and in the gain is the new
one, ``h_{k+1}``::

    theta_{k+1} = theta_k + L_{k+1} (z_{k+1} - h_{k+1} theta_k)
    L_{k+1}     = P_k h_{k+1}^T (h_{k+1} P_k h_{k+1}^T + W^-1)^-1
    P_{k+1}     = P_k - L_{k+1} h_{k+1} P_k

How it stays numerically safe:

* The rows of a measurement are processed one after the other (exact for a
  diagonal ``W``), so no matrix is inverted: each row is a scalar update with
  ``g = P h_i^T``, ``s = h_i g + 1/w_i``, ``theta += g e / s`` and the symmetric
  rank-one downdate ``P -= g g^T / s``. That downdate is the Joseph form
  ``(I - L h) P (I - L h)^T + L w^-1 L^T`` with the optimal gain, written so that
  it is computed once for the upper triangle and mirrored: ``P`` is exactly
  symmetric after every step.
* Each new diagonal entry is kept at or above its exact lower bound
  ``P_jj (1/w_i) / s`` (Cauchy-Schwarz), so rounding cannot drive a variance to
  zero or below.
* Forgetting ``lam`` in (0, 1] divides ``P`` by ``lam`` before each measurement
  (exponential forgetting: the sample of age ``a`` has weight ``lam**a``).
* Wind-up guard: with poor excitation, forgetting inflates ``P`` without bound in
  the directions the data do not reach (``P ~ lam**-k``), and the next burst of
  excitation then produces a huge jump. Here forgetting is only applied as far as
  no diagonal entry of ``P`` exceeds its cap ``p_cap`` (by default the initial
  covariance's diagonal): the division by ``lam`` is replaced by a multiplication
  by ``min(1/lam, min_i p_cap_i / P_ii)`` (never below 1). Since the measurement
  update only shrinks ``P``, every diagonal entry stays below its cap, and because
  ``P`` is positive definite ``|P_ij| <= sqrt(cap_i cap_j)``: ``P`` is bounded. The
  cost of the guard: once one unexcited direction has reached its cap,
  forgetting stops for all directions until that direction is excited again.
  With ``lam = 1`` there is no forgetting and ``P`` never grows.
* A measurement with a NaN or infinite entry in ``h``, ``z`` or ``w`` is skipped
  (the estimate and ``P`` are left untouched) and reported by the return flag so
  the caller can count it. A row with ``w_i = 0`` carries no information and is
  ignored.

Measured here (tests/blocks/test_estimation.py): 10^6 updates of the
18-parameter impedance regressor excited on one axis by one sine, with
forgetting 0.99, keep ``P`` exactly symmetric and positive definite and the
estimate finite; without the cap the same run overflows ``P`` within 10^5 steps.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "RLS_UPDATED",
    "RLS_SKIPPED_NONFINITE",
    "rls_update",
    "rls_apply_forgetting",
]

RLS_UPDATED = 0
"""Return flag of :func:`rls_update`: the measurement was used."""
RLS_SKIPPED_NONFINITE = 1
"""Return flag of :func:`rls_update`: a NaN or infinite entry, the measurement was skipped."""


@njit(cache=True)
def rls_apply_forgetting(P, lam, p_cap):
    """Divide ``P`` (n, n) by ``lam`` in place, as far as the diagonal caps ``p_cap`` (n,) allow.

    The applied factor is ``min(1/lam, min_i p_cap_i / P_ii)``, and at least 1.
    Returns the factor.
    """
    n = P.shape[0]
    if lam >= 1.0:
        return 1.0
    factor = 1.0 / lam
    for i in range(n):
        pii = P[i, i]
        if pii > 0.0:
            room = p_cap[i] / pii
            if room < factor:
                factor = room
    if factor <= 1.0:
        return 1.0
    for i in range(n):
        for j in range(n):
            P[i, j] *= factor
    return factor


@njit(cache=True)
def rls_update(theta, P, h, z, w, lam, p_cap, g, innovation):
    """One weighted RLS step (Eq. 15, corrected) in place; returns a flag.

    Args:
        theta: (n_params,) estimate, updated in place.
        P: (n_params, n_params) symmetric positive definite covariance, in place.
        h: (n_outputs, n_params) regressor rows of this measurement.
        z: (n_outputs,) measurement.
        w: (n_outputs,) diagonal of the measurement weight (1 / noise variance), >= 0.
        lam: forgetting factor in (0, 1]; 1 is none.
        p_cap: (n_params,) caps on the diagonal of ``P`` for the wind-up guard
            (``np.inf`` for no cap); see the module docstring.
        g: (n_params,) scratch array.
        innovation: (n_outputs,) written with the a-priori innovation ``z - h theta``
            (before this step), or left untouched when the step is skipped.

    Returns:
        :data:`RLS_UPDATED` (0), or :data:`RLS_SKIPPED_NONFINITE` (1) when ``h``,
        ``z`` or ``w`` holds a NaN or infinite value (nothing is changed).
    """
    n_outputs, n_params = h.shape
    for i in range(n_outputs):
        if not (np.isfinite(z[i]) and np.isfinite(w[i])):
            return RLS_SKIPPED_NONFINITE
        for j in range(n_params):
            if not np.isfinite(h[i, j]):
                return RLS_SKIPPED_NONFINITE

    for i in range(n_outputs):
        pred = 0.0
        for j in range(n_params):
            pred += h[i, j] * theta[j]
        innovation[i] = z[i] - pred

    rls_apply_forgetting(P, lam, p_cap)

    for i in range(n_outputs):
        wi = w[i]
        if not wi > 0.0:
            continue
        for a in range(n_params):
            g[a] = 0.0
        for b in range(n_params):
            hb = h[i, b]
            if hb != 0.0:
                for a in range(n_params):
                    g[a] += P[a, b] * hb
        s = 1.0 / wi
        pred = 0.0
        for b in range(n_params):
            s += h[i, b] * g[b]
            pred += h[i, b] * theta[b]
        if not (s > 0.0 and np.isfinite(s)):
            continue
        e = (z[i] - pred) / s
        for a in range(n_params):
            theta[a] += g[a] * e
        floor_ratio = (1.0 / wi) / s
        for a in range(n_params):
            ga = g[a] / s
            floor = P[a, a] * floor_ratio
            for b in range(a, n_params):
                P[a, b] -= ga * g[b]
            if P[a, a] < floor:
                P[a, a] = floor
            for b in range(a + 1, n_params):
                P[b, a] = P[a, b]
    return RLS_UPDATED
