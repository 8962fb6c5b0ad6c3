"""The examples a newcomer runs first do what they say."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_custom_block_matches_closed_form():
    assert _load("custom_block").main() < 1e-12


def test_closed_loop_equals_the_plain_python_w1_loop_scaled():
    # The example is the benchmark workload W1 (same plant, gains, filter) with a
    # 10 mm instead of a 1 m reference: by linearity, 0.01 times W1's trajectory.
    from benchmarks.hand_fused import w1_reference

    res = _load("closed_loop").main()
    np.testing.assert_allclose(res["plant.y"][:, 0], 0.01 * w1_reference(len(res)), rtol=0, atol=1e-14)


def test_custom_block_rejects_bad_leak():
    module = _load("custom_block")
    with pytest.raises(ValueError, match=r"leak must be in \[0, 1\)"):
        module.LeakyIntegrator(leak=1.5)


def _pendulum_cart_reference(module, n_ticks):
    """The example's closed loop in plain Python: the PID, low-pass and step recurrences of their
    docstrings, the plant integrated over each tick by scipy's DOP853 with the force held."""
    from scipy.integrate import solve_ivp

    P = module.PARAMS
    p = np.array([P["M"], P["m"], P["l"], P["g"], P["b"]])
    T = module.DT
    alpha = 1.0 - np.exp(-2.0 * np.pi * 0.5 * T)

    def pid(gains):
        state = {"i": 0.0, "e": 0.0, "d": 0.0}
        kp, ki, kd, nf = gains["kp"], gains["ki"], gains["kd"], gains["derivative_filter"]

        def step(e):
            d = (state["d"] + kd * nf * (e - state["e"])) / (1.0 + nf * T)
            v = kp * e + state["i"] + d
            state.update(i=state["i"] + ki * T * e, e=e, d=d)
            return v
        return step

    angle, position = pid(module.ANGLE_GAINS), pid(module.POSITION_GAINS)
    x, ref, out = np.array(module.X0, dtype=float), 0.0, []
    for k in range(n_ticks):
        target = 0.5 if k >= 2000 else 0.0
        ref = ref + alpha * (target - ref)
        force = angle(x[1]) + position(x[0] - ref)
        out.append(x)
        sol = solve_ivp(lambda t, xx: module.cart_pendulum(t, xx, [force], p), (0.0, T), x, method="DOP853",
                        rtol=1e-11, atol=1e-12)
        x = sol.y[:, -1]
    return np.array(out)


def test_pendulum_cart_balances_and_matches_a_plain_python_loop_with_scipy():
    module = _load("pendulum_cart")
    res = module.main(duration=10.0)
    state = res["plant.y"]
    late = res.t >= 8.0
    assert abs(state[late, 0].mean() - 0.5) < 1e-3
    assert np.abs(state[late, 1]).max() < np.radians(0.01)
    n = 2600
    np.testing.assert_allclose(state[:n], _pendulum_cart_reference(module, n), rtol=0, atol=1e-9)


def test_hardware_in_the_loop_palpates_over_udp_in_real_time_as_in_process():
    # the whole palpation (3.7 s of wall-clock time at 1 kHz) against the plant in a child process
    over_udp, in_process = _load("hardware_in_the_loop").main()
    assert over_udp.status == "ok" == in_process.status
    assert abs(over_udp.K_nn - 1500.0) / 1500.0 < 0.05  # the tissue's stiffness
    # the split loop runs the same ticks in the same order: equal to rounding (its clock is j * 1 ms)
    np.testing.assert_allclose(over_udp.K, in_process.K, rtol=1e-6, atol=1e-6 * np.abs(in_process.K).max())
    report = over_udp.report
    assert report.ticks == over_udp.ticks and report.stopped_by == "ctrl.sm"
    assert np.isfinite([report.lateness_p50, report.lateness_p99, report.lateness_max, report.step_p99]).all()
