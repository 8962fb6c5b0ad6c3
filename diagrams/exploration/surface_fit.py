"""Surface fitting on a grid by regularized least squares, the approach of D'Errico's gridfit.

The paper (Sec. 5.1) smoothed each scan's point cloud into a surface with
"gridfit" (J. D'Errico, MATLAB Central File Exchange). This is that method with
its defaults except for the interpolant (bilinear here, gridfit's default is
"triangle"); SI units (m) in, m out.

Exactly: the unknowns are the node heights ``Z[j, i]`` at ``(x_nodes[i], y_nodes[j])``
(the layout of ``numpy.meshgrid``), stacked row-major (``k = j nx + i``).

* Data rows ``A``: each point ``(x_n, y_n, z_n)`` in the cell ``[x_i, x_i+1] x [y_j, y_j+1]``
  with ``tx = (x_n - x_i) / (x_i+1 - x_i)``, ``ty = (y_n - y_j) / (y_j+1 - y_j)`` gives the row
  ``(1-tx)(1-ty) Z[j,i] + tx (1-ty) Z[j,i+1] + (1-tx) ty Z[j+1,i] + tx ty Z[j+1,i+1] = z_n``
  (a point on the last node line belongs to the last cell).
* Regularizer rows ``R`` (gridfit's "gradient" regularizer, a second difference
  along each axis at every interior node): along y, for ``1 <= j <= ny - 2`` and every i,
  with ``h1 = (y_j - y_j-1) / ys``, ``h2 = (y_j+1 - y_j) / ys`` and ``ys`` the mean y step::

      -2 / (h1 (h1 + h2)) Z[j-1,i] + 2 / (h1 h2) Z[j,i] - 2 / (h2 (h1 + h2)) Z[j+1,i] = 0

  and the same along x. Planes and the bilinear ``x y`` term are in its null space.
* The system ``[A; lambda R] Z = [z; 0]`` with ``lambda = smoothness ||A||_1 / ||R||_1``
  (``||.||_1`` the largest column sum of absolute values, as in gridfit) is solved in
  the least-squares sense through its normal equations,
  ``(A^T A + lambda^2 R^T R) Z = A^T z``, by a sparse direct solve (scipy.sparse).

Larger ``smoothness`` gives a smoother surface; gridfit's default is 1. The
scale ``||A||_1`` grows with the number of points per node, so the balance
between data and smoothness does not depend on how densely the scan sampled.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["gridfit", "data_matrix", "gradient_regularizer"]


def _nodes(field: str, values) -> np.ndarray:
    arr = np.array(values, dtype=np.float64)
    if arr.ndim != 1 or arr.size < 3:
        raise ValueError(f"{field} must be a 1-D array of at least 3 grid nodes (m), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{field} must be finite (no NaN or inf)")
    if np.any(np.diff(arr) <= 0):
        raise ValueError(f"{field} must be strictly increasing")
    return arr


def _points(x, y, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    out = []
    for field, values in (("x", x), ("y", y), ("z", z)):
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
        if not np.isfinite(arr).all():
            raise ValueError(f"{field} must be finite (no NaN or inf)")
        out.append(arr)
    if not (out[0].size == out[1].size == out[2].size):
        sizes = ", ".join(str(a.size) for a in out)
        raise ValueError(f"x, y and z must have the same number of points, got {sizes}")
    if out[0].size == 0:
        raise ValueError("x, y and z hold no points")
    return out[0], out[1], out[2]


def _cells(nodes: np.ndarray, values: np.ndarray, field: str) -> tuple[np.ndarray, np.ndarray]:
    outside = (values < nodes[0]) | (values > nodes[-1])
    if outside.any():
        bad = values[outside]
        raise ValueError(
            f"{field}: {outside.sum()} points lie outside the nodes [{nodes[0]:g}, {nodes[-1]:g}] "
            f"(from {bad.min():g} to {bad.max():g}); select the points inside or widen the grid"
        )
    i = np.clip(np.searchsorted(nodes, values, side="right") - 1, 0, nodes.size - 2)
    t = (values - nodes[i]) / (nodes[i + 1] - nodes[i])
    return i, t


def data_matrix(x, y, x_nodes, y_nodes) -> sp.csr_matrix:
    """The bilinear interpolation rows ``A`` (n_points x nx ny) of the module docstring."""
    xn, yn = _nodes("x_nodes", x_nodes), _nodes("y_nodes", y_nodes)
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    i, tx = _cells(xn, x, "x")
    j, ty = _cells(yn, y, "y")
    nx = xn.size
    k = j * nx + i
    rows = np.repeat(np.arange(x.size), 4)
    cols = np.column_stack([k, k + 1, k + nx, k + nx + 1]).reshape(-1)
    vals = np.column_stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty]).reshape(-1)
    return sp.csr_matrix((vals, (rows, cols)), shape=(x.size, nx * yn.size))


def _second_difference(nodes: np.ndarray):
    h = np.diff(nodes) / np.mean(np.diff(nodes))
    h1, h2 = h[:-1], h[1:]
    return -2.0 / (h1 * (h1 + h2)), 2.0 / (h1 * h2), -2.0 / (h2 * (h1 + h2))


def gradient_regularizer(x_nodes, y_nodes) -> sp.csr_matrix:
    """gridfit's "gradient" regularizer ``R``: second differences along y, then along x (module docstring)."""
    xn, yn = _nodes("x_nodes", x_nodes), _nodes("y_nodes", y_nodes)
    nx, ny = xn.size, yn.size
    blocks = []
    cm, c0, cp = _second_difference(yn)
    jj, ii = np.meshgrid(np.arange(1, ny - 1), np.arange(nx), indexing="ij")
    centre = (jj * nx + ii).reshape(-1)
    coef = np.column_stack([np.repeat(cm, nx), np.repeat(c0, nx), np.repeat(cp, nx)])
    blocks.append((centre, np.column_stack([centre - nx, centre, centre + nx]), coef))
    cm, c0, cp = _second_difference(xn)
    jj, ii = np.meshgrid(np.arange(ny), np.arange(1, nx - 1), indexing="ij")
    centre = (jj * nx + ii).reshape(-1)
    coef = np.column_stack([np.tile(cm, ny), np.tile(c0, ny), np.tile(cp, ny)])
    blocks.append((centre, np.column_stack([centre - 1, centre, centre + 1]), coef))
    mats = []
    for centre, cols, coef in blocks:
        rows = np.repeat(np.arange(centre.size), 3)
        mats.append(sp.csr_matrix((coef.reshape(-1), (rows, cols.reshape(-1))), shape=(centre.size, nx * ny)))
    return sp.vstack(mats).tocsr()


def gridfit(x, y, z, x_nodes, y_nodes, smoothness: float = 1.0) -> np.ndarray:
    """Node heights ``Z`` (ny, nx) of the regularized least-squares surface through the points (module docstring).

    x, y, z: the scattered points (any shape, same size), m; every point must lie
    inside the grid. x_nodes, y_nodes: strictly increasing node coordinates, at
    least 3 each. smoothness: >= 0 (gridfit's default 1; 0 is plain least
    squares, singular unless every node is pinned by the data).
    Raises ValueError naming the bad argument.
    """
    x, y, z = _points(x, y, z)
    xn, yn = _nodes("x_nodes", x_nodes), _nodes("y_nodes", y_nodes)
    lam = float(np.asarray(smoothness, dtype=np.float64))
    if not (np.isfinite(lam) and lam >= 0):
        raise ValueError(f"smoothness must be a finite number >= 0, got {smoothness!r}")
    A = data_matrix(x, y, xn, yn)
    R = gradient_regularizer(xn, yn)
    scale = lam * spla.norm(A, 1) / spla.norm(R, 1)
    normal = (A.T @ A + (scale * scale) * (R.T @ R)).tocsc()
    solution = spla.spsolve(normal, A.T @ z)
    if not np.isfinite(solution).all():
        raise ValueError("the fit is singular: too few points for the grid; raise smoothness or coarsen the grid")
    return solution.reshape(yn.size, xn.size)
