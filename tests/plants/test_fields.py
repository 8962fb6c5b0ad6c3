"""HeightMap and StiffnessMap against closed forms, scipy and matplotlib."""

import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from matplotlib.path import Path
from scipy.interpolate import CubicHermiteSpline, RegularGridInterpolator

from palpate.plants.fields import (
    EDGE_TOLERANCE,
    Disc,
    HeightMap,
    Polygon,
    StiffnessMap,
    height_and_gradient,
    stiffness_along,
    stiffness_at,
    surface_normal,
)

HYP = settings(max_examples=40, deadline=None)


def nonuniform_axis(rng, n, lo=-0.01, hi=0.02):
    steps = rng.uniform(0.2, 2.0, n - 1)
    return lo + (hi - lo) * np.concatenate([[0.0], np.cumsum(steps)]) / steps.sum()


def random_map(seed, nx=7, ny=5):
    rng = np.random.default_rng(seed)
    x, y = nonuniform_axis(rng, nx), nonuniform_axis(rng, ny, -0.005, 0.005)
    return HeightMap(x, y, rng.normal(0.0, 1e-3, (ny, nx))), rng


def packed_eval(packed, offset, xs, ys):
    return np.array([height_and_gradient(packed, offset, a, b) for a, b in zip(xs, ys)])


seeds = st.integers(0, 2**32 - 1)


# ---------------------------------------------------------------- HeightMap

@HYP
@given(seeds)
def test_height_is_exact_at_every_node(seed):
    hm, _ = random_map(seed)
    gx, gy = np.meshgrid(hm.x, hm.y)
    np.testing.assert_allclose(hm.height(gx, gy), hm.z, rtol=0, atol=1e-15)
    packed = hm.pack()
    nodes = packed_eval(packed, 0, gx.ravel(), gy.ravel())[:, 0]
    np.testing.assert_allclose(nodes, hm.z.ravel(), rtol=0, atol=1e-15)


def edge_order(n):
    return 2 if n > 2 else 1


@HYP
@given(seeds, st.integers(2, 9), st.integers(2, 9))
def test_height_and_gradient_are_continuous_across_grid_lines(seed, nx, ny):
    # C1: both one-sided limits at a grid line agree in height and in both slopes. A bilinear map
    # (piecewise-constant slope across the line) fails this by the slope change, of order 1 here.
    hm, rng = random_map(seed, nx, ny)
    eps = 1e-11
    h_min = min(np.diff(hm.x).min(), np.diff(hm.y).min())
    slope_scale = np.abs(hm.z).max() / h_min
    curvature_bound = 100 * slope_scale / h_min
    mid_y = 0.5 * (hm.y[0] + hm.y[-1])
    packed = hm.pack()
    for xi in hm.x[1:-1]:
        y = np.r_[rng.uniform(hm.y[0], hm.y[-1], 20), hm.y]
        lo, hi = xi - eps, xi + eps
        assert np.all(np.abs(hm.height(hi, y) - hm.height(lo, y)) <= 2 * eps * 100 * slope_scale + 1e-15)
        for g_hi, g_lo in zip(hm.gradient(hi, y), hm.gradient(lo, y), strict=True):
            assert np.all(np.abs(g_hi - g_lo) <= 2 * eps * curvature_bound + 1e-12)
        a = np.array(height_and_gradient(packed, 0, lo, mid_y))
        b = np.array(height_and_gradient(packed, 0, hi, mid_y))
        assert np.all(np.abs(a - b) <= 2 * eps * curvature_bound + 1e-12)
    for yj in hm.y[1:-1]:
        x = np.r_[rng.uniform(hm.x[0], hm.x[-1], 20), hm.x]
        lo, hi = yj - eps, yj + eps
        assert np.all(np.abs(hm.height(x, hi) - hm.height(x, lo)) <= 2 * eps * 100 * slope_scale + 1e-15)
        for g_hi, g_lo in zip(hm.gradient(x, hi), hm.gradient(x, lo), strict=True):
            assert np.all(np.abs(g_hi - g_lo) <= 2 * eps * curvature_bound + 1e-12)


def test_the_continuity_property_fails_for_the_bilinear_interpolant_of_the_same_nodes():
    # the property above can fail: across a grid line the bilinear slope jumps by O(1)
    hm, _ = random_map(11)
    reference = RegularGridInterpolator((hm.y, hm.x), hm.z, method="linear")
    xi, y, eps = hm.x[3], 0.5 * (hm.y[1] + hm.y[2]), 1e-9

    def bilinear_slope(x0):
        return (reference([[y, x0 + eps]]) - reference([[y, x0 - eps]]))[0] / (2 * eps)

    jump_bilinear = abs(bilinear_slope(xi + 10 * eps) - bilinear_slope(xi - 10 * eps))
    jump_bicubic = abs(hm.gradient(xi + 10 * eps, y)[0] - hm.gradient(xi - 10 * eps, y)[0])
    assert jump_bilinear > 1e-2 and jump_bicubic < 1e-3 * jump_bilinear


@HYP
@given(seeds)
def test_on_a_grid_line_the_height_is_scipys_1d_cubic_hermite_of_that_line(seed):
    # scipy's CubicHermiteSpline through the line's nodes, with numpy.gradient's second-order slopes
    hm, rng = random_map(seed)
    j = rng.integers(0, hm.y.size)
    slopes = np.gradient(hm.z, hm.x, axis=1, edge_order=edge_order(hm.x.size))[j]
    line = CubicHermiteSpline(hm.x, hm.z[j], slopes)
    x = rng.uniform(hm.x[0], hm.x[-1], 30)
    np.testing.assert_allclose(hm.height(x, hm.y[j]), line(x), rtol=0, atol=1e-15)
    np.testing.assert_allclose(hm.gradient(x, hm.y[j])[0], line(x, 1), rtol=1e-12, atol=1e-12)


@HYP
@given(seeds)
def test_separable_surface_is_the_product_of_scipy_cubic_hermite_splines(seed):
    rng = np.random.default_rng(seed)
    x, y = nonuniform_axis(rng, 8), nonuniform_axis(rng, 6, -0.005, 0.005)
    fx, gy = rng.normal(0, 1e-2, x.size), rng.normal(0, 1e-1, y.size)
    hm = HeightMap(x, y, np.outer(gy, fx))
    sx = CubicHermiteSpline(x, fx, np.gradient(fx, x, edge_order=2))
    sy = CubicHermiteSpline(y, gy, np.gradient(gy, y, edge_order=2))
    px, py = rng.uniform(x[0], x[-1], 200), rng.uniform(y[0], y[-1], 200)
    np.testing.assert_allclose(hm.height(px, py), sx(px) * sy(py), rtol=0, atol=1e-15)
    gx, gy_ = hm.gradient(px, py)
    np.testing.assert_allclose(gx, sx(px, 1) * sy(py), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(gy_, sx(px) * sy(py, 1), rtol=1e-10, atol=1e-13)


@HYP
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50), st.floats(-1, 1), seeds)
def test_quadratic_surface_is_reproduced_exactly_with_its_gradient(a, b, c, d, seed):
    rng = np.random.default_rng(seed)
    x, y = nonuniform_axis(rng, 6), nonuniform_axis(rng, 7)

    def f(X, Y):
        return a * X * X + b * X * Y + c * Y * Y + d * X

    hm = HeightMap.from_function(f, x, y)
    px, py = rng.uniform(x[0], x[-1], 50), rng.uniform(y[0], y[-1], 50)
    np.testing.assert_allclose(hm.height(px, py), f(px, py), rtol=0, atol=1e-14)
    gx, gy = hm.gradient(px, py)
    np.testing.assert_allclose(gx, 2 * a * px + b * py + d, rtol=0, atol=1e-11)
    np.testing.assert_allclose(gy, b * px + 2 * c * py, rtol=0, atol=1e-11)


@HYP
@given(st.floats(-2, 2), st.floats(-2, 2), st.floats(-0.05, 0.05), seeds)
def test_plane_is_reproduced_exactly_with_its_gradient(a, b, c, seed):
    rng = np.random.default_rng(seed)
    x, y = nonuniform_axis(rng, 6), nonuniform_axis(rng, 9)
    hm = HeightMap.from_function(lambda X, Y: a * X + b * Y + c, x, y)
    px = rng.uniform(x[0], x[-1], 50)
    py = rng.uniform(y[0], y[-1], 50)
    np.testing.assert_allclose(hm.height(px, py), a * px + b * py + c, rtol=0, atol=1e-14)
    gx, gy = hm.gradient(px, py)
    np.testing.assert_allclose(gx, a, rtol=0, atol=1e-11)
    np.testing.assert_allclose(gy, b, rtol=0, atol=1e-11)
    expected_normal = np.array([-a, -b, 1.0]) / np.sqrt(1 + a * a + b * b)
    np.testing.assert_allclose(hm.normal(px, py), np.broadcast_to(expected_normal, (50, 3)), atol=1e-11)
    packed = packed_eval(hm.pack(), 0, px, py)
    np.testing.assert_allclose(packed[:, 0], a * px + b * py + c, rtol=0, atol=1e-14)
    np.testing.assert_allclose(packed[:, 1], a, atol=1e-11)
    np.testing.assert_allclose(packed[:, 2], b, atol=1e-11)


@HYP
@given(seeds)
def test_gradient_matches_finite_differences_inside_cells(seed):
    hm, rng = random_map(seed)
    i = rng.integers(0, hm.x.size - 1, 30)
    j = rng.integers(0, hm.y.size - 1, 30)
    px = hm.x[i] + rng.uniform(0.2, 0.8, 30) * (hm.x[i + 1] - hm.x[i])
    py = hm.y[j] + rng.uniform(0.2, 0.8, 30) * (hm.y[j + 1] - hm.y[j])
    h = 1e-7
    fd_x = (hm.height(px + h, py) - hm.height(px - h, py)) / (2 * h)
    fd_y = (hm.height(px, py + h) - hm.height(px, py - h)) / (2 * h)
    gx, gy = hm.gradient(px, py)
    np.testing.assert_allclose(gx, fd_x, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(gy, fd_y, rtol=1e-5, atol=1e-6)


@HYP
@given(seeds)
def test_normals_are_unit_and_perpendicular_to_surface_tangents(seed):
    hm, rng = random_map(seed)
    i = rng.integers(0, hm.x.size - 1, 30)
    j = rng.integers(0, hm.y.size - 1, 30)
    px = hm.x[i] + rng.uniform(0.2, 0.8, 30) * (hm.x[i + 1] - hm.x[i])
    py = hm.y[j] + rng.uniform(0.2, 0.8, 30) * (hm.y[j + 1] - hm.y[j])
    n = hm.normal(px, py)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-14)
    assert np.all(n[:, 2] > 0)
    h = 1e-7
    tx = np.c_[np.full(30, 2 * h), np.zeros(30), hm.height(px + h, py) - hm.height(px - h, py)]
    ty = np.c_[np.zeros(30), np.full(30, 2 * h), hm.height(px, py + h) - hm.height(px, py - h)]
    for t in (tx, ty):
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        np.testing.assert_allclose(np.einsum("ij,ij->i", n, t), 0.0, atol=1e-6)
    packed = packed_eval(hm.pack(), 0, px, py)
    nb = np.array([surface_normal(gx, gy) for gx, gy in packed[:, 1:]])
    np.testing.assert_allclose(nb, n, atol=1e-14)


@HYP
@given(seeds)
def test_packed_evaluation_equals_python_inside_and_outside(seed):
    hm, rng = random_map(seed, nx=13, ny=6)
    prefix = rng.normal(size=rng.integers(0, 9))
    packed = np.concatenate([prefix, hm.pack(), rng.normal(size=4)])
    xmin, xmax, ymin, ymax = hm.bounds
    px = rng.uniform(xmin - 0.01, xmax + 0.01, 100)
    py = rng.uniform(ymin - 0.01, ymax + 0.01, 100)
    px[:10] = rng.choice(hm.x, 10)
    py[10:20] = rng.choice(hm.y, 10)
    got = packed_eval(packed, prefix.size, px, py)
    gx, gy = hm.gradient(px, py, outside="edge")
    np.testing.assert_allclose(got[:, 0], hm.height(px, py, outside="edge"), rtol=0, atol=1e-15)
    np.testing.assert_allclose(got[:, 1], gx, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[:, 2], gy, rtol=1e-12, atol=1e-12)


def test_outside_the_grid_the_edge_value_continues_with_zero_cross_slope():
    hm, rng = random_map(3)
    xmin, xmax, ymin, ymax = hm.bounds
    py = rng.uniform(ymin, ymax, 20)
    for x_out, x_edge in ((xmin - 0.003, xmin), (xmax + 0.003, xmax)):
        np.testing.assert_allclose(hm.height(x_out, py, outside="edge"), hm.height(x_edge, py), atol=1e-15)
        gx, gy = hm.gradient(x_out, py, outside="edge")
        assert np.all(gx == 0)
        np.testing.assert_allclose(gy, hm.gradient(x_edge, py)[1], atol=1e-12)
    corner = hm.height(xmax + 1.0, ymax + 1.0, outside="edge")
    assert corner == hm.z[-1, -1]
    assert hm.gradient(xmax + 1.0, ymax + 1.0, outside="edge") == (0.0, 0.0)


def test_methods_broadcast_and_keep_shapes():
    hm, _ = random_map(4)
    x = np.full((3, 4), 0.001)
    assert hm.height(x, 0.0).shape == (3, 4)
    assert hm.gradient(x, 0.0)[0].shape == (3, 4)
    assert hm.normal(x, 0.0).shape == (3, 4, 3)
    assert np.ndim(hm.height(0.0, 0.0)) == 0


def test_pack_layout_is_header_then_axes_then_row_major_heights_and_derivatives():
    hm, _ = random_map(5, nx=4, ny=3)
    p = hm.pack()
    assert p.dtype == np.float64 and p.ndim == 1
    assert p[0] == 4 and p[1] == 3
    np.testing.assert_array_equal(p[2:6], hm.x)
    np.testing.assert_array_equal(p[6:9], hm.y)
    np.testing.assert_array_equal(p[9:21], hm.z.ravel())
    np.testing.assert_allclose(p[21:33], np.gradient(hm.z, hm.x, axis=1, edge_order=2).ravel(), rtol=1e-12)
    np.testing.assert_allclose(p[33:45], np.gradient(hm.z, hm.y, axis=0, edge_order=2).ravel(), rtol=1e-12)
    assert p.size == 9 + 4 * 12


# ---------------------------------------------------------------- StiffnessMap

def random_tensor_field(rng, ny, nx):
    a = rng.normal(size=(ny, nx, 3, 3))
    return 100.0 * (a @ np.swapaxes(a, -1, -2)) + 10.0 * np.eye(3)


@HYP
@given(seeds)
def test_scalar_stiffness_matches_scipy_and_packed(seed):
    rng = np.random.default_rng(seed)
    x, y = nonuniform_axis(rng, 8), nonuniform_axis(rng, 6)
    k = rng.uniform(100, 5000, (6, 8))
    sm = StiffnessMap(x, y, k)
    px, py = rng.uniform(x[0], x[-1], 50), rng.uniform(y[0], y[-1], 50)
    expected = RegularGridInterpolator((y, x), k, method="linear")(np.c_[py, px])
    tensors = sm.tensor(px, py)
    np.testing.assert_allclose(tensors, expected[:, None, None] * np.eye(3), rtol=1e-13)
    packed = sm.pack()
    out = np.empty((3, 3))
    for n in range(50):
        stiffness_at(packed, 0, px[n], py[n], out)
        np.testing.assert_allclose(out, tensors[n], rtol=1e-13)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        assert stiffness_along(packed, 0, px[n], py[n], *u) == pytest.approx(expected[n], rel=1e-12)


@HYP
@given(seeds)
def test_tensor_stiffness_matches_scipy_per_component_and_stays_symmetric_psd(seed):
    rng = np.random.default_rng(seed)
    x, y = nonuniform_axis(rng, 5), nonuniform_axis(rng, 7)
    k = random_tensor_field(rng, 7, 5)
    sm = StiffnessMap(x, y, k)
    assert sm.is_tensor
    px = rng.uniform(x[0] - 0.002, x[-1] + 0.002, 40)
    py = rng.uniform(y[0] - 0.002, y[-1] + 0.002, 40)
    clamped = np.c_[np.clip(py, y[0], y[-1]), np.clip(px, x[0], x[-1])]
    expected = RegularGridInterpolator((y, x), k, method="linear")(clamped)
    got = sm.tensor(px, py, outside="edge")
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(got, np.swapaxes(got, -1, -2), atol=0)
    assert np.all(np.linalg.eigvalsh(got) > 0)
    packed = np.concatenate([np.zeros(3), sm.pack()])
    out = np.empty((3, 3))
    for n in range(40):
        stiffness_at(packed, 3, px[n], py[n], out)
        np.testing.assert_allclose(out, got[n], rtol=1e-12, atol=1e-9)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        assert stiffness_along(packed, 3, px[n], py[n], *u) == pytest.approx(u @ got[n] @ u, rel=1e-10)
        assert sm.along(px[n], py[n], u, outside="edge") == pytest.approx(u @ got[n] @ u, rel=1e-12)


def test_stiffness_pack_layout_uses_voigt_order():
    x, y = np.array([0.0, 1.0]), np.array([0.0, 2.0])
    t = np.array([[12.0, 6.0, 5.0], [6.0, 22.0, 4.0], [5.0, 4.0, 32.0]])
    p = StiffnessMap(x, y, np.broadcast_to(t, (2, 2, 3, 3))).pack()
    assert list(p[:3]) == [2, 2, 6]
    np.testing.assert_array_equal(p[7:13], [12, 22, 32, 4, 5, 6])
    assert p.size == 3 + 2 + 2 + 4 * 6
    assert list(StiffnessMap(x, y, np.ones((2, 2))).pack()[:3]) == [2, 2, 1]


def test_from_regions_disc_and_polygon_against_exact_membership():
    x = np.linspace(0, 0.02, 81)
    y = np.linspace(0, 0.01, 41)
    star = np.array([[0.0151 + r * np.cos(t), 0.00503 + r * np.sin(t)] for t, r in
                     zip(np.linspace(0, 2 * np.pi, 10, endpoint=False), [0.004, 0.0015] * 5)])
    disc = Disc((0.005, 0.005), 0.003, 2000.0)
    sm = StiffnessMap.from_regions(x, y, 500.0, [disc, Polygon(star, 4000.0)])
    gx, gy = np.meshgrid(x, y)
    in_disc = np.hypot(gx - 0.005, gy - 0.005) <= 0.003
    in_star = Path(star).contains_points(np.c_[gx.ravel(), gy.ravel()]).reshape(gx.shape)
    expected = np.where(in_star, 4000.0, np.where(in_disc, 2000.0, 500.0))
    np.testing.assert_array_equal(sm.k, expected)


def test_later_regions_override_earlier_and_tensors_promote_scalars():
    x = y = np.linspace(0, 1, 11)
    soft = np.diag([1.0, 2.0, 3.0])
    sm = StiffnessMap.from_regions(x, y, 10.0, [Disc((0.5, 0.5), 0.3, soft), Disc((0.5, 0.5), 0.1, 7.0)])
    assert sm.is_tensor
    np.testing.assert_array_equal(sm.k[0, 0], 10.0 * np.eye(3))
    np.testing.assert_array_equal(sm.k[5, 5], 7.0 * np.eye(3))
    np.testing.assert_array_equal(sm.k[5, 7], soft)


@HYP
@given(seeds)
def test_polygon_membership_and_area_match_matplotlib_and_shoelace(seed):
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 9))
    radii = rng.uniform(0.3, 1.0, 9)
    verts = np.c_[radii * np.cos(angles), radii * np.sin(angles)]
    poly = Polygon(verts, 1.0)
    pts = rng.uniform(-1, 1, (4000, 2))
    np.testing.assert_array_equal(poly.contains(pts[:, 0], pts[:, 1]), Path(verts).contains_points(pts))
    fan = 0.5 * np.sin(np.diff(np.r_[angles, angles[0] + 2 * np.pi])) * radii * np.roll(radii, -1)
    assert poly.area == pytest.approx(abs(fan.sum()), rel=1e-12)


def test_region_areas_match_counting_on_a_fine_grid():
    g = np.linspace(-1, 1, 1601)
    gx, gy = np.meshgrid(g, g)
    cell = (g[1] - g[0]) ** 2
    disc = Disc((0.1, -0.2), 0.6, 1.0)
    assert disc.area == pytest.approx(np.pi * 0.36)
    assert np.count_nonzero(disc.contains(gx, gy)) * cell == pytest.approx(disc.area, rel=5e-3)
    l_shape = Polygon([[0, 0], [0.8, 0], [0.8, 0.3], [0.3, 0.3], [0.3, 0.9], [0, 0.9]], 1.0)
    assert l_shape.area == pytest.approx(0.8 * 0.3 + 0.3 * 0.6)
    assert np.count_nonzero(l_shape.contains(gx, gy)) * cell == pytest.approx(l_shape.area, rel=1e-2)


def test_from_label_image_of_two_materials():
    x = np.linspace(0, 1, 4)
    y = np.linspace(0, 1, 3)
    image = np.array([[0, 0, 1, 1], [0, 1, 1, 1], [1, 1, 1, 1]], dtype=bool)
    sm = StiffnessMap.from_label_image(x, y, image, [2000.0, 3500.0])
    np.testing.assert_array_equal(sm.k, np.where(image, 3500.0, 2000.0))
    labels = image.astype(int) * 3
    sm2 = StiffnessMap.from_label_image(x, y, labels, {0: 1.0, 3: np.diag([1.0, 1.0, 5.0])})
    assert sm2.is_tensor
    np.testing.assert_array_equal(sm2.k[2, 0], np.diag([1.0, 1.0, 5.0]))
    np.testing.assert_array_equal(sm2.k[0, 0], np.eye(3))
    with pytest.raises(ValueError, match=r"stiffness: no stiffness given for labels \[3\]"):
        StiffnessMap.from_label_image(x, y, labels, [1.0, 2.0])
    with pytest.raises(ValueError, match=r"labels: expected shape"):
        StiffnessMap.from_label_image(x, y, image.T, [1.0, 2.0])


# ---------------------------------------------------------------- bad inputs

GOOD_X = np.array([0.0, 1.0, 2.0])
GOOD_Y = np.array([0.0, 1.0])


@pytest.mark.parametrize("cls", [HeightMap, StiffnessMap])
@pytest.mark.parametrize("x, y, message", [
    ([0.0, 2.0, 1.0], GOOD_Y, r"^x: axis must be strictly increasing"),
    ([0.0, 1.0, 1.0], GOOD_Y, r"^x: axis must be strictly increasing"),
    (GOOD_X, [1.0, 0.0], r"^y: axis must be strictly increasing"),
    (GOOD_X, [0.0, np.nan], r"^y: axis contains NaN or inf"),
    ([0.0, np.inf, 3.0], GOOD_Y, r"^x: axis contains NaN or inf"),
    (GOOD_X, [0.0], r"^y: expected at least 2 grid nodes"),
    (np.zeros((3, 1)), GOOD_Y, r"^x: expected a 1-D axis"),
])
def test_bad_axes_are_named(cls, x, y, message):
    with pytest.raises(ValueError, match=message):
        cls(x, y, np.ones((2, 3)))


@pytest.mark.parametrize("z, message", [
    (np.ones((3, 2)), r"^z: expected shape \(ny, nx\) = \(2, 3\), got \(3, 2\)"),
    (np.array([[0, 0, np.nan], [0, 0, 0]]),
     r"^z must be numbers without NaN, got \[\[0\.0, 0\.0, nan\], \[0\.0, 0\.0, 0\.0\]\] \(contains NaN at index \(0, 2\)\)$"),
    (np.array([[0, 0, 0], [0, -np.inf, 0]]),
     r"^z must be finite, got \[\[0\.0, 0\.0, 0\.0\], \[0\.0, -inf, 0\.0\]\] \(an infinity at index \(1, 1\)\)$"),
])
def test_bad_heights_are_named(z, message):
    with pytest.raises(ValueError, match=message):
        HeightMap(GOOD_X, GOOD_Y, z)


def test_bad_stiffness_is_named():
    with pytest.raises(ValueError, match=r"^k: negative stiffness -1\.0 N/m at node \(j=1, i=2\)"):
        StiffnessMap(GOOD_X, GOOD_Y, [[1, 1, 1], [1, 1, -1.0]])
    with pytest.raises(ValueError, match=r"^k must be numbers without NaN, got \[\[1\.0, 1\.0, nan\], \[1\.0, 1\.0, 1\.0\]\] "
                                         r"\(contains NaN at index \(0, 2\)\)$"):
        StiffnessMap(GOOD_X, GOOD_Y, [[1, 1, np.nan], [1, 1, 1.0]])
    with pytest.raises(ValueError, match=r"^k: expected shape \(ny, nx\) = \(2, 3\) for scalars or \(2, 3, 3, 3\)"):
        StiffnessMap(GOOD_X, GOOD_Y, np.ones((3, 2)))
    indefinite = np.broadcast_to(np.diag([1.0, -2.0, 1.0]), (2, 3, 3, 3))
    with pytest.raises(ValueError, match=r"^k: negative stiffness .* expected positive semidefinite"):
        StiffnessMap(GOOD_X, GOOD_Y, indefinite)
    skew = np.broadcast_to(np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), (2, 3, 3, 3))
    with pytest.raises(ValueError, match=r"^k: stiffness tensor .* is not symmetric"):
        StiffnessMap(GOOD_X, GOOD_Y, skew)


def test_bad_regions_are_named():
    with pytest.raises(ValueError, match=r"^radius: expected a positive"):
        Disc((0, 0), 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^radius: expected a positive"):
        Disc((0, 0), np.nan, 1.0)
    with pytest.raises(ValueError, match=r"^stiffness: negative stiffness"):
        Disc((0, 0), 1.0, -5.0)
    with pytest.raises(ValueError, match=r"^vertices: a polygon needs at least 3 vertices, got 2"):
        Polygon([[0, 0], [1, 1]], 1.0)
    with pytest.raises(ValueError, match=r"^background: negative stiffness"):
        StiffnessMap.from_regions(GOOD_X, GOOD_Y, -1.0, [])


# ---------------------------------------------------------------- queries off the grid

def maps_on_one_grid(seed=11):
    """A HeightMap (x in [-10, 20] mm, y in [-5, 5] mm, uneven nodes) and a scalar StiffnessMap on its nodes."""
    hm, rng = random_map(seed)
    return hm, StiffnessMap(hm.x, hm.y, rng.uniform(100.0, 5000.0, hm.shape))


QUERIES = [("HeightMap", "height"), ("HeightMap", "gradient"), ("HeightMap", "normal"),
           ("StiffnessMap", "tensor"), ("StiffnessMap", "along")]


def query(owner, method):
    hm, sm = maps_on_one_grid()
    return getattr(hm if owner == "HeightMap" else sm, method), hm.bounds


def bounds_text(bounds):
    x0, x1, y0, y1 = bounds
    return re.escape(f"x in [{x0!r}, {x1!r}] m and y in [{y0!r}, {y1!r}] m")


@pytest.mark.parametrize("owner, method", QUERIES)
@pytest.mark.parametrize("point", [(0.0205, 0.0), (-0.0101, 0.001), (0.0, 0.0051), (0.003, -0.006), (1.0, 1.0)])
@pytest.mark.parametrize("kind", [float, np.float64, np.float32, np.asarray])
def test_a_point_off_the_grid_is_refused_naming_the_point_and_the_bounds(owner, method, point, kind):
    fn, bounds = query(owner, method)
    px, py = kind(point[0]), kind(point[1])
    named = re.escape(f"got ({float(px)!r}, {float(py)!r}) m")
    with pytest.raises(ValueError, match=rf"^{owner}\.{method} point \(x, y\) must lie inside the {owner}'s grid, "
                                         rf"{bounds_text(bounds)}, {named} \({owner}\.bounds; outside=\"edge\""):
        fn(px, py)


@pytest.mark.parametrize("owner, method", QUERIES)
def test_an_array_with_one_point_off_the_grid_is_refused_naming_the_first(owner, method):
    fn, bounds = query(owner, method)
    px, py = np.full((3, 4), 0.001), np.array([-0.004, 0.0, 0.004, 0.002])
    fn(px, py)
    px[1, 2], px[2, 3] = 0.05, -0.05
    with pytest.raises(ValueError, match=bounds_text(bounds) + re.escape(", got (0.05, 0.004) m at index (1, 2)")):
        fn(px, py)
    with pytest.raises(ValueError, match=re.escape("got (0.001, -0.01) m at index (5,)")):
        fn(np.float64(0.001), np.r_[np.zeros(5), -0.01, 0.0])


@pytest.mark.parametrize("owner, method", QUERIES)
def test_points_on_an_edge_up_to_rounding_are_on_the_grid(owner, method):
    fn, (x0, x1, y0, y1) = query(owner, method)
    wx, wy = EDGE_TOLERANCE * (x1 - x0), EDGE_TOLERANCE * (y1 - y0)
    px = np.array([x0, x1, x0 - 0.5 * wx, x1 + 0.5 * wx, x1, 0.0])
    py = np.array([y0, y1, y0, y1 + 0.5 * wy, 0.0, y0 - 0.5 * wy])
    on, at_edge = fn(px, py), fn(np.clip(px, x0, x1), np.clip(py, y0, y1))
    np.testing.assert_array_equal(np.stack(on) if method == "gradient" else on,
                                  np.stack(at_edge) if method == "gradient" else at_edge)
    with pytest.raises(ValueError, match=re.escape(f"got ({x1 + 2 * wx!r}, 0.0) m")):
        fn(x1 + 2 * wx, 0.0)
    with pytest.raises(ValueError, match=re.escape(f"got (0.0, {y0 - 2 * wy!r}) m")):
        fn(0.0, y0 - 2 * wy)


def test_a_grid_edge_met_by_rounding_and_the_corner_nodes():
    hm = HeightMap([0.0, 0.1, 0.3], [0.0, 0.2], [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert 0.1 + 0.2 > 0.3
    assert float(hm.height(0.1 + 0.2, 0.2)) == pytest.approx(6.0, abs=1e-12)
    hm2, sm = maps_on_one_grid()
    x0, x1, y0, y1 = hm2.bounds
    for (x, y), (j, i) in (((x0, y0), (0, 0)), ((x1, y0), (0, -1)), ((x0, y1), (-1, 0)), ((x1, y1), (-1, -1))):
        assert float(hm2.height(x, y)) == pytest.approx(hm2.z[j, i], abs=1e-15)
        assert float(sm.along(x, y)) == pytest.approx(sm.k[j, i], rel=1e-14)


def test_outside_must_be_raise_or_edge():
    hm, sm = maps_on_one_grid()
    with pytest.raises(ValueError, match=r"^HeightMap.normal outside must be one of 'raise', 'edge', got 'clamp'$"):
        hm.normal(0.0, 0.0, outside="clamp")
    with pytest.raises(ValueError, match=r"^StiffnessMap.along outside must be one of 'raise', 'edge', got None$"):
        sm.along(0.0, 0.0, outside=None)


def test_the_edge_continued_query_repeats_the_grids_edge_row():
    """Past an edge the queries take the values of the grid's edge row or column (independent: numpy's linear
    interpolation of that column for the bilinear stiffness; the edge nodes themselves and scipy's 1-D cubic
    Hermite of the edge with numpy's second-order slopes for the height)."""
    hm, sm = maps_on_one_grid()
    x0, x1, y0, y1 = hm.bounds
    rng = np.random.default_rng(2)
    py, px = rng.uniform(y0, y1, 25), rng.uniform(x0, x1, 25)
    for x_out, col in ((x0 - 3e-3, 0), (x1 + 3e-3, -1)):
        k_edge = np.interp(py, sm.y, sm.k[:, col])
        np.testing.assert_allclose(sm.along(x_out, py, outside="edge"), k_edge, rtol=1e-13)
        np.testing.assert_allclose(sm.tensor(np.full(25, x_out), py, outside="edge"), k_edge[:, None, None] * np.eye(3),
                                   rtol=1e-13)
        np.testing.assert_allclose(hm.height(x_out, hm.y, outside="edge"), hm.z[:, col], rtol=0, atol=1e-15)
        edge = CubicHermiteSpline(hm.y, hm.z[:, col], np.gradient(hm.z[:, col], hm.y, edge_order=2))
        np.testing.assert_allclose(hm.height(x_out, py, outside="edge"), edge(py), rtol=0, atol=1e-15)
        gx, gy = hm.gradient(x_out, py, outside="edge")
        assert np.all(gx == 0.0)
        np.testing.assert_allclose(gy, edge.derivative()(py), rtol=1e-12, atol=1e-12)
        n = np.c_[np.zeros(25), -edge.derivative()(py), np.ones(25)]
        np.testing.assert_allclose(hm.normal(x_out, py, outside="edge"), n / np.linalg.norm(n, axis=1, keepdims=True),
                                   atol=1e-12)
    for y_out, row in ((y0 - 2e-3, 0), (y1 + 2e-3, -1)):
        np.testing.assert_allclose(sm.along(px, y_out, outside="edge"), np.interp(px, sm.x, sm.k[row]), rtol=1e-13)
        np.testing.assert_allclose(hm.height(hm.x, y_out, outside="edge"), hm.z[row], rtol=0, atol=1e-15)
    assert float(hm.height(x1 + 1.0, y1 + 1.0, outside="edge")) == pytest.approx(hm.z[-1, -1], abs=1e-15)
    assert float(sm.along(x0 - 1.0, y1 + 1.0, outside="edge")) == pytest.approx(sm.k[-1, 0], rel=1e-14)
