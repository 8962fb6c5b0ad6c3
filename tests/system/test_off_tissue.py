"""Every request outside the tissue's maps is an error, at the entry (issue 24, item 3); inside a compiled run a
probe that drifts past an edge keeps the edge's values and the result says so.

References: the maps' own grids (the bounds are their extent, intersected), and the geometry of the
palpation's approach (its start lies ``standoff`` along the normal from the point).
"""

import math
import re

import numpy as np
import pytest

from palpate.diagrams.exploration import explore, follow_cleft, palpate
from palpate.diagrams.exploration.palpation import Palpator, PalpationSettings
from palpate.plants.fields import HeightMap, StiffnessMap
from palpate.plants.tissue import Tissue

MM = 1e-3
OUTSIDE = (r" must lie inside the tissue's maps \(Tissue\.bounds\), x in \[-0\.008, 0\.008\] m and y in "
           r"\[-0\.006, 0\.006\] m, got ")


@pytest.fixture(scope="module")
def tissue():
    x, y = np.linspace(-8 * MM, 8 * MM, 33), np.linspace(-6 * MM, 6 * MM, 25)
    surface = HeightMap(x, y, np.zeros((y.size, x.size)))
    wide = np.linspace(-10 * MM, 10 * MM, 41)
    return Tissue(surface, StiffnessMap.uniform(wide, wide, 1500.0))  # the surface's grid is the smaller


def test_the_bounds_are_where_both_maps_are(tissue):
    assert tissue.bounds == (-8 * MM, 8 * MM, -6 * MM, 6 * MM)
    assert tissue.contains(np.array([0.0, 8 * MM, 8.1 * MM]), np.array([0.0, 6 * MM, 0.0])).tolist() == [
        True, True, False]


def test_a_ground_truth_query_off_the_maps_names_the_point_and_the_bounds(tissue):
    with pytest.raises(ValueError, match=r"^point" + OUTSIDE + r"\(0\.05, 0\.0\) m$"):
        tissue.contact_stiffness(0.05, 0.0)
    assert tissue.contact_stiffness(0.0, 0.0)[2, 2] == pytest.approx(1500.0)


def test_palpate_far_outside_raises_before_anything_runs(tissue):
    with pytest.raises(ValueError, match=r"^point" + OUTSIDE + r"\(0\.1, 0\.1\) m$"):
        palpate(tissue, [0.1, 0.1, 0.0], [0.0, 0.0, 1.0])


def test_explore_over_an_area_100_mm_away_raises_before_anything_runs(tissue):
    with pytest.raises(ValueError, match=r"area \[0\.1, 0\.11, 0\.0, 0\.01\] m lies outside the tissue's maps "
                                         r"\(Tissue\.bounds\), x in \[-0\.008, 0\.008\] m and y in \[-0\.006, 0\.006\] m"):
        explore(tissue, (100 * MM, 110 * MM, 0.0, 10 * MM))


def test_follow_cleft_from_a_start_off_the_maps_raises_before_the_compile(tissue):
    with pytest.raises(ValueError, match=r"^start" + OUTSIDE + r"\(0\.02, 0\.0\) m$"):
        follow_cleft(tissue, [20 * MM, 0.0, -1 * MM], [1.0, 0.0, 0.0], 5 * MM)


def test_explore_with_a_force_below_the_noise_names_the_force(tissue):
    with pytest.raises(ValueError, match=r"^force must be at least 0\.03 N \(3 x the filtered force noise of 0\.01 N\) "
                                         r"for the scan to hold contact, got 1e-09$"):
        explore(tissue, (-4 * MM, 4 * MM, -4 * MM, 4 * MM), force=1e-9)


def test_a_palpation_whose_probe_drifts_past_the_edge_says_so(tissue):
    """At the edge x = 8 mm, along a normal tilted 45 deg outwards, the approach starts standoff / sqrt(2) past the
    edge: the run keeps the edge's values (as the compiled maps do) and the result says so; the same palpation
    1 mm inside along z does not."""
    settings = PalpationSettings(excite_min=0.5, excite_max=0.5)
    palpator = Palpator(tissue, settings=settings)
    inside = palpator.palpate([7 * MM, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert not inside.off_map
    tilted = palpator.palpate([8 * MM, 0.0, 0.0], [math.sqrt(0.5), 0.0, math.sqrt(0.5)])
    start_x = 8 * MM + settings.standoff * math.sqrt(0.5)
    assert start_x > tissue.bounds[1]
    assert tilted.off_map
    with pytest.raises(ValueError, match=r"^point" + OUTSIDE + r"\(0\.0081\d*, 0\.0\) m$"):
        palpator.palpate([8.1 * MM, 0.0, 0.0], [0.0, 0.0, 1.0])
