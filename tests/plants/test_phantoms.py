"""The phantoms' stated properties, measured independently of their construction."""

import numpy as np
import pytest

from palpate.plants.phantoms import (
    foam_cleft,
    hertz_contact_stiffness,
    kidney_fissure,
    kidney_lobe,
    shore_a_to_youngs_modulus,
    stiffness_phantom,
)

MM = 1e-3


def angles_deg(normals, direction):
    d = np.asarray(direction) / np.linalg.norm(direction)
    return np.degrees(np.arccos(np.clip(normals @ d, -1, 1)))


@pytest.fixture(scope="module")
def lobe():
    return kidney_lobe()


@pytest.fixture(scope="module")
def two_materials():
    return stiffness_phantom()


@pytest.fixture(scope="module")
def foam():
    return foam_cleft()


@pytest.fixture(scope="module")
def fissure():
    return kidney_fissure()


# ---------------------------------------------------------------- kidney lobe

def test_lobe_patch_is_20_by_20_mm_and_covered_by_the_grid(lobe):
    xmin, xmax, ymin, ymax = lobe.bounds
    assert (xmax - xmin, ymax - ymin) == pytest.approx((20 * MM, 20 * MM))
    gx0, gx1, gy0, gy1 = lobe.surface.bounds
    assert gx0 < xmin and gx1 > xmax and gy0 < ymin and gy1 > ymax


def test_lobe_normal_statistics_measured_on_the_height_map(lobe):
    xmin, xmax, ymin, ymax = lobe.bounds
    rng = np.random.default_rng(0)
    px, py = rng.uniform(xmin, xmax, 40000), rng.uniform(ymin, ymax, 40000)
    normals = lobe.surface.normal(px, py)
    mean = normals.mean(axis=0)
    deviation = angles_deg(normals, mean)
    assert 36 <= deviation.max() <= 44
    assert deviation.max() == pytest.approx(lobe.normal_deviation_max_deg, abs=1.0)
    assert deviation.mean() == pytest.approx(lobe.normal_deviation_mean_deg, abs=0.5)
    error = angles_deg(normals, lobe.a_priori_normal)
    assert error.mean() == pytest.approx(19, abs=1.0)
    assert error.std() == pytest.approx(8, abs=1.0)
    assert error.max() == pytest.approx(38, abs=1.5)
    assert angles_deg(lobe.mean_normal, mean) < 0.5


def test_lobe_reported_statistics_match_the_paper(lobe):
    assert lobe.normal_deviation_max_deg == pytest.approx(40, abs=2)
    assert lobe.a_priori_error_mean_deg == pytest.approx(19, abs=0.5)
    assert lobe.a_priori_error_std_deg == pytest.approx(8, abs=0.5)
    assert lobe.a_priori_error_max_deg == pytest.approx(38, abs=0.5)
    np.testing.assert_allclose(np.linalg.norm(lobe.a_priori_normal), 1.0)


def test_lobe_grid_follows_the_exact_smooth_surface(lobe):
    xmin, xmax, ymin, ymax = lobe.bounds
    rng = np.random.default_rng(1)
    px, py = rng.uniform(xmin, xmax, 5000), rng.uniform(ymin, ymax, 5000)
    assert np.max(np.abs(lobe.surface.height(px, py) - lobe.true_height(px, py))) < 0.01 * MM
    cos = np.einsum("ij,ij->i", lobe.surface.normal(px, py), lobe.true_normal(px, py))
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0
    h = 1e-7
    tx = np.c_[np.full(5000, 2 * h), np.zeros(5000), lobe.true_height(px + h, py) - lobe.true_height(px - h, py)]
    n = lobe.true_normal(px, py)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, tx) / (2 * h), 0.0, atol=1e-6)


def test_lobe_is_a_dome_with_realistic_stiffness(lobe):
    xmin, xmax, ymin, ymax = lobe.bounds
    g = np.linspace(xmin, xmax, 101)
    z = lobe.surface.height(*np.meshgrid(g, g))
    assert 2 * MM < z.max() - z.min() < 15 * MM
    j, i = np.unravel_index(np.argmax(z), z.shape)
    assert 0 < i < 100 and 0 < j < 100
    assert 10 <= lobe.stiffness.along(0.0, 0.0) <= 50


# ---------------------------------------------------------------- stiffness phantom

def test_shore_hardness_conversion_and_hertz_stiffness_are_physical():
    assert 0.8e6 < shore_a_to_youngs_modulus(27) < 1.2e6
    assert 1.5e6 < shore_a_to_youngs_modulus(41) < 2.2e6
    # the two published relations at a Shore A value of each by hand, and their geometric mean
    gent_41 = 1e6 * 0.0981 * (56 + 7.62336 * 41) / (0.137505 * (254 - 2.54 * 41))
    ruess_41 = 1e6 * 10 ** (0.0235 * 41 - 0.6403)
    assert shore_a_to_youngs_modulus(41, "gent") == pytest.approx(gent_41, rel=1e-12)
    assert shore_a_to_youngs_modulus(41, "ruess") == pytest.approx(ruess_41, rel=1e-12)
    assert 2.10e6 < ruess_41 < 2.11e6
    assert shore_a_to_youngs_modulus(41, "mean") == pytest.approx(np.sqrt(gent_41 * ruess_41), rel=1e-12)
    with pytest.raises(ValueError, match="relation"):
        shore_a_to_youngs_modulus(41, "shore")
    e, radius, delta = 1.5e6, 3.25 * MM, 0.2 * MM

    def force(d):
        return 4 / 3 * e / (1 - 0.25) * np.sqrt(radius) * d ** 1.5

    fd = (force(delta + 1e-9) - force(delta - 1e-9)) / 2e-9
    assert hertz_contact_stiffness(e, delta) == pytest.approx(fd, rel=1e-6)


def test_phantom_area_magnitudes_and_ratio(two_materials):
    p = two_materials
    xmin, xmax, ymin, ymax = p.bounds
    assert (xmax - xmin, ymax - ymin) == pytest.approx((16 * MM, 16 * MM))
    assert 1.75 <= p.stiffness_ratio <= 2.0  # DESIGN.md: Shore A 41 / A 27 silicone, ratio about 1.75-2
    assert 1e3 <= p.soft_stiffness < p.hard_stiffness <= 5e3  # 1-5 N/mm at the 6.5 mm probe
    assert (p.hard_shore_a, p.soft_shore_a) == (41, 27)


def test_phantom_map_takes_each_material_value_away_from_the_boundary(two_materials):
    p = two_materials
    xmin, xmax, ymin, ymax = p.bounds
    rng = np.random.default_rng(2)
    px, py = rng.uniform(xmin, xmax, 20000), rng.uniform(ymin, ymax, 20000)
    clearance = np.abs(py - p.boundary_y(px)) > 0.5 * MM
    k = p.stiffness.along(px, py)
    hard = p.is_hard(px, py)
    np.testing.assert_allclose(k[clearance & hard], p.hard_stiffness)
    np.testing.assert_allclose(k[clearance & ~hard], p.soft_stiffness)
    assert np.all((k >= p.soft_stiffness - 1e-9) & (k <= p.hard_stiffness + 1e-9))


def test_hard_region_area_and_curved_boundary(two_materials):
    p = two_materials
    xmin, xmax, ymin, ymax = p.bounds
    assert p.hard_area == pytest.approx(0.5 * 16 * MM * 16 * MM)
    n = 2000
    g = xmin + (np.arange(n) + 0.5) * (xmax - xmin) / n
    gx, gy = np.meshgrid(g, g)
    counted = np.count_nonzero(p.is_hard(gx, gy)) * ((xmax - xmin) / n) ** 2
    assert counted == pytest.approx(p.hard_area, rel=2e-3)
    node_x, node_y = np.meshgrid(p.stiffness.x, p.stiffness.y)
    on_nodes = np.where(p.is_hard(node_x, node_y), p.hard_stiffness, p.soft_stiffness)
    np.testing.assert_allclose(p.stiffness.k, on_nodes)
    boundary = p.boundary_y(np.linspace(xmin, xmax, 200))
    assert boundary.max() - boundary.min() > 4 * MM
    assert ymin < boundary.min() and boundary.max() < ymax


def test_tensor_phantom_has_mindlin_tangential_stiffness(two_materials):
    t = stiffness_phantom(tensor=True)
    k = t.stiffness.tensor(2 * MM, 2 * MM)
    assert t.is_hard(2 * MM, 2 * MM)
    np.testing.assert_allclose(k, np.diag([2 / 3, 2 / 3, 1.0]) * two_materials.hard_stiffness, rtol=1e-12)


# ---------------------------------------------------------------- foam cleft

def test_foam_cleft_follows_the_exact_sine(foam):
    x = np.linspace(0, foam.length, 2000)
    exact = np.c_[x, foam.centerline_y(x)]
    assert np.max(foam.cleft.distance_to_curve(exact)) < 1e-6
    samples = foam.cleft.point_at(np.linspace(0, foam.cleft.length, 500))
    assert np.max(np.abs(samples[:, 1] - foam.centerline_y(samples[:, 0]))) < 1e-6
    np.testing.assert_allclose(foam.cleft.points[0], foam.start)


def test_foam_cleft_least_stiff_direction_is_the_sine_tangent(foam):
    x = np.linspace(0.02, 0.98, 60) * foam.length
    probes = np.c_[x, foam.centerline_y(x)]
    reach = foam.cleft.reach(1.5 * MM, 3.25 * MM)  # the probe 1.5 mm deep
    _, s, vt = np.linalg.svd(foam.cleft.stiffness(probes, reach)[:, :2, :2])
    cos = np.abs(np.einsum("ij,ij->i", vt[:, -1, :], foam.centerline_tangent(x)))
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 2.0
    np.testing.assert_allclose(s[:, 0], 2 * foam.equilibrium_stiffness, rtol=1e-9)  # both walls across
    np.testing.assert_allclose(s[:, -1] / s[:, 0], 2 / 3, rtol=1e-9)  # their shear along, while they stick


def test_foam_relaxation_reproduces_the_paper_step(foam):
    step = 1 * MM
    assert foam.instantaneous_stiffness * step == pytest.approx(0.22)
    assert foam.equilibrium_stiffness * step == pytest.approx(0.15)
    assert foam.relaxation_time == 0.5
    assert foam.stiffness.along(0.01, 0.0) == pytest.approx(foam.equilibrium_stiffness)
    assert foam.cleft.wall_stiffness == pytest.approx(foam.equilibrium_stiffness)


def test_foam_block_is_flat_and_covers_the_cleft(foam):
    assert np.all(foam.surface.z == 0)
    gx0, gx1, gy0, gy1 = foam.surface.bounds
    pts = foam.cleft.points
    assert gx0 < pts[:, 0].min() and pts[:, 0].max() < gx1
    assert gy0 < pts[:, 1].min() and pts[:, 1].max() < gy1


def test_foam_cleft_parameters_are_honoured_and_validated():
    f = foam_cleft(amplitude=2 * MM, wavelength=20 * MM, length=30 * MM)
    assert f.cleft.points[:, 1].max() == pytest.approx(2 * MM, rel=1e-4)
    assert f.cleft.points[-1, 0] == pytest.approx(30 * MM)
    with pytest.raises(ValueError, match=r"^amplitude \(m\) must be a positive finite number, got 0.0"):
        foam_cleft(amplitude=0.0)
    with pytest.raises(ValueError, match=r"^wavelength \(m\) must be a positive finite number, got -1.0"):
        foam_cleft(wavelength=-1.0)


# ---------------------------------------------------------------- kidney fissure

def test_fissure_is_a_curved_cleft_of_kidney_scale(fissure):
    c = fissure.cleft
    assert 25 * MM < c.length < 40 * MM
    heading = np.degrees(np.arctan2(c.tangents[:, 1], c.tangents[:, 0]))
    assert heading.max() - heading.min() > 40
    assert np.sign(np.diff(heading)).tolist().count(1) > 0 and np.sign(np.diff(heading)).tolist().count(-1) > 0
    assert 10 <= c.wall_stiffness <= 50


def test_fissure_walls_are_wet_except_for_a_sticky_stretch_at_x_8_to_10_mm(fissure):
    c = fissure.cleft
    mu = c.friction_at(c.points)
    sticky = fissure.is_sticky(c.points[:, 0])
    assert sticky.any() and (~sticky).any()
    assert np.all(mu[sticky] == fissure.sticky_friction) and np.all(mu[~sticky] == fissure.wall_friction)
    assert 0.02 <= fissure.wall_friction < fissure.sticky_friction <= 0.3  # instrument-tissue range
    span = c.points[sticky, 0]
    assert span.min() >= 8 * MM and span.max() <= 10 * MM and span.max() - span.min() > 1.8 * MM


def test_fissure_lies_in_a_groove_of_the_surface(fissure):
    c = fissure.cleft
    s = np.linspace(0.1, 0.9, 40) * c.length
    on = c.point_at(s)
    t = c.tangent_at(s)
    normal = np.c_[-t[:, 1], t[:, 0]]
    z_on = fissure.surface.height(on[:, 0], on[:, 1])
    for side in (-1, 1):
        off = on + side * 3 * MM * normal
        assert np.all(fissure.surface.height(off[:, 0], off[:, 1]) > z_on + 0.5 * fissure.groove_depth)


def test_fissure_surface_grid_covers_the_cleft_and_stiffness_is_soft_tissue(fissure):
    gx0, gx1, gy0, gy1 = fissure.surface.bounds
    pts = fissure.cleft.points
    assert gx0 < pts[:, 0].min() and pts[:, 0].max() < gx1
    assert gy0 < pts[:, 1].min() and pts[:, 1].max() < gy1
    assert 10 <= fissure.stiffness.along(*fissure.start) <= 50
