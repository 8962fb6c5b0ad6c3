"""A reduced Fig. 11: kernel search on the two-material phantom, palpated, against the truth.

References: the phantom's known stiffness map and boundary (palpate.plants.phantoms),
and the closed-form segmentation error of a nearest-node grid classification
(a smooth boundary of length L through square cells of side h is misassigned
over a strip of mean width h / 4: area ~ L h / 4).
"""

import numpy as np
import pytest

from palpate.diagrams.exploration.kernel import kernel_search
from palpate.diagrams.exploration.palpation import Palpator
from palpate.diagrams.exploration.stiffness_map import (
    MM,
    phantom_field,
    phantom_tissue,
    run_stiffness_map,
    segment,
    two_means_threshold,
)
from palpate.plants.phantoms import stiffness_phantom

PHANTOM = stiffness_phantom()
EPS = 0.5 * (PHANTOM.hard_stiffness - PHANTOM.soft_stiffness)  # N/m, half the contrast


def boundary_length(ph, n=20001):
    x = np.linspace(ph.bounds[0], ph.bounds[1], n)
    y = ph.boundary_y(x)
    return float(np.sum(np.hypot(np.diff(x), np.diff(y))))


@pytest.fixture(scope="module")
def palpated():
    palpator = Palpator(phantom_tissue(PHANTOM), specialize=False)
    ks = run_stiffness_map(PHANTOM, 2 * MM, 4 * MM, EPS, "physical", "K_nn", palpator=palpator)
    raster = run_stiffness_map(PHANTOM, 2 * MM, 2 * MM, EPS, "physical", "K_nn", palpator=palpator)
    return ks, raster


def test_palpated_stiffness_matches_the_phantom_away_from_the_boundary(palpated):
    ks, raster = palpated
    for run in (ks, raster):
        assert run.K_nn_error(PHANTOM, margin=0.5 * MM) < 0.05
        lost = [s for s in run.result.status if s in ("no contact", "force limit")]
        assert not lost


def test_kernel_search_segments_as_well_as_the_raster_with_fewer_palpations(palpated):
    ks, raster = palpated
    assert raster.result.ratio_searched == 1.0
    assert ks.result.ratio_searched < 0.75
    for method in ("nearest", "linear"):
        a, b = ks.segmentations[method], raster.segmentations[method]
        assert a.symmetric_difference_area <= 1.1 * b.symmetric_difference_area
        assert a.symmetric_difference_fraction < 0.12
        assert a.node_misclassification <= 0.05
    # the palpated search makes the decisions the exact map would make (estimates within ~1 %)
    exact = kernel_search(phantom_field(PHANTOM), PHANTOM.bounds, 2 * MM, 4 * MM, EPS, criterion="K_nn")
    got = {tuple(p) for p in ks.result.lattice.tolist()}
    want = {tuple(p) for p in exact.lattice.tolist()}
    assert len(got ^ want) <= 4


def test_refinement_hugs_the_boundary(palpated):
    ks, _ = palpated
    pos = ks.result.positions
    fine = ks.result.levels == 1
    x = np.linspace(PHANTOM.bounds[0], PHANTOM.bounds[1], 4001)
    curve = np.column_stack([x, PHANTOM.boundary_y(x)])
    gap = np.min(np.linalg.norm(pos[fine, None, :] - curve[None, :, :], axis=2), axis=1)
    # a level-1 node is within h sqrt(2) of the midpoint of a straddling pair (h = 2 mm), which is
    # itself within h of the boundary crossing: at most (1 + sqrt 2) h
    assert fine.any() and gap.max() <= (1 + np.sqrt(2)) * 2 * MM
    # and the refinement is not everywhere: most of the area far from the boundary stays coarse
    assert np.mean(gap < 2 * MM) > 0.5


@pytest.mark.parametrize("h", [1.0 * MM, 0.5 * MM])
def test_nearest_grid_segmentation_error_matches_the_closed_form(h):
    raster = kernel_search(phantom_field(PHANTOM), PHANTOM.bounds, h, h, EPS, criterion="K_nn")
    seg = segment(raster, PHANTOM, method="nearest", resolution=0.02 * MM)
    predicted = boundary_length(PHANTOM) * h / 4.0
    assert 0.7 < seg.symmetric_difference_area / predicted < 1.4
    assert seg.node_misclassification == 0.0


def test_two_means_threshold_by_hand():
    assert two_means_threshold([1.0, 1.2, 0.8, 5.0, 5.2, 4.8, np.nan]) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="at least one finite"):
        two_means_threshold([np.nan])
