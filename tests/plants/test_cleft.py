"""Cleft geometry and its walls against closed forms and brute force."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad

from palpate.plants.cleft import Cleft, cleft_closest, cleft_locate

HYP = settings(max_examples=30, deadline=None)
AMPLITUDE, WAVELENGTH, LENGTH = 4e-3, 30e-3, 45e-3
WALL, WIDTH = 150.0, 2e-3
R_S = 2.0 / 3.0  # Mindlin's shear ratio
RADIUS = 3.25e-3


def sine(x):
    return AMPLITUDE * np.sin(2 * np.pi * x / WAVELENGTH)


def sine_tangent(x):
    t = np.stack([np.ones_like(x), AMPLITUDE * 2 * np.pi / WAVELENGTH * np.cos(2 * np.pi * x / WAVELENGTH)], -1)
    return t / np.linalg.norm(t, axis=-1, keepdims=True)


def sine_cleft(n=451, spline=False):
    x = np.linspace(0, LENGTH, n)
    return Cleft(np.c_[x, sine(x)], WIDTH, WALL, spline=spline)


def angle_deg(u, v):
    cos = np.abs(np.einsum("...i,...i->...", u, v)) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def probes_in_sine_cleft(rng, n=200):
    """Points within a third of the width of the analytic sine, with the x they belong to."""
    x = rng.uniform(0.05 * LENGTH, 0.95 * LENGTH, n)
    t = sine_tangent(x)
    normal = np.c_[-t[:, 1], t[:, 0]]
    offset = rng.uniform(-WIDTH / 3, WIDTH / 3, n)
    return np.c_[x, sine(x)] + offset[:, None] * normal, t


def dense_samples(points, per_segment=150):
    u = np.linspace(0, 1, per_segment, endpoint=False)[:, None]
    segs = [a + u * (b - a) for a, b in zip(points[:-1], points[1:])]
    return np.vstack(segs + [points[-1:]])


def min_singular_vector(k):
    _, s, vt = np.linalg.svd(k)
    return vt[..., -1, :], s


def reach(h, r=RADIUS):
    return np.sqrt(h * (2 * r - h)) if h < r else r


@pytest.mark.parametrize("spline, n", [(False, 451), (True, 13)])
def test_walls_least_singular_vector_follows_the_sine_tangent_within_2_degrees(spline, n):
    cleft = sine_cleft(n, spline)
    rng = np.random.default_rng(1)
    probes, tangent = probes_in_sine_cleft(rng)
    a = reach(1.5e-3)
    assert np.all(cleft.in_slot(probes, a))
    k = cleft.stiffness(probes, a)
    v, s = min_singular_vector(k[:, :2, :2])  # in the plane
    assert np.max(angle_deg(v, tangent)) < 2.0
    # both walls touch (|s| < a - g): 2 k_wall across, 2 (2/3) k_wall along and vertically
    np.testing.assert_allclose(np.linalg.eigvalsh(k), np.broadcast_to([2 * R_S * WALL, 2 * R_S * WALL, 2 * WALL],
                                                                     (len(probes), 3)), rtol=1e-10)
    np.testing.assert_allclose(k, np.swapaxes(k, -1, -2), atol=1e-12)


def test_wall_penetrations_and_the_slot_in_closed_form_on_a_straight_cut():
    g, L = 0.5 * WIDTH, 0.03
    cleft = Cleft([[0.0, 0.0], [L, 0.0]], WIDTH, WALL)
    a = reach(1.0e-3)
    s = np.linspace(-(a + g) + 1e-6, (a + g) - 1e-6, 41)
    q = np.c_[np.full_like(s, 0.01), s]
    left, right = cleft.wall_penetrations(q, a)
    np.testing.assert_allclose(left, np.clip(a + s - g, 0, None), atol=1e-15)
    np.testing.assert_allclose(right, np.clip(a - s - g, 0, None), atol=1e-15)
    assert np.all(cleft.in_slot(q, a))
    assert not np.any(cleft.in_slot(np.c_[np.full(3, 0.01), [a + g + 1e-6, -(a + g) - 1e-6, 0.02]], a))
    # the ends are open: the walls run on straight for one reach beyond each end
    beyond = np.array([[L + 0.5 * a, 0.2e-3], [-0.5 * a, -0.2e-3], [L + 1.01 * a, 0.0], [-1.01 * a, 0.0]])
    np.testing.assert_array_equal(cleft.in_slot(beyond, a), [True, True, False, False])
    f = cleft.frame(beyond)
    np.testing.assert_allclose(f.excess, [0.5 * a, 0.5 * a, 1.01 * a, 1.01 * a], rtol=1e-12)
    np.testing.assert_allclose(f.lateral, [0.2e-3, -0.2e-3, 0.0, 0.0], atol=1e-15)
    left, right = cleft.wall_penetrations(beyond[:2], a)
    np.testing.assert_allclose(left, [a + 0.2e-3 - g, a - 0.2e-3 - g], rtol=1e-12)
    assert not np.any(cleft.in_slot(q, 0.0))  # a tip above the surface reaches nothing
    assert np.all(cleft.stiffness(np.array([[0.01, 0.1]]), a) == 0.0)


def test_friction_profile_is_sampled_at_the_vertices_and_interpolated_along_the_curve():
    x = np.linspace(0.0, 0.02, 201)
    cleft = Cleft(np.c_[x, np.zeros_like(x)], WIDTH, WALL, friction=lambda px, py: 0.1 + 10.0 * px)
    q = np.c_[np.array([0.0013, 0.0101, 0.0199]), np.array([0.0004, -0.0003, 0.0])]
    np.testing.assert_allclose(cleft.friction_at(q), 0.1 + 10.0 * q[:, 0], rtol=1e-12)
    assert np.isnan(Cleft(np.c_[x, 0 * x], WIDTH, WALL).friction_at(q)).all()
    assert np.all(Cleft(np.c_[x, 0 * x], WIDTH, WALL, friction=0.2).friction == 0.2)
    packed = cleft.pack()
    for p in q:
        assert cleft_locate(packed, 0, p[0], p[1])[4] == pytest.approx(0.1 + 10.0 * p[0], rel=1e-12)
    assert cleft_locate(Cleft(np.c_[x, 0 * x], WIDTH, WALL).pack(), 0, 0.01, 0.0)[4] == -1.0


@HYP
@given(st.integers(0, 2**32 - 1))
def test_closest_distance_matches_brute_force_on_a_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    n = rng.integers(2, 40)
    pts = np.cumsum(rng.normal(0, 1e-3, (n, 2)), axis=0)
    cleft = Cleft(pts, 1e-3, WALL)
    dense = dense_samples(pts)
    spacing = np.max(np.linalg.norm(np.diff(dense, axis=0), axis=1))
    lo, hi = pts.min(0) - 3e-3, pts.max(0) + 3e-3
    q = rng.uniform(lo, hi, (100, 2))
    brute = np.min(np.linalg.norm(q[:, None] - dense[None], axis=-1), axis=1)
    c = cleft.closest(q)
    dist = np.abs(c.signed_distance)
    assert np.all(dist <= brute + 1e-15)
    assert np.all(brute - dist <= 0.5 * spacing + 1e-15)
    on_curve = np.min(np.linalg.norm(c.point[:, None] - dense[None], axis=-1), axis=1)
    assert np.all(on_curve <= 0.5 * spacing + 1e-15)
    np.testing.assert_allclose(cleft.point_at(c.arclength), c.point, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c.tangent, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(cleft.distance_to_curve(q), dist)


@HYP
@given(st.integers(0, 2**32 - 1))
def test_packed_closest_equals_python_across_many_chunks(seed):
    rng = np.random.default_rng(seed)
    n = rng.integers(2, 300)
    pts = np.cumsum(rng.normal(0, 1e-3, (n, 2)), axis=0)
    cleft = Cleft(pts, 1e-3, WALL)
    prefix = rng.normal(size=rng.integers(0, 5))
    packed = np.concatenate([prefix, cleft.pack()])
    lo, hi = pts.min(0) - 0.01, pts.max(0) + 0.01
    q = rng.uniform(lo, hi, (60, 2))
    ref = cleft.closest(q)
    got = np.array([cleft_closest(packed, prefix.size, a, b) for a, b in q])
    np.testing.assert_allclose(np.abs(got[:, 4]), np.abs(ref.signed_distance), rtol=1e-12, atol=1e-15)
    same = np.isclose(got[:, 5], ref.arclength, rtol=0, atol=1e-12)
    assert np.mean(same) > 0.95
    np.testing.assert_allclose(got[same, 0:2], ref.point[same], atol=1e-15)
    np.testing.assert_allclose(got[same, 2:4], ref.tangent[same], atol=1e-12)
    np.testing.assert_allclose(got[same, 4], ref.signed_distance[same], atol=1e-15)
    frame = cleft.frame(q)
    located = np.array([cleft_locate(packed, prefix.size, a, b) for a, b in q])
    np.testing.assert_allclose(located[same, 0:2], frame.tangent[same], atol=1e-12)
    np.testing.assert_allclose(located[same, 2], frame.lateral[same], atol=1e-15)
    np.testing.assert_allclose(located[same, 3], frame.excess[same], atol=1e-15)


def test_straight_cleft_distance_sign_and_arclength_in_closed_form():
    cleft = Cleft([[0.0, 0.0], [0.01, 0.0], [0.03, 0.0]], 1e-3, WALL)
    assert cleft.length == pytest.approx(0.03)
    q = np.array([[0.005, 0.002], [0.02, -0.004], [-0.003, 0.004], [0.035, 0.0]])
    c = cleft.closest(q)
    np.testing.assert_allclose(c.signed_distance, [0.002, -0.004, 0.005, 0.005])
    np.testing.assert_allclose(c.arclength, [0.005, 0.02, 0.0, 0.03])
    np.testing.assert_allclose(c.point, [[0.005, 0], [0.02, 0], [0, 0], [0.03, 0]], atol=1e-15)
    np.testing.assert_allclose(c.tangent, np.broadcast_to([1.0, 0.0], (4, 2)))


def test_circle_distance_and_tangent_in_closed_form():
    radius = 0.01
    theta = np.linspace(0, 1.5 * np.pi, 2001)
    cleft = Cleft(radius * np.c_[np.cos(theta), np.sin(theta)], 1e-3, WALL)
    rng = np.random.default_rng(3)
    phi = rng.uniform(0.1, 1.4 * np.pi, 100)
    r = rng.uniform(0.5, 1.5, 100) * radius
    q = r[:, None] * np.c_[np.cos(phi), np.sin(phi)]
    c = cleft.closest(q)
    chord_sag = radius * (1 - np.cos(0.5 * (theta[1] - theta[0])))
    np.testing.assert_allclose(c.signed_distance, radius - r, atol=chord_sag + 1e-12)
    np.testing.assert_allclose(c.arclength, radius * phi, atol=radius * (theta[1] - theta[0]))
    tangent = np.c_[-np.sin(phi), np.cos(phi)]
    assert np.max(angle_deg(c.tangent, tangent)) < 0.05


def test_sine_polyline_length_matches_the_arclength_integral():
    cleft = sine_cleft(2001)
    k = 2 * np.pi / WAVELENGTH
    exact, _ = quad(lambda x: np.sqrt(1 + (AMPLITUDE * k * np.cos(k * x)) ** 2), 0, LENGTH, limit=200)
    assert cleft.length == pytest.approx(exact, rel=1e-6)
    assert cleft.length < exact


def test_spline_passes_through_its_points_and_is_smooth():
    ctrl = np.array([[0, 0], [4, 2.2], [8, 3.4], [12, 3.0], [16, 1.2], [20, -1.2]]) * 1e-3
    cleft = Cleft(ctrl, 1e-3, WALL, spline=True, samples=501)
    assert len(cleft.points) == 501
    assert np.max(cleft.distance_to_curve(ctrl)) < 1e-6
    turn = angle_deg(cleft.tangents[1:], cleft.tangents[:-1])
    assert np.max(turn) < 1.0
    straight = Cleft([[0, 0], [0.01, 0.01]], 1e-3, WALL, spline=True)
    assert straight.length == pytest.approx(np.sqrt(2) * 0.01)


def test_distance_to_curve_accepts_a_3d_path():
    cleft = Cleft([[0.0, 0.0], [0.01, 0.0]], 1e-3, WALL)
    path = np.array([[0.002, 0.001, -0.003], [0.004, -0.002, 0.0]])
    np.testing.assert_allclose(cleft.distance_to_curve(path), [0.001, 0.002])


@pytest.mark.parametrize("kwargs, message", [
    (dict(points=[[0.0, 0.0]]), r"^points: a cleft needs at least 2 points, got 1"),
    (dict(points=np.zeros((0, 2))), r"^points: a cleft needs at least 2 points, got 0"),
    (dict(points=[[0, 0, 0], [1, 1, 1]]), r"^points: expected shape \(n, 2\)"),
    (dict(points=[[0, 0], [np.nan, 1]]), r"^points: contains NaN or inf"),
    (dict(points=[[0, 0], [1, 1], [1, 1]]), r"^points: consecutive points 1 and 2 coincide"),
    (dict(width=-1e-3), r"^width \(m\) must be a non-negative finite number, got "),
    (dict(width=np.nan), r"^width \(m\) must be a non-negative finite number, got "),
    (dict(wall_stiffness=-1.0), r"^wall_stiffness \(N/m\) must be a positive finite number, got "),
    (dict(wall_stiffness=0.0), r"^wall_stiffness \(N/m\) must be a positive finite number, got "),
    (dict(friction=1.5), r"^friction: expected coefficients in \[0, 1\]"),
    (dict(friction=lambda x, y: -0.1 + 0 * x), r"^friction: expected coefficients in \[0, 1\]"),
    (dict(friction="sticky"), r"^friction: expected None, a number"),
])
def test_bad_inputs_are_named(kwargs, message):
    args = dict(points=[[0.0, 0.0], [0.01, 0.0]], width=1e-3, wall_stiffness=WALL) | kwargs
    with pytest.raises(ValueError, match=message):
        Cleft(**args)


def test_a_closed_cut_has_zero_width_and_the_old_tensor_arguments_are_deprecated():
    assert Cleft([[0.0, 0.0], [0.01, 0.0]], 0.0, WALL).half_gap == 0.0
    with pytest.warns(DeprecationWarning, match="along_stiffness"):
        Cleft([[0.0, 0.0], [0.01, 0.0]], 1e-3, WALL, along_stiffness=15.0)
