"""UnitDelay, FirstOrderLowPass, MovingAverage and Decimate against numpy, scipy and closed forms."""

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings, strategies as st

from palpate.blocks.filters import Decimate, FirstOrderLowPass, MovingAverage, UnitDelay
from palpate.blocks.sources import Playback
from tests import padding
from palpate.diagrams import Diagram

DT = 0.01


def compile_padded(d: Diagram, **kw):
    """Compile ``d`` padded to the 'linear' test group's block kinds (tests/padding.py)."""
    return padding.pad(d, 'linear').compile(**kw)


def run_block(block, u, dt=DT, steps=None):
    """Play ``u`` (rows = ticks) into ``block.u``; returns (``y`` of shape (ticks, width), simulator)."""
    return padding.run_block(block, u, "linear", dt, steps)


def freq_response(lti, omega):
    """``C (e^{jwT} I - A)^-1 B + D`` for each w [rad/s]: shape (len(omega), q, m)."""
    A, B, C, D, T = lti
    out = []
    for w in omega:
        z = np.exp(1j * w * T)
        out.append(C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D if A.size else D.astype(complex))
    return np.array(out)


# -- UnitDelay --------------------------------------------------------------------------


def test_unit_delay_is_a_one_tick_shift_with_initial_value():
    rng = np.random.default_rng(1)
    u = rng.normal(size=(30, 3))
    y, _ = run_block(UnitDelay(initial=[1.0, -2.0, 3.0]), u)
    np.testing.assert_array_equal(y[0], [1.0, -2.0, 3.0])
    np.testing.assert_array_equal(y[1:], u[:-1])


def test_unit_delay_at_rate_5_delays_one_block_period_and_holds():
    u = np.arange(1.0, 31.0)
    y, _ = run_block(UnitDelay(rate=5), u)
    # updates at ticks 0, 5, 10, ...: y[5m .. 5m+4] = u[5(m-1)], y[0..4] = 0
    expected = np.concatenate([[0.0] * 5, np.repeat(u[0:25:5], 5)])
    np.testing.assert_array_equal(y[:, 0], expected)


def test_unit_delay_lti_has_the_block_period_in_seconds():
    b = UnitDelay(rate=5, width=2)
    assert b.lti()[4] is True            # before a compile the period is unknown
    b = run_block(b, np.zeros((3, 2)))[1].block("b")
    A, B, C, D, T = b.lti()
    assert T == pytest.approx(5 * DT)
    np.testing.assert_allclose(freq_response(b.lti(), [3.0])[0], np.exp(-1j * 3.0 * T) * np.eye(2))


# -- FirstOrderLowPass -----------------------------------------------------------------------


def test_lowpass_step_response_closed_form_and_initial_value():
    cutoff, n = 3.0, 50
    alpha = 1.0 - np.exp(-2 * np.pi * cutoff * DT)
    y, _ = run_block(FirstOrderLowPass(cutoff, initial=0.25), np.ones(n))
    k = np.arange(n)
    np.testing.assert_allclose(y[:, 0], 1.0 - 0.75 * (1.0 - alpha) ** (k + 1), rtol=1e-13)


def test_lowpass_against_lfilter_on_random_vector_input():
    rng = np.random.default_rng(2)
    u = rng.normal(size=(200, 2))
    alpha = 1.0 - np.exp(-2 * np.pi * 7.0 * DT)
    y, sim = run_block(FirstOrderLowPass(7.0), u)
    np.testing.assert_allclose(y, scipy.signal.lfilter([alpha], [1.0, alpha - 1.0], u, axis=0), rtol=1e-12, atol=1e-14)
    # a new cutoff without recompiling
    sim.reset()
    sim.set_param("b.cutoff", 2.0)
    y2 = sim.run(steps=len(u))["b.y"]
    a2 = 1.0 - np.exp(-2 * np.pi * 2.0 * DT)
    np.testing.assert_allclose(y2, scipy.signal.lfilter([a2], [1.0, a2 - 1.0], u, axis=0), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("how", ["rate", "sample_time"])
def test_lowpass_at_a_slower_rate_uses_its_own_period(how):
    cutoff = 4.0
    kw = {"rate": 5} if how == "rate" else {"sample_time": 5 * DT}
    rng = np.random.default_rng(3)
    u = rng.normal(size=40)
    y, _ = run_block(FirstOrderLowPass(cutoff, **kw), u)
    alpha = 1.0 - np.exp(-2 * np.pi * cutoff * 5 * DT)
    ref = scipy.signal.lfilter([alpha], [1.0, alpha - 1.0], u[::5])
    np.testing.assert_allclose(y[:, 0], np.repeat(ref, 5), rtol=1e-12)


def test_lowpass_lti_against_freqz():
    b = FirstOrderLowPass(5.0)
    b = run_block(b, np.zeros(2))[1].block("b")
    alpha = b.alpha(DT)
    omega = np.array([0.5, 10.0, 100.0])
    _, h = scipy.signal.freqz([alpha], [1.0, alpha - 1.0], worN=omega * DT)
    lti = b.lti()
    assert lti[4] == DT
    np.testing.assert_allclose(freq_response(lti, omega)[:, 0, 0], h, rtol=1e-12)


def test_lowpass_bad_cutoff_names_the_field():
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ValueError, match="cutoff"):
            FirstOrderLowPass(bad)


# -- MovingAverage ------------------------------------------------------------------------


def convolve_reference(u, n):
    return np.stack([np.convolve(u[:, c], np.ones(n) / n)[: len(u)] for c in range(u.shape[1])], axis=1)


@settings(max_examples=30)
@given(
    width=st.integers(1, 4),
    n=st.one_of(st.integers(1, 12), st.sampled_from([1, 2, 40, 257, 3000])),
    ticks=st.integers(1, 400),
    seed=st.integers(0, 2**32 - 1),
)
def test_moving_average_equals_numpy_convolve(width, n, ticks, seed):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(ticks, width)) + rng.uniform(-3, 3)
    y, _ = run_block(MovingAverage(n), u)
    ref = convolve_reference(u, n)
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-12 * np.abs(u).max())


def test_moving_average_n1_is_the_identity():
    u = np.random.default_rng(4).normal(size=(20, 2))
    y, _ = run_block(MovingAverage(1), u)
    np.testing.assert_array_equal(y, u)


def test_moving_average_does_not_drift_over_1e5_ticks():
    rng = np.random.default_rng(5)
    ticks, n = 100_000, 37
    u = 2.0 + rng.normal(size=(ticks, 2)) * np.array([1.0, 1e3])
    y, _ = run_block(MovingAverage(n), u)
    ref = convolve_reference(u, n)
    for c in range(2):       # relative to each channel's scale (the mean crosses zero in channel 1)
        np.testing.assert_allclose(y[:, c], ref[:, c], rtol=1e-12, atol=1e-12 * np.abs(ref[:, c]).max())
    # the end of the run is as exact as the beginning: no accumulated rounding
    err = (np.abs(y - ref) / np.abs(ref).max(axis=0)).max(axis=1)
    assert err[-1000:].max() < 1e-13
    assert err[-1000:].max() < 10 * err[:1000].max() + 1e-15


def test_moving_average_lti_against_freqz_and_period():
    n = 6
    b = MovingAverage(n, rate=2)
    b = run_block(b, np.zeros((4, 3)))[1].block("b")
    lti = b.lti()
    assert lti[4] == pytest.approx(2 * DT)
    omega = np.array([0.3, 7.0, 60.0])
    _, h = scipy.signal.freqz(np.ones(n) / n, [1.0], worN=omega * 2 * DT)
    H = freq_response(lti, omega)
    for c in range(3):
        np.testing.assert_allclose(H[:, c, c], h, rtol=1e-12)
    assert np.abs(H[:, 0, 1]).max() < 1e-15


def test_moving_average_bad_n_names_the_field():
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="n must be"):
            MovingAverage(bad)


# -- Decimate ----------------------------------------------------------------------------


def decimate_reference(u, factor, mode, offset, initial=0.0):
    """Independent reference: for each tick the last emission tick e <= j and its window value."""
    ticks, w = u.shape
    padded = np.vstack([np.zeros((factor - 1, w)), u])     # u[j] = 0 for j < 0
    y = np.empty_like(u)
    for j in range(ticks):
        e = j - ((j - offset) % factor)
        if e < 0:
            y[j] = initial
        elif mode == "sample":
            y[j] = u[e]
        else:
            y[j] = padded[e: e + factor].mean(axis=0)
    return y


def test_decimate_average_equals_numpy_reshape_mean_then_hold():
    rng = np.random.default_rng(6)
    f, m, w = 5, 12, 3
    u = rng.normal(size=(f * m, w))
    y, _ = run_block(Decimate(f, offset=f - 1), u)
    means = u.reshape(m, f, w).mean(axis=1)
    np.testing.assert_allclose(y[f - 1:: f], means, rtol=1e-13, atol=1e-15)
    # held in between, zero before the first emission
    np.testing.assert_array_equal(y[: f - 1], 0.0)
    for j in range(f - 1, f * m):
        np.testing.assert_array_equal(y[j], y[f - 1 + ((j - (f - 1)) // f) * f])


def test_decimate_sample_mode_is_every_factor_th_sample_held():
    u = np.arange(40.0).reshape(20, 2)
    y, _ = run_block(Decimate(4, mode="sample"), u)
    np.testing.assert_array_equal(y, np.repeat(u[::4], 4, axis=0))


@settings(max_examples=30)
@given(
    factor=st.integers(1, 9),
    mode=st.sampled_from(["average", "sample"]),
    data=st.data(),
    width=st.integers(1, 3),
    ticks=st.integers(1, 80),
    seed=st.integers(0, 2**32 - 1),
)
def test_decimate_any_factor_offset_and_width(factor, mode, data, width, ticks, seed):
    offset = data.draw(st.integers(0, factor - 1))
    u = np.random.default_rng(seed).normal(size=(ticks, width))
    y, _ = run_block(Decimate(factor, mode=mode, offset=offset, initial=0.5), u)
    np.testing.assert_allclose(y, decimate_reference(u, factor, mode, offset, 0.5), rtol=1e-12, atol=1e-14)


def test_decimate_feeds_a_slower_block_the_decimated_sequence():
    """The sensor chain of DESIGN.md in miniature: average-decimate by 5, then a 3-tap average at rate 5."""
    rng = np.random.default_rng(7)
    f, m = 5, 30
    u = rng.normal(size=(f * m, 1))
    d = Diagram(DT)
    d.add("src", Playback(u))
    d.add("dec", Decimate(f, offset=f - 1))
    d.add("ma", MovingAverage(3, rate=f, offset=f - 1))
    d.connect("src.y", "dec.u")
    d.connect("dec.y", "ma.u")
    res = compile_padded(d, log=["ma.y"]).run(steps=f * m)
    slow = convolve_reference(u.reshape(m, f, 1).mean(axis=1), 3)
    np.testing.assert_allclose(res["ma.y"][f - 1:: f], slow, rtol=1e-12, atol=1e-15)


def test_decimate_is_not_lti_and_keeps_its_factor():
    b = Decimate(3)
    assert b.lti() is None
    _, sim = run_block(b, np.zeros(4))
    with pytest.raises(ValueError, match="factor"):
        sim.set_param("b.factor", 4.0)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"factor": 0}, "factor"), ({"factor": -2}, "factor"), ({"factor": 2.5}, "factor"),
     ({"factor": 3, "mode": "max"}, "mode"), ({"factor": 3, "offset": 3}, "offset"),
     ({"factor": 3, "offset": -1}, "offset"), ({"factor": 3, "initial": [1.0, 2.0], "width": 3}, "initial")],
)
def test_decimate_bad_inputs_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Decimate(**kwargs)


def test_a_moving_average_too_long_for_memory_is_refused_naming_the_block():
    from palpate.blocks.filters import MAX_TAPS

    with pytest.raises(ValueError, match=rf"MovingAverage n must be an integer from 1 to {MAX_TAPS}, "
                                         r"got 1099511627776"):
        MovingAverage(2**40)
    with pytest.raises(ValueError, match=r"MovingAverage n must be an integer from 1 to .*, got True"):
        MovingAverage(True)
    assert MovingAverage(np.int64(3)).n == 3
