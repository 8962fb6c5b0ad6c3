"""Active palpation (Gaussian-process level-set search) and the phantoms and classifiers it is scored with.

References are independent of the code under test: closed-form boundaries (a circle,
a half-plane), the normal distribution through math.erfc, brute-force nearest
neighbours, and the phantoms' exact geometry. Fields are plain functions (no
physics) except one small palpated run.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from palpate.diagrams.exploration.active import (
    active_search,
    design_nodes,
    implicit_targets,
    misclassification_probability,
    straddle,
    u_function,
)
from palpate.diagrams.exploration.planner_study import active_study, active_study_table, travel_length
from palpate.diagrams.exploration.kernel import kernel_search
from palpate.diagrams.exploration.stiffness_map import phantom_field, phantom_tissue, segment, volume_contrast
from palpate.plants.phantoms import inclusion_phantom, stiffness_phantom

MM = 1e-3
SOFT, HARD = 4.0e9, 3.0e10  # V of the two materials, (N/m)^3
AREA = (0.0, 12 * MM, 0.0, 12 * MM)
CENTRE, RADIUS = (6.3 * MM, 5.8 * MM), 3.4 * MM


def disc_field(x, y):
    return HARD if math.hypot(x - CENTRE[0], y - CENTRE[1]) < RADIUS else SOFT


def half_plane_field(x, y):
    return HARD if x < 5.5 * MM else SOFT


def grid_of(area, step):
    x0, x1, y0, y1 = area
    gx = np.arange(x0, x1 + 0.5 * step, step)
    gy = np.arange(y0, y1 + 0.5 * step, step)
    return np.meshgrid(gx, gy)


@pytest.fixture(scope="module")
def disc_run():
    return active_search(disc_field, AREA, 1 * MM, expected_error=None)  # the per-node rule alone


def test_the_planner_finds_a_circular_boundary_to_within_one_grid_spacing(disc_run):
    res = disc_run
    assert res.extras["stop_reason"] == "confident"
    assert res.n_nodes < res.n_full // 2
    # every point of a fine grid the classifier gets wrong lies within one spacing of the circle
    qx, qy = grid_of(AREA, 0.1 * MM)
    r = np.hypot(qx - CENTRE[0], qy - CENTRE[1])
    wrong = res.is_stiff(qx, qy) != (r < RADIUS)
    assert wrong.mean() < 0.02
    assert np.all(np.abs(r[wrong] - RADIUS) <= 1 * MM)
    # and every node of the candidate grid is right
    gx, gy = grid_of(AREA, 1 * MM)
    assert np.array_equal(res.is_stiff(gx, gy), np.hypot(gx - CENTRE[0], gy - CENTRE[1]) < RADIUS)


def test_the_design_then_active_picks_on_the_grid_each_node_once(disc_run):
    res = disc_run
    nodes, step = design_nodes(12, 12, 1 * MM)
    assert step == pytest.approx(2 * MM)  # 12 intervals: 2^floor(log2(12 / 4)) = 2
    assert [tuple(v) for v in res.lattice[: len(nodes)]] == nodes
    assert nodes[:7] == [(i, 0) for i in range(0, 13, 2)] and nodes[7] == (12, 2)  # serpentine
    assert res.levels.tolist() == [0] * len(nodes) + [1] * (res.n_nodes - len(nodes))
    assert len({tuple(v) for v in res.lattice}) == res.n_nodes
    np.testing.assert_allclose(res.positions, res.lattice * 1 * MM)
    # the active picks concentrate at the boundary: nearer to it than the design's nodes
    d = np.abs(np.hypot(res.positions[:, 0] - CENTRE[0], res.positions[:, 1] - CENTRE[1]) - RADIUS)
    assert np.median(d[res.levels == 1]) < 0.5 * np.median(d[res.levels == 0])


def test_design_rule_from_the_area_and_step_min_only():
    nodes, step = design_nodes(16, 16, 1 * MM)
    assert step == pytest.approx(4 * MM) and len(nodes) == 25
    nodes, step = design_nodes(10, 3, 1 * MM)  # shorter side < 4 intervals: every node
    assert step == pytest.approx(1 * MM) and len(nodes) == 11 * 4
    nodes, _ = design_nodes(10, 4, 1 * MM, design_step=4 * MM)  # the last index joins the axis
    assert sorted({i for i, _ in nodes}) == [0, 4, 8, 10]


@settings(max_examples=60, deadline=None)
@given(level=st.floats(-5, 5), sigma=st.floats(0.01, 3.0), near=st.floats(0.0, 2.0), extra=st.floats(0.01, 3.0),
       side=st.sampled_from([-1.0, 1.0]), side2=st.sampled_from([-1.0, 1.0]))
def test_acquisitions_are_highest_at_the_level_and_fall_away_from_it(level, sigma, near, extra, side, side2):
    mu = np.array([level + side * near, level + side2 * (near + extra)])
    s = np.array([sigma, sigma])
    a = straddle(mu, s, level)
    assert a[0] > a[1]
    assert straddle(np.array([level]), np.array([sigma]), level)[0] == pytest.approx(1.96 * sigma)
    u = u_function(mu, s, level)
    assert -u[0] > -u[1]
    p = misclassification_probability(mu, s, level)
    assert p[0] > p[1] or p[0] == p[1] == 0.0  # both underflow when the nearer gap exceeds ~38 sigma
    # closed form: Phi(-g / sigma) = erfc(g / (sigma sqrt 2)) / 2
    expected = [0.5 * math.erfc(abs(m - level) / (sigma * math.sqrt(2))) for m in mu]
    np.testing.assert_allclose(p, expected, rtol=1e-9, atol=1e-300)
    assert misclassification_probability(np.array([level]), np.array([sigma]), level)[0] == pytest.approx(0.5)


def test_acquisition_of_a_fitted_gp_peaks_where_its_mean_crosses_the_level(disc_run):
    gp = disc_run.extras["gp"]
    qx, qy = grid_of(AREA, 0.25 * MM)
    q = np.column_stack([qx.ravel(), qy.ravel()]) / MM
    mu, sd = gp.predict(q, return_std=True)
    a = straddle(mu, sd, disc_run.extras["level"])
    dist = np.abs(np.hypot(qx.ravel() - CENTRE[0], qy.ravel() - CENTRE[1]) - RADIUS)
    assert dist[np.argmax(a)] < 1 * MM
    assert dist[np.argmin(a)] > 2 * MM


def test_the_per_node_rule_stops_before_the_cap_on_an_easy_field():
    res = active_search(half_plane_field, AREA, 1 * MM, max_palpations=120, expected_error=None)
    assert res.extras["stop_reason"] == "confident"
    assert res.n_nodes < 120
    tol = res.extras["tolerance"]
    assert tol == pytest.approx(0.5 * math.erfc(1.96 / math.sqrt(2)))
    max_p = res.extras["max_p"]
    assert max_p[-1] <= tol and all(p > tol for p in max_p[:-1])  # every pick was needed, the last check passed
    assert len(max_p) == res.n_nodes - int(np.sum(res.levels == 0)) + 1
    gx, gy = grid_of(AREA, 1 * MM)
    assert np.array_equal(res.is_stiff(gx, gy), gx < 5.5 * MM)


def expected_misclassified(res):
    """The grid's expected misclassified fraction, recomputed from the final GP: p = Phi(-|mu - level| /
    sigma) through erfc at unobserved nodes, 0/1 disagreement with the node's own criterion at palpated ones."""
    gp, level = res.extras["gp"], res.extras["level"]
    ny, nx = res.grid_shape
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny))
    X = np.column_stack([gi.ravel(), gj.ravel()]).astype(float)
    mu, sd = gp.predict(X, return_std=True)
    sigma = np.sqrt(np.maximum(sd ** 2 - gp.kernel_.k2.noise_level, 0.0))
    p = np.array([0.5 * math.erfc(abs(m - level) / (s * math.sqrt(2))) for m, s in zip(mu, sigma, strict=True)])
    flat = res.lattice[:, 1] * nx + res.lattice[:, 0]
    stiff = res.criterion > res.extras["threshold_criterion"]
    observed = np.zeros(mu.size, dtype=bool)
    observed[flat] = True
    return (p[~observed].sum() + np.sum((mu[flat] > level) != stiff)) / mu.size


def test_the_expected_error_rule_stops_first_and_only_below_its_threshold():
    res = active_search(half_plane_field, AREA, 1 * MM, max_palpations=120)
    assert res.extras["stop_reason"] == "expected_error" and res.n_nodes < 120
    e = res.extras["expected_misclassified"]
    assert res.extras["expected_error"] == 0.01
    assert expected_misclassified(res) == pytest.approx(e[-1], rel=1e-6, abs=1e-12)
    assert e[-1] <= 0.01 and all(v > 0.01 for v in e[:-1])
    assert max(res.extras["max_p"][-1], 0.0) > res.extras["tolerance"]  # the per-node rule would palpate on
    gx, gy = grid_of(AREA, 1 * MM)
    assert np.mean(res.is_stiff(gx, gy) != (gx < 5.5 * MM)) <= 0.02


def test_the_cap_stops_the_search():
    res = active_search(disc_field, AREA, 1 * MM, max_palpations=55)  # the design has 49 nodes
    assert res.extras["stop_reason"] == "max_palpations"
    assert res.n_nodes == 55


def test_one_material_stops_after_the_design_and_nothing_is_stiff():
    res = active_search(lambda x, y: SOFT * (1.0 + 0.01 * math.sin(1e3 * x + 2e3 * y)), AREA, 1 * MM)
    assert res.extras["stop_reason"] == "one_material"
    assert np.all(res.levels == 0)
    gx, gy = grid_of(AREA, 1 * MM)
    assert not res.is_stiff(gx, gy).any()


def test_a_larger_travel_cost_shortens_the_robots_path():
    # What the method guarantees: a cost on travel does not lengthen the path, and shortens it on average.
    # Measured over these 10 cases on an AMD EPYC: ratios 0.80-0.90, mean 0.85 (the disc at seed 0 gives
    # 0.904 there and below 0.8 on another CPU: the GP's fit differs in the last bits between CPUs).
    ratios = []
    for field in (disc_field, half_plane_field):
        for seed in range(5):
            free, costly = (travel_length(active_search(field, AREA, 1 * MM, travel_cost=c, seed=seed))
                            for c in (0.0, 0.5))
            ratios.append(costly / free)
    assert max(ratios) < 1.0, ratios
    assert np.mean(ratios) < 0.95, ratios


def test_the_criterion_model_and_the_straddle_run_on_the_same_field():
    res = active_search(half_plane_field, AREA, 1 * MM, model="criterion", acquisition="straddle",
                        max_palpations=60)
    assert res.extras["model"] == "criterion" and res.n_nodes <= 60
    gx, gy = grid_of(AREA, 1 * MM)
    assert np.mean(res.is_stiff(gx, gy) != (gx < 5.5 * MM)) < 0.05


def test_implicit_targets_are_half_the_distance_to_the_other_group():
    pos = np.array([[0.0, 0.0], [2.0, 0.0], [5.0, 0.0], [0.0, 3.0]])
    stiff = np.array([True, False, False, True])
    np.testing.assert_allclose(implicit_targets(pos, stiff), [1.0, -1.0, -2.5, math.hypot(2, 3) / 2])
    with pytest.raises(ValueError, match="stiff"):
        implicit_targets(pos, np.ones(4, dtype=bool))


@pytest.mark.parametrize("kwargs, name", [
    ({"step_min": -1.0}, "step_min"),
    ({"area": (0.0, 12 * MM, 0.0)}, "area"),
    ({"area": (0.0, 12.5 * MM, 0.0, 12 * MM)}, "area"),
    ({"travel_cost": -0.1}, "travel_cost"),
    ({"tolerance": 1.5}, "tolerance"),
    ({"expected_error": 0.0}, "expected_error"),
    ({"beta": 0}, "beta"),
    ({"model": "gaussian"}, "model"),
    ({"acquisition": "ei"}, "acquisition"),
    ({"design_step": 1.5 * MM}, "design_step"),
    ({"max_palpations": 3}, "max_palpations"),
    ({"nu": 3.0}, "nu"),
    ({"separation": 0.0}, "separation"),
    ({"seed": 1.5}, "seed"),
    ({"log_criterion": "yes"}, "log_criterion"),
    ({"criterion": "K_nn"}, "criterion"),
    ({"field": 42}, "field"),
    ({"surface": object()}, "surface"),
    ({"palpate": print}, "palpate"),
])
def test_bad_arguments_raise_naming_the_field(kwargs, name):
    args = {"field": disc_field, "area": AREA, "step_min": 1 * MM, **kwargs}
    field, area, step_min = args.pop("field"), args.pop("area"), args.pop("step_min")
    with pytest.raises(ValueError, match=name):
        active_search(field, area, step_min, **args)


def test_kernel_search_is_stiff_is_the_nearest_node_against_the_split():
    res = kernel_search(disc_field, AREA, 1 * MM, 4 * MM, eps=0.5 * (HARD - SOFT))
    rng = np.random.default_rng(3)
    q = rng.uniform([AREA[0], AREA[2]], [AREA[1], AREA[3]], size=(400, 2))
    # reference: the criterion has exactly two values, so any threshold between them splits them
    d = np.linalg.norm(q[:, None, :] - res.positions[None, :, :], axis=2)
    expected = res.criterion[np.argmin(d, axis=1)] > 0.5 * (SOFT + HARD)
    assert np.array_equal(res.is_stiff(q[:, 0], q[:, 1]), expected)
    assert res.is_stiff(q[:, 0].reshape(20, 20), q[:, 1].reshape(20, 20)).shape == (20, 20)
    res.classifier = lambda x, y: np.ones(np.shape(x), dtype=bool)
    assert res.is_stiff(q[:, 0], q[:, 1]).all()


def test_inclusion_phantom_geometry_and_map():
    centres, radii = [(4.0 * MM, 5.0 * MM), (11.0 * MM, 10.5 * MM)], [2.5 * MM, 3.1 * MM]
    ph = inclusion_phantom(centres, radii)
    x = np.array([4.0, 6.4, 6.6, 11.0, 14.0, 8.0]) * MM
    y = np.array([5.0, 5.0, 5.0, 13.5, 10.5, 8.0]) * MM
    assert ph.is_hard(x, y).tolist() == [True, True, False, True, True, False]
    nearest = min(math.hypot(4, 3) - 2.5, math.hypot(3, 2.5) - 3.1)
    np.testing.assert_allclose(ph.distance_to_boundary(x, y), np.array([2.5, 0.1, 0.1, 0.1, 0.1, nearest]) * MM,
                               atol=1e-12)
    assert ph.hard_area == pytest.approx(math.pi * (2.5 ** 2 + 3.1 ** 2) * MM ** 2)
    gx, gy = grid_of(ph.bounds, 1 * MM)
    K = phantom_field(ph)
    kzz = np.array([[K(a, b)[2, 2] for a, b in zip(rx, ry, strict=True)] for rx, ry in zip(gx, gy, strict=True)])
    assert np.array_equal(kzz > 0.5 * (ph.hard_stiffness + ph.soft_stiffness), ph.is_hard(gx, gy))
    assert ph.stiffness_ratio == pytest.approx(stiffness_phantom().stiffness_ratio)
    tensor = inclusion_phantom(centres, radii, tensor=True)
    np.testing.assert_allclose(tensor.stiffness.tensor(4 * MM, 5 * MM), np.diag([2 / 3, 2 / 3, 1]) * ph.hard_stiffness)


def test_segment_scores_an_inclusion_phantom_by_its_circles():
    centre, radius = (6.3 * MM, 5.8 * MM), 3.4 * MM
    ph = inclusion_phantom([centre], [radius], bounds=AREA, tensor=True)
    v_hard, v_soft = volume_contrast(ph)
    res = kernel_search(phantom_field(ph), AREA, 1 * MM, 4 * MM, eps=0.5 * (v_hard - v_soft))
    seg = segment(res, ph, resolution=0.1 * MM)
    gx, gy = seg.grid
    qx, qy = np.meshgrid(gx, gy)
    assert np.array_equal(seg.true_hard, np.hypot(qx - centre[0], qy - centre[1]) < radius)
    wrong = seg.estimated_hard != seg.true_hard
    assert wrong.any()
    # reference: brute force to 20000 points of the circle (chord error < 1e-7 m)
    t = np.linspace(0.0, 2 * np.pi, 20000, endpoint=False)
    circle = np.column_stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)])
    pts = np.column_stack([qx[wrong], qy[wrong]])
    worst = max(np.min(np.hypot(*(circle - q).T)) for q in pts)
    assert seg.max_error_distance == pytest.approx(worst, abs=1e-6)
    assert seg.symmetric_difference_area == pytest.approx(wrong.sum() * (0.1 * MM) ** 2)


@pytest.mark.parametrize("centres, radii, name", [
    ([(4 * MM, 4 * MM), (6 * MM, 4 * MM)], [1.5 * MM, 1.5 * MM], "overlap"),
    ([(1 * MM, 8 * MM)], [2 * MM], "inside bounds"),
    ([(8 * MM, 8 * MM)], [-1.0], "radii"),
    ([(8 * MM, 8 * MM)], [1 * MM, 2 * MM], "radii"),
    ([[8 * MM]], [1 * MM], "centres"),
])
def test_inclusion_phantom_rejects_bad_geometry(centres, radii, name):
    with pytest.raises(ValueError, match=name):
        inclusion_phantom(centres, radii)


def test_study_rows_score_every_planner_the_same_way():
    ph = {"disc": lambda tensor=False: inclusion_phantom([(6.3 * MM, 5.8 * MM)], [3.4 * MM], tensor=tensor,
                                                          bounds=AREA)}
    rows = active_study(ph, seeds=(0,), relative_noise=(0.05,), physical=False)
    assert [r.planner for r in rows] == ["raster", "kernel", "active"]
    raster, kernel, active = rows
    assert raster.n_palpated == raster.n_grid == 169
    assert active.n_palpated < kernel.n_palpated < raster.n_palpated
    for r in rows:
        gx, gy = grid_of(AREA, 1 * MM)
        wrong = int(np.sum(r.result.is_stiff(gx, gy) != (np.hypot(gx - 6.3 * MM, gy - 5.8 * MM) < 3.4 * MM)))
        assert r.misclassified == wrong
        assert r.history_misclassified[-1] == wrong and r.history_n[-1] == r.n_palpated
        assert r.simulated_s == pytest.approx(r.n_palpated * 3.7 + r.travel_m / 5e-3)
    assert raster.travel_m == pytest.approx(13 * 12 * MM + 12 * MM)  # serpentine: 13 rows of 12 mm, 12 steps up
    table = active_study_table(rows)
    assert table.count("\n") == 4 and "kernel search" in table


def test_palpated_active_search_on_the_fig11_phantom_at_2mm():
    ph = stiffness_phantom()
    res = active_search(phantom_tissue(ph), ph.bounds, 2 * MM)
    assert set(res.status) == {"ok"}
    assert np.all(res.durations > 1.0)
    np.testing.assert_allclose(res.points[:, 2], 0.0, atol=1e-12)
    gx, gy = grid_of(ph.bounds, 2 * MM)
    assert np.mean(res.is_stiff(gx, gy) != ph.is_hard(gx, gy)) <= 0.05
    assert res.n_nodes < res.n_full
