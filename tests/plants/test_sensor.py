"""ForceSensor (noise, bias, quantization, seeding) and the paper's sensor chain (noise gain, unit gain, delay)."""

import numpy as np
import pytest

from palpate.blocks.sources import Constant, Playback
from tests import padding
from palpate.diagrams import DiagramError
from palpate.diagrams.exploration.sensing import (
    chain_group_delay, chain_impulse_response, chain_noise_gain, predicted_noise_std, raw_noise_for, sensor_chain,
)
from palpate.plants.sensor import NANO17_RESOLUTION, ForceSensor, output_noise_std

DT = 2e-4


def run_sensor(sensor, force=(0.0, 0.0, 0.0), steps=1000, dt=DT):
    d = padding.diagram(dt, "plants")
    src = Playback(force) if np.ndim(force) == 2 else Constant(force)
    d.add("force", src)
    d.add("s", sensor)
    d.connect("force.y", "s.f")
    sim = d.compile(log=["s.y"])
    return sim, sim.run(steps=steps)


# -- the sensor --------------------------------------------------------------------


def test_without_noise_the_reading_is_the_quantized_force():
    q = np.array([1 / 80, 1 / 160, 1 / 320])
    f = np.array([0.1234, -0.0777, 2.5])
    _, res = run_sensor(ForceSensor(noise_std=0.0, resolution=q, bias=0.0), f, steps=5)
    np.testing.assert_allclose(res["s.y"], np.tile(q * np.floor(f / q + 0.5), (5, 1)), rtol=0, atol=1e-15)


def test_quantization_steps_equal_the_resolution():
    q = np.array([1 / 80, 1 / 160, 1 / 320])
    _, res = run_sensor(ForceSensor(noise_std=3 * q, resolution=q, seed=1), [0.3, -0.1, 0.05], steps=20000)
    y = res["s.y"]
    for i in range(3):
        levels = np.unique(y[:, i])
        np.testing.assert_allclose(np.diff(levels), q[i], rtol=1e-9)  # consecutive levels, one step apart
        np.testing.assert_allclose(levels / q[i], np.round(levels / q[i]), atol=1e-9)  # on the grid
        assert levels.size >= 10


def test_noise_std_and_mean_match_the_parameters():
    s = np.array([0.01, 0.02, 0.005])
    bias = np.array([0.05, -0.1, 0.0])
    n = 50000
    # effectively unquantized: the std is noise_std
    _, res = run_sensor(ForceSensor(noise_std=s, resolution=1e-9, bias=bias, seed=11), steps=n)
    y = res["s.y"]
    np.testing.assert_allclose(y.std(axis=0), s, rtol=0.1)
    np.testing.assert_allclose(y.std(axis=0), s, rtol=0.02)  # 50000 samples: about 0.3 % sampling error
    np.testing.assert_allclose(y.mean(axis=0), bias, atol=float(4 * s.max() / np.sqrt(n)))
    assert np.abs(np.corrcoef(y.T) - np.eye(3)).max() < 0.03  # independent axes
    z = (y - bias) / s
    assert np.mean(np.abs(z) < 1) == pytest.approx(0.6827, abs=0.01)  # Gaussian
    assert np.mean(z**4) == pytest.approx(3.0, abs=0.1)
    # quantized at the noise level: Gaussian plus uniform rounding error, sqrt(s^2 + q^2 / 12)
    q = s.copy()
    _, res = run_sensor(ForceSensor(noise_std=s, resolution=q, bias=bias, seed=12), steps=n)
    np.testing.assert_allclose(res["s.y"].std(axis=0), output_noise_std(s, q), rtol=0.02)


def test_same_seed_same_noise_across_runs_and_after_reset_and_matches_the_reference():
    s = 0.01
    sim1, r1 = run_sensor(ForceSensor(noise_std=s, resolution=1e-9, seed=42), steps=500)
    sim2, r2 = run_sensor(ForceSensor(noise_std=s, resolution=1e-9, seed=42), steps=500)
    np.testing.assert_array_equal(r1["s.y"], r2["s.y"])
    sim1.reset()
    np.testing.assert_array_equal(sim1.run(steps=500)["s.y"], r1["s.y"])
    np.testing.assert_allclose(r1["s.y"], s * ForceSensor.reference_noise(42, 500), atol=1e-9)
    _, r3 = run_sensor(ForceSensor(noise_std=s, resolution=1e-9, seed=43), steps=500)
    assert np.abs(np.corrcoef(r1["s.y"][:, 0], r3["s.y"][:, 0])[0, 1]) < 0.2
    # a continued run continues the sequence
    sim2.reset()
    a = sim2.run(steps=200)["s.y"]
    b = sim2.run(steps=300)["s.y"]
    np.testing.assert_array_equal(np.vstack([a, b]), r1["s.y"])
    # the seed is a parameter: changing it changes the noise without recompiling
    sim2.reset()
    sim2.set_param("s.seed", 43)
    np.testing.assert_array_equal(sim2.run(steps=500)["s.y"], r3["s.y"])


def test_samples_at_5khz_by_default_and_the_noise_is_per_sample():
    # on a 0.1 ms base tick the default sensor runs at rate 2 and draws the same noise per sample
    _, fast = run_sensor(ForceSensor(noise_std=0.01, resolution=1e-9, seed=5), steps=400, dt=1e-4)
    _, ref = run_sensor(ForceSensor(noise_std=0.01, resolution=1e-9, seed=5), steps=200, dt=2e-4)
    np.testing.assert_array_equal(fast["s.y"][::2], ref["s.y"])
    np.testing.assert_array_equal(fast["s.y"][1::2], ref["s.y"])  # held in between
    with pytest.raises(DiagramError, match="integer multiple"):
        run_sensor(ForceSensor(), steps=1, dt=3e-4)


def test_saturates_at_its_range():
    _, res = run_sensor(ForceSensor(noise_std=0.0, limit=[25.0, 25.0, 35.0]), [30.0, -40.0, 34.0], steps=2)
    np.testing.assert_allclose(res["s.y"][0], [25.0, -25.0, 34.0], atol=NANO17_RESOLUTION / 2)


def test_follows_a_changing_force():
    ramp = np.linspace(0.0, 1.0, 101)[:, None] * np.array([1.0, -2.0, 0.5])
    _, res = run_sensor(ForceSensor(noise_std=0.0, resolution=1e-6), ramp, steps=101)
    np.testing.assert_allclose(res["s.y"], ramp, atol=5e-7)


@pytest.mark.parametrize("kwargs, field", [
    (dict(resolution=0.0), "resolution"), (dict(resolution=-1 / 160), "resolution"),
    (dict(resolution=[0.01, 0.0, 0.01]), "resolution"), (dict(noise_std=-0.01), "noise_std"),
    (dict(noise_std=np.nan), "noise_std"), (dict(bias=[0.0, np.inf, 0.0]), "bias"), (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"), (dict(limit=0.0), "limit"), (dict(noise_std=[0.01, 0.01]), "noise_std"),
])
def test_bad_input_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ForceSensor(**kwargs)


def test_bad_set_param_raises_value_error():
    sim, _ = run_sensor(ForceSensor(), steps=1)
    with pytest.raises(ValueError, match="resolution"):
        sim.set_param("s.resolution", 0.0)
    with pytest.raises(ValueError, match="noise_std"):
        sim.set_param("s.noise_std", -1.0)


# -- the chain ----------------------------------------------------------------------


def run_chain(force, steps, dt=DT, **chain_kw):
    d = padding.diagram(dt, "plants")
    src = Playback(force) if np.ndim(force) == 2 else Constant(force)
    d.add("force", src)
    d.add("chain", sensor_chain(**chain_kw))
    d.connect("force.y", "chain.f")
    sim = d.compile(log=["chain.f_filtered", "chain.f_raw", "chain.f_fast"])
    return sim, sim.run(steps=steps)


def test_noise_gain_closed_form():
    # sample decimation: h = c(n) / 1200, sum c^2 = 2 * 5 * (1 + 4 + ... + 49) + 115 * 64 = 8760
    h = chain_impulse_response()
    assert h.size == 40 + 29 * 5 and h.sum() == pytest.approx(1.0)
    c = np.rint(h * 1200).astype(int)
    np.testing.assert_array_equal(c, np.r_[np.repeat(np.arange(1, 8), 5), np.full(115, 8), np.repeat(np.arange(7, 0, -1), 5)])
    assert chain_noise_gain() ** 2 == pytest.approx(8760 / 1200**2, rel=1e-12)
    # the same without decimation would be the MA40 * MA30 cascade at 5 kHz; a single MA40 gives 1/sqrt(40)
    assert chain_noise_gain(40, 1, 1) == pytest.approx(1 / np.sqrt(40))
    # group delay: 19.5 x 0.2 ms + 14.5 x 1 ms = 18.4 ms; averaging decimation adds 2 x 0.2 ms
    assert chain_group_delay() == pytest.approx(3.9e-3 + 14.5e-3)
    assert chain_group_delay(decimate_mode="average") == pytest.approx(3.9e-3 + 14.5e-3 + 0.4e-3)


@pytest.mark.parametrize("mode", ["sample", "average"])
def test_chain_noise_std_matches_the_prediction_from_the_moving_average_lengths(mode):
    s, q = 1 / 160, 1 / 160  # the defaults: quantization noise q^2/12 included in the prediction
    steps = 150000  # 30 s at 5 kHz: ~800 independent filtered values per axis
    f0 = np.array([0.3, -0.2, 1.0])
    _, res = run_chain(f0, steps, noise_std=s, resolution=q, seed=3, decimate_mode=mode)
    y = res["chain.f_filtered"][1000::5]  # the 1 kHz values, after the transient
    predicted = predicted_noise_std(s, q, decimate_mode=mode)
    np.testing.assert_allclose(y.std(axis=0), predicted, rtol=0.1)
    np.testing.assert_allclose(y.mean(axis=0), f0, atol=float(5 * predicted * np.sqrt(185 / len(y))))
    np.testing.assert_allclose(res["chain.f_raw"].std(axis=0), output_noise_std(s, q), rtol=0.03)
    # a noisier sensor (the paper's 0.01 N filtered): raw noise from raw_noise_for
    s_paper = float(raw_noise_for(0.01, q))
    _, res = run_chain(f0, steps, noise_std=s_paper, resolution=q, seed=4, decimate_mode=mode)
    np.testing.assert_allclose(res["chain.f_filtered"][1000::5].std(axis=0), 0.01, rtol=0.1)


def test_constant_force_passes_with_unit_gain_after_the_transient():
    f0 = np.array([0.25, -0.5, 1.0])  # multiples of the resolution, no noise: exact
    _, res = run_chain(f0, 400, noise_std=0.0, resolution=1 / 160)
    y = res["chain.f_filtered"]
    settle = 40 + 29 * 5  # the impulse response has 185 taps
    np.testing.assert_allclose(y[settle:], np.tile(f0, (400 - settle, 1)), rtol=1e-12)
    assert np.all(np.abs(y[settle - 5]) < np.abs(f0))  # still rising one 1 kHz sample earlier
    np.testing.assert_allclose(res["chain.f_fast"][40:], np.tile(f0, (360, 1)), rtol=1e-12)


def test_a_ramp_comes_out_delayed_by_the_group_delay():
    r = np.array([1.0, -0.5, 2.0])  # N/s
    n = 1000
    t = np.arange(n) * DT
    _, res = run_chain(t[:, None] * r, n, noise_std=0.0, resolution=1e-9)
    y = res["chain.f_filtered"]
    k = np.arange(300, n, 5)  # the 1 kHz instants after the transient
    np.testing.assert_allclose(y[k], (t[k, None] - chain_group_delay()) * r, atol=1e-8)


def test_chain_runs_on_a_faster_base_tick_unchanged():
    _, a = run_chain([0.1, 0.2, 0.3], 2000, dt=DT, seed=9)
    _, b = run_chain([0.1, 0.2, 0.3], 4000, dt=DT / 2, seed=9)
    np.testing.assert_array_equal(b["chain.f_filtered"][::2], a["chain.f_filtered"])
    np.testing.assert_array_equal(b["chain.f_raw"][::2], a["chain.f_raw"])


def test_chain_parameters_are_reachable_and_checked():
    sim, _ = run_chain([0.0, 0.0, 0.0], 10)
    sim.set_param("chain.sensor.noise_std", 0.0)
    sim.set_param("chain.sensor.bias", [0.5, 0.5, 0.5])
    sim.reset()
    res = sim.run(steps=400)
    np.testing.assert_allclose(res["chain.f_filtered"][-1], [0.5, 0.5, 0.5], rtol=1e-12)
    with pytest.raises(ValueError, match="decimate_mode"):
        sensor_chain(decimate_mode="mean")
    with pytest.raises(ValueError, match="resolution"):
        sensor_chain(resolution=-1.0)
    with pytest.raises(ValueError, match="filtered_std"):
        raw_noise_for(1e-6, 1 / 160)
