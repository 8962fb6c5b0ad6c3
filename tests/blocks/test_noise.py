"""WhiteNoise and BandLimitedNoise: variance, independence, whiteness, reproducibility, distinct streams."""

import numpy as np
import pytest

from palpate.blocks import BandLimitedNoise, WhiteNoise
from palpate.blocks.noise import reference_normals
from palpate.blocks.testing import run_block
from palpate.diagrams import Diagram

N = 20_000


def autocorrelation(x, lags):
    x = x - x.mean()
    return np.array([np.dot(x[:-lag], x[lag:]) / np.dot(x, x) for lag in lags])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_white_noise_has_its_std_mean_and_is_white_and_uncorrelated(seed):
    std, mean = np.array([0.5, 2.0, 1.0]), np.array([0.0, 1.0, -3.0])
    y = run_block(WhiteNoise(std, seed=seed, mean=mean), steps=N).outputs["y"]
    assert np.all(np.abs(y.std(axis=0) / std - 1) < 0.03)
    assert np.all(np.abs(y.mean(axis=0) - mean) < 4 * std / np.sqrt(N))
    corr = np.corrcoef(y.T)[np.triu_indices(3, 1)]
    assert np.all(np.abs(corr) < 4 / np.sqrt(N))            # 4 standard errors
    for c in range(3):
        assert np.all(np.abs(autocorrelation(y[:, c], [1, 2, 5, 17])) < 4 / np.sqrt(N))
    np.testing.assert_array_equal(y, mean + std * reference_normals(seed, 3, N))


def test_band_limited_noise_has_variance_power_over_the_period():
    power = 2e-3
    for dt, rate in ((1e-3, 1), (1e-3, 4)):
        y = run_block(BandLimitedNoise(power, seed=5, width=2, rate=rate), steps=N * rate, dt=dt).outputs["y"][::rate]
        T = dt * rate
        assert np.all(np.abs(y.var(axis=0) / (power / T) - 1) < 0.06)    # variance: 2 x the std's 3 %
        assert np.all(np.abs(autocorrelation(y[:, 0], [1, 3])) < 4 / np.sqrt(N))


def test_streams_reproduce_across_reset_recompile_and_saving_and_differ_between_blocks(tmp_path):
    a, b = WhiteNoise(1.0), WhiteNoise(1.0)
    assert a.seed != b.seed and 0 <= a.seed < 2**53
    d = Diagram(dt=0.01)
    d.add("a", a)
    d.add("b", b)
    d.add("c", WhiteNoise(1.0, seed=a.seed))
    sim = d.compile(log=["a.y", "b.y", "c.y"])
    first = sim.run(steps=500)
    sim.reset()
    again = sim.run(steps=500)
    recompiled = d.compile(log=["a.y"]).run(steps=500)
    d.save(tmp_path / "noise.toml")                      # the drawn seed is saved with the block
    loaded = Diagram.load(tmp_path / "noise.toml").compile(log=["a.y"]).run(steps=500)
    np.testing.assert_array_equal(first["a.y"], loaded["a.y"])
    np.testing.assert_array_equal(first["a.y"], again["a.y"])
    np.testing.assert_array_equal(first["a.y"], recompiled["a.y"])
    np.testing.assert_array_equal(first["a.y"], first["c.y"])             # same seed, same stream
    assert abs(np.corrcoef(first["a.y"][:, 0], first["b.y"][:, 0])[0, 1]) < 0.2


@pytest.mark.parametrize("make, match", [
    (lambda: WhiteNoise(-1.0), "WhiteNoise std must be non-negative"),
    (lambda: WhiteNoise(np.inf), "WhiteNoise std must be finite"),
    (lambda: WhiteNoise(1.0, seed=-1), r"WhiteNoise seed must be an integer from 0 to"),
    (lambda: WhiteNoise(1.0, seed=1.5), "WhiteNoise seed must be an integer"),
    (lambda: WhiteNoise([1.0, 2.0], width=3), "WhiteNoise: the per-channel values and width disagree"),
    (lambda: WhiteNoise(1.0, mean=np.nan), "WhiteNoise mean"),
    (lambda: BandLimitedNoise(-2.0), "BandLimitedNoise power must be non-negative"),
    (lambda: BandLimitedNoise(1.0, width=0), "BandLimitedNoise width must be an integer >= 1"),
])
def test_bad_input_names_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()
