"""Sources against independent references: numpy, scipy.signal.chirp, exact arithmetic, closed forms."""

from fractions import Fraction

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from palpate.blocks.sources import Chirp, Constant, Playback, Sine, Step
from tests import padding


def run_one(block, steps, dt=0.01, name="b"):
    return padding.play(block, [], "sources", dt, steps, name)


# -- Constant -------------------------------------------------------------------


def test_constant_vector_and_set_param():
    value = np.array([[1.0, -2.0], [3.5, 0.0]])
    sim, res = run_one(Constant(value), steps=4)
    np.testing.assert_array_equal(res["b.y"], np.tile(value.ravel(), (4, 1)))
    sim.set_param("b.value", [4.0, 5.0, 6.0, 7.0])
    res = sim.run(steps=2)
    np.testing.assert_array_equal(res["b.y"], [[4, 5, 6, 7]] * 2)


def test_constant_scalar_is_width_one():
    _, res = run_one(Constant(2.5), steps=3)
    assert res["b.y"].shape == (3, 1)
    np.testing.assert_array_equal(res["b.y"], 2.5)


@pytest.mark.parametrize("bad", [[1.0, np.nan], "abc"])
def test_constant_rejects_bad_value(bad):
    with pytest.raises(ValueError, match="Constant value"):
        Constant(bad)


# -- Step -------------------------------------------------------------------------


def exact_step_tick(time: str, dt: str) -> int:
    """First k with k * dt >= time in exact decimal arithmetic."""
    ratio = Fraction(time) / Fraction(dt)
    return max(0, -((-ratio.numerator) // ratio.denominator))


@pytest.mark.parametrize(
    "time, dt",
    [("0.3", "0.1"), ("0.25", "0.1"), ("0.9", "0.3"), ("0", "0.01"), ("-1", "0.01"), ("0.0499999", "0.01")],
)
def test_step_timing_matches_exact_arithmetic(time, dt):
    # 3 * 0.3 == 0.8999999999999999 < 0.9 in floating point: a naive k*dt >= time steps one tick late.
    k_step = exact_step_tick(time, dt)
    _, res = run_one(Step(time=float(time), final=[2.0, -1.0], initial=[0.5, 0.25]), steps=12, dt=float(dt))
    expected = np.where((np.arange(12) >= k_step)[:, None], [2.0, -1.0], [0.5, 0.25])
    np.testing.assert_array_equal(res["b.y"], expected)


def test_step_timing_late_in_a_long_run():
    # 13682 * 0.3 == 4104.599999999999 < 4104.6: the step must still come at tick 13682.
    d = padding.diagram(0.3, "sources")
    d.add("b", Step(time=4104.6))
    res = d.compile(log=["b.y"]).run(steps=13690)
    first = int(np.argmax(res["b.y"][:, 0] > 0.5))
    assert first == exact_step_tick("4104.6", "0.3") == 13682


def test_step_at_a_slower_rate_appears_at_the_next_due_tick():
    # due at ticks 1, 5, 9, ...; step time tick 6 -> seen from tick 9, held in between
    _, res = run_one(Step(time=0.06, final=3.0, initial=1.0, rate=4, offset=1), steps=16)
    y = res["b.y"][:, 0]
    np.testing.assert_array_equal(y[1:9], 1.0)
    np.testing.assert_array_equal(y[9:], 3.0)


def test_step_time_set_param_without_recompiling():
    sim, res = run_one(Step(time=0.05), steps=10)
    assert int(np.argmax(res["b.y"][:, 0])) == 5
    sim.set_param("b.time", 0.02)
    sim.reset()
    assert int(np.argmax(sim.run(steps=10)["b.y"][:, 0])) == 2


def test_step_scalar_initial_broadcasts_to_vector_final():
    _, res = run_one(Step(time=0.0, final=[1.0, 2.0, 3.0], initial=-1.0), steps=2)
    np.testing.assert_array_equal(res["b.y"], [[1, 2, 3]] * 2)


def test_step_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match=r"Step initial has 2 entries; expected 1 or 3 \(initial: 2, final: 3\)"):
        Step(final=[1, 2, 3], initial=[0, 0])
    with pytest.raises(ValueError, match=r"Step time must be a number, got \[0.1, 0.2\]$"):
        Step(time=[0.1, 0.2])
    with pytest.raises(ValueError, match="Step initial"):
        Step(initial=np.nan)


# -- Sine -------------------------------------------------------------------------


def test_sine_one_frequency_per_axis_against_numpy():
    amp = np.array([1.0, 2.0, 0.5])
    freq = np.array([1.0, 3.5, 10.0])
    phase = np.array([0.0, 0.3, -1.0])
    offset = np.array([0.0, 1.0, -2.0])
    _, res = run_one(Sine(amplitude=amp, frequency=freq, phase=phase, offset=offset), steps=250, dt=0.002)
    t = np.arange(250) * 0.002
    np.testing.assert_allclose(res.t, t)
    expected = amp * np.sin(2 * np.pi * freq * t[:, None] + phase) + offset
    np.testing.assert_allclose(res["b.y"], expected, rtol=0, atol=1e-12)


def test_sine_scalars_broadcast_and_slow_rate_holds():
    _, res = run_one(Sine(amplitude=2.0, frequency=[1.0, 2.0], rate=3), steps=30, dt=0.01)
    k_held = (np.arange(30) // 3) * 3
    expected = 2.0 * np.sin(2 * np.pi * np.array([1.0, 2.0]) * (k_held * 0.01)[:, None])
    np.testing.assert_allclose(res["b.y"], expected, rtol=0, atol=1e-12)


def test_sine_bad_widths_name_the_field():
    with pytest.raises(ValueError, match="Sine frequency has 2 entries; expected 1 or 3"):
        Sine(amplitude=[1, 2, 3], frequency=[1, 2])


# -- Chirp -------------------------------------------------------------------------


def chirp_reference_after_sweep(t, amp, f0, f1, T, method, phase):
    """amp sin(2 pi int_0^t f + phase) with f the sweep until T and f1 after, by quadrature."""

    def f(s):
        if s > T:
            return f1
        return f0 + (f1 - f0) * s / T if method == "linear" else f0 * (f1 / f0) ** (s / T)

    phi = [2 * np.pi * scipy.integrate.quad(f, 0.0, ti, points=[T] if ti > T else None, epsabs=1e-13, epsrel=1e-13)[0]
           for ti in t]
    return amp * np.sin(np.array(phi) + phase)


@pytest.mark.parametrize("method", ["linear", "logarithmic"])
def test_chirp_against_scipy(method):
    dt, T = 0.001, 0.5
    amp, f0, f1, phase = 1.5, 2.0, 40.0, 0.4
    _, res = run_one(Chirp(amp, f0, f1, T, method=method, phase=phase, offset=0.25), steps=800, dt=dt)
    t, y = res.t, res["b.y"][:, 0]
    sweep = t <= T
    expected = amp * scipy.signal.chirp(t[sweep], f0, T, f1, method=method, phi=np.degrees(phase) - 90) + 0.25
    np.testing.assert_allclose(y[sweep], expected, rtol=0, atol=1e-9)
    # after the sweep: a sine at f1, phase continuous with the sweep
    after = ~sweep
    expected = chirp_reference_after_sweep(t[after], amp, f0, f1, T, method, phase) + 0.25
    np.testing.assert_allclose(y[after], expected, rtol=0, atol=1e-8)


def test_chirp_vector_one_sweep_per_axis():
    dt, T = 0.002, 0.4
    f0, f1 = np.array([1.0, 5.0]), np.array([20.0, 0.5])
    _, res = run_one(Chirp([1.0, 2.0], f0, f1, T), steps=200, dt=dt)
    t = res.t
    for i in range(2):
        expected = [1.0, 2.0][i] * scipy.signal.chirp(t, f0[i], T, f1[i], method="linear", phi=-90)
        np.testing.assert_allclose(res["b.y"][:, i], expected, rtol=0, atol=1e-9)


def test_logarithmic_chirp_with_equal_frequencies_is_a_sine():
    _, res = run_one(Chirp(1.0, 3.0, 3.0, 0.2, method="logarithmic"), steps=100, dt=0.005)
    np.testing.assert_allclose(res["b.y"][:, 0], np.sin(2 * np.pi * 3.0 * res.t), rtol=0, atol=1e-12)


def test_chirp_set_param_without_recompiling():
    sim, _ = run_one(Chirp(1.0, 1.0, 10.0, 1.0), steps=1, dt=0.01)
    sim.set_param("b.f1", 30.0)
    sim.set_param("b.duration", 0.5)
    sim.reset()
    res = sim.run(steps=50)
    expected = scipy.signal.chirp(res.t, 1.0, 0.5, 30.0, phi=-90)
    np.testing.assert_allclose(res["b.y"][:, 0], expected, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="Chirp duration"):
        sim.set_param("b.duration", -1.0)
    assert sim.get_param("b.duration") == 0.5


def test_chirp_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match="Chirp duration"):
        Chirp(1.0, 1.0, 2.0, 0.0)
    with pytest.raises(ValueError, match="Chirp f0 and f1 must be positive"):
        Chirp(1.0, 0.0, 2.0, 1.0, method="logarithmic")
    with pytest.raises(ValueError, match="Chirp method"):
        Chirp(1.0, 1.0, 2.0, 1.0, method="quadratic")
    with pytest.raises(ValueError, match="Chirp f1"):
        Chirp(1.0, 1.0, np.inf, 1.0)


# -- Playback -------------------------------------------------------------------


def expected_playback(data, steps, rate, offset):
    """Row j at tick offset + j rate, held in between and after the last row (ticks >= offset)."""
    k = np.arange(offset, steps)
    return data[np.minimum((k - offset) // rate, len(data) - 1)]


@pytest.mark.parametrize("rate, offset", [(1, 0), (3, 1)])
def test_playback_hold_plays_rows_at_its_rate_then_holds(rate, offset):
    data = np.random.default_rng(1).normal(size=(5, 2))
    steps = offset + 5 * rate + 7
    _, res = run_one(Playback(data, rate=rate, offset=offset), steps=steps)
    assert res.stopped_by is None and len(res) == steps
    np.testing.assert_array_equal(res["b.y"][offset:], expected_playback(data, steps, rate, offset))


@pytest.mark.parametrize("rate, offset", [(1, 0), (3, 1)])
def test_playback_stop_ends_the_run_after_the_last_row(rate, offset):
    data = np.random.default_rng(2).normal(size=(5, 2))
    last_tick = offset + 4 * rate
    sim, res = run_one(Playback(data, at_end="stop", rate=rate, offset=offset), steps=100)
    assert res.stopped_by == "b"
    assert res.stop_tick == last_tick
    assert len(res) == last_tick + 1
    np.testing.assert_array_equal(res["b.y"][offset:], expected_playback(data, last_tick + 1, rate, offset))
    # a further run holds the last row and stops again after one due tick
    more = sim.run(steps=100)
    assert more.stopped_by == "b" and more.stop_tick == last_tick + rate
    np.testing.assert_array_equal(more["b.y"], np.tile(data[-1], (rate, 1)))
    # reset starts the recording over
    sim.reset()
    again = sim.run(steps=100)
    assert len(again) == last_tick + 1
    np.testing.assert_array_equal(again["b.y"], res["b.y"])


def test_playback_stop_with_step_reports_the_block():
    sim, _ = run_one(Playback([1.0, 2.0], at_end="stop"), steps=0)
    sim.step()
    assert sim.stopped_by is None and sim.read("b.y")[0] == 1.0
    sim.step()
    assert sim.stopped_by == "b" and sim.read("b.y")[0] == 2.0


def test_playback_one_dimensional_data_is_one_channel_and_set_param_swaps_it():
    sim, res = run_one(Playback([1.0, 2.0, 3.0]), steps=4)
    assert res["b.y"].shape == (4, 1)
    np.testing.assert_array_equal(res["b.y"][:, 0], [1, 2, 3, 3])
    sim.set_param("b.data", [[7.0], [8.0], [9.0]])
    sim.reset()
    np.testing.assert_array_equal(sim.run(steps=4)["b.y"][:, 0], [7, 8, 9, 9])


@pytest.mark.parametrize("bad", [np.zeros((0, 2)), np.zeros((2, 0)), np.zeros((2, 2, 2)), [1.0, np.nan]])
def test_playback_bad_data_names_the_field(bad):
    with pytest.raises(ValueError, match="Playback data"):
        Playback(bad)


def test_playback_bad_at_end_names_the_field():
    with pytest.raises(ValueError, match="Playback at_end"):
        Playback([1.0], at_end="loop")


def test_parameters_whose_phase_coefficients_overflow_are_refused_naming_the_block():
    with pytest.raises(ValueError, match=r"Sine frequency must give a finite 2 pi frequency \(rad/s\), got \[inf\]"):
        Sine(frequency=1e308)
    sine = Sine(frequency=1.0)
    sine.params["frequency"] = np.array([1e308])
    with pytest.raises(ValueError, match="Sine frequency must give a finite"):
        sine.pack_params(sine.params, 0.01)
    with pytest.raises(ValueError, match="Chirp f0, f1, duration must give a finite phase coefficient"):
        Chirp(1.0, 1.0, 1e308, 1.0)
