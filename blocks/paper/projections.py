"""Projection matrices of hybrid force-motion control (paper Eqs. 1-2).

For a unit surface normal ``n`` (3,), ``tangent_frame(n)`` gives the right-handed
frame (u, v, w = n); ``surface_bases(n)`` the 6-D bases N (force) and T (motion) of
Eq. (2); ``constraint_projection(N)`` and ``motion_projection(T)`` the orthogonal
projectors Omega = N (N^T N)^-1 N^T and Omega_bar = T (T^T T)^-1 T^T of Eq. (1).
Dimensionless.
"""

from __future__ import annotations

import numpy as np

__all__ = ["constraint_projection", "motion_projection", "tangent_frame", "surface_bases", "RANK_TOLERANCE"]

RANK_TOLERANCE = 1e-9
"""A basis is rank-deficient when its smallest singular value is at most this times its largest."""


def _full_rank_basis(field: str, basis) -> np.ndarray:
    """``basis`` as an (n, r) float array with r linearly independent columns, or a ValueError naming ``field``."""
    try:
        arr = np.array(basis, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field} must be a numeric matrix, got {basis!r}") from exc
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2 or arr.shape[1] < 1 or arr.shape[0] < arr.shape[1]:
        raise ValueError(
            f"{field} must be an n x r matrix of r <= n basis columns (a 6 x r screw basis), got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{field} must be finite (no NaN or inf), got {arr.tolist()}")
    sv = np.linalg.svd(arr, compute_uv=False)
    if sv[0] == 0.0 or sv[-1] <= RANK_TOLERANCE * sv[0]:
        rank = int(np.sum(sv > RANK_TOLERANCE * sv[0])) if sv[0] > 0 else 0
        raise ValueError(
            f"{field} is rank-deficient: its {arr.shape[1]} columns span only rank {rank} "
            f"(singular values {np.array2string(sv, precision=3)}); the columns must be linearly independent"
        )
    return arr


def _projector(basis: np.ndarray) -> np.ndarray:
    omega = basis @ np.linalg.solve(basis.T @ basis, basis.T)
    return 0.5 * (omega + omega.T)


def constraint_projection(N) -> np.ndarray:
    """``Omega = N (N^T N)^-1 N^T`` of Eq. (1): the projection onto the constrained (force-controlled) space.

    ``N`` is an n x r matrix of r linearly independent constraint wrench screws
    (n = 6, force preceding moment, for the paper's screws; n = 3 for the
    translational part alone); a 1-D vector is one column. Omega is symmetric,
    idempotent, of rank r, and ``Omega N = N``. Raises ValueError (naming ``N``)
    for a non-numeric, non-finite or rank-deficient basis (smallest singular
    value at most ``RANK_TOLERANCE`` times the largest).
    """
    return _projector(_full_rank_basis("N", N))


def motion_projection(T) -> np.ndarray:
    """``Omega_bar = T (T^T T)^-1 T^T`` of Eq. (1): the projection onto the free (motion-controlled) space.

    ``T`` is an n x (n - r) matrix of linearly independent twist screws (linear
    velocity preceding angular velocity). When the columns of T span the
    orthogonal complement of those of N (as for the bases of Eq. (2)),
    ``Omega_bar = I - Omega``. Raises ValueError (naming ``T``) for a
    rank-deficient basis.
    """
    return _projector(_full_rank_basis("T", T))


def tangent_frame(normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal right-handed frame ``(u, v, w)`` with ``w`` along ``normal`` (Sec. 4.2).

    Exactly: ``w = normal / |normal|``; ``u = (e_y x w) / |e_y x w|``, the unit
    vector perpendicular to w in the world x-z plane (towards +x when
    ``w_z > 0``), or, when ``|w_y| > 0.999`` (w within 2.6 degrees of the y
    axis), the unit projection of e_x onto the plane perpendicular to w;
    ``v = w x u``, so ``u x v = w``. As u has no y component, the points
    ``o + u_c u + v_c v`` of a line of constant ``v_c`` all have the same
    world y: raster lines along u run along world x. Raises ValueError (naming
    ``normal``) for anything but 3 finite numbers of nonzero length.
    """
    w = _unit_normal(normal)
    if abs(w[1]) <= 0.999:
        u = np.cross([0.0, 1.0, 0.0], w)
    else:
        u = np.array([1.0, 0.0, 0.0]) - w[0] * w
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    return u, v, w


def _unit_normal(normal) -> np.ndarray:
    try:
        n = np.array(normal, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"normal must be 3 numbers, got {normal!r}") from exc
    if n.size != 3 or not np.isfinite(n).all():
        raise ValueError(f"normal must be 3 finite numbers, got {np.asarray(normal).tolist()}")
    length = float(np.linalg.norm(n))
    if not length > 1e-12:
        raise ValueError(f"normal must have a nonzero length, got {n.tolist()}")
    return n / length


def surface_bases(normal) -> tuple[np.ndarray, np.ndarray]:
    """The wrench basis ``N`` (6 x 1) and twist basis ``T`` (6 x 5) of Eq. (2) for a surface normal.

    With ``(u, v, w) = tangent_frame(normal)``::

        N = [w; 0],   T = [[u, v, 0, 0, 0], [0, 0, u, v, w]]

    (a pure force along the normal is constrained; the two tangential
    translations and all three rotations are free). Columns are orthonormal,
    so ``constraint_projection(N) + motion_projection(T) = I``.
    """
    u, v, w = tangent_frame(normal)
    z = np.zeros(3)
    N = np.concatenate([w, z]).reshape(6, 1)
    T = np.column_stack([np.concatenate([u, z]), np.concatenate([v, z]),
                         np.concatenate([z, u]), np.concatenate([z, v]), np.concatenate([z, w])])
    return N, T
