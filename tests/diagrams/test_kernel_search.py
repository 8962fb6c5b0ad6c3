"""Kernel search (Algorithm 1) on hand-made function fields, node by node.

The expected node sets and sequences are worked by hand from the rules in the
docstring of diagrams.exploration.kernel (serpentine initial raster;
comparisons W, S, E, N at the current step; kernel = the 3 x 3 half-step block
around the pair, order m, b+n, m+n, a+n, a-n, m-n, b-n; depth-first, LIFO).
Lattice coordinates are in units of step_min; positions are in m (1 unit = 1 mm).
"""

import math
import re
import types

import numpy as np
import pytest

from palpate.diagrams.exploration import active_search
from palpate.diagrams.exploration.kernel import (
    kernel_search,
    random_criterion_field,
    ratio_gradients,
    stiffness_volume,
)
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

MM = 1e-3


def _flat_tissue(x0, x1, y0, y1, k=100.0):
    x, y = np.linspace(x0, x1, 7), np.linspace(y0, y1, 5)
    return Tissue(HeightMap(x, y, np.zeros((5, 7))), StiffnessMap.uniform(x, y, k))


def lattice_of(result):
    return [tuple(int(v) for v in p) for p in result.lattice]


def test_constant_field_explores_only_the_initial_grid_in_a_serpentine_raster():
    res = kernel_search(lambda x, y: 5.0, (0.0, 8 * MM, 0.0, 4 * MM), 1 * MM, 4 * MM, eps=0.0)
    assert lattice_of(res) == [(0, 0), (4, 0), (8, 0), (8, 4), (4, 4), (0, 4)]
    assert res.levels.tolist() == [0] * 6
    assert res.pairs == []
    assert res.n_full == 9 * 5
    assert res.ratio_searched == pytest.approx(6 / 45)
    np.testing.assert_allclose(res.positions[1], [4 * MM, 0.0])


def test_a_single_step_edge_refines_exactly_along_the_edge_down_to_step_min():
    # V = 1 left of x = 2.5 mm, 2 right of it; 8 x 8 mm, step_max 4 mm, step_min 1 mm (two levels)
    def field(x, y):
        return 1.0 if x < 2.5 * MM else 2.0

    res = kernel_search(field, (0.0, 8 * MM, 0.0, 8 * MM), 1 * MM, 4 * MM, eps=0.5)
    got = {node: int(level) for node, level in zip(lattice_of(res), res.levels, strict=True)}
    assert len(got) == res.n_nodes  # every node once
    level0 = {(x, y) for x in (0, 4, 8) for y in (0, 4, 8)}
    # level-1 kernels around the straddling pairs (0, y)-(4, y), y = 0, 4, 8: columns 0, 2, 4, rows 0..8 step 2
    level1 = {(x, y) for x in (0, 2, 4) for y in range(0, 9, 2)} - level0
    # level-2 kernels around the straddling level-1 pairs (2, y)-(4, y): columns 2, 3, 4, every row
    level2 = {(x, y) for x in (2, 3, 4) for y in range(9)} - level0 - level1
    expected = {**{n: 0 for n in level0}, **{n: 1 for n in level1}, **{n: 2 for n in level2}}
    assert got == expected
    assert res.ratio_searched == pytest.approx(35 / 81)
    finest = {n for n, lev in got.items() if lev == 2}
    assert {x for x, _ in finest} == {2, 3, 4}  # the finest nodes hug the edge


def test_lifo_order_of_fig5_node_by_node():
    # V = 2 in the corner x > 2.5 mm, y < 1.5 mm, else 1; 4 x 4 mm, step_max 4, step_min 1 (1x, 2x, 4x)
    def field(x, y):
        return 2.0 if (x > 2.5 * MM and y < 1.5 * MM) else 1.0

    res = kernel_search(field, (0.0, 4 * MM, 0.0, 4 * MM), 1 * MM, 4 * MM, eps=0.5)
    expected = [
        ((0, 0), 0),   # 1  P_{n-1}
        ((4, 0), 0),   # 2  P_n: |2 - 1| > eps with (0, 0): 2x kernel around it (m = (2, 0))
        ((2, 0), 1),   # 3  kernel node 1 (m); exceeds with (4, 0) (E): 4x kernel around (4,0)-(2,0)
        ((3, 0), 2),   # 4  4x kernel: m
        ((4, 1), 2),   # 5  a - h n (d = -x, n = -y)
        ((3, 1), 2),   # 6  m - h n
        ((2, 1), 2),   # 7  b - h n; 4x kernel done, back to 2x
        ((4, 2), 1),   # 8  2x kernel node 2 (b + h n); exceeds with (4, 0) (S): 4x kernel around (4,0)-(4,2)
        ((3, 2), 2),   # 9  its only new node (b + h n); the others are explored or outside
        ((2, 2), 1),   # 10 2x kernel node 3 (m + h n)
        ((0, 2), 1),   # 11 2x kernel node 4 (a + h n); nodes 5-7 lie outside (y < 0): back to 1x
        ((4, 4), 0),   # 12 P_{n+1}: exceeds with (4, 0): 2x kernel around (4,0)-(4,4) (m = (4, 2) explored)
        ((2, 4), 1),   # 13 its only new node (b + h n)
        ((0, 4), 0),   # 14 last initial node
    ]
    assert list(zip(lattice_of(res), res.levels.tolist(), strict=True)) == expected
    assert res.ratio_searched == pytest.approx(14 / 25)
    # exceeding pairs in order of detection: (earlier, later, level) as node numbers - 1
    assert res.pairs[:3] == [(0, 1, 0), (1, 2, 1), (2, 3, 2)]


def test_every_pair_exceeding_reaches_step_min_everywhere():
    def plane(x, y):  # every neighbour pair differs by at least 1 at every step
        return 1.0 + x / MM + 100.0 * y / MM

    res = kernel_search(plane, (0.0, 8 * MM, 0.0, 4 * MM), 1 * MM, 4 * MM, eps=0.5)
    nodes = lattice_of(res)
    assert len(set(nodes)) == len(nodes) == 9 * 5
    assert res.ratio_searched == 1.0
    assert set(nodes) == {(i, j) for i in range(9) for j in range(5)}


def test_tensor_field_and_the_normal_stiffness_criterion():
    def field(x, y):
        k = 2000.0 if x < 1.5 * MM else 4000.0
        return np.diag([0.5 * k, 0.5 * k, k])

    res = kernel_search(field, (0.0, 4 * MM, 0.0, 2 * MM), 1 * MM, 2 * MM, eps=1000.0, criterion="K_nn")
    np.testing.assert_allclose(res.criterion, res.K[:, 2, 2])
    np.testing.assert_allclose(res.V, 0.25 * res.K[:, 2, 2] ** 3)
    assert {tuple(n) for n in lattice_of(res) if n[0] == 1} == {(1, 0), (1, 1), (1, 2)}
    assert stiffness_volume(np.diag([1.0, -2.0, 3.0])) == pytest.approx(6.0)  # singular values, not eigenvalues


def test_failed_palpations_never_trigger_a_kernel():
    class Failing:
        """Palpations that fail (no contact) right of x = 1 mm: NaN criteria, flagged failed."""

        def __call__(self, point, normal):
            failed = point[0] > 1 * MM
            K = np.full((3, 3), np.nan) if failed else np.eye(3) * 100.0
            return types.SimpleNamespace(K=K, B=K, M=K, failed=failed, duration=1.0,
                                         status="no contact" if failed else "ok")

    tissue = _flat_tissue(-1 * MM, 5 * MM, -1 * MM, 3 * MM)
    res = kernel_search(tissue, (0.0, 4 * MM, 0.0, 2 * MM), 1 * MM, 2 * MM, 0.0, palpate=Failing())
    assert res.n_nodes == 6 and res.failed.sum() == 4 and res.pairs == []
    assert np.isnan(res.criterion[res.failed]).all()


def test_ratio_gradients_by_hand():
    v = np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 3.0]])
    # horizontal diffs 1, 0, 0, 3; vertical 0, 1, 2: above 0.5 -> 1, 3, 1, 2 = 4 of 7
    assert ratio_gradients(v, 0.5) == pytest.approx(4 / 7)
    assert ratio_gradients(v, 5.0) == 0.0
    f, values = random_criterion_field((0.0, 4.0, 0.0, 2.0), 1.0, mean=2.0, std=0.5, seed=3)
    assert values.shape == (3, 5) and f(3.0, 1.0) == values[1, 3]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(step_max=3 * MM), "step_max must be step_min times a power of two"),
        (dict(step_max=0.5 * MM), "step_max must be step_min times a power of two"),
        (dict(area=(0.0, 0.0, 0.0, 4 * MM)), "area is empty"),
        (dict(area=(0.0, 4 * MM, 4 * MM, 0.0)), "area is empty"),
        (dict(area=(0.0, 6 * MM, 0.0, 4 * MM)), "area width .* not an integer multiple of step_max"),
        (dict(area=(0.0, 4 * MM)), "area must be four finite numbers"),
        (dict(eps=-1.0), r"eps \(the threshold on \|change of V\|\) must be a non-negative number, got -1.0"),
        (dict(eps=np.nan), r"eps \(the threshold on \|change of V\|\) must be a non-negative number, got nan"),
        (dict(step_min=0.0), r"step_min \(m\) must be a positive finite number, got 0.0"),
        (dict(field=42), "field must be a plants.Tissue or a function"),
        (dict(criterion="volume"), "criterion must be"),
    ],
)
def test_bad_input_raises_a_value_error_naming_the_field(kwargs, match):
    args = dict(field=lambda x, y: 1.0, area=(0.0, 4 * MM, 0.0, 4 * MM), step_min=1 * MM, step_max=4 * MM, eps=0.1)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        kernel_search(**args)


# -- issue 24: one material, criteria that are not finite or not positive, areas off the tissue ------------------------

V_SOFT = 1.0e9
"""V of the synthetic soft material, (N/m)^3 (1000 N/m cubed)."""


def _noisy(relative_noise, seed, ratio=1.0):
    """V(x, y): V_SOFT, times ``ratio`` right of x = 7.5 mm, times (1 + relative_noise N(0, 1)) per node."""
    cache = {}
    rng = np.random.default_rng(seed)

    def field(x, y):
        key = (round(x / 1e-9), round(y / 1e-9))
        if key not in cache:
            cache[key] = V_SOFT * (ratio if x > 7.5 * MM else 1.0) * (1.0 + relative_noise * rng.standard_normal())
        return cache[key]
    return field


AREA16 = (0.0, 16 * MM, 0.0, 16 * MM)


@pytest.mark.parametrize("relative_noise", [0.01, 0.02, 0.05])
def test_a_uniform_tissue_is_one_material_at_every_noise_level_and_a_2_to_1_contrast_still_splits(relative_noise):
    """The one-material rule (kernel.py docstring): the split is kept only when the groups' gap exceeds what the
    scatter within them explains. Reference: the field's own construction (one material, or two at 2:1)."""
    qx, qy = np.meshgrid(np.linspace(0, 16 * MM, 33), np.linspace(0, 16 * MM, 33))
    for seed in range(5):
        eps = 3 * relative_noise * V_SOFT  # refines where the noise exceeds 3 sigma, as a search on noise would
        one = kernel_search(_noisy(relative_noise, seed), AREA16, 2 * MM, 8 * MM, eps)
        assert one.one_material, (relative_noise, seed)
        assert math.isnan(one.threshold) and not one.is_stiff(qx, qy).any()
        two = kernel_search(_noisy(relative_noise, seed, ratio=2.0), AREA16, 2 * MM, 8 * MM, 0.5 * V_SOFT)
        assert not two.one_material and V_SOFT < two.threshold < 2 * V_SOFT
        stiff = two.is_stiff(qx, qy)
        far = np.abs(qx - 7.5 * MM) > 2 * MM  # beyond one finest step of the boundary
        np.testing.assert_array_equal(stiff[far], (qx > 7.5 * MM)[far])


@pytest.mark.parametrize("relative_noise", [0.01, 0.02, 0.05])
def test_the_active_search_says_one_material_too(relative_noise):
    for seed in range(3):
        res = active_search(_noisy(relative_noise, seed), AREA16, 2 * MM, expected_error=None, seed=seed)
        assert res.one_material and math.isnan(res.threshold), (relative_noise, seed, res.extras["stop_reason"])
        assert not res.is_stiff(np.array([1 * MM, 15 * MM]), np.array([1 * MM, 15 * MM])).any()
    two = active_search(_noisy(relative_noise, 0, ratio=2.0), AREA16, 2 * MM, expected_error=None)
    assert not two.one_material and V_SOFT < two.threshold < 2 * V_SOFT
    assert two.is_stiff(np.array([15 * MM]), np.array([8 * MM]))[0] and not two.is_stiff(np.array([1 * MM]),
                                                                                           np.array([8 * MM]))[0]


@pytest.mark.parametrize("value", [np.nan, np.inf, 0.0, -V_SOFT])
@pytest.mark.parametrize("search", ["kernel", "active"])
def test_a_field_value_that_is_not_finite_and_positive_raises_naming_the_node(value, search):
    def field(x, y):
        return value if (x > 5 * MM and y > 5 * MM) else V_SOFT

    run = (lambda: kernel_search(field, (0.0, 8 * MM, 0.0, 8 * MM), 1 * MM, 4 * MM, 0.1 * V_SOFT)) \
        if search == "kernel" else (lambda: active_search(field, (0.0, 8 * MM, 0.0, 8 * MM), 1 * MM))
    with pytest.raises(ValueError, match=r"gave V = .* at the node x = ([0-9.e-]+) m, y = ([0-9.e-]+) m: the criterion "
                                         r"must be finite and positive") as info:
        run()
    x, y = (float(v) for v in re.search(r"node x = ([0-9.e-]+) m, y = ([0-9.e-]+) m", str(info.value)).groups())
    assert x > 5 * MM and y > 5 * MM  # the node named is one where the field is bad
    assert f"V = {float(value)!r}" in str(info.value)


def test_a_tensor_field_with_nan_raises_naming_the_node():
    def field(x, y):
        return np.full((3, 3), np.nan) if x > 3 * MM else np.eye(3) * 100.0

    with pytest.raises(ValueError, match=r"field\(0\.004, 0\) .* returned a K that is not finite"):
        kernel_search(field, (0.0, 4 * MM, 0.0, 4 * MM), 1 * MM, 4 * MM, 1.0, criterion="K_nn")


@pytest.mark.parametrize("search", ["kernel", "active"])
def test_an_area_off_the_tissue_raises_naming_the_area_and_the_bounds_before_any_palpation(search):
    tissue = _flat_tissue(0.0, 16 * MM, 0.0, 16 * MM)
    far = (100 * MM, 116 * MM, 0.0, 16 * MM)

    def never(point, normal):
        raise AssertionError("palpated a point off the tissue")

    run = (lambda: kernel_search(tissue, far, 4 * MM, 16 * MM, 1.0, palpate=never)) if search == "kernel" else \
        (lambda: active_search(tissue, far, 4 * MM, never))
    with pytest.raises(ValueError, match=r"area \[0\.1, 0\.116, 0\.0, 0\.016\] m lies outside the tissue's maps \(Tissue\.bounds\), "
                                         r"x in \[0, 0\.016\] m and y in \[0, 0\.016\] m"):
        run()
