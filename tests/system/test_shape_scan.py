"""Whole shape-scanning experiments (paper Sec. 5.1) at reduced size: a flat plane recovered within the
deflection F_d / k, the raster's uphill/downhill line bias on a tilted plane against statics, and the
kidney-lobe experiment with both patterns."""

import math

import numpy as np
import pytest

from palpate.diagrams.exploration import shape_scan
from palpate.plants import HeightMap
from palpate.plants.phantoms import kidney_lobe

F_D = 0.075
RESOLUTION = 0.01  # N: the chain's filtered noise std (the paper's resolution), shape_scan's default


def plane(slope_x=0.0):
    axis = np.linspace(-0.02, 0.02, 41)
    gx, _ = np.meshgrid(axis, axis)
    return HeightMap(axis, axis, slope_x * gx)


@pytest.mark.parametrize("pattern", ["raster", "cycloid"])
def test_flat_frictionless_surface_is_recovered_within_the_deflection(pattern):
    k = 100.0
    r = shape_scan(plane(), (-5e-3, 5e-3, -3e-3, 3e-3), pattern, friction=0.0, stiffness=k, seed=2,
                   compensate=False)
    assert r.stopped_by == "path" and r.retractions == 0 and not r.off_map
    x, y, Z = r.grid
    assert Z.shape == (y.size, x.size) == r.truth.shape
    # the probe rests F_d / k below the surface; the force settles within the resolution, so the
    # estimate is within RESOLUTION / k of that plane (and its mean far closer)
    deflection = F_D / k
    np.testing.assert_allclose(Z, -deflection, atol=RESOLUTION / k)
    assert r.errors["mean"] == pytest.approx(-deflection, abs=0.2 * RESOLUTION / k)
    assert r.errors["max"] < deflection + RESOLUTION / k
    if pattern == "cycloid":
        assert r.settings["filter_points"] and 0.5 < r.kept.mean() < 1.0
    else:
        assert r.kept.all()


def test_a_scan_whose_probe_drifts_past_the_grid_says_so():
    """The cycloid's loops reach b = 2 mm beyond its lines: on a grid that just covers the area the probe leaves
    the grid (issue 24, item 3); the compiled map keeps its edge values there and the result says so."""
    x, y = np.linspace(-5e-3, 5e-3, 21), np.linspace(-3e-3, 3e-3, 13)
    r = shape_scan(HeightMap(x, y, np.zeros((y.size, x.size))), (-5e-3, 5e-3, -3e-3, 3e-3), "cycloid", friction=0.0,
                   seed=2, compensate=False)
    assert r.off_map


def test_raster_lines_are_biased_in_opposite_directions_uphill_and_downhill():
    """Statics on a plane of slope theta under a vertical a-priori normal (Fig. 2): the controller holds
    f_z = F_d, so f_n = F_d / (cos - mu sin) sliding uphill and F_d / (cos + mu sin) downhill, and the
    probe sits f_n / (k cos) below the surface (vertically)."""
    theta, mu, k = math.radians(20.0), 0.3, 40.0
    r = shape_scan(plane(math.tan(theta)), (-5e-3, 5e-3, -3e-3, 3e-3), "raster", normal=(0, 0, 1), friction=mu,
                   stiffness=k, seed=4, compensate=False)
    c, s = math.cos(theta), math.sin(theta)
    uphill, downhill, frictionless = (-F_D / (k * c * (c - mu * s)), -F_D / (k * c * (c + mu * s)),
                                      -F_D / (k * c * c))
    residual, line, x = r.residuals(), r.samples["line"], r.contact[:, 0]
    biases = []
    for j in range(4):
        middle = (line == j) & (np.abs(x) < 3e-3)
        assert middle.sum() > 1000
        biases.append(residual[middle].mean())
    # even lines run +x (uphill), odd lines -x (downhill); 0.1 mm is 4 mN of force error at 40 N/m
    for j, bias in enumerate(biases):
        expected = uphill if j % 2 == 0 else downhill
        assert bias == pytest.approx(expected, abs=1e-4)
        assert (bias < frictionless) if j % 2 == 0 else (bias > frictionless)


@pytest.fixture(scope="module")
def lobe():
    return kidney_lobe()


@pytest.fixture(scope="module")
def kidney_scans(lobe):
    area = (-5e-3, 5e-3, -5e-3, 5e-3)
    return {pattern: shape_scan(lobe.surface, area, pattern, normal=lobe.a_priori_normal, friction=0.2, seed=1,
                                stiffness=lobe.stiffness, truth=lobe.true_height, compensate=False)
            for pattern in ("raster", "cycloid")}


def test_kidney_lobe_experiment_at_reduced_size(lobe, kidney_scans):
    area = (-5e-3, 5e-3, -5e-3, 5e-3)
    gx, gy = np.meshgrid(np.linspace(-5e-3, 5e-3, 41), np.linspace(-5e-3, 5e-3, 41))
    n = lobe.true_normal(gx, gy)
    cos_err = n @ lobe.a_priori_normal
    theta = np.arccos(cos_err.min())
    mu, k = 0.2, 40.0
    # quasi-static bound on a point's vertical offset: f_n <= F_d / (cos - mu sin) at the worst
    # a-priori error, offset f_n / (k n_z); the fit adds its smoothing and the force settling
    bound = F_D / (k * n[..., 2].min() * (math.cos(theta) - mu * math.sin(theta)))
    lower = F_D / k
    for pattern, r in kidney_scans.items():
        assert r.stopped_by == "path" and r.retractions == 0
        assert set(r.errors) >= {"max", "rms", "mean", "cross_sections"}
        assert sorted(r.errors["cross_sections"]) == [-5e-3, 0.0, 5e-3]
        for xs, z_fit, z_true in r.errors["cross_sections"].values():
            assert xs.shape == z_fit.shape == z_true.shape
        inside = ((r.points[:, 0] >= area[0]) & (r.points[:, 0] <= area[1])
                  & (r.points[:, 1] >= area[2]) & (r.points[:, 1] <= area[3]))
        assert inside.sum() > 5000
        assert -bound - 2e-4 < r.errors["mean"] < -lower
        assert r.errors["max"] < bound + 3e-4
        assert r.errors["max"] < 2.5e-3  # the paper's figure, on this flatter centre patch
    cycloid = kidney_scans["cycloid"]
    assert np.all(cycloid.samples["motion_force"][cycloid.kept] <= 0.02)
    assert 0.05 < cycloid.kept.mean() < 0.9


@pytest.mark.parametrize("kwargs, field", [
    (dict(pattern="spiral"), "pattern"), (dict(area=(0.0, 1.0, 0.0, 1.0)), "area"),
    (dict(area=(1e-3, 0.0, 0.0, 1e-3)), "area"), (dict(force=-0.1), "force"), (dict(spacing=0.0), "spacing"),
    (dict(speed=np.nan), "speed"), (dict(friction=1.5), "friction"), (dict(normal=(0, 0, 0)), "normal"),
    (dict(surface="flat"), "surface"), (dict(grid_step=-1.0), "grid_step"), (dict(noise=-0.01), "noise"),
])
def test_bad_inputs_raise_naming_the_field(kwargs, field):
    args = dict(surface=plane(), area=(-5e-3, 5e-3, -3e-3, 3e-3))
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{field}"):
        shape_scan(**args)
