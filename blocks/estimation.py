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

Positive definite under any excitation: the covariance form, exactly symmetric,
with an eigenvalue floor that acts only where it is needed.

* Rows one at a time (exact for a diagonal ``W``), so no matrix is inverted: row
  ``h`` (1 x n) with noise variance ``r = 1/w_i`` is the scalar update::

      g = P h^T,   s = h g + r,   theta += g (z - h theta) / s,   P -= u u^T,   u = g / sqrt(s)    (F1)

  the symmetric rank-one downdate, i.e. the Joseph form with the optimal gain;
  entries (a, b) and (b, a) get the same floating-point product, so ``P`` stays
  exactly symmetric. ``h g`` is non-negative in exact arithmetic and is used as
  such (``s >= r``).
* The floor. ``C = diag(c)`` holds the variance scale of each parameter
  (``c = diag(P_0)`` for :class:`RLS`, 1 for the scaled parameters of
  :class:`ImpedanceEstimator`); the floor is on ``S = C^-1/2 P C^-1/2``. Two
  bounds ride along with ``P`` (the ``bounds`` of :func:`rls_update`): ``L`` above
  the largest eigenvalue of ``S`` and ``l`` below the smallest. After forgetting by
  the factor ``f``, ``L = min(f L, trace S)`` (a downdate never raises an
  eigenvalue); after each row, in information form,
  ``1/l = 1/l + |C^1/2 h^T|^2 / r`` (Eq. F2: ``P_+^-1 = P^-1 + h^T h / r``). While
  ``l >= rho L`` nothing else is done: the update is exact RLS, so on well-posed
  data it equals batch least squares and filterpy to rounding. When ``l`` falls
  below ``rho L`` (or every :data:`RLS_CHECK_EVERY` updates),
  :func:`rls_floor_check` estimates the smallest eigenvalue by inverse iteration
  and proves a new ``l >= 2 rho L`` by a Cholesky factorization of ``S - l I``;
  where the smallest eigenvalue is below ``2 rho L`` it is raised to ``4 rho L`` by
  an exactly symmetric rank-one repair along its eigenvector (Eq. F3); should two repairs in one check
  not suffice, every eigenvalue below ``4 rho L`` is raised to it (Eq. F4,
  ``S = V max(Lambda, 4 rho L) V^T``), with the eigenvectors from :func:`jacobi_eigen`, a cyclic
  Jacobi solver in plain loops over the ``work`` scratch: no LAPACK and no allocation, so the RLS
  and ImpedanceEstimator kernels export to C (``palpate.diagrams.export.export_c``). So after
  every update ``S`` is positive definite with a condition number below
  ``1/rho = 5e11`` (:data:`RLS_FLOOR` ``rho = 2e-12``, about 10^4 times the rounding
  error of a downdate, so rounding cannot make ``P`` indefinite), and its Cholesky
  factorization succeeds. What the floor changes: only directions whose variance
  would fall below ``2 rho L c`` (a constant ``h`` of 1e8 under forgetting, 10^6
  well-excited updates on one axis); there the reported variance stays at
  ``2-4 rho L c``: no estimate claims more than ~10^11 times the information of
  the largest variance. The checks cost a Cholesky factorization (O(n^3/6)) when
  they run, which in the tests is once per thousands of updates.
* Why not a square-root (Potter) or UD (Bierman) factor: either keeps its factor
  positive definite, but the covariance users read (the ``P`` state, ``P_diag``)
  must still be formed from it, at O(n^3) per update (two to three times the
  O(n^2) of this form), and a covariance formed from a factor with a condition
  number above 1e8 can itself fail Cholesky, so bounding the condition number
  needs a floor either way; an additive floor (``P = Q + eps C`` with ``eps C``
  never downdated) was tried and costs ~1e-5 relative accuracy against batch least
  squares with a diffuse prior, because it takes ``eps h C h^T / r`` of every
  row's information. This form keeps ``P`` itself, exact until the floor is
  reached, at the cost per row it had.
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
* Overflow: with ``p_cap = inf`` forgetting is still never allowed to raise a
  diagonal entry above :data:`RLS_VARIANCE_LIMIT` ``c_j`` (1e150 times its
  scale). When that limit holds forgetting back, or a row's ``h P h^T``
  overflows (the row is then not used), the update returns :data:`RLS_OVERFLOW`;
  the blocks count these updates in their ``overflow`` output and, by default,
  stop with :class:`RLSOverflowError` saying which parameter and what to change.
  ``P`` never becomes infinite.
* A measurement with a NaN or infinite entry in ``h``, ``z`` or ``w`` is skipped
  (the estimate and ``P`` are left untouched) and reported by the return flag so
  the caller can count it. A row with ``w_i = 0`` carries no information and is
  ignored.

Measured (tests/blocks/test_estimation.py, 10^7 updates each, compiled loops):
a constant ``h`` of 1e8 with forgetting 0.99 keeps ``P`` exactly symmetric with a
successful Cholesky factorization and a scaled condition number of 1.0-1.25e11
(before the floor: smallest eigenvalue -2e-10 to -3.5e-10 against a largest of
1e6, Cholesky failing from 10^5 updates on); with ``covariance_cap=inf`` forgetting
meets the overflow limit after 34,376 updates, is held there and counted (or
raises), and ``P`` stays finite (before: inf); the impedance estimator under
one-axis excitation keeps the condition number of its scaled covariance at 1.1e11
(before: 1e13 in the same scaling, above 1e15 unscaled). In the benchmark diagram
(benchmarks/bench_impedance.py, 21 parameters) the estimator runs at 1.29e6
updates/s against 1.38e6 before, measured back to back; the floor's check ran 24
times in the first 10^5 one-axis updates (0.7 us per 18-parameter update). One
regime is slow: ``covariance_cap=inf`` with
forgetting and poor excitation winds ``L`` up, every update then needs a repair,
and the 18-parameter update takes about 25 us instead of 0.7 us.
"""

from __future__ import annotations


import numpy as np
from numba import njit

from . import checks
from .base import Block
from .layout import Fields

__all__ = [
    "RLS",
    "RLSOverflowError",
    "RLS_UPDATED",
    "RLS_SKIPPED_NONFINITE",
    "RLS_OVERFLOW",
    "RLS_FLOOR",
    "RLS_VARIANCE_LIMIT",
    "rls_update",
    "rls_apply_forgetting",
    "rls_bounds",
    "rls_floor_check",
    "jacobi_eigen",
]

RLS_UPDATED = 0
"""Return flag of :func:`rls_update`: the measurement was used."""
RLS_SKIPPED_NONFINITE = 1
"""Return flag of :func:`rls_update`: a NaN or infinite entry, the measurement was skipped."""
RLS_OVERFLOW = 2
"""Return flag of :func:`rls_update`: the measurement was used, but forgetting was held back at
:data:`RLS_VARIANCE_LIMIT` (or a row's ``h P h^T`` overflowed and that row was not used)."""
RLS_FLOOR = 2e-12
"""rho of the eigenvalue floor (F2-F3): the scaled covariance keeps a condition number below 1/rho = 5e11."""
RLS_VARIANCE_LIMIT = 1e150
"""Forgetting never raises ``P_jj`` above this many times its scale ``c_j`` (the overflow guard)."""
RLS_FLOOR_RAISE = 4.0
"""A repair raises the smallest eigenvalue to this many times the floor ``rho L``."""
RLS_CHECK_EVERY = 4096
"""The floor's check also runs after this many updates without one (against rounding drift)."""
RLS_REPAIRS = 2
"""Rank-one repairs one check makes before it clips the eigenvalues instead."""

_OWNERS = ("RLS", "ImpedanceEstimator")


class RLSOverflowError(FloatingPointError):
    """Raised by an RLS or ImpedanceEstimator block (``on_overflow="raise"``) when its covariance
    reached :data:`RLS_VARIANCE_LIMIT` times its scale, or ``h P h^T`` overflowed.

    ``owner``: 0 RLS, 1 ImpedanceEstimator; ``index``: the parameter with the largest
    scaled variance; ``value``: that variance over its scale; ``forgetting``: the block's
    lambda (1: none, so the overflow came from ``h P h^T``, not from forgetting).
    """

    def __init__(self, owner, index, value, forgetting=0.0):
        super().__init__(owner, index, value, forgetting)
        self.owner, self.index, self.value = int(owner), int(index), float(value)
        self.forgetting = float(forgetting)

    def __str__(self) -> str:
        who = _OWNERS[self.owner] if 0 <= self.owner < len(_OWNERS) else "RLS"
        if self.forgetting >= 1.0:
            return (f"{who}: the covariance reached its overflow limit with no forgetting (forgetting = 1): "
                    "h P h^T overflowed to inf, so a regressor row (or the prior covariance) is too large for "
                    f"float64 (parameter {self.index} has variance {self.value:.3g} times its scale). Rescale h "
                    "and z, or give a smaller initial_covariance; on_overflow='hold' skips such rows and counts "
                    "them in the 'overflow' output")
        return (f"{who}: the covariance reached its overflow limit: parameter {self.index} has variance "
                f"{self.value:.3g} times its scale (the limit is {RLS_VARIANCE_LIMIT:.0e}; beyond it P would "
                "overflow to inf), because forgetting winds up the directions "
                "the data do not excite and covariance_cap=inf disables the wind-up guard. Give a finite "
                "covariance_cap (the default caps at the prior variances), forgetting closer to 1, or "
                "on_overflow='hold' to hold forgetting at the limit and count it in the 'overflow' output")


@njit(cache=True)
def rls_apply_forgetting(P, lam, p_cap, scale):
    """Divide ``P`` (n, n) by ``lam`` in place, as far as the caps ``p_cap`` (n,) and the overflow limit allow.

    The applied factor is ``min(1/lam, min_i p_cap_i / P_ii, min_i RLS_VARIANCE_LIMIT scale_i / P_ii)``,
    and at least 1 (entries with ``P_ii = 0`` or ``scale_i = 0`` do not limit it). Returns
    ``(factor, held)``: ``held`` is True when the overflow limit, not a cap, held forgetting back.
    """
    n = P.shape[0]
    if lam >= 1.0:
        return 1.0, False
    wanted = 1.0 / lam
    for i in range(n):
        pii = P[i, i]
        if pii > 0.0:
            room = p_cap[i] / pii
            if room < wanted:
                wanted = room
    factor = wanted
    for i in range(n):
        pii = P[i, i]
        if pii > 0.0 and scale[i] > 0.0:
            room = RLS_VARIANCE_LIMIT * scale[i] / pii
            if room < factor:
                factor = room
    held = factor < wanted
    if factor <= 1.0:
        return 1.0, held
    for i in range(n):
        for j in range(n):
            P[i, j] *= factor
    return factor, held


@njit(cache=True)
def _factor_shifted(P, root, shift, F):
    """Cholesky factor (lower, into F) of ``S - shift I``, ``S = C^-1/2 P C^-1/2``; False unless positive definite.

    ``root`` holds ``1/sqrt(c_j)``, 0 for a fixed parameter (which factors as the identity).
    """
    n = P.shape[0]
    for j in range(n):
        rj = root[j]
        if rj == 0.0:
            for i in range(j, n):
                F[i, j] = 0.0
            F[j, j] = 1.0
            continue
        d = P[j, j] * rj * rj - shift
        for k in range(j):
            d -= F[j, k] * F[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        F[j, j] = d
        for i in range(j + 1, n):
            t = P[i, j] * root[i] * rj
            for k in range(j):
                t -= F[i, k] * F[j, k]
            F[i, j] = t / d
    return True


@njit(cache=True)
def _solve_factored(F, v, y):
    """y = (F F^T)^-1 v for a lower-triangular F."""
    n = v.size
    for i in range(n):
        t = v[i]
        for k in range(i):
            t -= F[i, k] * y[k]
        y[i] = t / F[i, i]
    for i in range(n - 1, -1, -1):
        t = y[i]
        for k in range(i + 1, n):
            t -= F[k, i] * y[k]
        y[i] = t / F[i, i]


@njit(cache=True)
def _normalize(v, root):
    """v / |v| with the fixed parameters zeroed; all ones (normalized) when nothing is left."""
    norm = 0.0
    for a in range(v.size):
        if root[a] == 0.0:
            v[a] = 0.0
        norm += v[a] * v[a]
    if not (norm > 0.0 and norm < np.inf):
        norm = 0.0
        for a in range(v.size):
            v[a] = 1.0 if root[a] != 0.0 else 0.0
            norm += v[a]
    r = 1.0 / np.sqrt(norm)
    for a in range(v.size):
        v[a] *= r


JACOBI_MAX_SWEEPS = 60
"""Sweep cap of :func:`jacobi_eigen`. Measured: random symmetric matrices of order 6-21 converge in 5-8
sweeps (order 40: 7-8), the near-singular and repeated-eigenvalue ones of tests/blocks/test_estimation.py
in at most 12."""


@njit(cache=True)
def jacobi_eigen(A, V, active, max_sweeps=JACOBI_MAX_SWEEPS):
    """Eigenvalues and eigenvectors of a real symmetric matrix by cyclic Jacobi rotations, in place (Eq. J1).

    No LAPACK and no allocation: pure loops over the caller's arrays, so a kernel that
    uses it exports to C (:func:`palpate.diagrams.export.export_c`).

    Args:
        A: (n, n) symmetric (only the problem's rows and columns are read; the two
            triangles are averaged on entry, so after the call ``A`` is exactly symmetric).
            On return its diagonal holds the eigenvalues (unsorted) and its off-diagonal
            entries are below ``eps ||A||_F`` in root-sum-square (0 where rotated away).
        V: (n, n) written with the orthonormal eigenvectors as columns: column ``k``
            belongs to ``A[k, k]``, so ``A_in = V diag(A) V^T`` to rounding.
        active: (n,) nonzero for the rows and columns in the problem. Rows and columns
            with ``active[i] == 0`` are left out: neither ``A`` nor ``V`` is read or written
            there (the caller's other data, e.g. a fixed parameter's covariance row, stays).
        max_sweeps: the sweep cap (default :data:`JACOBI_MAX_SWEEPS`).

    Each sweep rotates every pair (p, q), p < q, of the problem once (the cyclic-by-rows
    order): the rotation ``J`` with ``t = tan(phi)`` the smaller root of
    ``t^2 + 2 theta t - 1 = 0``, ``theta = (a_qq - a_pp) / (2 a_pq)`` (Rutishauser's
    formulas), zeroes ``a_pq`` and leaves ``A <- J^T A J`` (Eq. J1), ``V <- V J``.
    A pair whose ``|a_pq|`` does not change ``|a_pp|`` or ``|a_qq|`` in floating point is
    set to 0 without a rotation (it is below their rounding). Sweeps continue until
    ``off(A) = sqrt(sum_{i != j} a_ij^2) <= eps ||A||_F`` (eps = 2.2e-16, the norm of
    the input; Eq. J2). By Weyl's inequality the sorted diagonal then differs from the
    sorted eigenvalues by at most ``off(A)`` plus the rounding of the rotations: measured
    (orders 1-18, random, near-singular, repeated-eigenvalue and diagonal matrices) within
    7 eps ||A||_F of ``numpy.linalg.eigh``, ``V diag V^T`` within 4 eps ||A||_F of the
    input. Convergence is quadratic (:data:`JACOBI_MAX_SWEEPS` gives the sweeps measured).

    Returns the number of sweeps made (0 for a diagonal matrix), or ``-1`` when
    ``max_sweeps`` sweeps did not meet Eq. J2 or ``A`` holds a NaN or an
    infinity. ``A`` and ``V`` then hold the last sweep's state, still an orthogonal
    similarity of the input to rounding: each ``A[k, k]`` is within ``off(A)`` of an
    eigenvalue (finite input), only not to machine precision.
    """
    n = A.shape[0]
    biggest = 0.0
    for i in range(n):
        if active[i] == 0.0:
            continue
        for j in range(i, n):
            if active[j] == 0.0:
                continue
            a = 0.5 * (A[i, j] + A[j, i])
            A[i, j] = a
            A[j, i] = a
            if not abs(a) <= biggest:
                biggest = abs(a)
        for j in range(n):
            if active[j] != 0.0:
                V[i, j] = 1.0 if i == j else 0.0
    if not biggest < np.inf:
        return -1
    if biggest == 0.0:
        return 0
    norm = 0.0
    for i in range(n):
        if active[i] != 0.0:
            for j in range(n):
                if active[j] != 0.0:
                    norm += (A[i, j] / biggest) ** 2
    target = (2.220446049250313e-16 ** 2) * norm
    for sweep in range(max_sweeps + 1):
        off = 0.0
        for i in range(n):
            if active[i] != 0.0:
                for j in range(i + 1, n):
                    if active[j] != 0.0:
                        off += 2.0 * (A[i, j] / biggest) ** 2
        if off <= target:
            return sweep
        if sweep == max_sweeps:
            break
        for p in range(n):
            if active[p] == 0.0:
                continue
            for q in range(p + 1, n):
                if active[q] == 0.0:
                    continue
                apq = A[p, q]
                if apq == 0.0:
                    continue
                app, aqq = A[p, p], A[q, q]
                g = 100.0 * abs(apq)
                if abs(app) + g == abs(app) and abs(aqq) + g == abs(aqq):
                    A[p, q] = 0.0
                    A[q, p] = 0.0
                    continue
                theta = (aqq - app) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                tau = s / (1.0 + c)
                A[p, p] = app - t * apq
                A[q, q] = aqq + t * apq
                A[p, q] = 0.0
                A[q, p] = 0.0
                for k in range(n):
                    if active[k] == 0.0 or k == p or k == q:
                        continue
                    akp, akq = A[k, p], A[k, q]
                    new_p = akp - s * (akq + tau * akp)
                    new_q = akq + s * (akp - tau * akq)
                    A[k, p] = new_p
                    A[p, k] = new_p
                    A[k, q] = new_q
                    A[q, k] = new_q
                for k in range(n):
                    if active[k] == 0.0:
                        continue
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p] = vkp - s * (vkq + tau * vkp)
                    V[k, q] = vkq + s * (vkp - tau * vkq)
    return -1


@njit(cache=True)
def _clip_eigenvalues(P, root, level, V, lam):
    """Raise every eigenvalue of ``S = C^-1/2 P C^-1/2`` below ``level`` to it, in place (Eq. F4).

    ``S = V Lambda V^T`` by :func:`jacobi_eigen` (S is formed in ``P``'s own entries), then
    ``P = C^1/2 V max(Lambda, level) V^T C^1/2`` (Eq. F4), exactly symmetric. The last resort of
    :func:`rls_floor_check`; O(n^3), no allocation. ``V`` (n, n) and ``lam`` (n,) are scratch;
    ``root`` holds ``1/sqrt(c_j)``, 0 for a fixed parameter, whose row and column of ``P`` are
    left as they are. A ``P`` with a NaN or an infinity is left unchanged; should Jacobi meet its
    sweep cap, its eigenvalues (each within ``off(S)`` of the exact one) are used as they are.
    Measured (load 5.4 on 2 cores): 0.2 ms for n = 21 (LAPACK's ``eigh``, used before, 0.06 ms;
    the clip runs far less often than the floor's check), 0.5 us for n = 4.
    """
    n = P.shape[0]
    for i in range(n):
        if root[i] != 0.0:
            for j in range(n):
                if root[j] != 0.0 and not np.isfinite(P[i, j]):
                    return
    for i in range(n):
        if root[i] != 0.0:
            for j in range(n):
                if root[j] != 0.0:
                    P[i, j] *= root[i] * root[j]
    jacobi_eigen(P, V, root)
    for k in range(n):
        lam[k] = max(P[k, k], level) if root[k] != 0.0 else 0.0
    for i in range(n):
        if root[i] == 0.0:
            continue
        for j in range(i, n):
            if root[j] == 0.0:
                continue
            t = 0.0
            for k in range(n):
                if root[k] != 0.0:
                    t += V[i, k] * lam[k] * V[j, k]
            t /= root[i] * root[j]
            P[i, j] = t
            P[j, i] = t


@njit(cache=True)
def rls_floor_check(P, scale, bounds, start, work):
    """Prove ``lambda_min(S) >= 2 rho L`` (S = C^-1/2 P C^-1/2), raising the smallest eigenvalues where it fails.

    Called by :func:`rls_update` when its certificate ``bounds[1]`` has fallen below
    ``rho L`` (or every :data:`RLS_CHECK_EVERY` updates). Inverse iteration on the
    Cholesky factor of ``S + rho L I`` (from ``start``, the scaled regressor of the last
    row) estimates the smallest eigenvalue ``mu`` and its unit eigenvector ``v``; a
    Cholesky factorization of ``S - tau I`` proves ``lambda_min >= tau`` for
    ``tau = mu/2, mu/8, ...`` down to ``2 rho L``, and the proven ``tau`` is the new
    certificate. Where none can be proven, ``P`` gets the rank-one repair (Eq. F3)
    ``P += (4 rho L - mu) C^1/2 v v^T C^1/2`` (exactly symmetric) and the check repeats;
    after :data:`RLS_REPAIRS` repairs the eigenvalues below ``4 rho L`` are clipped
    instead (Eq. F4, :func:`jacobi_eigen` on the first n rows of ``work``). ``work``: (n + 3, n)
    scratch. Returns the number of repairs (a clip counts as one more).
    """
    n = P.shape[0]
    floor = RLS_FLOOR * bounds[0]
    F = work[:n]
    v = work[n]
    y = work[n + 1]
    root = work[n + 2]
    for a in range(n):
        root[a] = 1.0 / np.sqrt(scale[a]) if scale[a] > 0.0 else 0.0
    repairs = 0
    for attempt in range(RLS_REPAIRS):
        if not _factor_shifted(P, root, -floor, F):
            break
        for a in range(n):
            v[a] = start[a]
        _normalize(v, root)
        for it in range(3):
            _solve_factored(F, v, y)
            for a in range(n):
                v[a] = y[a]
            _normalize(v, root)
        mu = 0.0
        for a in range(n):
            if v[a] != 0.0:
                ta = v[a] * root[a]
                for b in range(n):
                    mu += ta * P[a, b] * (v[b] * root[b])
        tau = 0.5 * mu
        while tau >= 2.0 * floor:
            if _factor_shifted(P, root, tau, F):
                bounds[1] = tau
                return repairs
            tau *= 0.25
        delta = RLS_FLOOR_RAISE * floor - mu
        if not delta > floor:
            delta = floor
        for a in range(n):
            y[a] = v[a] / root[a] if root[a] != 0.0 else 0.0
        for a in range(n):
            if y[a] != 0.0:
                for b in range(n):
                    P[a, b] += delta * (y[a] * y[b])
        repairs += 1
    _clip_eigenvalues(P, root, RLS_FLOOR_RAISE * floor, F, y)
    bounds[1] = 2.0 * floor
    return repairs + 1


@njit(cache=True)
def rls_update(theta, P, h, z, w, lam, p_cap, scale, bounds, g, innovation, work):
    """One weighted RLS step (Eq. 15, corrected; F1) with the eigenvalue floor (F2-F3), in place; returns a flag.

    Args:
        theta: (n_params,) estimate, updated in place.
        P: (n_params, n_params) symmetric positive definite covariance, in place.
        h: (n_outputs, n_params) regressor rows of this measurement.
        z: (n_outputs,) measurement.
        w: (n_outputs,) diagonal of the measurement weight (1 / noise variance), >= 0.
        lam: forgetting factor in (0, 1]; 1 is none.
        p_cap: (n_params,) caps on the diagonal of ``P`` for the wind-up guard
            (``np.inf`` for no cap); see the module docstring.
        scale: (n_params,) the variance scales ``c`` of the floor (``diag(P_0)`` is the
            natural choice); 0 for a parameter held fixed (its ``P`` row and column 0).
        bounds: (3,) ``[L, l, updates since the last check]``: bounds on the largest and the
            smallest eigenvalue of ``C^-1/2 P C^-1/2``, kept by the caller between updates;
            start from :func:`rls_bounds` of ``P_0``.
        g: (n_params,) scratch array.
        innovation: (n_outputs,) written with the a-priori innovation ``z - h theta``
            (before this step), or left untouched when the step is skipped.
        work: (n_params + 3, n_params) scratch array for the floor's check.

    Returns:
        :data:`RLS_UPDATED` (0); :data:`RLS_SKIPPED_NONFINITE` (1) when ``h``, ``z`` or
        ``w`` holds a NaN or infinite value (nothing is changed); :data:`RLS_OVERFLOW`
        (2) when the update was made but the overflow limit held forgetting back or a
        row overflowed.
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

    flag = RLS_UPDATED
    factor, held = rls_apply_forgetting(P, lam, p_cap, scale)
    if held:
        flag = RLS_OVERFLOW
    trace = 0.0
    for a in range(n_params):
        if scale[a] > 0.0:
            trace += P[a, a] / scale[a]
    top = bounds[0] * factor
    if not (top > 0.0 and top <= trace):
        top = trace
    bounds[0] = top
    low = bounds[1] * factor
    last = -1

    for i in range(n_outputs):
        wi = w[i]
        if not wi > 0.0:
            continue
        for a in range(n_params):
            g[a] = 0.0
        hh = 0.0
        for b in range(n_params):
            hb = h[i, b]
            if hb != 0.0:
                hh += scale[b] * hb * hb
                for a in range(n_params):
                    g[a] += P[b, a] * hb
        r = 1.0 / wi
        hph = 0.0
        pred = 0.0
        for b in range(n_params):
            hph += h[i, b] * g[b]
            pred += h[i, b] * theta[b]
        s = r + max(hph, 0.0)
        if not s < np.inf:
            flag = RLS_OVERFLOW
            continue
        e = (z[i] - pred) / s
        for a in range(n_params):
            theta[a] += g[a] * e
        scale_g = 1.0 / np.sqrt(s)
        for a in range(n_params):
            g[a] *= scale_g
        for a in range(n_params):
            ga = g[a]
            for b in range(n_params):
                P[a, b] -= ga * g[b]
        low = low * r / (r + low * hh)
        last = i

    bounds[2] += 1.0
    if not (low >= RLS_FLOOR * top) or bounds[2] >= RLS_CHECK_EVERY:
        start = g
        for a in range(n_params):
            start[a] = h[last, a] * np.sqrt(scale[a]) if last >= 0 else 1.0
        bounds[1] = low
        rls_floor_check(P, scale, bounds, start, work)
        bounds[2] = 0.0
    else:
        bounds[1] = low
    return flag


def rls_bounds(P, scale) -> np.ndarray:
    """``[largest, smallest eigenvalue of C^-1/2 P C^-1/2, 0]``: the starting ``bounds`` of :func:`rls_update`."""
    P = np.asarray(P, dtype=np.float64)
    c = np.asarray(scale, dtype=np.float64)
    active = c > 0
    d = np.sqrt(c[active])
    S = P[np.ix_(active, active)] / np.outer(d, d)
    eig = np.linalg.eigvalsh(0.5 * (S + S.T)) if S.size else np.ones(1)
    return np.array([eig[-1] * (1.0 + 1e-9), eig[0] * (1.0 - 1e-9), 0.0])


@njit(cache=True)
def _worst_scaled_variance(P, scale):
    """(index, P_jj / scale_j) of the largest scaled variance."""
    worst, value = 0, 0.0
    for j in range(P.shape[0]):
        if scale[j] > 0.0 and P[j, j] / scale[j] > value:
            worst, value = j, P[j, j] / scale[j]
    return worst, value


def _on_overflow(owner: str, value) -> float:
    if value not in ("raise", "hold"):
        raise ValueError(f"{owner} on_overflow must be 'raise' or 'hold', got {value!r}")
    return 1.0 if value == "raise" else 0.0


# -- the generic RLS block ---------------------------------------------------------------

_RLS_COUNTS = Fields("RLS counts", ("updates", 1), ("skipped", 1), ("overflow", 1))
_RLS_STATE = Fields("RLS state", ("counts", _RLS_COUNTS), ("floor_bounds", 3), ("theta", "n"), ("P", ("n", "n")),
                    ("innovation", "m"), ("scratch", "n"), ("work", ("work_rows", "n")))
"""n parameters, m outputs; work: the (n + 3, n) work space of :func:`rls_update`."""
_RLS_OUTPUTS = Fields("RLS outputs", ("theta", "n"), ("P_diag", "n"), ("innovation", "m"), ("skipped", 1),
                      ("overflow", 1))
_RLS_INPUTS = Fields("RLS inputs", ("h", ("m", "n")), ("z", "m"))
_RLS_PARAMS = Fields.headed("RLS kernel parameters", ("n_params", 1), ("n_outputs", 1), ("forgetting", 1),
                            ("raise_on_overflow", 1), ("state", _RLS_STATE.header()),
                            ("outputs", _RLS_OUTPUTS.header()), ("inputs", _RLS_INPUTS.header()),
                            ("weights", "m"), ("covariance_cap", "n"), ("scale", "n"))
_RX = _RLS_STATE.at
_RY = _RLS_OUTPUTS.at
_RU = _RLS_INPUTS.at
_RP = _RLS_PARAMS.at


@njit(cache=True)
def _rls_output(k, x, u, p, y):
    n = int(p[_RP.n_params])
    m = int(p[_RP.n_outputs])
    P0 = int(p[_RP.state.P])
    diagonal = int(p[_RP.outputs.P_diag])
    for i in range(n):
        y[_RY.theta + i] = x[_RX.theta + i]
        y[diagonal + i] = x[P0 + i * n + i]
    base = int(p[_RP.state.innovation])
    innovation = int(p[_RP.outputs.innovation])
    for i in range(m):
        y[innovation + i] = x[base + i]
    y[int(p[_RP.outputs.skipped])] = x[_RX.counts.skipped]
    y[int(p[_RP.outputs.overflow])] = x[_RX.counts.overflow]


@njit(cache=True)
def _rls_update(k, x, u, p):
    n = int(p[_RP.n_params])
    m = int(p[_RP.n_outputs])
    theta = x[_RX.theta:_RX.theta + n]
    P0 = int(p[_RP.state.P])
    P = x[P0:P0 + n * n].reshape((n, n))
    base = int(p[_RP.state.innovation])
    innovation = x[base:base + m]
    scratch = int(p[_RP.state.scratch])
    g = x[scratch:scratch + n]
    at = int(p[_RP.state.work])
    work = x[at:at + (n + 3) * n].reshape((n + 3, n))
    h = u[_RU.h:_RU.h + m * n].reshape((m, n))
    z_at = int(p[_RP.inputs.z])
    z = u[z_at:z_at + m]
    w = p[_RP.weights:_RP.weights + m]
    cap_at = int(p[_RP.at.covariance_cap])
    p_cap = p[cap_at:cap_at + n]
    scale_at = int(p[_RP.at.scale])
    scale = p[scale_at:scale_at + n]
    flag = rls_update(theta, P, h, z, w, p[_RP.forgetting], p_cap, scale, x[_RX.floor_bounds:_RX.floor_bounds + 3], g,
                      innovation, work)
    if flag == RLS_SKIPPED_NONFINITE:
        x[_RX.counts.skipped] += 1.0
        return
    x[_RX.counts.updates] += 1.0
    if flag == RLS_OVERFLOW:
        x[_RX.counts.overflow] += 1.0
        if p[_RP.raise_on_overflow] > 0.5:
            j, value = _worst_scaled_variance(P, scale)
            raise RLSOverflowError(0, j, value, p[_RP.forgetting])


def _forgetting(owner: str, value) -> float:
    """lambda in (0, 1], as :func:`checks.in_range` reports it."""
    return checks.in_range(f"{owner} forgetting", value, 0.0, 1.0, lo_open=True, unit="(1 = no forgetting)")


def _covariance(owner: str, value, n: int) -> np.ndarray:
    """P_0, symmetric positive definite, and scaled by its diagonal not singular to within RLS_FLOOR."""
    arr = checks.symmetric_positive_definite(f"{owner} initial_covariance", value, n)
    d = np.sqrt(np.diag(arr))
    eig = np.linalg.eigvalsh(arr / np.outer(d, d))
    if not eig[0] >= RLS_FLOOR * eig[-1]:
        raise ValueError(f"{owner} initial_covariance is numerically singular: scaled by its diagonal, its condition "
                         f"number is {eig[-1] / max(eig[0], 1e-300):.3g}, above 1/RLS_FLOOR = {1 / RLS_FLOOR:.0e}")
    return arr


class RLS(Block):
    """Weighted recursive least squares (Eq. 15, corrected) for ``z = h theta + v``.

    Each due tick takes one measurement: the regressor rows ``h`` and the
    measurement ``z``, and updates the estimate with :func:`rls_update` (exactly
    symmetric covariance, positive definite with a condition number below 5e11 after
    scaling by ``diag(P_0)`` (the eigenvalue floor), forgetting, the wind-up cap, the
    overflow guard, NaN skipping; see the module docstring).

    Inputs:
        h (n_outputs * n_params): the regressor, row-major (row i is output i).
        z (n_outputs): the measurement.
    Outputs (no direct feedthrough: at tick k they hold the result of the
    measurements up to the previous due tick):
        theta (n_params): the estimate.
        P_diag (n_params): the diagonal of the covariance P (the variances of theta
            when ``weights`` are 1 / noise variance).
        innovation (n_outputs): ``z - h theta`` of the last used measurement, before it.
        skipped (1): how many measurements were skipped for NaN or infinite values.
        overflow (1): how many updates met the overflow limit (only possible with an
            infinite ``covariance_cap``; with ``on_overflow="raise"`` the first one stops
            the run with :class:`RLSOverflowError`).
    States: ``theta`` (n_params) and ``P`` (n_params x n_params) are the estimate and its
    covariance, as in Eq. (15).

    Args:
        n_params, n_outputs: sizes (fixed at construction).
        initial_covariance: P_0, a scalar (times I), its diagonal, or a matrix (SPD; scaled
            by its diagonal, its condition number at most 1/RLS_FLOOR). Its diagonal is the
            scale ``c`` of the eigenvalue floor.
        initial_estimate: theta_0 (default 0).
        weights: the diagonal of the measurement weight W, ``n_outputs`` values or one
            (default 1); changeable between runs.
        forgetting: lambda in (0, 1], 1 = none; changeable between runs.
        covariance_cap: the caps on the diagonal of P for the wind-up guard (default
            the diagonal of P_0; ``inf`` disables the guard, the overflow limit stays);
            changeable between runs.
        on_overflow: ``"raise"`` (default) stops the run with :class:`RLSOverflowError` at
            the first update that meets the overflow limit; ``"hold"`` holds forgetting
            there and counts it in ``overflow``.
    """

    output = staticmethod(_rls_output)
    update = staticmethod(_rls_update)

    def __init__(self, n_params: int, n_outputs: int = 1, initial_covariance=1e6, initial_estimate=0.0,
                 weights=1.0, forgetting=1.0, covariance_cap=None, on_overflow="raise", **kw):
        super().__init__(**kw)
        owner = "RLS"
        n = self.n_params = checks.count(f"{owner} n_params", n_params)
        m = self.n_outputs = checks.count(f"{owner} n_outputs", n_outputs)
        P0 = _covariance(owner, initial_covariance, n)
        theta0 = checks.per_axis(f"{owner} initial_estimate", initial_estimate, n, allow_inf=True)
        w = checks.per_axis(f"{owner} weights", weights, m, allow_inf=True)
        if np.any(w < 0):
            raise ValueError(f"{owner} weights must be non-negative (0 ignores that output), got {w}")
        if covariance_cap is None:
            cap = np.diag(P0).copy()
        else:
            cap = checks.per_axis(f"{owner} covariance_cap", covariance_cap, n, allow_inf=True)
        if np.any(~(cap > 0)):
            raise ValueError(f"{owner} covariance_cap must be positive (inf for no cap), got {cap}")
        self._raise = _on_overflow(owner, on_overflow)
        self.on_overflow = on_overflow
        self._scale = np.diag(P0).copy()
        self.declare_param("forgetting", _forgetting(owner, forgetting))
        self.declare_param("weights", w)
        self.declare_param("covariance_cap", cap)
        dims = self._dims()
        _RLS_INPUTS.declare_inputs(self, dims=dims)
        _RLS_OUTPUTS.declare_outputs(self, dims=dims)
        self.declare_no_feedthrough()
        _RLS_STATE.declare_states(self, dims=dims, counts=np.zeros(_RLS_COUNTS.size),
                                  floor_bounds=rls_bounds(P0, self._scale), theta=theta0, P=P0, innovation=np.zeros(m),
                                  scratch=np.zeros(n), work=np.zeros((n + 3) * n))

    def _dims(self) -> dict[str, int]:
        return {"n": self.n_params, "m": self.n_outputs, "work_rows": self.n_params + 3}

    def pack_params(self, values, dt):
        lam = _forgetting("RLS", values["forgetting"])
        w = np.broadcast_to(values["weights"], (self.n_outputs,))
        cap = np.broadcast_to(values["covariance_cap"], (self.n_params,))
        if np.any(w < 0) or np.any(~(cap > 0)):
            raise ValueError("RLS weights must be >= 0 and covariance_cap > 0")
        dims = self._dims()
        return _RLS_PARAMS.pack(dims=dims, at=_RLS_PARAMS.bases(**dims), n_params=self.n_params,
                                n_outputs=self.n_outputs, forgetting=lam, raise_on_overflow=self._raise,
                                state=_RLS_STATE.bases(**dims), outputs=_RLS_OUTPUTS.bases(**dims),
                                inputs=_RLS_INPUTS.bases(**dims), weights=w, covariance_cap=cap, scale=self._scale)

