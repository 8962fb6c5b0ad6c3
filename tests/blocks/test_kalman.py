"""KalmanFilter against filterpy (time-varying), python-control's dlqe (steady state), and its own invariants."""

import control
import numpy as np
import pytest
import scipy.signal
from filterpy.kalman import KalmanFilter as FilterpyKF

from palpate.blocks import Constant, KalmanFilter
from palpate.blocks.testing import run_block
from palpate.diagrams import Diagram, DiagramError

A = np.array([[1.0, 0.1, 0.0], [0.0, 0.95, 0.1], [0.0, -0.2, 0.9]])
B = np.array([[0.0], [0.1], [0.05]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
Q = np.diag([1e-4, 2e-4, 1e-3])
R = np.array([[0.01, 0.002], [0.002, 0.02]])
X0 = np.array([0.1, -0.2, 0.3])
P0 = np.diag([1.0, 2.0, 3.0])


def data(n, seed=1):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 1)), rng.normal(size=(n, 2))


def filterpy_run(u, z, D=None):
    f = FilterpyKF(dim_x=3, dim_z=2, dim_u=1)
    f.F, f.B, f.Q, f.R, f.x, f.P = A, B, Q, R, X0.copy(), P0.copy()
    xs, Ps, es = [], [], []
    u_prev = np.zeros(1)
    for k in range(len(z)):
        f.predict(u=u_prev)
        f.H = C
        zk = z[k] if D is None else z[k] - D @ u[k]
        f.update(zk)
        xs.append(f.x.copy())
        Ps.append(f.P.ravel().copy())
        es.append(f.y.copy())
        u_prev = u[k]
    return np.array(xs), np.array(Ps), np.array(es)


@pytest.mark.parametrize("with_d", [False, True])
def test_the_time_varying_filter_equals_filterpy_over_3000_ticks(with_d):
    u, z = data(3000)
    D = np.array([[0.3], [-0.1]]) if with_d else None
    run = run_block(KalmanFilter(A, B, C, Q, R, x0=X0, P0=P0, D=D), {"u": u, "z": z})
    xs, Ps, es = filterpy_run(u, z, D)
    scale = np.abs(xs).max(axis=0)
    assert np.max(np.abs(run.outputs["x"] - xs) / scale) < 1e-9
    assert np.max(np.abs(run.outputs["P"] - Ps)) < 1e-9 * np.abs(Ps).max()
    assert np.max(np.abs(run.outputs["innovation"] - es)) < 1e-9 * np.abs(es).max()


def test_z_feeds_through_and_u_only_with_d():
    kf = KalmanFilter(A, B, C, Q, R)
    assert kf.has_feedthrough("z", "x") and not kf.has_feedthrough("u", "x")
    assert not kf.has_feedthrough("z", "P")
    kf_d = KalmanFilter(A, B, C, Q, R, D=[[1.0], [0.0]])
    assert kf_d.has_feedthrough("u", "x") and kf_d.has_feedthrough("u", "innovation")
    assert "u" not in KalmanFilter(A, None, C, Q, R).inputs


def test_the_steady_state_gain_is_python_controls_dlqe():
    kf = KalmanFilter(A, B, C, Q, R, steady_state=True)
    L, P, _ = control.dlqe(A, np.eye(3), C, Q, R)       # predictor gain A K, prior covariance
    K = kf.gain()
    np.testing.assert_allclose(A @ K, L, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(K, P @ C.T @ np.linalg.inv(C @ P @ C.T + R), rtol=1e-9)
    u, z = data(400)
    run = run_block(kf, {"u": u, "z": z})
    x, expected = np.zeros(3), []
    u_prev = np.zeros(1)
    for k in range(400):
        prior = A @ x + B @ u_prev
        x = prior + K @ (z[k] - C @ prior)
        expected.append(x)
        u_prev = u[k]
    np.testing.assert_allclose(run.outputs["x"], expected, rtol=1e-12, atol=1e-13)
    assert run.states["P"].shape[1] == 0
    # and the time-varying filter converges to the same gain's covariance
    tv = run_block(KalmanFilter(A, B, C, Q, R), {"u": u, "z": z})
    np.testing.assert_allclose(tv.outputs["P"][-1], run.outputs["P"][-1], rtol=1e-6)


def test_the_covariance_stays_exactly_symmetric_and_psd_over_ten_million_ticks():
    # a stiff case: position and velocity, a tiny process noise, an accurate position sensor, a diffuse prior
    A2 = np.array([[1.0, 1e-3], [0.0, 0.999]])
    C2 = np.array([[1.0, 0.0]])
    d = Diagram(dt=1e-3)
    d.add("z", Constant(0.5))                  # P does not depend on the measurements' values
    d.add("kf", KalmanFilter(A2, None, C2, np.diag([1e-14, 1e-10]), 1e-8, P0=np.diag([1e2, 1e6])))
    d.connect("z.y", "kf.z")
    sim = d.compile(log=["kf.P"], log_every=1_000_000)
    res = sim.run(steps=10_000_000)
    rows = list(res["kf.P"]) + [sim.get_state("kf.P")]
    assert len(rows) >= 10 and all(np.isfinite(np.asarray(r)).all() for r in rows)
    for row in rows:
        P = np.asarray(row).reshape(2, 2)
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() >= -1e-12 * np.abs(P).max()


def test_from_model_takes_python_control_and_scipy_and_checks_the_period():
    sys = control.ss(A, B, C, 0, 0.01)
    u, z = data(50)
    ref = run_block(KalmanFilter(A, B, C, Q, R), {"u": u, "z": z}, dt=0.01).outputs["x"]
    for model in (sys, scipy.signal.dlti(A, B, C, np.zeros((2, 1)), dt=0.01)):
        kf = KalmanFilter.from_model(model, Q, R)
        np.testing.assert_array_equal(run_block(kf, {"u": u, "z": z}, dt=0.01).outputs["x"], ref)
    d = Diagram(dt=0.02)
    d.add("u", Constant(0.0))
    d.add("z", Constant([0.0, 0.0]))
    d.add("kf", KalmanFilter.from_model(sys, Q, R))
    d.connect("u.y", "kf.u")
    d.connect("z.y", "kf.z")
    with pytest.raises(DiagramError, match=r"'kf'.*KalmanFilter model dt must equal the block's period 0.02 s, got dt=0.01"):
        d.compile()
    with pytest.raises(ValueError, match="must be a discrete-time model"):
        KalmanFilter.from_model(control.ss(A, B, C, 0), Q, R)


@pytest.mark.parametrize("kw, match", [
    (dict(A=np.ones((2, 3))), "KalmanFilter A must be a non-empty square matrix"),
    (dict(B=np.ones((2, 1))), "KalmanFilter B must have 3 rows"),
    (dict(C=np.ones((2, 2))), "KalmanFilter C must have 3 columns"),
    (dict(Q=-np.eye(3)), r"KalmanFilter Q must be .*positive semi-definite.*smallest eigenvalue"),
    (dict(Q=np.array([[1, 2, 0], [0, 1, 0], [0, 0, 1.0]])), r"KalmanFilter Q .*not symmetric"),
    (dict(R=np.diag([1.0, -1.0])), "KalmanFilter R must be"),
    (dict(P0=np.diag([1.0, -1.0, 1.0])), "KalmanFilter P0 must be"),
    (dict(x0=[1.0, 2.0]), "KalmanFilter x0 must have 3 entries"),
    (dict(B=None, D=[[1.0], [0.0]]), "KalmanFilter D must be None when B is None"),
    (dict(steady_state=True, P0=np.eye(3)), "KalmanFilter P0 must be None with steady_state=True"),
    (dict(steady_state="yes"), "KalmanFilter steady_state must be True or False"),
])
def test_bad_input_names_the_field(kw, match):
    args = dict(A=A, B=B, C=C, Q=Q, R=R)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        KalmanFilter(**args)


def test_the_readme_kalman_loop_filters_the_noise_and_tracks(tmp_path, monkeypatch, capsys):
    from tests.test_readme import run_snippet

    ns = run_snippet("kalman-loop", tmp_path, monkeypatch)
    res = ns["res"]
    noise = res["sensor.y"] - res["cart.y"]
    assert abs(np.std(noise) / 0.005 - 1) < 0.05
    assert np.std(res["position.y"] - res["cart.y"]) < np.std(noise) / 4
    assert abs(res["cart.y"][-1, 0] - 0.2) < 0.005          # m: the loop on the estimate reaches the step
    assert "Kalman" in capsys.readouterr().out
