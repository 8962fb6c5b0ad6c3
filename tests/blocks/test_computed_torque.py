"""ComputedTorque: the control law, its error dynamics, and tracking within the derived bound."""

import numpy as np
import pytest

from palpate.blocks.computed_torque import ComputedTorque, error_impulse_norms, tracking_error_bound, tracking_error_estimate
from palpate.blocks.sources import Constant, Sine
from tests import padding
from palpate.plants.robot import CartesianRobot


def law(m, kp, kd, b, fc, eps, pd, vd, ad, p, v, fx, vc):
    s = np.clip(vc / eps, -1, 1) if eps > 0 else np.sign(vc)
    return m * (ad + kd * (vd - v) + kp * (pd - p)) + b * v + fc * s + fx


@pytest.mark.parametrize("mode, eps", [("desired", 1e-3), ("measured", 1e-3), ("desired", 0.0), ("measured", 0.0)])
def test_output_is_the_computed_torque_law(mode, eps):
    m, kp, kd = np.array([1.0, 2.0, 0.5]), np.array([100.0, 400.0, 900.0]), np.array([20.0, 40.0, 60.0])
    b, fc = np.array([3.0, 0.0, 1.0]), np.array([0.4, 0.2, 0.1])
    ins = {
        "p_d": [0.01, -0.02, 0.0], "v_d": [0.0005, -0.2, 0.0], "a_d": [1.0, 0.0, -2.0],
        "p": [0.012, -0.019, 0.001], "v": [-0.0002, -0.1, 0.3], "f_extra": [0.0, 0.5, -0.25],
    }
    d = padding.diagram(1e-3, "plants")
    ct = d.add("ct", ComputedTorque(m, kp, kd, viscous=b, coulomb=fc, coulomb_smoothing=eps, coulomb_velocity=mode))
    for name, value in ins.items():
        d.add(f"in_{name}", Constant(value))
        d.connect(f"in_{name}.y", ct[name])
    sim = d.compile(log=["ct.f"])
    res = sim.run(steps=1)
    a = {k: np.array(v) for k, v in ins.items()}
    vc = a["v"] if mode == "measured" else a["v_d"]
    expected = law(m, kp, kd, b, fc, eps, a["p_d"], a["v_d"], a["a_d"], a["p"], a["v"], a["f_extra"], vc)
    np.testing.assert_allclose(res["ct.f"][0], expected, rtol=1e-12)
    sim.set_param("ct.kp", [0.0, 0.0, 0.0])
    res = sim.run(steps=1)
    expected = law(m, 0.0, kd, b, fc, eps, a["p_d"], a["v_d"], a["a_d"], a["p"], a["v"], a["f_extra"], vc)
    np.testing.assert_allclose(res["ct.f"][0], expected, rtol=1e-12)


def closed_loop(kp, kd, *, m=1.0, b=0.0, fc=0.0, model_b=None, model_fc=None, amplitude=5e-3, freq=1.0,
                x0=None, v0=None, steps=10000, dt=2e-4, f_extra=(0.0, 0.0, 0.0), **ct_kw):
    """Robot at the base rate (dt) under ComputedTorque at 1 kHz tracking a sine on all three axes."""
    W = 2 * np.pi * freq
    d = padding.diagram(dt, "plants")
    d.add("pd", Sine(amplitude, freq, [0.0, 0.0, 0.0]))
    d.add("vd", Sine(amplitude * W, freq, [np.pi / 2] * 3))
    d.add("ad", Sine(amplitude * W**2, freq, [np.pi] * 3))
    d.add("fx", Constant(f_extra))
    d.add("zero", Constant([0.0, 0.0, 0.0]))
    d.add("ct", ComputedTorque(m, kp, kd, viscous=b if model_b is None else model_b,
                               coulomb=fc if model_fc is None else model_fc, **ct_kw))
    d.add("robot", CartesianRobot(m, viscous=b, coulomb=fc, x0=x0, v0=[amplitude * W] * 3 if v0 is None else v0))
    d.connect("pd.y", "ct.p_d")
    d.connect("vd.y", "ct.v_d")
    d.connect("ad.y", "ct.a_d")
    d.connect("fx.y", "ct.f_extra")
    d.connect("robot.p", "ct.p")
    d.connect("robot.v", "ct.v")
    d.connect("ct.f", "robot.f")
    d.connect("zero.y", "robot.f_ext")
    sim = d.compile(log=["pd.y", "robot.p", "robot.v", "ct.f"])
    return sim, sim.run(steps=steps)


@pytest.mark.parametrize("fn", [5.0, 10.0])
def test_tracks_a_1hz_5mm_sine_within_the_derived_bound(fn):
    """Bound: tracking_error_bound (ZOH of the 1 kHz force, Euler robot, small gain); see its docstring."""
    m, b, A = 1.0, 5.0, 5e-3
    kp, kd = ComputedTorque.gains(fn, 1.0)
    _, res = closed_loop(kp, kd, m=m, b=b, amplitude=A, steps=10000)  # 2 s, two periods
    err = np.abs(res["pd.y"] - res["robot.p"]).max()
    bound = tracking_error_bound(A, 1.0, kp, kd, control_period=1e-3, robot_step=2e-4, viscous_over_mass=b / m)
    assert err <= bound
    assert err >= bound / 20  # the bound is not vacuous: within a factor 20 of what happens
    assert err < 1e-3 * A  # about a micrometre on 5 mm


@pytest.mark.parametrize("b", [0.0, 5.0])
@pytest.mark.parametrize("rate, T", [(None, 1e-3), (1, 2e-4)])
def test_steady_state_error_matches_the_first_order_estimate(rate, T, b):
    """tracking_error_estimate: ZOH delay T/2, implicit viscous and Euler lead as disturbances (its docstring)."""
    kp, kd = ComputedTorque.gains(5.0)
    kw = {} if rate is None else dict(rate=rate)  # rate=1: the controller at 5 kHz
    _, res = closed_loop(kp, kd, b=b, steps=15000, **kw)  # 3 s; the transient is over after ~0.5 s
    err = res["pd.y"] - res["robot.p"]
    steady = np.abs(err[-5000:]).max()
    estimate = tracking_error_estimate(5e-3, 1.0, kp, kd, T, 2e-4, b)
    assert steady == pytest.approx(estimate, rel=0.03)
    assert np.abs(err).max() <= tracking_error_bound(5e-3, 1.0, kp, kd, T, 2e-4, b)


def test_error_dynamics_have_the_natural_frequency_and_damping_of_the_gains():
    # A 1 mm initial error with p_d = 0 decays as e0 (1 + w t) exp(-w t) at critical damping.
    fn, e0, dt = 5.0, 1e-3, 2e-4
    kp, kd = ComputedTorque.gains(fn, 1.0)
    w = 2 * np.pi * fn
    assert kp == pytest.approx(w**2) and kd == pytest.approx(2 * w)
    _, res = closed_loop(kp, kd, amplitude=0.0, x0=[-e0] * 3, v0=[0.0] * 3, steps=2500, dt=dt)
    t = np.arange(2500) * dt
    e = -res["robot.p"][:, 0]
    expected = e0 * (1 + w * t) * np.exp(-w * t)
    # sampled-data effects of order w T = 0.03 (T = 1 ms)
    assert np.abs(e - expected).max() <= 0.05 * e0
    assert np.all(e >= -0.02 * e0)  # critically damped: no overshoot beyond the sampling effects
    # underdamped: zeta = 0.2 overshoots by about exp(-pi zeta / sqrt(1 - zeta^2)) = 53 %
    kp, kd = ComputedTorque.gains(fn, 0.2)
    _, res = closed_loop(kp, kd, amplitude=0.0, x0=[-e0] * 3, v0=[0.0] * 3, steps=2500, dt=dt)
    overshoot = -(-res["robot.p"][:, 0]).min() / e0
    assert overshoot == pytest.approx(np.exp(-np.pi * 0.2 / np.sqrt(1 - 0.04)), abs=0.05)


def test_coulomb_compensation_removes_most_of_the_friction_error():
    kp, kd = ComputedTorque.gains(5.0)
    _, comp = closed_loop(kp, kd, b=2.0, fc=0.5, steps=10000)
    _, none = closed_loop(kp, kd, b=2.0, fc=0.5, model_fc=0.0, steps=10000)
    e_comp = np.abs(comp["pd.y"] - comp["robot.p"]).max()
    e_none = np.abs(none["pd.y"] - none["robot.p"]).max()
    # uncompensated, the friction step 2 Fc at each reversal gives about 2 Fc / (m kp) (1 + e^-2 ...) of error
    assert e_none > 0.5 * 0.5 / kp
    assert e_comp < e_none / 5


def test_f_extra_is_added_to_the_force():
    kp, kd = ComputedTorque.gains(5.0)
    _, base = closed_loop(kp, kd, amplitude=0.0, v0=[0.0] * 3, steps=10)
    # f_extra shows in the command; the robot then moves, so compare tick 0 only
    _, extra = closed_loop(kp, kd, amplitude=0.0, v0=[0.0] * 3, steps=10, f_extra=[0.5, -1.0, 2.0])
    np.testing.assert_allclose(extra["ct.f"][0] - base["ct.f"][0], [0.5, -1.0, 2.0], rtol=1e-12)


def test_runs_at_1khz_by_default_and_holds_its_output():
    kp, kd = ComputedTorque.gains(5.0)
    _, res = closed_loop(kp, kd, steps=50, dt=2e-4)
    f = res["ct.f"][:, 0]
    blocks = f.reshape(-1, 5)
    assert np.all(blocks == blocks[:, :1])  # held for 5 base ticks
    assert np.all(np.diff(blocks[:, 0]) != 0)


def test_impulse_norms_closed_form_and_numeric_agree():
    w = 2 * np.pi * 5
    g1, dg1 = error_impulse_norms(w**2, 2 * w)
    assert g1 == pytest.approx(1 / w**2) and dg1 == pytest.approx(2 / (np.e * w))
    g1n, dg1n = error_impulse_norms(w**2, 2 * w * (1 + 1e-6))
    assert g1n == pytest.approx(g1, rel=1e-4) and dg1n == pytest.approx(dg1, rel=1e-4)
    g1u, _ = error_impulse_norms(w**2, 0.4 * w)  # underdamped: ||g||_1 > 1 / kp
    assert g1u > 1 / w**2
    with pytest.raises(ValueError, match="small-gain"):
        tracking_error_bound(5e-3, 1.0, *ComputedTorque.gains(200.0), 1e-3, 2e-4)


@pytest.mark.parametrize("kwargs, field", [
    (dict(mass=-1.0, kp=1.0, kd=1.0), "mass"), (dict(mass=0.0, kp=1.0, kd=1.0), "mass"),
    (dict(mass=1.0, kp=-1.0, kd=1.0), "kp"), (dict(mass=1.0, kp=1.0, kd=[1.0, -1.0, 1.0]), "kd"),
    (dict(mass=1.0, kp=1.0, kd=1.0, viscous=-2.0), "viscous"), (dict(mass=1.0, kp=1.0, kd=1.0, coulomb=-0.1), "coulomb"),
    (dict(mass=1.0, kp=1.0, kd=1.0, coulomb_smoothing=-1e-3), "coulomb_smoothing"),
    (dict(mass=1.0, kp=1.0, kd=1.0, coulomb_velocity="sign"), "coulomb_velocity"),
    (dict(mass=[1.0, np.nan, 1.0], kp=1.0, kd=1.0), "mass"),
])
def test_bad_input_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ComputedTorque(**kwargs)


def test_bad_gain_helpers():
    with pytest.raises(ValueError, match="natural_frequency"):
        ComputedTorque.gains(-1.0)
    with pytest.raises(ValueError, match="damping"):
        ComputedTorque.critically_damped(1.0, 5.0, damping=-1.0)
