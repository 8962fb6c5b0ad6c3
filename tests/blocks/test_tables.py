"""LookupTable against numpy.interp, LookupTable2D against scipy's RegularGridInterpolator."""

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from palpate.blocks import LookupTable, LookupTable2D
from palpate.blocks.testing import run_block

X = np.array([-2.0, -0.5, 0.0, 1.0, 4.0])
Y = np.array([3.0, -1.0, 0.5, 0.5, 7.0])


def inputs(n=600, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(-4, 6, n), X, [X[0] - 1e-300, X[-1] + 1e-12, X[1] + 1e-15, 1.0]]).reshape(-1, 3)


def test_lookup_table_equals_numpy_interp_and_clamps():
    u = inputs()
    y = run_block(LookupTable(X, Y), {"u": u}).outputs["y"]
    np.testing.assert_allclose(y, np.interp(u, X, Y), rtol=1e-15, atol=1e-15)


def test_lookup_table_linear_extrapolates_the_end_segments():
    u = inputs(seed=1)
    y = run_block(LookupTable(X, Y, extrapolate="linear"), {"u": u}).outputs["y"]
    slope0 = (Y[1] - Y[0]) / (X[1] - X[0])
    slope1 = (Y[-1] - Y[-2]) / (X[-1] - X[-2])
    expected = np.where(u < X[0], Y[0] + slope0 * (u - X[0]),
                        np.where(u > X[-1], Y[-1] + slope1 * (u - X[-1]), np.interp(u, X, Y)))
    np.testing.assert_allclose(y, expected, rtol=1e-13, atol=1e-13)


def test_lookup_table_2d_is_bilinear_and_clamped_like_scipy():
    x = np.array([0.0, 0.5, 2.0, 3.0])
    yv = np.array([-1.0, 0.0, 1.0])
    rng = np.random.default_rng(2)
    z = rng.normal(size=(4, 3))
    pts = np.column_stack([rng.uniform(-1, 4, 500), rng.uniform(-2, 2, 500)])
    pts = np.vstack([pts, np.array(np.meshgrid(x, yv)).reshape(2, -1).T])
    y = run_block(LookupTable2D(x, yv, z), {"u": pts}).outputs["y"][:, 0]
    clipped = np.column_stack([np.clip(pts[:, 0], x[0], x[-1]), np.clip(pts[:, 1], yv[0], yv[-1])])
    np.testing.assert_allclose(y, RegularGridInterpolator((x, yv), z)(clipped), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("make, match", [
    (lambda: LookupTable([0, 0, 1], [1, 2, 3]), "LookupTable x must be strictly increasing"),
    (lambda: LookupTable([0, 1], [1, 2, 3]), "LookupTable y must have the 2 entries"),
    (lambda: LookupTable([0, 1], [1, 2], extrapolate="nearest"), "LookupTable extrapolate must be one of"),
    (lambda: LookupTable2D([0, 1], [0, 1, 2], np.zeros((3, 2))), r"LookupTable2D z must have shape \(2, 3\)"),
    (lambda: LookupTable2D([0], [0, 1], np.zeros((1, 2))), "LookupTable2D x must be a 1-D sequence of at least 2"),
])
def test_bad_tables_are_refused_naming_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()
