"""PID and DiscreteIntegrator against plain-Python loops of their equations, python-control and scipy."""

import control as ct
import numpy as np
import pytest
import scipy.signal
from hypothesis import HealthCheck, given, settings, strategies as st

from palpate.blocks.control import PID, DiscreteIntegrator
from palpate.blocks.lti import StateSpace
from palpate.blocks.math import Sum
from palpate.blocks.sources import Playback
from tests import padding
from tests.padding import pad
from palpate.diagrams import Diagram

DT = 0.01
SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def compile_padded(d: Diagram, **kw):
    """Compile ``d`` padded to the 'linear' test group's block kinds (tests/padding.py)."""
    return pad(d, 'linear').compile(**kw)


def run_block(block, u, dt=DT, steps=None):
    """Play ``u`` (rows = ticks) into ``block.u``; returns (``y`` of shape (ticks, width), simulator)."""
    return padding.run_block(block, u, "linear", dt, steps)


def response(lti, omega):
    A, B, C, D, T = lti
    return ct.ss(A, B, C, D, T).frequency_response(omega).complex.reshape(D.shape[0], D.shape[1], -1)


# -- PID --------------------------------------------------------------------------------------


def pid_reference(e, kp, ki, kd, nf, T, lower=-np.inf, upper=np.inf):
    """The PID equations, written out in plain Python, one scalar channel."""
    i, e_prev, d_prev = 0.0, 0.0, 0.0
    ys, integrals = [], []
    for ek in e:
        d = (d_prev + kd * nf * (ek - e_prev)) / (1 + nf * T)
        v = kp * ek + i + d
        ys.append(min(max(v, lower), upper))
        integrals.append(i)
        if not ((v > upper and ek > 0) or (v < lower and ek < 0)):
            i = i + ki * T * ek
        e_prev, d_prev = ek, d
    return np.array(ys), np.array(integrals)


def pid_tf(kp, ki, kd, nf, T):
    """The unsaturated PID as a python-control transfer function on the dt grid."""
    z = ct.tf([1.0, 0.0], [1.0], T)
    return kp + ki * T / (z - 1) + kd * nf * (z - 1) / ((1 + nf * T) * z - 1)


@SETTINGS
@given(kp=st.floats(0.0, 5.0), ki=st.floats(0.0, 50.0), kd=st.floats(0.0, 0.5), nf=st.floats(1.0, 500.0),
       limit=st.floats(0.2, 3.0), seed=st.integers(0, 2**32 - 1))
def test_pid_equals_a_plain_python_loop_of_its_equations(kp, ki, kd, nf, limit, seed):
    rng = np.random.default_rng(seed)
    e = np.cumsum(rng.normal(size=150)) * 0.2
    y, _ = run_block(PID(kp, ki, kd, nf, lower=-limit, upper=0.5 * limit), e)
    ref, _ = pid_reference(e, kp, ki, kd, nf, DT, -limit, 0.5 * limit)
    np.testing.assert_allclose(y[:, 0], ref, rtol=1e-13, atol=1e-13)


def test_pid_per_channel_gains_and_limits():
    rng = np.random.default_rng(1)
    e = rng.normal(size=(100, 3))
    kp, ki, kd, nf = [1.0, 2.0, 0.5], [10.0, 0.0, 30.0], [0.1, 0.02, 0.0], [100.0, 20.0, 50.0]
    lo, hi = [-1.0, -np.inf, -0.3], [1.0, np.inf, 0.3]
    y, sim = run_block(PID(kp, ki, kd, nf, lower=lo, upper=hi), e)
    for c in range(3):
        ref, integ = pid_reference(e[:, c], kp[c], ki[c], kd[c], nf[c], DT, lo[c], hi[c])
        np.testing.assert_allclose(y[:, c], ref, rtol=1e-13, atol=1e-13)


def test_pid_unsaturated_equals_control_transfer_function_forced_response():
    kp, ki, kd, nf = 200.0, 5000.0, 15.0, 200.0
    dt = 1e-3
    t = np.arange(400) * dt
    e = np.sin(2 * np.pi * 3.0 * t) + 0.3 * np.random.default_rng(2).normal(size=t.size)
    y, _ = run_block(PID(kp, ki, kd, nf), e, dt=dt)
    ref = ct.forced_response(pid_tf(kp, ki, kd, nf, dt), T=t, U=e).outputs
    np.testing.assert_allclose(y[:, 0], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_pid_lti_against_control_frequency_response():
    kp, ki, kd, nf = 2.0, 30.0, 0.2, 80.0
    b = PID(kp, ki, kd, nf, rate=2, width=2)
    b = run_block(b, np.zeros((2, 2)))[1].block("b")
    lti = b.lti()
    T = 2 * DT
    assert lti[4] == pytest.approx(T)
    assert lti[0].shape == (6, 6)         # states i, e_prev, d_prev per channel
    omega = np.array([0.1, 2.0, 20.0, 150.0])
    ref = pid_tf(kp, ki, kd, nf, T).frequency_response(omega).complex.ravel()
    H = response(lti, omega)
    np.testing.assert_allclose(H[0, 0], ref, rtol=1e-10)
    np.testing.assert_allclose(H[1, 1], ref, rtol=1e-10)
    assert np.abs(H[0, 1]).max() < 1e-12
    assert PID(1.0, upper=3.0).lti(dt=DT) is None       # not LTI with a finite limit


def test_pid_without_derivative_filter_is_a_backward_difference():
    kp, kd = 0.5, 0.03
    e = np.random.default_rng(3).normal(size=50)
    y, _ = run_block(PID(kp, 0.0, kd), e)
    np.testing.assert_allclose(y[:, 0], kp * e + kd * np.diff(e, prepend=0.0) / DT, rtol=1e-12, atol=1e-14)


def test_pid_anti_windup_on_a_saturating_step():
    kp, ki, upper = 1.0, 50.0, 2.0
    e = np.concatenate([np.ones(100), -np.ones(20)])     # a step that saturates, then reverses
    y, _ = run_block(PID(kp, ki, 0.0, 100.0, lower=-upper, upper=upper), e)
    y = y[:, 0]
    ref, integ = pid_reference(e, kp, ki, 0.0, 100.0, DT, -upper, upper)
    np.testing.assert_allclose(y, ref, rtol=1e-13, atol=1e-13)
    assert np.all(np.abs(y) <= upper)
    # the integrator stops growing once v = kp e + i exceeds the limit: i stays near upper - kp
    first_sat = int(np.argmax(y >= upper))
    assert 0 < first_sat < 100
    assert np.all(np.diff(integ[first_sat + 1: 100]) == 0.0)
    assert integ[99] <= upper - kp + ki * DT * 1.0 + 1e-12
    # no windup: the output leaves the limit on the first tick of the reversed error
    assert y[100] < upper - 1.0
    # the same run without anti-windup would still be saturated for many ticks
    unlimited, _ = pid_reference(e, kp, ki, 0.0, 100.0, DT)
    assert np.clip(unlimited[100:110], -upper, upper).min() == upper


def test_pid_anti_windup_on_the_lower_limit_keeps_the_state():
    e = -np.ones(80)
    _, sim = run_block(PID(0.5, 20.0, lower=-1.0), e)
    i = sim.get_state("b")["i"][0]
    _, integ = pid_reference(e, 0.5, 20.0, 0.0, 1.0, DT, lower=-1.0)     # kd = 0: any filter
    assert i == integ[-1] == integ[3]            # frozen from the tick v first fell below the limit
    assert -1.0 + 0.5 - 20.0 * DT - 1e-12 <= i < -0.5 + 1e-12


@pytest.mark.parametrize("how", ["rate", "sample_time"])
def test_pid_at_rate_5_uses_its_period_and_holds(how):
    kw = {"rate": 5} if how == "rate" else {"sample_time": 5 * DT}
    e = np.random.default_rng(4).normal(size=60)
    y, _ = run_block(PID(1.5, 20.0, 0.05, 40.0, **kw), e)
    ref, _ = pid_reference(e[::5], 1.5, 20.0, 0.05, 40.0, 5 * DT)
    np.testing.assert_allclose(y[:, 0], np.repeat(ref, 5), rtol=1e-13, atol=1e-13)


def test_pid_set_param_without_recompiling():
    e = np.random.default_rng(5).normal(size=40)
    _, sim = run_block(PID(1.0, 5.0, 0.1, 50.0), e)
    sim.reset()
    sim.set_param("b.derivative_filter", 10.0)
    sim.set_param("b.kp", 3.0)
    y = sim.run(steps=40)["b.y"][:, 0]
    np.testing.assert_allclose(y, pid_reference(e, 3.0, 5.0, 0.1, 10.0, DT)[0], rtol=1e-13, atol=1e-13)
    with pytest.raises(ValueError, match="derivative_filter"):
        sim.set_param("b.derivative_filter", 0.0)


def test_pid_in_closed_loop_with_a_zoh_plant_equals_a_plain_loop():
    """r -> err -> pid -> plant -> err; the ZOH plant has no feedthrough, so no delay is needed."""
    m, b, k = 0.5, 2.0, 100.0
    A, B, C = np.array([[0.0, 1.0], [-k / m, -b / m]]), np.array([[0.0], [1.0 / m]]), np.array([[1.0, 0.0]])
    kp, ki, kd, nf, umax = 200.0, 400.0, 10.0, 100.0, 5.0
    dt, n = 1e-3, 800
    r = 0.01 * np.sin(2 * np.pi * np.arange(n) * dt)
    d = Diagram(dt)
    d.add("ref", Playback(r))
    d.add("err", Sum("+-"))
    d.add("pid", PID(kp, ki, kd, nf, lower=-umax, upper=umax))
    d.add("plant", StateSpace(A, B, C, 0.0, method="zoh"))
    d.connect("ref.y", "err.u1")
    d.connect("plant.y", "err.u2")
    d.connect("err.y", "pid.u")
    d.connect("pid.y", "plant.u")
    res = compile_padded(d, log=["plant.y", "pid.y"]).run(steps=n)
    Ad, Bd, _, _, _ = scipy.signal.cont2discrete((A, B, C, np.zeros((1, 1))), dt, method="zoh")
    x, i, e_prev, d_prev = np.zeros(2), 0.0, 0.0, 0.0
    pos, force = [], []
    for kk in range(n):
        yk = x[0]
        e = r[kk] - yk
        dd = (d_prev + kd * nf * (e - e_prev)) / (1 + nf * dt)
        v = kp * e + i + dd
        u = min(max(v, -umax), umax)
        if not ((v > umax and e > 0) or (v < -umax and e < 0)):
            i += ki * dt * e
        e_prev, d_prev = e, dd
        x = Ad @ x + Bd[:, 0] * u
        pos.append(yk)
        force.append(u)
    np.testing.assert_allclose(res["plant.y"][:, 0], pos, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(res["pid.y"][:, 0], force, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"derivative_filter": 0.0}, "derivative_filter"), ({"derivative_filter": -5.0}, "derivative_filter"),
     ({"lower": 1.0, "upper": -1.0}, "lower must not exceed upper"), ({"kp": np.nan}, "kp"),
     ({"ki": np.inf}, "ki"), ({"kp": [1.0, 2.0], "kd": [1.0, 2.0, 3.0]}, "width"), ({"kd": [[1.0]]}, "kd")],
)
def test_pid_bad_inputs_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PID(**kwargs)


# -- DiscreteIntegrator -------------------------------------------------------------------------

INTEGRATOR_FILTERS = {       # lfilter (b, a) of each rule for K T = 1, from y[-1] = 0
    "forward": ([0.0, 1.0], [1.0, -1.0]),
    "backward": ([1.0], [1.0, -1.0]),
    "trapezoidal": ([0.5, 0.5], [1.0, -1.0]),
}


@pytest.mark.parametrize("method", list(INTEGRATOR_FILTERS))
def test_integrator_equals_lfilter_with_initial_value(method):
    gain, initial = 3.0, [0.5, -1.0]
    u = np.random.default_rng(6).normal(size=(50, 2))
    blk = DiscreteIntegrator(gain, method=method, initial=initial)
    assert blk.has_feedthrough("u", "y") == (method != "forward")
    y, _ = run_block(blk, u)
    b, a = INTEGRATOR_FILTERS[method]
    ref = np.array(initial) + scipy.signal.lfilter(gain * DT * np.array(b), a, u, axis=0)
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("method, ct_method", [("forward", "zoh"), ("backward", "backward_diff"),
                                               ("trapezoidal", "tustin")])
def test_integrator_lti_against_control_sample_system(method, ct_method):
    gain = 2.5
    blk = DiscreteIntegrator(gain, method=method, rate=3, width=1)
    blk = run_block(blk, np.zeros(2))[1].block("b")
    lti = blk.lti()
    assert lti[4] == pytest.approx(3 * DT)
    ref = ct.sample_system(ct.tf([gain], [1.0, 0.0]), 3 * DT, method=ct_method)
    omega = np.array([0.2, 3.0, 40.0])
    np.testing.assert_allclose(response(lti, omega)[0, 0], ref.frequency_response(omega).complex.ravel(), rtol=1e-10)
    assert DiscreteIntegrator(lower=-1.0).lti(dt=DT) is None


def test_forward_integrator_closes_a_loop_on_itself():
    """y[k+1] = y[k] + K T y[k]: y[k] = (1 + K T)^k y[0], no delay needed."""
    d = Diagram(DT)
    d.add("i", DiscreteIntegrator(-4.0, initial=2.0, width=1))
    d.connect("i.y", "i.u")
    y = compile_padded(d, log=["i.y"]).run(steps=30)["i.y"][:, 0]
    np.testing.assert_allclose(y, 2.0 * (1 - 4.0 * DT) ** np.arange(30), rtol=1e-12)


@pytest.mark.parametrize("method", list(INTEGRATOR_FILTERS))
def test_saturating_integrator_stays_within_limits_and_leaves_them_at_once(method):
    gain, lo, hi = 10.0, -0.5, 1.0
    u = np.concatenate([np.ones(30), -np.ones(40), np.ones(10)])
    y, _ = run_block(DiscreteIntegrator(gain, method=method, lower=lo, upper=hi), u)
    y = y[:, 0]
    KT = gain * DT
    prev, u_prev, ref = 0.0, 0.0, []
    for uk in u:       # y[k] = clip(y[k-1] + increment)
        inc = {"forward": KT * u_prev, "backward": KT * uk, "trapezoidal": KT * (uk + u_prev) / 2}[method]
        prev = min(max(prev + inc, lo), hi)
        ref.append(prev)
        u_prev = uk
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-13)
    assert y.max() == hi and y.min() == lo
    assert y[31] < hi and y[71] > lo          # leaves the limit right after u reverses


@pytest.mark.parametrize("how", ["rate", "sample_time"])
def test_integrator_at_rate_5_integrates_over_its_period(how):
    kw = {"rate": 5} if how == "rate" else {"sample_time": 5 * DT}
    u = np.ones(30)
    y, _ = run_block(DiscreteIntegrator(method="forward", **kw), u)
    np.testing.assert_allclose(y[:, 0], np.repeat(5 * DT * np.arange(6), 5), rtol=1e-12, atol=1e-15)


def test_integrator_set_param_gain_without_recompiling():
    u = np.ones(10)
    _, sim = run_block(DiscreteIntegrator(1.0, method="backward"), u)
    sim.reset()
    sim.set_param("b.gain", -2.0)
    np.testing.assert_allclose(sim.run(steps=10)["b.y"][:, 0], -2.0 * DT * np.arange(1, 11), rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"method": "rk4"}, "method"), ({"lower": 2.0, "upper": 1.0}, "lower must not exceed upper"),
     ({"gain": np.inf}, "gain"), ({"initial": [0.0, 1.0], "width": 3}, "width")],
)
def test_integrator_bad_inputs_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        DiscreteIntegrator(**kwargs)


def test_integrator_initial_outside_limits_names_the_field():
    with pytest.raises(ValueError, match="initial"):
        run_block(DiscreteIntegrator(initial=2.0, upper=1.0), np.zeros(2))


def test_blocks_in_a_slower_nested_diagram_use_its_period():
    """A child diagram at 5 x the base period: PID and integrator coefficients use T = 5 dt."""
    e = np.random.default_rng(7).normal(size=12)
    child = Diagram(5 * DT)
    child.add("src", Playback(e))
    child.add("pid", PID(1.0, 20.0, 0.05, 40.0))
    child.add("int", DiscreteIntegrator(2.0, method="backward"))
    child.connect("src.y", "pid.u", "int.u")
    child.export_output("pid", "pid.y")
    child.export_output("int", "int.y")
    d = Diagram(DT)
    d.add("slow", child)
    res = compile_padded(d, log=["slow.pid", "slow.int"]).run(steps=60)
    np.testing.assert_allclose(res["slow.pid"][:, 0], np.repeat(pid_reference(e, 1.0, 20.0, 0.05, 40.0, 5 * DT)[0], 5),
                               rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(res["slow.int"][:, 0], np.repeat(2.0 * 5 * DT * np.cumsum(e), 5), rtol=1e-12, atol=1e-14)


# -- bumpless transfer: track and reset ----------------------------------------------------


def bumpless_reference(e, track, reset, kp, ki, kd, nf, kt, T, lower=-np.inf, upper=np.inf):
    """The tracking/reset PID of the docstring, in plain Python, one channel."""
    i = e_prev = d_prev = 0.0
    g = 1.0 if np.isinf(kt) else kt * T / (1 + kt * T)
    ys = []
    for k, ek in enumerate(e):
        if reset is not None and reset[k] != 0:
            i = e_prev = d_prev = 0.0
        d = (d_prev + kd * nf * (ek - e_prev)) / (1 + nf * T)
        v = kp * ek + i + d
        ys.append(min(max(v, lower), upper))
        if track is not None:
            i = i + ki * T * ek + g * (track[k] - v)
        elif not ((v > upper and ek > 0) or (v < lower and ek < 0)):
            i = i + ki * T * ek
        e_prev, d_prev = ek, d
    return np.array(ys)


def test_tracking_and_reset_pid_equal_the_plain_loop():
    from palpate.blocks.testing import run_block as run_kernels

    rng = np.random.default_rng(4)
    e, track = rng.normal(size=400), rng.normal(size=400)
    reset = (rng.uniform(size=400) < 0.05).astype(float)
    gains = dict(kp=2.0, ki=3.0, kd=0.1, derivative_filter=40.0)
    block = PID(**gains, upper=1.5, lower=-1.0, track=True, kt=7.0, reset=True)
    assert not block.has_feedthrough("track", "y") and block.has_feedthrough("reset", "y")
    y = run_kernels(block, {"u": e[:, None], "track": track[:, None], "reset": reset[:, None]}, dt=DT).outputs["y"]
    expected = bumpless_reference(e, track, reset, 2.0, 3.0, 0.1, 40.0, 7.0, DT, -1.0, 1.5)
    np.testing.assert_allclose(y[:, 0], expected, rtol=1e-12, atol=1e-12)
    only_reset = run_kernels(PID(**gains, reset=True), {"u": e[:, None], "reset": reset[:, None]}, dt=DT)
    np.testing.assert_allclose(only_reset.outputs["y"][:, 0],
                               bumpless_reference(e, None, reset, 2.0, 3.0, 0.1, 40.0, 0.0, DT), rtol=1e-12, atol=1e-12)


def test_default_tracking_gain_is_astrom_hagglunds():
    from palpate.blocks.control import default_tracking_gain

    np.testing.assert_allclose(PID(kp=2.0, ki=8.0, kd=0.5, track=True).params["kt"], 1 / np.sqrt((2 / 8) * (0.5 / 2)))
    np.testing.assert_allclose(PID(kp=2.0, ki=8.0, track=True).params["kt"], 8.0 / 2.0)
    assert default_tracking_gain(0.0, 1.0, 0.0) == np.inf
    with pytest.raises(ValueError, match="PID kt: the default tracking gain .* needs ki != 0"):
        PID(kp=1.0, track=True)
    with pytest.raises(ValueError, match="PID kt applies with track=True only"):
        PID(kp=1.0, kt=3.0)
    with pytest.raises(ValueError, match=r"PID kt must be >= 0"):
        PID(kp=1.0, ki=1.0, track=True, kt=-1.0)
    with pytest.raises(ValueError, match="PID track must be True or False"):
        PID(track=1)


def test_integrator_tracks_and_resets():
    from palpate.blocks.testing import run_block as run_kernels

    rng = np.random.default_rng(5)
    u, track = rng.normal(size=200), rng.normal(size=200)
    reset = (rng.uniform(size=200) < 0.05).astype(float)
    block = DiscreteIntegrator(gain=2.0, method="trapezoidal", initial=0.5, track=True, kt=30.0, reset=True)
    y = run_kernels(block, {"u": u[:, None], "track": track[:, None], "reset": reset[:, None]}, dt=DT).outputs["y"]
    g, KT = 30.0 * DT / (1 + 30.0 * DT), 2.0 * DT
    s, expected = 0.5, []
    for k in range(200):
        if reset[k]:
            s = 0.5
        v = s + 0.5 * KT * u[k]
        expected.append(v)
        s = v + g * (track[k] - v) + 0.5 * KT * u[k]
    np.testing.assert_allclose(y[:, 0], expected, rtol=1e-12, atol=1e-12)
    follows = run_kernels(DiscreteIntegrator(track=True), {"u": u[:, None], "track": track[:, None]}, dt=DT)
    np.testing.assert_allclose(follows.outputs["y"][1:, 0], track[:-1] + DT * u[:-1], rtol=1e-12)   # kt = inf


def test_a_switch_between_tracking_pids_jumps_at_most_5_percent_of_one_without():
    from tests.test_examples import _load

    example = _load("bumpless_switch")
    sim = example.build(tracking=True).compile(log=["actuator.y", "mode.select"])
    t_with, with_tracking = example.switch_jump(sim.run(duration=1.2))
    for pid in ("coarse", "fine"):                # kt = 0: no tracking (and, unsaturated here, a plain PID)
        sim.set_param(f"{pid}.kt", 0.0)
    sim.reset()
    t_without, without = example.switch_jump(sim.run(duration=1.2))
    assert 0.9 < t_without < 1.2 and 0.9 < t_with < 1.2
    assert without > 0.5                          # N: the idle PID's integrator had wound up
    assert with_tracking <= 0.05 * without


@pytest.mark.parametrize("kw, match", [
    (dict(kd=1e200, derivative_filter=1e200), r"PID kd \* derivative_filter is not finite"),
    (dict(kd=1e307), r"PID kd / T is not finite"),
    (dict(ki=1e308, sample_time=100.0), r"PID ki \* T = \[inf\] is not finite"),
])
def test_overflowing_pid_coefficients_are_refused_naming_the_parameters(kw, match):
    d = Diagram(dt=DT)
    d.add("src", Playback(np.zeros((3, 1))))
    d.add("pid", PID(**kw))
    d.connect("src.y", "pid.u")
    with pytest.raises(Exception, match=match) as info:
        d.compile()
    assert "'pid'" in str(info.value)


def test_the_readme_bumpless_switch_makes_no_jump(tmp_path, monkeypatch):
    from tests.test_readme import run_snippet

    res = run_snippet("bumpless-switch", tmp_path, monkeypatch)["res"]
    k = int(np.flatnonzero(np.diff(res["mode.select"][:, 0]))[0]) + 1
    force = res["actuator.y"][:, 0]
    assert 0.9 < res.t[k] < 1.2
    assert abs(force[k] - force[k - 1]) < 0.05 * 0.5          # N; the same switch without tracking jumps 0.93 N
