"""Bilinear impedance model, symmetric regressor and batch estimate, against independent references.

References: scipy.signal.bilinear / cont2discrete / lfilter, control.sample_system,
the Kronecker form of Eq. (7) with the symmetry constraints of Eq. (8) built here
from the paper's index lists, and data made with the continuous model
f = K p + B p' + M p'' from analytic derivatives of the excitation.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal as signal
from hypothesis import given, settings
from hypothesis import strategies as st

from palpate.blocks.paper.impedance import (
    DEFAULT_PRIOR_STD,
    bilinear_coefficients,
    estimate_impedance,
    impedance_from_coefficients,
    impedance_from_x,
    impedance_regressor,
    regression_data,
    regressor,
    regressor_into,
    theta_from_x,
    x_from_impedance,
    x_from_theta,
)
from tests import impedance_data

T = 1e-3
K_TRUE = np.array([[600.0, 80.0, -40.0], [80.0, 400.0, 30.0], [-40.0, 30.0, 900.0]])
B_TRUE = np.array([[3.0, 0.5, -0.2], [0.5, 2.0, 0.3], [-0.2, 0.3, 4.0]])
M_TRUE = np.array([[0.02, 0.003, -0.002], [0.003, 0.015, 0.001], [-0.002, 0.001, 0.03]])

PAPER_FREQUENCIES = [[0.8], [0.9], [1.0]]
PAPER_AMPLITUDES = [[5e-5], [5e-5], [5e-5]]
MULTI_FREQUENCIES = [[1.0, 3.7, 9.1, 21.3, 47.0], [1.3, 4.9, 11.7, 27.1, 43.0], [0.7, 6.1, 14.3, 33.0, 50.0]]
MULTI_AMPLITUDES = [[5e-5, 3e-5, 2e-5, 1e-5, 1e-5]] * 3

# Lower triangle, column by column (Eq. 9), written out here independently of the code.
LOWER = [(0, 0), (1, 0), (2, 0), (1, 1), (2, 1), (2, 2)]


def x_by_hand(A1, A2, A3):
    return np.array([A[r, c] for A in (A1, A2, A3) for r, c in LOWER])


def excitation(frequencies, amplitudes, duration=20.0, seed=0):
    """Positions and their analytic first and second derivatives, one sum of sines per axis."""
    return impedance_data.excitation(frequencies, amplitudes, np.arange(int(round(duration / T))) * T, seed)


def continuous_forces(p, dp, ddp, noise_std, seed):
    rng = np.random.default_rng(1000 + seed)
    return p @ K_TRUE.T + dp @ B_TRUE.T + ddp @ M_TRUE.T + noise_std * rng.standard_normal(p.shape)


def relative_error(estimate, truth):
    return np.abs(estimate - truth).max() / np.abs(truth).max()


# -- Eq. (6) against scipy and python-control ----------------------------------------


@pytest.mark.parametrize("K, B, M", [(600.0, 3.0, 0.02), (50.0, 0.5, 1e-4), (1200.0, 10.0, 0.5)])
def test_bilinear_coefficients_equal_scipy_bilinear(K, B, M):
    num, den = signal.bilinear([M, B, K], [1.0], fs=1.0 / T)
    scale = den[0]
    np.testing.assert_allclose(den / scale, [1.0, 2.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(bilinear_coefficients(K, B, M, T), num / scale, rtol=1e-10, atol=1e-9 * np.abs(num).max())


@pytest.mark.parametrize("tau", [1e-3, 5e-3])
def test_bilinear_coefficients_against_cont2discrete_and_sample_system(tau):
    """Z(s) = M s^2 + B s + K is improper, so discretize Z(s)/(tau s + 1)^2 and divide out
    the discretized 1/(tau s + 1)^2: the bilinear substitution is a ring homomorphism."""
    K, B, M = 600.0, 3.0, 0.02
    A1, A2, A3 = bilinear_coefficients(K, B, M, T)
    den_c = [tau**2, 2 * tau, 1.0]
    z = np.exp(1j * 2 * np.pi * np.linspace(0.1, 400.0, 57) * T)
    ours = (A1 + A2 / z + A3 / z**2) / (1 + 1 / z) ** 2

    num_g, den_g, _ = signal.cont2discrete(([M, B, K], den_c), T, method="bilinear")
    num_f, den_f, _ = signal.cont2discrete(([1.0], den_c), T, method="bilinear")
    G = np.polyval(np.ravel(num_g), z) / np.polyval(den_g, z)
    F = np.polyval(np.ravel(num_f), z) / np.polyval(den_f, z)
    np.testing.assert_allclose(ours, G / F, rtol=1e-8)

    Gc = control.sample_system(control.tf([M, B, K], den_c), T, method="tustin")
    Fc = control.sample_system(control.tf([1.0], den_c), T, method="tustin")
    np.testing.assert_allclose(ours, Gc(z) / Fc(z), rtol=1e-8)


def test_bilinear_response_is_the_impedance_at_the_prewarped_frequency():
    K, B, M = 600.0, 3.0, 0.02
    A1, A2, A3 = bilinear_coefficients(K, B, M, T)
    w = 2 * np.pi * np.array([0.5, 5.0, 50.0, 300.0])
    z = np.exp(1j * w * T)
    w_d = (2 / T) * np.tan(w * T / 2)
    np.testing.assert_allclose((A1 + A2 / z + A3 / z**2) / (1 + 1 / z) ** 2, K + 1j * w_d * B - w_d**2 * M, rtol=1e-9)


def test_bilinear_coefficients_of_matrices_are_the_entrywise_scalar_ones():
    A = bilinear_coefficients(K_TRUE, B_TRUE, M_TRUE, T)
    for r in range(3):
        for c in range(3):
            num, den = signal.bilinear([M_TRUE[r, c], B_TRUE[r, c], K_TRUE[r, c]], [1.0], fs=1.0 / T)
            np.testing.assert_allclose([a[r, c] for a in A], num / den[0], rtol=1e-9, atol=1e-6)
    assert all(isinstance(a, float) for a in bilinear_coefficients(1.0, 2.0, 3.0, T))


finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(finite, finite, finite),
    st.floats(1e-5, 1e-1),
)
def test_round_trip_impedance_coefficients_impedance(kbm, period):
    K, B, M = kbm[0], kbm[1] / 100, kbm[2] / 1e4
    A = bilinear_coefficients(K, B, M, period)
    K2, B2, M2 = impedance_from_coefficients(*A, period)
    scale = 8 * np.finfo(float).eps * max(abs(a) for a in A)
    assert abs(K2 - K) <= scale
    assert abs(B2 - B) <= scale * period
    assert abs(M2 - M) <= scale * period**2
    A_back = bilinear_coefficients(K2, B2, M2, period)
    np.testing.assert_allclose(A_back, A, rtol=0, atol=8 * scale)


def test_round_trip_of_matrices_and_x():
    x = x_from_impedance(K_TRUE, B_TRUE, M_TRUE, T)
    K, B, M = impedance_from_x(x, T)
    for est, truth in ((K, K_TRUE), (B, B_TRUE), (M, M_TRUE)):
        np.testing.assert_allclose(est, truth, rtol=1e-10, atol=1e-10 * np.abs(truth).max())
        assert np.array_equal(est, est.T)


# -- the regressor (Eq. 11, corrected) ---------------------------------------------------


def symmetric_from(values):
    A = np.asarray(values, dtype=float).reshape(3, 3)
    return A + A.T


@settings(max_examples=150, deadline=None)
@given(
    st.lists(finite, min_size=27, max_size=27),
    st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9),
)
def test_regressor_identity_for_random_symmetric_matrices(a_values, p_values):
    A1, A2, A3 = (symmetric_from(a_values[9 * i : 9 * i + 9]) for i in range(3))
    p_k, p_km1, p_km2 = (np.array(p_values[3 * i : 3 * i + 3]) for i in range(3))
    h = regressor(p_k, p_km1, p_km2)
    assert h.shape == (3, 18)
    expected = A1 @ p_k + A2 @ p_km1 + A3 @ p_km2
    scale = 1e-12 * (1 + np.abs(a_values).max() * 6)
    np.testing.assert_allclose(h @ x_by_hand(A1, A2, A3), expected, rtol=0, atol=scale)
    x = x_from_theta(A1, A2, A3)
    np.testing.assert_array_equal(x, x_by_hand(A1, A2, A3))
    for got, want in zip(theta_from_x(x), (A1, A2, A3)):
        np.testing.assert_array_equal(got, want)


def constraint_map():
    """27x18 map theta = S x from Eq. (8) (the repeated rows) and Eq. (9) (the kept ones)."""
    kept = [1, 2, 3, 5, 6, 9, 10, 11, 12, 14, 15, 18, 19, 20, 21, 23, 24, 27]
    twin = {}
    for n in range(3):
        twin[9 * n + 4] = 9 * n + 2
        twin[9 * n + 7] = 9 * n + 3
        twin[9 * n + 8] = 9 * n + 6
    S = np.zeros((27, 18))
    for i in range(1, 28):
        S[i - 1, kept.index(twin.get(i, i))] = 1.0
    return S


def test_regressor_is_the_constrained_kronecker_form_of_eq7():
    S = constraint_map()
    printed_b1 = [1, 2, 3, 2, 4, 5, 3, 5, 6, 7, 8, 9, 8, 10, 11, 9, 11, 12, 13, 14, 15, 14, 16, 17, 15, 17, 18]
    assert [int(np.argmax(row)) + 1 for row in S] == printed_b1
    rng = np.random.default_rng(3)
    for _ in range(20):
        p_k, p_km1, p_km2 = rng.standard_normal((3, 3))
        phi = np.concatenate([p_k, p_km1, p_km2])
        psi_T = np.kron(phi[None, :], np.eye(3))
        np.testing.assert_allclose(regressor(p_k, p_km1, p_km2), psi_T @ S, rtol=0, atol=0)
        A1, A2, A3 = (symmetric_from(rng.standard_normal(9)) for _ in range(3))
        theta = np.hstack([A1, A2, A3]).ravel(order="F")
        np.testing.assert_allclose(psi_T @ theta, A1 @ p_k + A2 @ p_km1 + A3 @ p_km2, atol=1e-12)


def test_compiled_regressor_writes_the_same_rows():
    rng = np.random.default_rng(4)
    p = rng.standard_normal((3, 3))
    h = np.full((3, 18), np.nan)
    regressor_into(p[0], p[1], p[2], h)
    np.testing.assert_array_equal(h, regressor(*p))


def test_impedance_regressor_gives_the_same_force_sum():
    rng = np.random.default_rng(5)
    p = rng.standard_normal((3, 3)) * 1e-4
    A1, A2, A3 = bilinear_coefficients(K_TRUE, B_TRUE, M_TRUE, T)
    q = x_by_hand(K_TRUE, B_TRUE, M_TRUE)
    expected = A1 @ p[0] + A2 @ p[1] + A3 @ p[2]
    np.testing.assert_allclose(impedance_regressor(p[0], p[1], p[2], T) @ q, expected, rtol=1e-9, atol=1e-12)


# -- batch estimate --------------------------------------------------------------------


def test_noise_free_bilinear_data_are_recovered_exactly():
    p, _, _ = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=5.0)
    A1, A2, A3 = bilinear_coefficients(K_TRUE, B_TRUE, M_TRUE, T)
    f = np.zeros_like(p)
    for i in range(3):
        for j in range(3):
            f[:, i] += signal.lfilter([A1[i, j], A2[i, j], A3[i, j]], [1.0, 2.0, 1.0], p[:, j])
    H, Z = regression_data(p, f)
    np.testing.assert_allclose(H @ x_by_hand(A1, A2, A3), Z, rtol=0, atol=1e-9 * np.abs(Z).max())
    est = estimate_impedance(p, f, T, prior_std=(np.inf, np.inf, np.inf))
    for e, truth in ((est.K, K_TRUE), (est.B, B_TRUE), (est.M, M_TRUE)):
        assert relative_error(e, truth) < 1e-6
    assert est.rank == 18 + 3  # K, B, M and the three bias entries
    np.testing.assert_allclose(est.bias, 0.0, atol=1e-9)
    plain = estimate_impedance(p, f, T, prior_std=(np.inf, np.inf, np.inf), bias=False)
    assert plain.rank == 18 and np.all(plain.bias == 0.0)
    assert relative_error(plain.K, K_TRUE) < 1e-6


def test_noise_free_data_with_a_constant_force_recover_it_and_the_impedance_exactly():
    p, _, _ = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=5.0)
    A1, A2, A3 = bilinear_coefficients(K_TRUE, B_TRUE, M_TRUE, T)
    f0 = np.array([0.3, -0.2, 1.5])
    f = np.zeros_like(p)
    for i in range(3):
        for j in range(3):
            f[:, i] += signal.lfilter([A1[i, j], A2[i, j], A3[i, j]], [1.0, 2.0, 1.0], p[:, j])
    est = estimate_impedance(p, f + f0, T, prior_std=(np.inf, np.inf, np.inf))
    np.testing.assert_allclose(est.bias, f0, rtol=1e-8)
    for e, truth in ((est.K, K_TRUE), (est.B, B_TRUE), (est.M, M_TRUE)):
        assert relative_error(e, truth) < 1e-6


@pytest.mark.parametrize("noise_std", [0.003, 0.01])
def test_the_preload_is_estimated_within_5_percent_with_its_standard_error(noise_std):
    # the paper's excitation about an operating point that the probe presses with a preload f_0
    p, dp, ddp = excitation(PAPER_FREQUENCIES, PAPER_AMPLITUDES, duration=5.0)
    preload = np.array([0.015, 0.02, 0.4])
    est = estimate_impedance(p, continuous_forces(p, dp, ddp, noise_std, seed=5) + preload, T)
    assert np.all(np.abs(est.bias - preload) <= 0.05 * np.abs(preload).max())
    assert abs(est.bias[2] - preload[2]) <= 0.05 * preload[2]
    assert np.all(est.bias_std > 0) and np.all(np.abs(est.bias - preload) < 5 * est.bias_std)
    assert relative_error(est.K, K_TRUE) < 0.03


@pytest.mark.parametrize("noise_std", [0.003, 0.01])
def test_paper_excitation_recovers_K_and_reports_M_unidentified(noise_std):
    p, dp, ddp = excitation(PAPER_FREQUENCIES, PAPER_AMPLITUDES)
    est = estimate_impedance(p, continuous_forces(p, dp, ddp, noise_std, seed=1), T)
    assert relative_error(est.K, K_TRUE) < 0.03
    assert np.array_equal(est.K, est.K.T)
    assert est.rank == 15 + 3  # three K - w^2 M pairs seen as one each; the bias is seen
    prior_m = DEFAULT_PRIOR_STD[2]
    assert np.all(np.diag(est.M_std) > 0.99 * prior_m)
    assert np.all(est.M_std > 0.5 * prior_m)
    identified = est.identified(rel_tol=0.1)
    assert identified["K"].all()
    assert not identified["M"].any()
    assert est.force_noise_std == pytest.approx(noise_std, rel=0.05)


@pytest.mark.parametrize("noise_std", [0.003, 0.01])
def test_multisine_excitation_recovers_K_B_M(noise_std):
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES)
    est = estimate_impedance(p, continuous_forces(p, dp, ddp, noise_std, seed=2), T)
    assert relative_error(est.K, K_TRUE) < 0.05
    assert relative_error(est.B, B_TRUE) < 0.05
    assert relative_error(est.M, M_TRUE) < 0.05
    assert est.rank == 18 + 3
    assert all(mask.all() for mask in est.identified(rel_tol=0.05).values())
    assert est.M_std.max() < 0.01 * DEFAULT_PRIOR_STD[2]


def eq16_coefficients(entry: int, which: str) -> np.ndarray:
    """Row vector c with c @ x = K_entry, B_entry or M_entry, from Eq. (16) (corrected)."""
    c = np.zeros(18)
    if which == "K":
        c[[entry, entry + 6, entry + 12]] = 0.25
    elif which == "B":
        c[entry], c[entry + 12] = T / 4, -T / 4
    else:
        c[entry], c[entry + 6], c[entry + 12] = T**2 / 16, -(T**2) / 16, T**2 / 16
    return c


def test_one_frequency_per_axis_sees_only_K_minus_w2_M():
    """Per axis only K_ii - w_d^2 M_ii (w_d the prewarped frequency) is determined."""
    p, dp, ddp = excitation(PAPER_FREQUENCIES, PAPER_AMPLITUDES)
    paper = estimate_impedance(p, continuous_forces(p, dp, ddp, 0.003, seed=3), T)
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES)
    multi = estimate_impedance(p, continuous_forces(p, dp, ddp, 0.003, seed=3), T)
    for axis, entry in ((0, 0), (1, 3), (2, 5)):
        w = 2 * np.pi * PAPER_FREQUENCIES[axis][0]
        w_d2 = ((2 / T) * np.tan(w * T / 2)) ** 2
        cK, cM = eq16_coefficients(entry, "K"), eq16_coefficients(entry, "M")
        for est, tight in ((paper, True), (multi, False)):
            C = est.covariance
            var_K, var_M, cov_KM = cK @ C @ cK, cM @ C @ cM, cK @ C @ cM
            var_combination = (cK - w_d2 * cM) @ C @ (cK - w_d2 * cM)
            correlation = cov_KM / np.sqrt(var_K * var_M)
            if tight:
                assert correlation > 0.95
                assert var_combination < 0.1 * var_K
                assert np.sqrt(var_M) > 0.99 * DEFAULT_PRIOR_STD[2]
            else:
                assert abs(correlation) < 0.9
                assert np.sqrt(var_M) < 0.01 * DEFAULT_PRIOR_STD[2]


def test_reported_standard_errors_match_the_spread_over_noise_draws():
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=5.0)
    noise_free = continuous_forces(p, dp, ddp, 0.0, seed=0)
    rng = np.random.default_rng(11)
    draws, reported = [], []
    for _ in range(30):
        est = estimate_impedance(p, noise_free + 0.01 * rng.standard_normal(p.shape), T)
        draws.append(np.concatenate([est.K.ravel(), est.B.ravel(), est.M.ravel()]))
        reported.append(np.concatenate([est.K_std.ravel(), est.B_std.ravel(), est.M_std.ravel()]))
    ratio = np.std(draws, axis=0, ddof=1) / np.mean(reported, axis=0)
    assert np.all((ratio > 0.65) & (ratio < 1.35)), ratio.reshape(3, 9).round(2)


def test_weights_select_samples():
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=4.0)
    f = continuous_forces(p, dp, ddp, 0.003, seed=4)
    f_corrupt = f.copy()
    f_corrupt[2000:2100] += 5.0
    weights = np.ones(p.shape[0])
    weights[2000:2102] = 0.0
    clean = estimate_impedance(p[:2000], f[:2000], T)
    masked = estimate_impedance(p, f_corrupt, T, weights=weights)
    assert relative_error(masked.K, K_TRUE) < 0.02
    assert relative_error(masked.K, K_TRUE) < relative_error(clean.K, K_TRUE) * 2
    assert relative_error(estimate_impedance(p, f_corrupt, T).K, K_TRUE) > 0.05


# -- bad input ------------------------------------------------------------------------


GOOD_P = np.zeros((50, 3)) + np.linspace(0, 1e-4, 50)[:, None] * [1, 2, 3]
GOOD_F = GOOD_P * 500.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(positions=np.zeros((50, 2))), "positions must have shape"),
        (dict(positions=np.zeros(50)), "positions must have shape"),
        (dict(forces=np.zeros((49, 3))), "forces must have the shape"),
        (dict(positions=np.where(np.arange(150).reshape(50, 3) == 7, np.nan, GOOD_P)),
         r"positions must be numbers without NaN, got an array of shape \(50, 3\) \(contains NaN at index \(2, 1\)\)"),
        (dict(forces=np.where(np.arange(150).reshape(50, 3) == 7, np.inf, GOOD_F)),
         r"forces must be finite, got an array of shape \(50, 3\) \(an infinity at index \(2, 1\)\)"),
        (dict(T=0.0), r"T \(sample period, s\) must be a positive finite number, got 0\.0$"),
        (dict(T=-1e-3), r"T \(sample period, s\) must be a positive finite number, got -0\.001$"),
        (dict(T=np.nan), r"T \(sample period, s\) must be a positive finite number, got nan$"),
        (dict(T="1ms"), r"T \(sample period, s\) must be a positive finite number, got '1ms'$"),
        (dict(positions=GOOD_P[:7], forces=GOOD_F[:7]), "at least 8 samples"),
        (dict(weights=-np.ones(50)), "weights must be non-negative"),
        (dict(weights=np.ones(49)), "weights must have shape"),
        (dict(weights=np.zeros(50)), "21 are needed"),
        (dict(weights=np.zeros(50), bias=False), "18 are needed"),
        (dict(bias_prior_std=0.0), "bias_prior_std"),
        (dict(weights=np.full(50, np.nan)),
         r"weights must be numbers without NaN, got an array of shape \(50,\) \(contains NaN at index \(0,\)\)"),
        (dict(prior_std=(1.0, 2.0)), "prior_std"),
        (dict(prior_std=(1.0, -2.0, 3.0)), "prior_std"),
        (dict(prior_std="weak"), "prior_std"),
        (dict(noise_lags=-1), "noise_lags"),
    ],
)
def test_estimate_impedance_rejects_bad_input(kwargs, match):
    args = dict(positions=GOOD_P, forces=GOOD_F, T=T)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        estimate_impedance(**args)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: bilinear_coefficients(np.eye(3), np.eye(3), 1.0, T), "common shape"),
        (lambda: bilinear_coefficients(1.0, np.nan, 1.0, T),
         r"B must be numbers without NaN, got nan \(contains NaN\)$"),
        (lambda: bilinear_coefficients(1.0, 1.0, 1.0, 0.0),
         r"T \(sample period, s\) must be a positive finite number, got 0\.0$"),
        (lambda: impedance_from_coefficients(1.0, 1.0, np.inf, T), r"A3 must be finite, got inf \(an infinity\)$"),
        (lambda: regressor(np.zeros(3), np.zeros(2), np.zeros(3)),
         r"p_km1 must have shape \(3,\), got \[0\.0, 0\.0\] \(shape \(2,\)\)"),
        (lambda: regressor(np.zeros(3), np.zeros(3), [0, np.nan, 0]),
         r"p_km2 must be numbers without NaN, got \[0, nan, 0\] \(contains NaN at index \(1,\)\)"),
        (lambda: theta_from_x(np.zeros(17)), r"x must have shape \(18,\), got an array of shape \(17,\)"),
        (lambda: x_from_theta(np.eye(3), np.arange(9.0).reshape(3, 3), np.eye(3)),
         r"A2 must be a finite symmetric \(3, 3\) matrix, got an array of shape \(3, 3\) "
         r"\(not symmetric: max \|A - A\.T\| = 4 > 1e-09 max \|A\|\)"),
        (lambda: x_from_theta(np.eye(3), np.eye(2), np.eye(3)),
         r"A2 must be a finite symmetric \(3, 3\) matrix, got \[\[1\.0, 0\.0\], \[0\.0, 1\.0\]\] \(shape \(2, 2\)\)"),
        (lambda: impedance_regressor(np.zeros(3), np.zeros(3), np.zeros(3), -1.0),
         r"T \(sample period, s\) must be a positive finite number, got -1\.0$"),
    ],
)
def test_helpers_reject_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# -- the ImpedanceModel block inside compiled diagrams ----------------------------------------

from palpate.blocks import Playback  # noqa: E402
from palpate.blocks.paper.impedance import ImpedanceModel  # noqa: E402
from palpate.diagrams import Diagram, DiagramError  # noqa: E402


def scipy_bilinear_forces(p, K, B, M, period):
    """Force of the Tustin-discretized impedance, entry by entry with scipy.signal.bilinear + lfilter."""
    f = np.zeros_like(p)
    for i in range(3):
        for j in range(3):
            num, den = signal.bilinear([M[i, j], B[i, j], K[i, j]], [1.0], fs=1.0 / period)
            f[:, i] += signal.lfilter(num, den, p[:, j])
    return f


def smooth_positions(n, seed=0):
    """Multi-sine that starts at rest (zero position and velocity): no jump for the model."""
    t = np.arange(n) * T
    p, _, _ = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=n * T, seed=seed)
    ramp = np.clip(t / 0.5, 0, 1) ** 3
    return (p - p[0]) * ramp[:, None]


def model_diagram(positions, dt=T, **model_kw):
    d = Diagram(dt=dt)
    d.add("pos", Playback(positions))
    d.add("env", ImpedanceModel(K_TRUE, B_TRUE, M_TRUE, **model_kw))
    d.connect("pos.y", "env.p")
    return d


def test_impedance_model_in_a_diagram_equals_scipy_lfilter():
    p = smooth_positions(3000)
    res = model_diagram(p).compile(log=["env.f"]).run(steps=p.shape[0])
    expected = scipy_bilinear_forces(p, K_TRUE, B_TRUE, M_TRUE, T)
    np.testing.assert_allclose(res["env.f"], expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_impedance_model_runs_at_its_own_rate():
    p = smooth_positions(1500)
    d = Diagram(dt=T / 4)
    d.add("pos", Playback(p, rate=4))
    d.add("env", ImpedanceModel(K_TRUE, B_TRUE, M_TRUE, rate=4))
    d.connect("pos.y", "env.p")
    res = d.compile(log=["env.f"]).run(steps=4 * p.shape[0])
    expected = scipy_bilinear_forces(p, K_TRUE, B_TRUE, M_TRUE, T)
    f = res["env.f"]
    np.testing.assert_allclose(f[::4], expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    np.testing.assert_array_equal(f[3::4], f[::4])


def test_impedance_model_parameters_change_without_recompiling():
    p = smooth_positions(1000)
    sim = model_diagram(p).compile(log=["env.f"])
    sim.run(steps=p.shape[0])
    sim.reset()
    sim.set_param("env.K", 2 * K_TRUE)
    res = sim.run(steps=p.shape[0])
    expected = scipy_bilinear_forces(p, 2 * K_TRUE, B_TRUE, M_TRUE, T)
    np.testing.assert_allclose(res["env.f"], expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_impedance_model_starts_at_rest_at_its_initial_position():
    p0 = np.array([1e-4, -2e-4, 3e-4])
    res = model_diagram(np.tile(p0, (200, 1)), initial_position=p0).compile(log=["env.f"]).run(steps=200)
    np.testing.assert_allclose(res["env.f"], np.tile(K_TRUE @ p0, (200, 1)), rtol=0, atol=1e-10)


def test_impedance_model_lti_matches_python_control():
    model = ImpedanceModel(K_TRUE, B_TRUE, M_TRUE)
    with pytest.raises(ValueError, match="needs the sample period"):
        model.lti()
    A, Bm, C, D, dt = model.lti(dt=T)
    assert dt == T
    sys = control.ss(A, Bm, C, D, dt)
    w = 2 * np.pi * np.array([0.5, 5.0, 50.0, 200.0])
    response = control.frequency_response(sys, w)
    w_d = (2 / T) * np.tan(w * T / 2)
    for n, wd in enumerate(w_d):
        expected = K_TRUE + 1j * wd * B_TRUE - wd**2 * M_TRUE
        np.testing.assert_allclose(response.complex[:, :, n], expected, rtol=1e-7, atol=1e-7 * np.abs(expected).max())
    p = smooth_positions(2000)
    sim = control.forced_response(sys, U=p.T)
    expected = scipy_bilinear_forces(p, K_TRUE, B_TRUE, M_TRUE, T)
    np.testing.assert_allclose(sim.outputs.T, expected, rtol=0, atol=1e-8 * np.abs(expected).max())


def test_impedance_model_lti_after_compile_uses_its_period():
    d = model_diagram(smooth_positions(10), dt=T / 2, rate=2)
    sim = d.compile(log=None)
    assert sim.block("env").lti()[4] == pytest.approx(T)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(K=np.eye(2)), r"K must be a scalar \(isotropic\) or a finite \(3, 3\) matrix"),
        (dict(B=np.full((3, 3), np.nan)),
         r"ImpedanceModel B must be numbers without NaN, got an array of shape \(3, 3\) "
         r"\(contains NaN at index \(0, 0\)\)"),
        (dict(M="heavy"), "M must be numeric"),
        (dict(initial_position=[0.0, 1.0]),
         r"initial_position \(m\) must be a scalar or 3 finite numbers, got \[0\.0, 1\.0\]"),
    ],
)
def test_impedance_model_rejects_bad_input(kwargs, match):
    args = dict(K=K_TRUE, B=B_TRUE, M=M_TRUE)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ImpedanceModel(**args)


def test_impedance_model_reports_unconnected_position():
    d = Diagram(dt=T)
    d.add("env", ImpedanceModel(K_TRUE))
    with pytest.raises(DiagramError, match="env.p"):
        d.compile()
