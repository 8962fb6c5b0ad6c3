"""CartesianRobot against closed forms of its semi-implicit Euler scheme and of the continuous physics."""

import numpy as np
import pytest

from palpate.blocks.sources import Constant
from tests import padding
from palpate.plants.robot import CartesianRobot


def run_robot(robot, f, f_ext=(0.0, 0.0, 0.0), steps=1000, dt=1e-3):
    d = padding.diagram(dt, "plants")
    d.add("fc", Constant(np.broadcast_to(f, 3).astype(float)))
    d.add("fe", Constant(np.broadcast_to(f_ext, 3).astype(float)))
    d.add("robot", robot)
    d.connect("fc.y", "robot.f")
    d.connect("fe.y", "robot.f_ext")
    sim = d.compile(log=["robot.p", "robot.v"])
    return sim, sim.run(steps=steps)


def test_constant_force_without_friction_follows_f_t2_over_2m():
    m = np.array([0.5, 1.0, 2.0])
    F = np.array([1.0, -3.0, 0.25])
    h, n = 1e-3, 2000
    sim, res = run_robot(CartesianRobot(m), F, steps=n, dt=h)
    k = np.arange(n)[:, None]
    t = k * h
    # The scheme exactly: v_k = F t / m, p_k = F h^2 k (k + 1) / (2 m).
    np.testing.assert_allclose(res["robot.v"], F * t / m, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res["robot.p"], F * h**2 * k * (k + 1) / (2 * m), rtol=1e-12, atol=1e-18)
    # Against the continuous x = F t^2 / (2 m): the documented error F h t / (2 m), i.e. relative h / t.
    err = res["robot.p"] - F * t**2 / (2 * m)
    np.testing.assert_allclose(err, F * h * t / (2 * m), rtol=1e-9, atol=1e-15)
    final = res["robot.p"][-1]
    assert np.all(np.abs(final / (F * t[-1] ** 2 / (2 * m)) - 1) <= 1.001 * h / t[-1])


def test_external_force_adds_to_the_actuator_force():
    m = 2.0
    _, res = run_robot(CartesianRobot(m), f=[1.0, 0.0, -2.0], f_ext=[0.5, -1.5, 2.0], steps=10)
    np.testing.assert_allclose(res["robot.v"][-1], np.array([1.5, -1.5, 0.0]) * 9e-3 / m, rtol=1e-12, atol=1e-18)


def test_viscous_decay_matches_exp_minus_b_t_over_m():
    m = np.array([1.0, 0.5, 2.0])
    b = np.array([4.0, 3.0, 10.0])
    v0 = np.array([0.1, -0.05, 0.02])
    h, n = 2e-4, 10000
    _, res = run_robot(CartesianRobot(m, viscous=b, v0=v0), f=0.0, steps=n, dt=h)
    t = np.arange(n)[:, None] * h
    exact = v0 * np.exp(-b * t / m)
    rel = res["robot.v"] / exact - 1
    # (1 + h b / m)^-k exp(+b t / m) - 1 = t h b^2 / (2 m^2) to leading order, and positive.
    bound = t * h * (b / m) ** 2 / 2
    assert np.all(rel >= -1e-12)
    assert np.all(rel <= 1.01 * bound + 1e-12)
    assert rel[-1].max() > 0.5 * bound[-1].min()  # the bound is not vacuous
    # Travelled distance: the scheme's sum h v0 sum_j r^j = v0 m / b exactly, as in continuous time.
    _, res = run_robot(CartesianRobot(m, viscous=b, v0=v0), f=0.0, steps=60000, dt=h)
    np.testing.assert_allclose(res["robot.p"][-1], v0 * m / b, rtol=1e-6)


def test_coulomb_friction_stops_a_sliding_mass_in_m_v0_over_fc():
    m = np.array([1.0, 2.0, 0.5])
    fc = np.array([0.5, 1.0, 0.2])
    v0 = np.array([0.1, -0.04, 0.03])
    h, n = 2e-4, 3000
    _, res = run_robot(CartesianRobot(m, coulomb=fc, v0=v0), f=0.0, steps=n, dt=h)
    v = res["robot.v"]
    t_stop_expected = m * np.abs(v0) / fc
    for i in range(3):
        moving = np.flatnonzero(v[:, i] != 0.0)
        t_stop = (moving[-1] + 1) * h  # first tick with v exactly 0
        assert abs(t_stop - t_stop_expected[i]) <= h + 1e-12
        assert np.all(v[moving[-1] + 1:, i] == 0.0)  # stays stopped: no chatter
        assert np.all(np.sign(v[moving, i]) == np.sign(v0[i]))  # never reverses
        # decelerates by exactly h Fc / m per step while sliding
        np.testing.assert_allclose(np.diff(v[moving, i]), -np.sign(v0[i]) * h * fc[i] / m[i], rtol=1e-9)
    # distance m v0^2 / (2 Fc), to within one step of travel
    np.testing.assert_allclose(res["robot.p"][-1], np.sign(v0) * m * v0**2 / (2 * fc), atol=float(np.max(np.abs(v0))) * h)


def test_static_friction_holds_below_fc_and_slips_above():
    m, fc, h = 1.0, 0.5, 1e-3
    _, res = run_robot(CartesianRobot(m, coulomb=fc), f=[0.3, -0.49, 0.8], steps=500, dt=h)
    assert np.all(res["robot.p"][:, :2] == 0.0) and np.all(res["robot.v"][:, :2] == 0.0)
    k = np.arange(500)
    np.testing.assert_allclose(res["robot.v"][:, 2], (0.8 - fc) / m * k * h, rtol=1e-12, atol=1e-15)


def test_force_limit_saturates_and_can_be_changed_without_recompiling():
    m, h = 2.0, 1e-3
    robot = CartesianRobot(m, force_limit=[5.0, 5.0, 100.0])
    sim, res = run_robot(robot, f=[100.0, -100.0, 3.0], steps=100, dt=h)
    k = np.arange(100)[:, None]
    np.testing.assert_allclose(res["robot.v"], np.array([5.0, -5.0, 3.0]) / m * k * h, rtol=1e-12, atol=1e-15)
    sim.reset()
    sim.set_param("robot.force_limit", [1.0, 2.0, 1.0])
    res = sim.run(steps=100)
    np.testing.assert_allclose(res["robot.v"], np.array([1.0, -2.0, 1.0]) / m * k * h, rtol=1e-12, atol=1e-15)


def test_outputs_are_the_state_no_feedthrough():
    robot = CartesianRobot(1.0, x0=[0.01, 0.02, 0.03])
    assert not any(robot.has_feedthrough(i, o) for i in robot.inputs for o in robot.outputs)
    _, res = run_robot(robot, f=[1e6, 1e6, 1e6], steps=2)
    np.testing.assert_array_equal(res["robot.p"][0], [0.01, 0.02, 0.03])  # the force is not seen at tick 0
    np.testing.assert_array_equal(res["robot.v"][0], [0.0, 0.0, 0.0])


def test_lti_matches_the_simulation_and_is_none_with_friction_or_limit():
    m, b, h = np.array([1.0, 0.5, 2.0]), np.array([3.0, 0.0, 8.0]), 5e-4
    robot = CartesianRobot(m, viscous=b, v0=[0.1, 0.0, -0.2])
    f, fe = np.array([1.0, -2.0, 0.5]), np.array([0.2, 0.0, -0.1])
    sim, res = run_robot(robot, f, fe, steps=200, dt=h)
    A, B, C, D, T = sim.block("robot").lti()
    assert T == pytest.approx(h)
    x, u = np.r_[0, 0, 0, 0.1, 0.0, -0.2], np.r_[f, fe]
    ys = []
    for _ in range(200):
        ys.append(C @ x + D @ u)
        x = A @ x + B @ u
    np.testing.assert_allclose(np.hstack([res["robot.p"], res["robot.v"]]), ys, rtol=1e-10, atol=1e-15)
    assert CartesianRobot(1.0, coulomb=0.1).lti() is None
    assert CartesianRobot(1.0, force_limit=10.0).lti() is None


def test_block_period_is_the_integration_step():
    # rate=2 on a 0.5 ms base: a 1 ms step, outputs held in between.
    m, F = 1.0, 2.0
    _, res = run_robot(CartesianRobot(m, rate=2), f=F, steps=8, dt=5e-4)
    v = res["robot.v"][:, 0]
    np.testing.assert_allclose(v, F / m * 1e-3 * (np.arange(8) // 2), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("kwargs, field", [
    (dict(mass=-1.0), "mass"), (dict(mass=0.0), "mass"), (dict(mass=[1.0, np.nan, 1.0]), "mass"),
    (dict(mass=[1.0, 2.0]), "mass"), (dict(mass=1.0, viscous=-0.1), "viscous"),
    (dict(mass=1.0, coulomb=[0.0, -1.0, 0.0]), "coulomb"), (dict(mass=1.0, force_limit=0.0), "force_limit"),
    (dict(mass=1.0, x0=[0.0, 0.0]), "x0"), (dict(mass=1.0, v0=[np.inf, 0, 0]), "v0"),
])
def test_bad_input_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        CartesianRobot(**kwargs)


def test_bad_set_param_raises_value_error():
    sim, _ = run_robot(CartesianRobot(1.0), f=0.0, steps=1)
    with pytest.raises(ValueError, match="mass"):
        sim.set_param("robot.mass", [-1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="coulomb"):
        sim.set_param("robot.coulomb", -0.5)
