"""Recursive least squares and the impedance estimator, against independent references.

References: batch numpy.linalg.lstsq on the stacked (weighted) equations,
filterpy's KalmanFilter used as RLS (F = I, Q = 0, R = W^-1; fading memory
alpha^2 = 1/lambda for forgetting), and data of the continuous model
f = K p + B p' + M p'' with analytic derivatives.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from numba import njit

from palpate.blocks.estimation import RLS_SKIPPED_NONFINITE, RLS_UPDATED, rls_bounds, rls_update
from palpate.blocks.paper.impedance import impedance_regressor_into
from tests import impedance_data

T = 1e-3
K_TRUE = np.array([[600.0, 80.0, -40.0], [80.0, 400.0, 30.0], [-40.0, 30.0, 900.0]])
B_TRUE = np.array([[3.0, 0.5, -0.2], [0.5, 2.0, 0.3], [-0.2, 0.3, 4.0]])
M_TRUE = np.array([[0.02, 0.003, -0.002], [0.003, 0.015, 0.001], [-0.002, 0.001, 0.03]])
MULTI_FREQUENCIES = [[1.0, 3.7, 9.1, 21.3, 47.0], [1.3, 4.9, 11.7, 27.1, 43.0], [0.7, 6.1, 14.3, 33.0, 50.0]]
MULTI_AMPLITUDES = [[5e-5, 3e-5, 2e-5, 1e-5, 1e-5]] * 3
LOWER = [(0, 0), (1, 0), (2, 0), (1, 1), (2, 1), (2, 2)]


def random_problem(n_steps, n_params, n_outputs, seed, noise=0.1):
    rng = np.random.default_rng(seed)
    theta_true = rng.standard_normal(n_params) * 3
    h = rng.standard_normal((n_steps, n_outputs, n_params))
    w = rng.uniform(0.5, 2.0, (n_steps, n_outputs))
    z = np.einsum("kij,j->ki", h, theta_true) + noise * rng.standard_normal((n_steps, n_outputs)) / np.sqrt(w)
    return h, z, w


def run_rls(h, z, w, P0, lam=1.0, p_cap=None):
    n_params = h.shape[2]
    theta = np.zeros(n_params)
    P = P0.copy()
    g = np.zeros(n_params)
    innovation = np.zeros(h.shape[1])
    cap = np.full(n_params, np.inf) if p_cap is None else p_cap
    scale, bounds, work = np.diag(P0).copy(), rls_bounds(P0, np.diag(P0)), np.zeros((P0.shape[0] + 3, P0.shape[0]))
    for k in range(h.shape[0]):
        flag = rls_update(theta, P, h[k], z[k], w[k], lam, cap, scale, bounds, g, innovation, work)
        assert flag == RLS_UPDATED
    return theta, P


def batch_reference(h, z, w):
    """Weighted batch least squares by numpy.linalg.lstsq: (theta, the covariance (H^T W H)^-1)."""
    n = h.shape[-1]
    sqrt_w = np.sqrt(w).reshape(-1)
    H = h.reshape(-1, n) * sqrt_w[:, None]
    return np.linalg.lstsq(H, z.reshape(-1) * sqrt_w, rcond=None)[0], np.linalg.inv(H.T @ H)


def test_rls_equals_batch_weighted_least_squares():
    h, z, w = random_problem(400, 7, 3, seed=1)
    theta, P = run_rls(h, z, w, 1e8 * np.eye(7))
    batch, covariance = batch_reference(h, z, w)
    np.testing.assert_allclose(theta, batch, rtol=1e-6, atol=1e-6 * np.abs(batch).max())
    np.testing.assert_allclose(P, covariance, rtol=1e-6, atol=1e-9 * np.abs(P).max())
    assert np.array_equal(P, P.T)


@pytest.mark.parametrize("lam", [1.0, 0.98])
def test_rls_equals_filterpy_kalman_filter_as_rls(lam):
    h, z, w = random_problem(300, 5, 2, seed=2)
    P0 = np.diag([10.0, 20.0, 5.0, 100.0, 1.0])
    kf = KalmanFilter(dim_x=5, dim_z=2)
    kf.x = np.zeros((5, 1))
    kf.P = P0.copy()
    kf.F = np.eye(5)
    kf.Q = np.zeros((5, 5))
    kf.alpha = 1.0 / np.sqrt(lam)
    theta = np.zeros(5)
    P = P0.copy()
    g, innovation = np.zeros(5), np.zeros(2)
    cap = np.full(5, np.inf)
    scale, bounds, work = np.diag(P0).copy(), rls_bounds(P0, np.diag(P0)), np.zeros((P0.shape[0] + 3, P0.shape[0]))
    for k in range(h.shape[0]):
        kf.predict()
        kf.update(z[k][:, None], R=np.diag(1.0 / w[k]), H=h[k])
        rls_update(theta, P, h[k], z[k], w[k], lam, cap, scale, bounds, g, innovation, work)
        np.testing.assert_allclose(innovation, kf.y.ravel(), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(theta, kf.x.ravel(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(P, kf.P, rtol=1e-8, atol=1e-12 * np.abs(P).max())


def test_forgetting_equals_exponentially_weighted_batch():
    lam = 0.97
    h, z, w = random_problem(200, 4, 2, seed=3)
    n = h.shape[0]
    theta, _ = run_rls(h, z, w, 1e9 * np.eye(4), lam=lam)
    age_weight = lam ** (n - 1 - np.arange(n))
    sqrt_w = np.sqrt(w * age_weight[:, None]).reshape(-1)
    batch = np.linalg.lstsq(h.reshape(-1, 4) * sqrt_w[:, None], z.reshape(-1) * sqrt_w, rcond=None)[0]
    np.testing.assert_allclose(theta, batch, rtol=1e-6)


def test_nonfinite_measurements_are_skipped_and_flagged():
    h, z, w = random_problem(3, 4, 2, seed=4)
    theta = np.array([1.0, 2.0, 3.0, 4.0])
    P = np.eye(4) * 5.0
    g, innovation = np.zeros(4), np.full(2, -7.0)
    cap = np.full(4, np.inf)
    for bad in ("z", "h", "w"):
        hh, zz, ww = h[0].copy(), z[0].copy(), w[0].copy()
        {"z": zz, "h": hh, "w": ww}[bad].flat[1] = np.nan if bad != "w" else np.inf
        theta_before, P_before = theta.copy(), P.copy()
        assert rls_update(theta, P, hh, zz, ww, 0.9, cap, np.full(4, 5.0), np.array([1.0, 1.0, 0.0]), g, innovation,
                          np.zeros((7, 4))) == RLS_SKIPPED_NONFINITE
        np.testing.assert_array_equal(theta, theta_before)
        np.testing.assert_array_equal(P, P_before)
        np.testing.assert_array_equal(innovation, [-7.0, -7.0])


def test_zero_weight_rows_carry_no_information():
    h, z, w = random_problem(50, 3, 2, seed=5)
    w[:, 1] = 0.0
    z[:, 1] = 1e6
    theta, P = run_rls(h, z, w, 1e8 * np.eye(3))
    theta_first_rows, _ = run_rls(h[:, :1], z[:, :1], w[:, :1], 1e8 * np.eye(3))
    np.testing.assert_allclose(theta, theta_first_rows, rtol=1e-12)


# -- long run with poor excitation ---------------------------------------------------


@njit(cache=True)
def poorly_excited_run(n_steps, lam, p_cap, P0, seed):
    """18-parameter impedance RLS, one 1 Hz sine on x only; returns (P, theta, max diag seen)."""
    np.random.seed(seed)
    theta = np.zeros(18)
    P = P0.copy()
    h = np.zeros((3, 18))
    g = np.zeros(18)
    innovation = np.zeros(3)
    z = np.zeros(3)
    w = np.full(3, 1.0 / (16 * 0.01**2))
    q_true = np.zeros(18)
    q_true[0], q_true[3], q_true[5] = 600.0, 400.0, 900.0
    p = np.zeros((3, 3))
    scale = np.diag(P0).copy()
    bounds = np.array([1.0, 1.0, 0.0])
    work = np.zeros((21, 18))
    max_diag = 0.0
    for k in range(n_steps):
        p[2, :] = p[1, :]
        p[1, :] = p[0, :]
        p[0, 0] = 5e-5 * np.sin(2 * np.pi * 1.0 * k * T)
        impedance_regressor_into(p[0], p[1], p[2], T, h)
        for i in range(3):
            acc = 0.0
            for j in range(18):
                acc += h[i, j] * q_true[j]
            z[i] = acc + 0.04 * np.random.standard_normal()
        rls_update(theta, P, h, z, w, lam, p_cap, scale, bounds, g, innovation, work)
        for j in range(18):
            if not P[j, j] <= max_diag:
                max_diag = P[j, j]
    return P, theta, max_diag


def test_million_poorly_excited_updates_keep_P_symmetric_positive_definite():
    prior = np.repeat([1e5**2, 1e3**2, 0.1**2], 6)
    P0 = np.diag(prior)
    P, theta, max_diag = poorly_excited_run(1_000_000, 0.99, prior.copy(), P0, 7)
    assert np.array_equal(P, P.T)
    assert np.all(np.isfinite(theta)) and np.all(np.isfinite(P))
    np.linalg.cholesky(P)
    assert np.linalg.eigvalsh(P).min() > 0
    assert np.all(np.diag(P) <= prior * (1 + 1e-12))
    assert max_diag <= prior.max() * (1 + 1e-12)
    assert abs(theta[0] - 600.0) < 4 * np.sqrt(P[0, 0])


def test_without_the_cap_forgetting_winds_up():
    prior = np.repeat([1e5**2, 1e3**2, 0.1**2], 6)
    _, _, max_diag = poorly_excited_run(100_000, 0.99, np.full(18, np.inf), np.diag(prior), 7)
    assert not max_diag < 1e100


def test_long_run_without_forgetting_stays_positive_definite():
    prior = np.repeat([1e5**2, 1e3**2, 0.1**2], 6)
    P, theta, _ = poorly_excited_run(300_000, 1.0, prior.copy(), np.diag(prior), 8)
    assert np.array_equal(P, P.T)
    np.linalg.cholesky(P)
    assert np.all(np.isfinite(theta))
    assert abs(theta[0] - 600.0) < 4 * np.sqrt(P[0, 0])


# -- the blocks inside compiled diagrams ---------------------------------------------------

from palpate.blocks import Block, Playback, Sine  # noqa: E402
from palpate.blocks.estimation import RLS
from palpate.blocks.paper.estimation import ImpedanceEstimator  # noqa: E402
from palpate.blocks.paper.impedance import ImpedanceModel  # noqa: E402
from palpate.diagrams import Diagram, DiagramError  # noqa: E402


@njit(cache=True)
def _nan_at_output(k, x, u, p, y):
    bad = False
    for j in range(p.size):
        if k == p[j]:
            bad = True
    for i in range(y.size):
        y[i] = np.nan if bad else u[i]


class NaNAt(Block):
    """Passes its input through, except at the given ticks, where it outputs NaN."""

    output = staticmethod(_nan_at_output)

    def __init__(self, ticks, **kw):
        super().__init__(**kw)
        self.declare_param("ticks", np.asarray(ticks, dtype=float))
        self.declare_input("u")
        self.declare_output("y")


def test_rls_block_in_a_diagram_equals_lstsq_and_counts_nan_samples():
    h, z, w = random_problem(300, 6, 2, seed=9)
    bad_ticks = [10, 11, 150]
    d = Diagram(dt=0.01)
    d.add("h", Playback(h.reshape(300, 12)))
    d.add("z", Playback(z))
    d.add("holes", NaNAt(bad_ticks))
    d.add("rls", RLS(6, 2, initial_covariance=1e8, weights=[1.0, 2.0]))
    d.connect("h.y", "rls.h")
    d.connect("z.y", "holes.u")
    d.connect("holes.y", "rls.z")
    res = d.compile(log=["rls.theta", "rls.skipped", "rls.P_diag"]).run(steps=301)
    keep = np.setdiff1d(np.arange(300), bad_ticks)
    sqrt_w = np.sqrt(np.tile([1.0, 2.0], (keep.size, 1))).reshape(-1)
    H = h[keep].reshape(-1, 6) * sqrt_w[:, None]
    batch = np.linalg.lstsq(H, z[keep].reshape(-1) * sqrt_w, rcond=None)[0]
    np.testing.assert_allclose(res["rls.theta"][-1], batch, rtol=1e-6)
    np.testing.assert_allclose(res["rls.P_diag"][-1], np.diag(np.linalg.inv(H.T @ H)), rtol=1e-6)
    assert res["rls.skipped"][-1, 0] == 3
    assert res["rls.skipped"][12, 0] == 2


def excitation(frequencies, amplitudes, duration=20.0, seed=0):
    return impedance_data.excitation(frequencies, amplitudes, np.arange(int(round(duration / T))) * T, seed)


def estimator_diagram(p, f, nan_ticks=(-1,), **estimator_kw):
    """Playback(p) -> est.p, Playback(f) -> NaNAt(nan_ticks) -> est.f (one set of kinds for every test)."""
    d = Diagram(dt=T)
    d.add("pos", Playback(p))
    d.add("force", Playback(f))
    d.add("holes", NaNAt(nan_ticks))
    d.add("est", ImpedanceEstimator(T, **estimator_kw))
    d.connect("pos.y", "est.p")
    d.connect("force.y", "holes.u")
    d.connect("holes.y", "est.f")
    return d


def relative_error(estimate, truth):
    return np.abs(estimate - truth).max() / np.abs(truth).max()


def kron_regression(p):
    """Stacked q-regressor built independently: psi^T = phi^T kron I3 (Eq. 7), the symmetry map
    of Eq. (8)-(9), and x = J q of Eq. (B3)."""
    kept = [1, 2, 3, 5, 6, 9, 10, 11, 12, 14, 15, 18, 19, 20, 21, 23, 24, 27]
    twin = {9 * n + 4: 9 * n + 2 for n in range(3)} | {9 * n + 7: 9 * n + 3 for n in range(3)}
    twin |= {9 * n + 8: 9 * n + 6 for n in range(3)}
    S = np.zeros((27, 18))
    for i in range(1, 28):
        S[i - 1, kept.index(twin.get(i, i))] = 1.0
    J = np.zeros((18, 18))
    for i in range(6):
        J[i, [i, 6 + i, 12 + i]] = [1.0, 2.0 / T, 4.0 / T**2]
        J[6 + i, [i, 12 + i]] = [2.0, -8.0 / T**2]
        J[12 + i, [i, 6 + i, 12 + i]] = [1.0, -2.0 / T, 4.0 / T**2]
    phi = np.hstack([p[2:], p[1:-1], p[:-2]])
    psi_T = np.einsum("ka,ij->kiaj", phi, np.eye(3)).reshape(-1, 3, 27)
    return (psi_T @ S @ J).reshape(-1, 18)


def test_estimator_recovers_K_from_the_impedance_model_driven_by_sines():
    d = Diagram(dt=T)
    d.add("exc", Sine(amplitude=5e-5, frequency=[0.8, 0.9, 1.0]))
    d.add("env", ImpedanceModel(K_TRUE, B_TRUE, M_TRUE))
    d.add("est", ImpedanceEstimator(T))
    d.connect("exc.y", "env.p", "est.p")
    d.connect("env.f", "est.f")
    res = d.compile(log=["est.K", "est.B", "est.converged", "est.M_std", "est.updates"]).run(duration=20.0)
    K = res["est.K"][-1].reshape(3, 3)
    assert np.array_equal(K, K.T)
    assert relative_error(K, K_TRUE) < 0.005
    assert relative_error(res["est.B"][-1].reshape(3, 3), B_TRUE) < 0.01
    assert res["est.converged"][-1, 0] == 1.0
    first = np.argmax(res["est.converged"][:, 0] > 0)
    assert 2000 <= first <= 5000
    assert np.all(res["est.M_std"][-1].reshape(3, 3).diagonal() > 0.99 * 0.1)
    assert res["est.updates"][-1, 0] == 20000 - 1 - 2


@pytest.mark.parametrize("noise_std, with_bias", [(0.003, True), (0.01, True), (0.01, False)])
def test_estimator_on_continuous_model_data_matches_batch_reference(noise_std, with_bias):
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES)
    rng = np.random.default_rng(20)
    f = p @ K_TRUE.T + dp @ B_TRUE.T + ddp @ M_TRUE.T + noise_std * rng.standard_normal(p.shape)
    res = estimator_diagram(p, f, force_noise_std=noise_std, with_bias=with_bias).compile(
        log=["est.K", "est.B", "est.M", "est.bias"]).run(steps=p.shape[0] + 1)
    K, B, M = (res[f"est.{n}"][-1].reshape(3, 3) for n in "KBM")
    assert relative_error(K, K_TRUE) < 0.05
    assert relative_error(B, B_TRUE) < 0.05
    assert relative_error(M, M_TRUE) < 0.05
    # the batch reference: the same weighted, regularized least squares, with the bias columns 4 I
    w = 1.0 / (16 * noise_std**2)
    H = kron_regression(p)
    prior = np.repeat([1e5, 1e3, 0.1], 6)
    if with_bias:
        H = np.hstack([H, np.tile(4.0 * np.eye(3), (p.shape[0] - 2, 1))])
        prior = np.r_[prior, np.full(3, 10.0)]
    A = np.vstack([H * np.sqrt(w), np.diag(1.0 / prior)])
    b = np.concatenate([(f[2:] + 2 * f[1:-1] + f[:-2]).reshape(-1) * np.sqrt(w), np.zeros(prior.size)])
    q = np.linalg.lstsq(A, b, rcond=None)[0]
    for n, est in enumerate((K, B, M)):
        reference = np.array([est[r, c] for r, c in LOWER])
        np.testing.assert_allclose(reference, q[6 * n : 6 * n + 6], rtol=1e-6, atol=1e-7 * np.abs(q[6 * n : 6 * n + 6]).max())
    bias = res["est.bias"][-1]
    np.testing.assert_allclose(bias, q[18:] if with_bias else 0.0, atol=1e-7)


def test_estimator_finds_the_preload_within_5_percent():
    # a probe pressing with a preload f_0 while excited about its operating point: f = K p + B p' + f_0
    p, dp, ddp = excitation([[0.8], [0.9], [1.0]], [[5e-5]] * 3, duration=8.0)
    preload = np.array([0.02, -0.015, 0.45])  # N, mostly along the normal
    rng = np.random.default_rng(22)
    f = p @ K_TRUE.T + dp @ B_TRUE.T + ddp @ M_TRUE.T + preload + 0.01 * rng.standard_normal(p.shape)
    res = estimator_diagram(p, f, force_noise_std=0.01).compile(
        log=["est.bias", "est.bias_std", "est.K"]).run(steps=p.shape[0] + 1)
    bias, std = res["est.bias"][-1], res["est.bias_std"][-1]
    assert np.all(np.abs(bias - preload) <= 0.05 * np.abs(preload).max())
    assert abs(bias[2] - preload[2]) <= 0.05 * preload[2]
    assert np.all(std > 0) and np.all(np.abs(bias - preload) < 5 * std + 1e-4)
    assert relative_error(res["est.K"][-1].reshape(3, 3), K_TRUE) < 0.02
    # without the bias the same data bend K: the preload has nowhere else to go
    off = estimator_diagram(p, f, force_noise_std=0.01, with_bias=False).compile(log=["est.K", "est.bias"]).run(
        steps=p.shape[0] + 1)
    assert np.all(off["est.bias"][-1] == 0.0)
    assert relative_error(off["est.K"][-1].reshape(3, 3), K_TRUE) > 2 * relative_error(res["est.K"][-1].reshape(3, 3), K_TRUE)


def test_estimator_standard_deviations_match_the_spread_over_noise_draws():
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=10.0)
    f0 = p @ K_TRUE.T + dp @ B_TRUE.T + ddp @ M_TRUE.T
    rng = np.random.default_rng(21)
    sim = estimator_diagram(p, f0, force_noise_std=0.01).compile(log=None)
    names = ["est.K", "est.B", "est.M", "est.K_std", "est.B_std", "est.M_std"]
    draws, reported = [], []
    for _ in range(30):
        sim.reset()
        sim.set_param("force.data", f0 + 0.01 * rng.standard_normal(p.shape))
        sim.run(steps=p.shape[0] + 1, log=None)
        values = [sim.read(n) for n in names]
        draws.append(np.concatenate(values[:3]))
        reported.append(np.concatenate(values[3:]))
    ratio = np.std(draws, axis=0, ddof=1) / np.mean(reported, axis=0)
    assert np.all((ratio > 0.65) & (ratio < 1.35)), ratio.reshape(3, 9).round(2)


def test_estimator_skips_and_counts_nan_samples():
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=5.0)
    f = p @ K_TRUE.T + dp @ B_TRUE.T + ddp @ M_TRUE.T
    d = estimator_diagram(p, f, nan_ticks=[100, 2000, 2001, 4000])
    res = d.compile(log=["est.K", "est.skipped", "est.updates"]).run(steps=p.shape[0] + 1)
    assert res["est.skipped"][-1, 0] == 4
    # 4 NaN samples cut the record into 4 runs; each run spends 2 samples on history
    assert res["est.updates"][-1, 0] == p.shape[0] - 4 - 4 * 2
    assert np.all(np.isfinite(res["est.K"]))
    assert relative_error(res["est.K"][-1].reshape(3, 3), K_TRUE) < 0.01


def test_estimator_reset_input_restarts_the_estimate():
    p, dp, ddp = excitation(MULTI_FREQUENCIES, MULTI_AMPLITUDES, duration=4.0)
    f = p @ K_TRUE.T + dp @ B_TRUE.T + ddp @ M_TRUE.T
    reset = np.zeros((p.shape[0], 1))
    reset[2000] = 1.0
    d = estimator_diagram(p, 3 * f, with_reset=True)
    d.add("reset", Playback(reset))
    d.connect("reset.y", "est.reset")
    sim = d.compile(log=["est.K", "est.updates"])
    sim.set_param("force.data", np.where(np.arange(p.shape[0])[:, None] < 2000, f, 3 * f))
    res = sim.run(steps=p.shape[0] + 1)
    assert res["est.updates"][2001, 0] == 0
    assert res["est.updates"][-1, 0] == p.shape[0] - 2000 - 2
    assert relative_error(res["est.K"][1999].reshape(3, 3), K_TRUE) < 0.01
    assert relative_error(res["est.K"][-1].reshape(3, 3), 3 * K_TRUE) < 0.01


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(T=0.0), "T .sample period"),
        (dict(T=np.nan), "T .sample period"),
        (dict(rate=2), "give T, not rate"),
        (dict(force_noise_std=-0.01), "force_noise_std"),
        (dict(prior_std=(1.0, 2.0)), "prior_std"),
        (dict(forgetting=1.5), r"forgetting must be a finite number in \(0, 1\] \(1 = no forgetting\), got 1\.5"),
        (dict(initial=(np.eye(3), np.eye(3))), "initial must be"),
        (dict(initial=(np.arange(9.0).reshape(3, 3), 0.0, 0.0)),
         r"initial K must be a scalar or a finite symmetric \(3, 3\) matrix, got an array of shape \(3, 3\) "
         r"\(not symmetric: max \|A - A\.T\| = 4 > 1e-09 max \|A\|\)"),
        (dict(covariance_cap=np.ones(5)), "covariance_cap must have 1, 18 or 21"),
        (dict(bias_prior_std=0.0), "bias_prior_std"),
        (dict(initial_bias=[1.0, 2.0]), r"initial_bias \(N\) must be a scalar or 3 finite numbers, got \[1\.0, 2\.0\]"),
    ],
)
def test_estimator_rejects_bad_input(kwargs, match):
    args = dict(T=T)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ImpedanceEstimator(**args)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_params=0), "n_params must be an integer >= 1, got 0"),
        (dict(n_outputs=2.5), "n_outputs must be an integer >= 1, got 2.5"),
        (dict(initial_covariance=-np.eye(3)), r"initial_covariance must be .* positive definite matrix, got .* "
                                               r"\(smallest eigenvalue -1\)"),
        (dict(initial_covariance=np.ones((2, 2))),
         r"RLS initial_covariance must be a scalar, its diagonal \(3,\) or a \(3, 3\) symmetric positive definite "
         r"matrix, got \[\[1\.0, 1\.0\], \[1\.0, 1\.0\]\] \(shape \(2, 2\)\)"),
        (dict(weights=[1.0, -1.0]), "weights must be non-negative"),
        (dict(forgetting=0.0), r"RLS forgetting must be a finite number in \(0, 1\] \(1 = no forgetting\), got 0\.0"),
        (dict(initial_estimate=[1.0, 2.0]), r"RLS initial_estimate must be a scalar or 3 numbers, got \[1\.0, 2\.0\]"),
    ],
)
def test_rls_block_rejects_bad_input(kwargs, match):
    args = dict(n_params=3, n_outputs=2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        RLS(**args)


def test_estimator_period_must_fit_the_diagram():
    d = estimator_diagram(np.zeros((10, 3)), np.zeros((10, 3)))
    d.blocks["est"] = ImpedanceEstimator(1.5 * T)
    with pytest.raises(DiagramError, match="not an integer multiple"):
        d.compile()


# -- positive definite under any excitation (issue 19 item 7) ---------------------------------
#
# Each case runs 10^7 updates in a compiled loop. Before the eigenvalue floor: the constant
# regressor made P indefinite (smallest eigenvalue -3e-10 against 1e6, Cholesky failing within
# 10^5 updates); covariance_cap=inf let P reach inf; one-axis excitation took the scaled
# covariance of the impedance estimator to a condition number of 1e13.

from palpate.blocks import Constant  # noqa: E402
from palpate.blocks.estimation import RLS_OVERFLOW, RLS_VARIANCE_LIMIT, RLSOverflowError  # noqa: E402
from palpate.diagrams import SimulationError  # noqa: E402

H_CONSTANT = 1e8 * np.array([1.0, 1.37, 1.74, 2.11])


@njit(cache=True)
def constant_regressor_run(n_steps, lam, p_cap, P0, bounds, n_snapshots, seed):
    """RLS on z = h theta + v with h = 1e8 x a constant row, unit noise; P at n_snapshots times, theta, overflows."""
    np.random.seed(seed)
    n = P0.shape[0]
    theta = np.zeros(n)
    P = P0.copy()
    scale = np.zeros(n)
    for j in range(n):
        scale[j] = P0[j, j]
    h = np.zeros((1, n))
    h[0, :] = H_CONSTANT
    truth = h[0].sum()
    z, w = np.zeros(1), np.ones(1)
    g, innovation, work = np.zeros(n), np.zeros(1), np.zeros((n + 3, n))
    snapshots = np.zeros((n_snapshots, n, n))
    every = n_steps // n_snapshots
    overflows = 0
    first_overflow = -1
    for k in range(n_steps):
        z[0] = truth + np.random.standard_normal()
        if rls_update(theta, P, h, z, w, lam, p_cap, scale, bounds, g, innovation, work) == RLS_OVERFLOW:
            overflows += 1
            if first_overflow < 0:
                first_overflow = k
        if (k + 1) % every == 0:
            snapshots[(k + 1) // every - 1] = P
    return snapshots, theta, overflows, first_overflow


def scaled_condition(P, scale):
    d = np.sqrt(scale)
    eig = np.linalg.eigvalsh(P / np.outer(d, d))
    return eig[-1] / eig[0], eig[0]


def test_constant_huge_regressor_with_forgetting_keeps_P_positive_definite_for_1e7_updates():
    P0 = 1e6 * np.eye(4)
    snapshots, theta, overflows, _ = constant_regressor_run(10**7, 0.99, np.diag(P0).copy(), P0,
                                                            rls_bounds(P0, np.diag(P0)), 10, 3)
    for P in snapshots:
        assert np.array_equal(P, P.T)
        np.linalg.cholesky(P)
        cond, smallest = scaled_condition(P, np.diag(P0))
        assert smallest > 0 and cond < 1e12
    assert overflows == 0
    # the one direction the data see is estimated to a few noise stds; the others keep their prior
    assert abs(H_CONSTANT @ theta - H_CONSTANT.sum()) < 5.0
    assert np.all(np.diag(snapshots[-1]) <= 1e6 * (1 + 1e-12))


def test_infinite_covariance_cap_reports_the_overflow_instead_of_reaching_inf():
    P0 = 1e6 * np.eye(4)
    snapshots, theta, overflows, first = constant_regressor_run(10**7, 0.99, np.full(4, np.inf), P0,
                                                                rls_bounds(P0, np.diag(P0)), 10, 3)
    assert np.all(np.isfinite(snapshots)) and np.all(np.isfinite(theta))
    assert np.max(np.diag(snapshots[-1])) <= RLS_VARIANCE_LIMIT * 1e6 * (1 + 1e-12)
    # forgetting reaches the limit after log(1e150) / log(1/0.99) = 34,370 updates, then is held there
    assert 34000 < first < 35000
    assert overflows == 10**7 - first
    for P in snapshots:
        assert np.array_equal(P, P.T)
        np.linalg.cholesky(P)
        assert scaled_condition(P, np.diag(P0))[0] < 1e12


def constant_rls_diagram(**rls_kw):
    d = Diagram(dt=0.01)
    d.add("h", Constant(H_CONSTANT))
    d.add("z", Constant([H_CONSTANT.sum()]))
    d.add("rls", RLS(4, 1, initial_covariance=1e6, forgetting=0.99, covariance_cap=np.inf, **rls_kw))
    d.connect("h.y", "rls.h")
    d.connect("z.y", "rls.z")
    return d


def test_rls_block_with_infinite_cap_raises_a_clear_overflow_error_or_counts_it():
    sim = constant_rls_diagram().compile(log=None)
    with pytest.raises(SimulationError, match="RLS: the covariance reached its overflow limit.*covariance_cap=inf"
                                              ".*on_overflow='hold'") as info:
        sim.run(steps=100_000)
    assert isinstance(info.value.__cause__, RLSOverflowError)
    assert 34000 < sim.k < 35000
    held = constant_rls_diagram(on_overflow="hold").compile(log=["rls.overflow"])
    res = held.run(steps=100_000)
    assert res["rls.overflow"][-1, 0] == 100_000 - 1 - (34376 - 1)
    P = held.get_state("rls.P")
    assert np.all(np.isfinite(P)) and np.array_equal(P, P.T)
    np.linalg.cholesky(P)


def one_axis_estimator(**kw):
    d = Diagram(dt=T)
    d.add("exc", Sine(amplitude=[5e-5, 0.0, 0.0], frequency=1.0))
    d.add("env", ImpedanceModel(K_TRUE, B_TRUE, M_TRUE))
    d.add("est", ImpedanceEstimator(T, **kw))
    d.connect("exc.y", "env.p", "est.p")
    d.connect("env.f", "est.f")
    return d


def test_impedance_estimator_under_one_axis_excitation_keeps_its_condition_below_1e12_for_1e7_updates():
    sim = one_axis_estimator().compile(log=None)
    est = sim.block("est")
    conditions = []
    for _ in range(10):
        sim.run(steps=10**6, log=None, progress=False)
        P_s = sim.get_state("est.P_scaled")
        assert np.array_equal(P_s, P_s.T)
        np.linalg.cholesky(P_s)
        eig = np.linalg.eigvalsh(P_s)
        assert eig[0] > 0
        conditions.append(eig[-1] / eig[0])
        # the unscaled covariance is P_scaled with the parameter scales put back (the output is one update older)
        P = est.covariance(sim.get_state("est"))
        np.testing.assert_allclose(np.sqrt(np.diag(P)[:6]), sim.read("est.K_std")[[0, 3, 6, 4, 7, 8]], rtol=1e-6)
    assert max(conditions) < 1e12, conditions
    assert sim.read("est.updates")[0] == 10**7 - 1 - 2
    # the excited row of K is still estimated (the bilinear model is exact for this data)
    K = sim.read("est.K").reshape(3, 3)
    assert np.all(np.isfinite(K)) and abs(K[0, 0] - K_TRUE[0, 0]) < 0.01 * K_TRUE[0, 0]


def test_impedance_estimator_with_infinite_cap_raises_on_overflow_or_counts_it():
    sim = one_axis_estimator(forgetting=0.99, covariance_cap=np.inf).compile(log=None)
    with pytest.raises(SimulationError, match="ImpedanceEstimator: the covariance reached its overflow limit"):
        sim.run(steps=40_000, progress=False)
    assert 34_000 < sim.k < 35_000
    held = one_axis_estimator(forgetting=0.99, covariance_cap=np.inf, on_overflow="hold").compile(
        log=["est.overflow", "est.K_std"])
    res = held.run(steps=40_000, progress=False)
    assert 5_000 < res["est.overflow"][-1, 0] < 6_000
    assert np.all(np.isfinite(res["est.K_std"])) and np.all(np.isfinite(held.get_state("est.P_scaled")))


@njit(cache=True)
def stress_run(n_steps, P0, lam, seed, n_snapshots):
    """Random regressors whose columns span 1e-6 to 1e6 and switch between sparse and dense; P snapshots."""
    np.random.seed(seed)
    n = P0.shape[0]
    theta, P = np.zeros(n), P0.copy()
    scale = np.zeros(n)
    for j in range(n):
        scale[j] = P0[j, j]
    bounds = np.array([1.0, 1.0, 0.0])
    h, z, w = np.zeros((3, n)), np.zeros(3), np.full(3, 1e4)
    g, innovation, work = np.zeros(n), np.zeros(3), np.zeros((n + 3, n))
    col = np.zeros(n)
    for j in range(n):
        col[j] = 10.0 ** (12.0 * j / (n - 1) - 6.0)
    cap = np.full(n, np.inf)
    for j in range(n):
        cap[j] = P0[j, j]
    snapshots = np.zeros((n_snapshots, n, n))
    every = n_steps // n_snapshots
    for k in range(n_steps):
        dense = (k // 1000) % 3 == 0
        for i in range(3):
            for j in range(n):
                h[i, j] = col[j] * np.random.standard_normal() if dense or j % 3 == i else 0.0
            z[i] = np.random.standard_normal()
        rls_update(theta, P, h, z, w, lam, cap, scale, bounds, g, innovation, work)
        if (k + 1) % every == 0:
            snapshots[(k + 1) // every - 1] = P
    return snapshots


@pytest.mark.parametrize("lam", [1.0, 0.999])
def test_badly_scaled_switching_excitation_stays_positive_definite(lam):
    P0 = np.diag(10.0 ** np.linspace(-4, 8, 9))
    for P in stress_run(300_000, P0, lam, 11, 30):
        assert np.array_equal(P, P.T)
        np.linalg.cholesky(P)
        cond, smallest = scaled_condition(P, np.diag(P0))
        assert smallest > 0 and cond < 1e12


def test_long_well_posed_run_still_equals_batch_least_squares():
    # 10^5 three-row measurements: the scaled covariance falls 10^5-fold, uniformly; the floor never acts
    h, z, w = random_problem(100_000, 6, 3, seed=12)
    theta, P = run_rls(h, z, w, 1e8 * np.eye(6))
    batch, covariance = batch_reference(h, z, w)
    np.testing.assert_allclose(theta, batch, rtol=1e-9, atol=1e-9 * np.abs(batch).max())
    np.testing.assert_allclose(P, covariance, rtol=1e-7, atol=1e-9 * np.abs(P).max())


def test_an_overflow_without_forgetting_does_not_blame_forgetting():
    d = Diagram(dt=0.01)
    d.add("h", Constant([1e160, 1.0]))
    d.add("z", Constant([1.0]))
    d.add("rls", RLS(2, 1, initial_covariance=1e6))
    d.connect("h.y", "rls.h")
    d.connect("z.y", "rls.z")
    with pytest.raises(SimulationError, match=r"with no forgetting \(forgetting = 1\): h P h\^T overflowed") as info:
        d.compile(log=None).run(steps=3)
    assert "forgetting winds up" not in str(info.value)
    assert isinstance(info.value.__cause__, RLSOverflowError) and info.value.__cause__.forgetting == 1.0


# -- the in-kernel eigensolver of the floor's last resort (no LAPACK: the estimators export to C) ---------------

from palpate.blocks.estimation import _clip_eigenvalues, jacobi_eigen  # noqa: E402

EPS = np.finfo(np.float64).eps


def symmetric_cases(n, seed):
    """(kind, S) of order n: random, near-singular (eigenvalues 1e-17 to 1), repeated eigenvalues, diagonal."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, n))
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    near = 10.0 ** rng.uniform(-15.0, 0.0, n)
    near[0] = 1e-17
    repeated = np.resize(np.repeat(rng.standard_normal(max(1, n // 3)), 3), n)
    return [("random", 0.5 * (X + X.T)), ("near-singular", Q @ np.diag(near) @ Q.T),
            ("repeated", Q @ np.diag(repeated) @ Q.T), ("diagonal", np.diag(rng.standard_normal(n)))]


@pytest.mark.parametrize("n", range(1, 19))
def test_jacobi_eigen_equals_numpy_eigh_and_reconstructs_the_matrix(n):
    for seed in range(3):
        for kind, S in symmetric_cases(n, 100 * n + seed):
            S = 0.5 * (S + S.T)
            A, V = S.copy(), np.full((n, n), np.nan)
            sweeps = jacobi_eigen(A, V, np.ones(n))
            assert 0 <= sweeps <= 15, (kind, sweeps)
            norm = np.linalg.norm(S)
            # measured: within 7 eps ||S|| of LAPACK (orders 1-18), V diag V^T within 4 eps ||S|| of S
            np.testing.assert_allclose(np.sort(np.diag(A)), np.linalg.eigh(S)[0], rtol=0, atol=50 * EPS * norm,
                                       err_msg=kind)
            np.testing.assert_allclose(V @ np.diag(np.diag(A)) @ V.T, S, rtol=0, atol=50 * EPS * norm, err_msg=kind)
            np.testing.assert_allclose(V.T @ V, np.eye(n), rtol=0, atol=50 * EPS, err_msg=kind)
            off = A - np.diag(np.diag(A))
            assert np.array_equal(A, A.T) and np.linalg.norm(off) <= EPS * norm
            if kind == "diagonal":
                assert sweeps == 0 and np.array_equal(A, S) and np.array_equal(V, np.eye(n))


def test_jacobi_eigen_leaves_inactive_rows_alone_and_reports_the_sweep_cap():
    rng = np.random.default_rng(5)
    X = rng.standard_normal((7, 7))
    S = X + X.T
    active = np.array([1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0])
    on = active != 0
    A, V = S.copy(), np.full((7, 7), -3.0)
    assert jacobi_eigen(A, V, active) > 0
    np.testing.assert_allclose(np.sort(np.diag(A)[on]), np.linalg.eigvalsh(S[np.ix_(on, on)]), atol=50 * EPS * 30)
    assert np.array_equal(A[~on], S[~on]) and np.array_equal(A[:, ~on], S[:, ~on])
    assert np.all(V[~on] == -3.0) and np.all(V[:, ~on] == -3.0)
    # one sweep is not enough for a dense 7 x 7: -1, and what is left is still an orthogonal similarity of S
    A, V = S.copy(), np.zeros((7, 7))
    assert jacobi_eigen(A, V, np.ones(7), 1) == -1
    off = np.linalg.norm(A - np.diag(np.diag(A)))
    assert off > EPS * np.linalg.norm(S)
    np.testing.assert_allclose(V @ A @ V.T, S, atol=50 * EPS * np.linalg.norm(S))
    assert np.all(np.abs(np.sort(np.diag(A)) - np.linalg.eigvalsh(S)) <= off + 50 * EPS * np.linalg.norm(S))
    assert jacobi_eigen(np.full((3, 3), np.nan), np.zeros((3, 3)), np.ones(3)) == -1


def test_clipping_raises_only_the_small_eigenvalues_of_the_scaled_covariance_as_numpy_does():
    rng = np.random.default_rng(9)
    n = 8
    Q = np.linalg.qr(rng.standard_normal((n - 2, n - 2)))[0]
    S = Q @ np.diag([1.0, 0.3, 1e-13, 3e-14, 0.02, 1e-15]) @ Q.T
    c = 10.0 ** rng.uniform(-6, 6, n)
    c[[2, 5]] = 0.0  # fixed parameters: their rows and columns are zero and stay as they are
    on = c > 0
    P = np.zeros((n, n))
    P[np.ix_(on, on)] = S * np.sqrt(np.outer(c[on], c[on]))
    P = 0.5 * (P + P.T)
    root = np.where(on, 1.0 / np.sqrt(np.where(on, c, 1.0)), 0.0)
    level = 4e-12
    clipped = P.copy()
    _clip_eigenvalues(clipped, root, level, np.zeros((n, n)), np.zeros(n))
    lam, W = np.linalg.eigh(S)
    reference = W @ np.diag(np.maximum(lam, level)) @ W.T
    d = np.sqrt(c[on])
    got = clipped[np.ix_(on, on)] / np.outer(d, d)
    np.testing.assert_allclose(got, reference, rtol=0, atol=50 * EPS)
    np.testing.assert_allclose(np.linalg.eigvalsh(got), np.maximum(lam, level), rtol=0, atol=50 * EPS)
    assert np.array_equal(clipped, clipped.T)
    assert np.all(clipped[~on] == 0.0) and np.all(clipped[:, ~on] == 0.0)
    bad = P.copy()
    bad[0, 1] = bad[1, 0] = np.nan
    kept = bad.copy()
    _clip_eigenvalues(bad, root, level, np.zeros((n, n)), np.zeros(n))
    assert np.array_equal(bad, kept, equal_nan=True)


def test_the_floor_check_clips_three_lost_directions_by_jacobi_after_two_repairs():
    from palpate.blocks.estimation import RLS_FLOOR, rls_floor_check

    rng = np.random.default_rng(4)
    n = 10
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    lam = np.concatenate([[1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01], [1e-14, -2e-13, 3e-15]])  # three below the floor
    c = 10.0 ** rng.uniform(-3, 3, n)
    P = (Q @ np.diag(lam) @ Q.T) * np.sqrt(np.outer(c, c))
    P = 0.5 * (P + P.T)
    bounds = np.array([1.0, 1e-15, 0.0])
    repairs = rls_floor_check(P, c, bounds, Q[:, 7] * np.sqrt(c), np.zeros((n + 3, n)))
    assert repairs == 3  # two rank-one repairs, then the eigenvalues are clipped
    S = P / np.sqrt(np.outer(c, c))
    eig = np.linalg.eigvalsh(S)
    floor = RLS_FLOOR * bounds[0]
    assert np.array_equal(P, P.T) and bounds[1] == 2.0 * floor
    np.linalg.cholesky(P)
    assert eig[0] >= 2.0 * floor * (1 - 1e-3)
    # the well-determined directions keep their variances
    np.testing.assert_allclose(eig[3:], np.sort(lam[:7]), rtol=1e-9)
