"""explore(): the whole system on organs it was not told about, with the ground truth out of reach.

While ``explore`` runs, every ground-truth query of the plants (the HeightMap's height,
gradient and normal, the StiffnessMap's tensor and along, Tissue.contact_stiffness, a
Cleft's geometry, the phantoms' exact height, normals and material masks) is replaced by a
function that raises; the compiled Tissue kernels, which are the physics, are untouched.
Afterwards the truth is restored and the result is scored against it, by
``score_exploration`` and by direct comparison with the phantoms' own geometry.

References: the phantoms' known stiffness and geometry (palpate.plants.phantoms,
palpate.plants.fields), the ground-truth placement's 0.3 % misclassification on the
two-material phantom (the kernel_search experiment), and closed forms for the sensed
rules (medians, the two-means split and Hertz's contact radius of exact synthetic data).
"""

import contextlib
import math

import numpy as np
import pytest

from palpate.diagrams.exploration.pipeline import (
    MIN_CONTRAST,
    ExplorationResult,
    SurfaceEstimate,
    explore,
    find_groove,
    score_exploration,
    sensed_eps,
    sensed_force,
    sensed_steps,
)
from palpate.plants import phantoms as P
from palpate.plants.cleft import Cleft
from palpate.plants.contact import MINDLIN_SHEAR_RATIO
from palpate.plants.fields import Disc, HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

MM = 1e-3

TRUTH_QUERIES = [
    (HeightMap, "height"), (HeightMap, "gradient"), (HeightMap, "normal"),
    (StiffnessMap, "tensor"), (StiffnessMap, "along"), (Tissue, "contact_stiffness"),
    (Cleft, "closest"), (Cleft, "distance_to_curve"), (Cleft, "point_at"), (Cleft, "tangent_at"),
    (Cleft, "frame"), (Cleft, "in_slot"), (Cleft, "wall_penetrations"), (Cleft, "stiffness"),
    (Cleft, "friction_at"),
    (P.StiffnessPhantom, "is_hard"), (P.StiffnessPhantom, "boundary_y"),
    (P.KidneyLobe, "true_height"), (P.KidneyLobe, "true_normal"), (P.KidneyLobe, "patch_normals"),
]


class TruthQueried(AssertionError):
    pass


@contextlib.contextmanager
def truth_forbidden():
    """Every ground-truth query raises inside the block; the attempts are listed in the yielded list."""
    attempts = []
    mp = pytest.MonkeyPatch()

    def forbidden(name):
        def raise_(*args, **kwargs):
            attempts.append(name)
            raise TruthQueried(f"exploration called the ground-truth query {name}")
        return raise_

    try:
        for owner, attr in TRUTH_QUERIES:
            mp.setattr(owner, attr, forbidden(f"{owner.__name__}.{attr}"))
        yield attempts
    finally:
        mp.undo()


def lobe_with_inclusion():
    """The kidney lobe's surface, 40 N/m, with a disc of radius 4.5 mm three times stiffer at (-2, 3) mm."""
    lobe = P.kidney_lobe()
    x, y = lobe.surface.x, lobe.surface.y
    disc = Disc((-2.0 * MM, 3.0 * MM), 4.5 * MM, 3.0 * P.KIDNEY_STIFFNESS)
    stiffness = StiffnessMap.from_regions(x, y, P.KIDNEY_STIFFNESS, [disc])
    return lobe, disc, Tissue(lobe.surface, stiffness, friction=0.3)


LOBE_AREA = (-9.0 * MM, 5.0 * MM, -4.0 * MM, 10.0 * MM)


@pytest.fixture(scope="module")
def two_material():
    ph = P.stiffness_phantom()
    tissue = Tissue(ph.surface, ph.stiffness, friction=ph.friction)
    with truth_forbidden() as attempts:
        result = explore(tissue, ph.bounds, seed=3)
    assert attempts == []
    return ph, tissue, result


@pytest.fixture(scope="module")
def lobe():
    lobe, disc, tissue = lobe_with_inclusion()
    with truth_forbidden() as attempts:
        result = explore(tissue, LOBE_AREA, normal=lobe.a_priori_normal, seed=1)
    assert attempts == []
    return lobe, disc, tissue, result


def test_the_guard_raises_and_restores():
    ph = P.stiffness_phantom()
    with truth_forbidden() as attempts:
        with pytest.raises(TruthQueried):
            ph.surface.height(0.0, 0.0)
        with pytest.raises(TruthQueried):
            ph.is_hard(0.0, 0.0)
    assert attempts == ["HeightMap.height", "StiffnessPhantom.is_hard"]
    assert float(ph.surface.height(0.0, 0.0)) == 0.0


# -- the two-material phantom ----------------------------------------------------------


def test_two_material_segmentation_on_the_estimated_surface(two_material):
    ph, tissue, r = two_material
    assert isinstance(r, ExplorationResult)
    assert r.stiffness_feature
    # the stiffness search's full-resolution grid, labelled by is_stiff, against the phantom's mask
    x, y = r.stiffness.full_grid()
    qx, qy = np.meshgrid(x, y)
    wrong = float(np.mean(r.is_stiff(qx, qy) != ph.is_hard(qx, qy)))
    assert wrong <= 0.02  # ground-truth placement: 0.3 %
    score = score_exploration(r, ph)
    assert score.misclassified_rate == pytest.approx(wrong)
    assert score.grid_nodes == qx.size


def test_two_material_surface_and_boundary(two_material):
    ph, tissue, r = two_material
    gx, gy = np.meshgrid(np.linspace(0, 16 * MM, 33), np.linspace(0, 16 * MM, 33))
    # the phantom is flat at z = 0; the scan presses it by 0.075 N / (2-4 N/mm), which explore adds back
    assert np.max(np.abs(r.surface_height(gx, gy))) < 0.05 * MM
    n = r.surface.normal(gx, gy)
    assert np.degrees(np.arccos(np.min(n[..., 2]))) < 3.0
    (boundary,) = [f for f in r.features if f.kind == "boundary"]
    assert boundary.path.shape[0] >= 10
    # every followed node lies on the true boundary y = 8 + 3 sin(2 pi x / 16) mm, to 0.5 mm
    xs = np.linspace(-2 * MM, 18 * MM, 20001)
    curve = np.column_stack([xs, ph.boundary_y(xs)])
    dist = np.min(np.linalg.norm(boundary.path[:, None, :2] - curve[None], axis=2), axis=1)
    assert np.max(dist) < 0.5 * MM
    # the follower covers the boundary across the area (it runs from edge to edge)
    assert np.ptp(boundary.path[:, 0]) > 12 * MM
    assert score_exploration(r, ph).feature_path_error == pytest.approx(np.max(dist), abs=0.02 * MM)


def test_two_material_sensed_eps_is_half_the_materials_contrast(two_material):
    ph, tissue, r = two_material
    # closed form: V = s1 s2 s3 of the isotropic contact tensor k diag(r, r, 1), r = 2/3
    r2 = MINDLIN_SHEAR_RATIO ** 2
    half_contrast = 0.5 * (ph.hard_stiffness ** 3 - ph.soft_stiffness ** 3) * r2
    assert r.rules["eps"] == pytest.approx(half_contrast, rel=0.1)
    coarse = [p.V for p in r.palpations if p.stage == "coarse"]
    assert len(coarse) == 25  # the 4 mm grid of the 16 mm phantom
    assert r.rules["eps"] == sensed_eps(coarse)[0]
    # the steps: Hertz's contact radius of the 6.5 mm probe at the touch-down's indentation, ~1.1 mm
    assert (r.rules["step_min"], r.rules["step_max"]) == (pytest.approx(1 * MM), pytest.approx(4 * MM))


def test_two_material_bookkeeping(two_material):
    ph, tissue, r = two_material
    stages = {p.stage for p in r.palpations}
    assert {"touchdown", "coarse", "kernel", "boundary"} <= stages
    assert r.n_palpations == len(r.palpations) > r.stiffness.n_nodes
    durations = sum(p.duration for p in r.palpations)
    assert r.simulated_time == pytest.approx(durations + r.scan["simulated_s"])
    # the robot moved at least the scan path's length and every palpation's approach and retreat
    assert r.path_length > 0.5
    assert r.scan["pattern"] == "cycloid"


# -- the kidney lobe with a stiff inclusion --------------------------------------------


def test_lobe_inclusion_found_on_the_estimated_surface(lobe):
    lobe_, disc, tissue, r = lobe
    assert r.stiffness_feature
    x, y = r.stiffness.full_grid()
    qx, qy = np.meshgrid(x, y)
    truth = disc.contains(qx, qy)
    assert np.mean(r.is_stiff(qx, qy) != truth) <= 0.08
    score = score_exploration(r, tissue)
    assert score.misclassified_rate <= 0.08
    # the inclusion's edge is followed all round, within a millimetre of the true circle
    (boundary,) = [f for f in r.features if f.kind == "boundary"]
    radius = np.hypot(boundary.path[:, 0] - disc.center[0], boundary.path[:, 1] - disc.center[1])
    assert np.max(np.abs(radius - disc.radius)) < 1.0 * MM
    angles = np.arctan2(boundary.path[:, 1] - disc.center[1], boundary.path[:, 0] - disc.center[0])
    covered = np.unique(np.floor((angles + np.pi) / (np.pi / 4)))
    assert covered.size >= 6  # at least 6 of the 8 octants of the circle


def test_lobe_surface_corrected_for_the_scan_force(lobe):
    lobe_, disc, tissue, r = lobe
    gx, gy = np.meshgrid(r.surface.x, r.surface.y)
    true = lobe_.true_height(gx, gy)
    err = r.surface.Z - true
    raw = r.surface.Z_fit - true
    # the soft organ yields F/k = 0.075 N / 40 N/m = 1.9 mm under the scan: the raw fit lies that far below
    assert np.mean(raw) < -1.0 * MM
    assert abs(np.mean(err)) < 0.3 * MM
    assert np.max(np.abs(err)) < 1.2 * MM
    # the normals the palpations used: within 10 degrees of the true ones on most of the area
    n = r.surface.normal(gx, gy)
    ang = np.degrees(np.arccos(np.clip(np.sum(n * lobe_.true_normal(gx, gy), axis=-1), -1, 1)))
    assert np.percentile(ang, 90) < 10.0
    # the reported uncertainty is of the size of the error
    assert 0.02 * MM < np.max(r.surface.height_std_grid) < 2.0 * MM
    assert np.all(r.surface.normal_std(gx, gy) >= 0)


# -- a one-material organ: nothing to follow, and it says so ------------------------------


def test_homogeneous_organ_reports_no_feature():
    axis = np.linspace(-8 * MM, 8 * MM, 65)
    surface = HeightMap.from_function(lambda x, y: 0.15 * x - 0.05 * y + 2 * MM, axis, axis)
    tissue = Tissue(surface, StiffnessMap.uniform(axis, axis, 1500.0), friction=0.3)
    with truth_forbidden() as attempts:
        r = explore(tissue, (-4 * MM, 4 * MM, -4 * MM, 4 * MM))
    assert attempts == []
    assert not r.stiffness_feature and r.features == []
    assert r.one_material and math.isnan(r.threshold)  # issue 24: a one-material search says so
    assert r.features_note.startswith("No feature followed")
    assert not np.any(r.is_stiff(*np.meshgrid(np.linspace(-4, 4, 9) * MM, np.linspace(-4, 4, 9) * MM)))
    score = score_exploration(r, tissue)
    assert score.misclassified_rate == 0.0 and math.isnan(score.feature_path_error)
    gx, gy = np.meshgrid(r.surface.x, r.surface.y)
    assert np.max(np.abs(r.surface.Z - (0.15 * gx - 0.05 * gy + 2 * MM))) < 0.1 * MM


# -- the sensed rules against closed forms -----------------------------------------------


def test_sensed_eps_closed_form_two_materials():
    a, b, d = 2.0e9, 9.0e9, 0.05e9
    values = [a - d, a + d] * 7 + [b - d, b + d] * 5 + [math.nan]
    eps, found, c = sensed_eps(values)
    # groups {a +- d} and {b +- d}: medians a and b, every deviation d, MAD d
    assert (c["low"], c["high"]) == (pytest.approx(a), pytest.approx(b))
    assert c["t"] == pytest.approx(0.5 * (a + b))
    assert c["spread"] == pytest.approx(1.4826 * d)
    assert eps == pytest.approx(0.5 * (b - a))
    assert found and c["n"] == 24


def test_sensed_eps_closed_form_noise_dominates():
    # groups {8..12} and {14..18} (x 1e9): medians 10 and 16, deviations {2, 1, 0, 1, 2}: MAD 1
    values = [v * 1e9 for v in (8, 9, 10, 11, 12, 14, 15, 16, 17, 18)]
    eps, found, c = sensed_eps(values)
    assert (c["low"], c["high"], c["C"]) == (pytest.approx(10e9), pytest.approx(16e9), pytest.approx(6e9))
    assert c["spread"] == pytest.approx(1.4826e9)
    assert eps == pytest.approx(3 * 1.4826e9)  # the spread, not the contrast (3e9), sets eps
    assert not found                            # half the contrast is within 3 spreads


def test_sensed_eps_closed_form_one_material():
    a = 3.0e9
    eps, found, c = sensed_eps([a] * 9)
    assert c["C"] == 0.0 and c["spread"] == 0.0
    assert eps == pytest.approx(0.5 * MIN_CONTRAST * a)  # the floor: half the smallest contrast that counts
    assert not found
    with pytest.raises(ValueError, match="values"):
        sensed_eps([math.nan, -1.0])


def test_sensed_force_and_steps_closed_forms():
    assert sensed_force(40.0) == pytest.approx(0.05)     # 40 N/m x 1 mm = 0.04 N, below the 0.05 N floor
    assert sensed_force(60.0) == pytest.approx(0.06)     # 60 N/m x 1 mm
    assert sensed_force(3000.0) == pytest.approx(0.075)  # the paper's setpoint
    # contact radius a = sqrt(R delta) = sqrt(3.25 mm x 0.4 mm) = 1.14 mm; 16 mm / (4 a) = 3.5 -> 4 cells
    step_min, step_max, search = sensed_steps((0, 16 * MM, 0, 16 * MM), 0.4 * MM, 3.25 * MM, 2)
    assert (step_min, step_max) == (pytest.approx(1 * MM), pytest.approx(4 * MM))
    assert search == pytest.approx((0, 16 * MM, 0, 16 * MM))
    # an oblong area: cells of the shorter side, the longer one trimmed symmetrically
    step_min, step_max, search = sensed_steps((0, 23 * MM, 0, 12 * MM), 1.5 * MM, 3.25 * MM, 2)
    a_ = math.sqrt(3.25 * 1.5) * MM
    n = math.ceil(12 * MM / (4 * a_))
    assert step_max == pytest.approx(12 * MM / n) and step_min == pytest.approx(step_max / 4)
    k = math.floor(23 * MM / step_max)
    assert search == pytest.approx((0.5 * (23 * MM - k * step_max), 0.5 * (23 * MM + k * step_max), 0, 12 * MM))


def _synthetic_surface(Z_of, x, y):
    gx, gy = np.meshgrid(x, y)
    Z = Z_of(gx, gy)
    std = np.full(Z.shape, 0.01 * MM)
    return SurfaceEstimate(x, y, Z, 0.0, std, std, 1000)


def test_find_groove_on_a_synthetic_valley():
    # a Gaussian valley 1 mm deep (sigma 1.2 mm) along the line through (0, 1 mm) at 20 deg, on a gentle slope
    theta = math.radians(20.0)
    t = np.array([math.cos(theta), math.sin(theta)])

    def Z(x, y):
        d = -(x - 0.0) * t[1] + (y - 1 * MM) * t[0]
        return 0.05 * x - 1.0 * MM * np.exp(-0.5 * (d / (1.2 * MM)) ** 2)

    x = np.linspace(-10 * MM, 10 * MM, 41)
    surface = _synthetic_surface(Z, x, x)
    area = (-10 * MM, 10 * MM, -10 * MM, 10 * MM)
    g = find_groove(surface, area, 2 * MM)
    assert g is not None and g["kind"] == "groove"
    start = g["start"]
    off_line = abs(-start[0] * t[1] + (start[1] - 1 * MM) * t[0])
    assert off_line < 0.5 * MM
    assert abs(start[0]) > 7 * MM  # at an end of the valley, near the area's edge
    assert abs(g["heading"] @ t) > math.cos(math.radians(8))
    centre = np.zeros(2)
    assert g["heading"] @ (centre - start) > 0  # into the area
    # a plain slope (no valley) has none
    assert find_groove(_synthetic_surface(lambda x, y: 0.05 * x + 0.02 * y, x, x), area, 2 * MM) is None


def test_find_groove_from_where_the_scan_fell_in():
    x = np.linspace(-10 * MM, 10 * MM, 41)
    surface = _synthetic_surface(lambda x, y: 0.0 * x, x, x)
    rng = np.random.default_rng(0)
    s = rng.uniform(-9 * MM, 9 * MM, 300)
    fallen = np.column_stack([s, -0.5 * s + rng.normal(0, 0.3 * MM, s.size), np.full(s.size, -20 * MM)])
    g = find_groove(surface, (-10 * MM, 10 * MM, -10 * MM, 10 * MM), 2 * MM, fallen=fallen)
    assert g is not None and g["kind"] == "cleft"
    t = np.array([1.0, -0.5]) / math.hypot(1.0, 0.5)
    assert abs(g["heading"] @ t) > math.cos(math.radians(8))
    assert abs(-g["start"][0] * t[1] + g["start"][1] * t[0]) < 1.0 * MM


# -- bad arguments ------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, field", [
    ({"area": (0.0, 1.0)}, "area"),
    ({"area": (0.0, 0.016, 0.01, 0.0)}, "area"),
    ({"area": (0.0, 0.001, 0.0, 0.016)}, "area"),
    ({"normal": (0.0, 0.0, 0.0)}, "normal"),
    ({"normal": (1.0, 0.0, 0.0)}, "normal"),
    ({"pattern": "spiral"}, "pattern"),
    ({"levels": -1}, "levels"),
    ({"levels": 1.5}, "levels"),
    ({"force": 0.2}, "force"),
    ({"force": -0.01}, "force"),
    ({"eps": -1.0}, "eps"),
    ({"eps": math.nan}, "eps"),
    ({"step_min": 0.0}, "step_min"),
    ({"step_min": 0.005}, "step_min"),
    ({"spacing": "2 mm"}, "spacing"),
    ({"cleft_depth": -1.0}, "cleft_depth"),
    ({"home_height": math.inf}, "home_height"),
    ({"seed": -3}, "seed"),
    ({"max_follow_length": 0.0}, "max_follow_length"),
    ({"spacingg": 1e-3}, r"explore: unknown option\(s\) spacingg; the options are normal, pattern, spacing"),
    ({"settings": "fast"}, "settings must be an ExploreSettings or None, got str"),
])
def test_bad_arguments_name_the_field(kwargs, field):
    ph = P.stiffness_phantom()
    tissue = Tissue(ph.surface, ph.stiffness)
    args = {"area": ph.bounds, **kwargs}
    area = args.pop("area")
    with pytest.raises(ValueError, match=field):
        explore(tissue, area, **args)


def test_settings_and_options_give_the_same_checked_settings():
    from palpate.diagrams.exploration import ExploreSettings

    s = ExploreSettings(spacing=np.float64(3e-3), levels=np.int64(1), normal=(0.0, 0.0, -2.0))
    assert s.spacing == 3e-3 and type(s.spacing) is float and s.levels == 1 and type(s.levels) is int
    np.testing.assert_array_equal(s.unit_normal, [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"step_min = 0\.005 m gives step_max = 2\^levels step_min = 0\.01 m"):
        ExploreSettings(step_min=5e-3, levels=1).check_area((0.0, 8e-3, 0.0, 8e-3))


def test_bad_tissue_and_truth_name_the_field():
    with pytest.raises(ValueError, match="tissue"):
        explore("an organ", (0.0, 0.01, 0.0, 0.01))
    with pytest.raises(ValueError, match="result"):
        score_exploration("not a result", P.stiffness_phantom())
