"""Shape and stiffness from one continuous scan (issue 15): the indentation taken out on a flat tissue of known
stiffness against the closed form, the continuous stiffness estimate on a uniform tissue, and the estimate's
half-way crossing of a step in stiffness against the bound set by the forgetting window and the scan speed.

References: the flat tissue's surface is z = 0 and its stiffness the map's; the probe rests F_d / k below it
(statics); the step's bound is Eq. (E3) of palpate.diagrams.exploration.scan_estimator with the displacement
amplitudes from the closed-form probe-tissue impedance, and the high-pass's group delay from scipy."""

import math

import numpy as np
import pytest
from scipy.signal import butter, group_delay

from palpate.blocks.paper.hybrid import FORCE_KV
from palpate.diagrams.exploration.continuous_scan import PHANTOM_CONTINUOUS
from palpate.diagrams.exploration.rig import CONTROL_PERIOD, ROBOT_MASS
from palpate.diagrams.exploration.sensing import FAST_TAPS, SAMPLE_PERIOD, SLOW_TAPS
from palpate.diagrams.exploration.shape import SCAN_SPEED, shape_scan
from palpate.plants import HeightMap
from palpate.plants.fields import StiffnessMap
from palpate.plants.tissue import DEFAULT_DAMPING

F_D = 0.075
K_FLAT = 200.0
AREA = (-5e-3, 5e-3, -3e-3, 3e-3)


def flat(half=0.02, n=41):
    axis = np.linspace(-half, half, n)
    return HeightMap(axis, axis, np.zeros((n, n)))


@pytest.fixture(scope="module")
def flat_scan():
    return shape_scan(flat(), AREA, "raster", friction=0.1, stiffness=K_FLAT, seed=2, compensate=True)


def test_indentation_is_taken_out_on_a_flat_tissue(flat_scan):
    r = flat_scan
    assert r.stopped_by == "path" and r.retractions == 0 and r.settings["compensate"]
    # the raw probe points rest F_d / k below the surface (statics), the corrected ones on it
    assert r.raw_contact[:, 2].mean() == pytest.approx(-F_D / K_FLAT, abs=0.02e-3)
    np.testing.assert_allclose(r.grid[2], 0.0, atol=0.05e-3)
    assert abs(r.errors["mean"]) < 0.02e-3
    # each point's indentation against the closed form (the depth of the filtered position below z = 0),
    # and its reported standard deviation against the spread of the errors
    err = r.estimates["indentation"] + r.estimates["p_filtered"][:, 2]
    assert abs(err.mean()) < 0.02e-3
    z = err / r.point_std
    assert 0.5 < np.sqrt(np.mean(z**2)) < 2.0


def test_continuous_stiffness_on_a_uniform_tissue_is_within_5_percent(flat_scan):
    k = flat_scan.estimates["stiffness"]
    assert k.mean() == pytest.approx(K_FLAT, rel=0.05)
    assert np.percentile(np.abs(k / K_FLAT - 1.0), 90) < 0.2
    c = flat_scan.estimates["damping"]
    assert c.mean() == pytest.approx(DEFAULT_DAMPING["kelvin-voigt"], abs=0.5)
    # the one-scan map of a uniform tissue (lines 2 mm apart on a 1 mm grid: every other row is reached)
    m = flat_scan.stiffness_map
    reached = m.count > 0
    assert reached.mean() > 0.4
    assert np.all(np.abs(m.K[reached] / K_FLAT - 1.0) < 0.25)
    assert np.median(m.K) == pytest.approx(K_FLAT, rel=0.05)


def _step_scan(k_left, k_right):
    """A single raster line along +x over a step in stiffness at x = 0 (the map's nodes at +-0.05 mm around it),
    noise-free sensor (quantization only): the crossing then measures the window, not a noise excursion."""
    axis = np.linspace(-10.05e-3, 10.05e-3, 202)
    gx, gy = np.meshgrid(axis, axis)
    stiffness = StiffnessMap.from_label_image(axis, axis, gx > 0, [k_left, k_right])
    surface = HeightMap(axis, axis, np.zeros_like(gx))
    return shape_scan(surface, (-6e-3, 6e-3, -0.5e-3, 0.5e-3), "raster", friction=0.3, stiffness=stiffness,
                      seed=3, noise=0.0, compensate=True, continuous=PHANTOM_CONTINUOUS)


def _impedance(k):
    """|k - m w^2 + j w (c + m kv)|: the probe on the tissue driven by the force set-point at the excitation."""
    w = 2 * math.pi * PHANTOM_CONTINUOUS.frequency
    return abs(k - ROBOT_MASS * w * w + 1j * w * (DEFAULT_DAMPING["kelvin-voigt"] + ROBOT_MASS * FORCE_KV))


def _half_way_bound(k1, k2):
    """Eq. (E3): v tau ln(1 + (X1/X2)^2), X = amplitude / |impedance|, plus v times the high-pass's group delay
    at the excitation, the chain's length (the blur of the filtered position and force) and half the
    excitation's period (the information arrives at the excitation's peaks, twice a period)."""
    st = PHANTOM_CONTINUOUS
    ratio = _impedance(k2) / _impedance(k1)
    b, a = butter(4, st.highpass_cutoff, "highpass", fs=1.0 / CONTROL_PERIOD)
    tau_h = float(group_delay((b, a), w=[st.frequency], fs=1.0 / CONTROL_PERIOD)[1][0]) * CONTROL_PERIOD
    chain = FAST_TAPS * SAMPLE_PERIOD + (SLOW_TAPS - 1) * CONTROL_PERIOD
    return SCAN_SPEED * (st.time_constant * math.log(1.0 + ratio**2) + tau_h + chain + 0.5 / st.frequency)


@pytest.mark.parametrize("k1, k2", [(2000.0, 4000.0), (4000.0, 2000.0)])
def test_step_in_stiffness_is_crossed_half_way_within_the_window_bound(k1, k2):
    r = _step_scan(k1, k2)
    assert r.stopped_by == "path" and r.retractions == 0
    x = r.estimates["p_filtered"][:, 0]
    k = r.estimates["stiffness"]
    before = (x > -3e-3) & (x < -0.5e-3)
    after = x > 4e-3
    assert before.sum() > 500 and after.sum() > 500
    np.testing.assert_allclose(k[before], k1, rtol=0.05)
    np.testing.assert_allclose(k[after], k2, rtol=0.05)
    mid = 0.5 * (k1 + k2)
    crossed = (x > -1e-3) & ((k - mid) * np.sign(k2 - k1) > 0)
    x_half = x[np.argmax(crossed)]
    bound = _half_way_bound(k1, k2)
    assert 0.0 < x_half <= bound
    # soft to hard is the slow direction: the old, softer data carry (k2 / k1)^2 times the information
    if k2 > k1:
        assert x_half > 0.5 * bound
