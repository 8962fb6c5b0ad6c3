"""The force sensor: sampling, Gaussian noise, bias, saturation and quantization (Nano17 class).

At each of its ticks (5 kHz by default) the sensor reads the true force ``f``
(3, N) and outputs, per axis ``i``::

    y_i = q_i round((clip(f_i + n_i + b_i, -limit_i, limit_i)) / q_i)

with ``n_i`` zero-mean Gaussian noise of standard deviation ``noise_std_i``,
``b_i`` the bias and ``q_i`` the resolution (round half up: ``floor(z + 1/2)``).

Noise model: white Gaussian, independent across axes and samples, drawn by a
counter-based generator in the kernel: the draws of sample ``n`` are a
function of ``(seed, n)`` only. Four splitmix64 outputs
``mix(seed_key + c * 0x9E3779B97F4A7C15)`` at counters ``c = 4 n + 1 .. 4 n + 4``
(``seed_key = mix(seed + 0x9E3779B97F4A7C15)``) give two pairs of 53-bit
uniforms ``(u1, u2)``, ``u1`` in (0, 1); Box-Muller turns the first pair into
the x and y draws (``r cos``, ``r sin`` with ``r = sqrt(-2 ln u1)``, angle
``2 pi u2``) and the second into the z draw (``r cos``).
``n`` counts the sensor's own samples (a state, back to 0 on ``sim.reset()``),
so the same seed gives the same noise in every run, after a reset, at any base
period, and whatever other blocks do with ``np.random``.
:meth:`ForceSensor.reference_noise` computes the same sequence in numpy.
Two sensors with the same seed draw the same noise: give each its own seed.

Quantization noise: with ``noise_std`` at least about half the resolution the
Gaussian noise dithers the quantizer, and the rounding error is close to
uniform on ``[-q/2, q/2]``, white and independent of the signal: the output
noise variance is ``noise_std^2 + q^2 / 12`` (:func:`output_noise_std`).

Defaults (Nano17 class; the paper's sensor is an ATI Nano17 SI-25-0.25):
``resolution = 1/160 N``, the figure ATI gives for the SI-25-0.25 calibration
(1/320 N for SI-12-0.12 and 1/80 N for SI-50-0.5, with a 16-bit DAQ);
``noise_std = 1/160 N``, because the quoted resolution is noise-limited
(the smallest detectable change is about one count of noise); ``bias = 0``;
``limit = (25, 25, 35) N``, the SI-25-0.25 sensing ranges (Fx, Fy, Fz).
The paper reports 0.01 N after its filter chain, more than these figures
predict (about 5e-4 N standard deviation, see ``palpate.diagrams.exploration.sensing``): the
real set-up was noisier than the data sheet. ``palpate.diagrams.exploration.sensing.raw_noise_for``
gives the ``noise_std`` that reproduces a chosen filtered noise level.
"""

from __future__ import annotations

import numbers

import numpy as np
from numba import njit

from palpate.blocks import checks
from palpate.blocks.base import Block
from palpate.blocks.layout import Fields
from palpate.blocks.noise import normal_pair, stream_key

__all__ = ["ForceSensor", "output_noise_std", "NANO17_RESOLUTION", "NANO17_NOISE_STD", "NANO17_RANGE"]

NANO17_RESOLUTION = 1.0 / 160.0
NANO17_NOISE_STD = 1.0 / 160.0
NANO17_RANGE = (25.0, 25.0, 35.0)

_NAME = "ForceSensor"
_GOLDEN = 0x9E3779B97F4A7C15
_MIX1 = 0xBF58476D1CE4E5B9
_MIX2 = 0x94D049BB133111EB


def _seed(value) -> float:
    arr = np.array(value, dtype=np.float64) if not isinstance(value, numbers.Integral) else np.array(float(value))
    if arr.size != 1:
        raise ValueError(f"{_NAME} seed must be one integer, got {value!r}")
    s = float(arr.reshape(-1)[0])
    if not np.isfinite(s) or s < 0 or s != int(s) or s >= 2.0**53:
        raise ValueError(f"{_NAME} seed must be an integer in [0, 2**53), got {value!r}")
    return s


def output_noise_std(noise_std, resolution) -> np.ndarray:
    """Standard deviation of the sensor's output noise: ``sqrt(noise_std^2 + resolution^2 / 12)``."""
    s = np.asarray(noise_std, dtype=np.float64)
    q = np.asarray(resolution, dtype=np.float64)
    return np.sqrt(s**2 + q**2 / 12.0)


_PARAMS = Fields("ForceSensor parameters", ("noise_std", 3), ("resolution", 3), ("bias", 3), ("limit", 3), ("seed", 1))
_P = _PARAMS.at
_STATE = Fields("ForceSensor state", ("count", 1))
_X = _STATE.at


@njit(cache=True)
def _sensor_output(k, x, u, p, y):
    key = stream_key(p[_P.seed])
    base = np.uint64(int(x[_X.count])) * np.uint64(4)
    g0, g1 = normal_pair(key, base + np.uint64(1))
    g2, _ = normal_pair(key, base + np.uint64(3))
    for i in range(3):
        g = g0 if i == 0 else (g1 if i == 1 else g2)
        v = u[i] + p[_P.noise_std + i] * g + p[_P.bias + i]
        lim = p[_P.limit + i]
        if v > lim:
            v = lim
        elif v < -lim:
            v = -lim
        q = p[_P.resolution + i]
        y[i] = q * np.floor(v / q + 0.5)


@njit(cache=True)
def _sensor_update(k, x, u, p):
    x[_X.count] += 1.0


class ForceSensor(Block):
    """A 3-axis force sensor: samples ``f``, adds Gaussian noise and bias, saturates, quantizes.

    Ports: input ``f`` (3, N, the true force), output ``y`` (3, N, the reading;
    direct feedthrough: the sample is taken at the tick it is read).

    Parameters (scalars or 3 per-axis values; changeable with ``set_param``):
        noise_std: standard deviation of the Gaussian noise, N (>= 0; default 1/160).
        resolution: quantization step, N (> 0; default 1/160).
        bias: constant offset added before quantization, N (default 0).
        limit: sensing range, N (> 0, may be inf; default (25, 25, 35)).
        seed: integer seed of the noise (default 0).

    Runs at 5 kHz by default (``sample_time=2e-4`` when neither ``rate`` nor
    ``sample_time`` is given; ``rate=1`` on a 0.2 ms base tick). State:
    ``count``, the number of samples taken (it indexes the noise sequence).
    Noise model and defaults: see the module docstring.
    """

    output = staticmethod(_sensor_output)
    update = staticmethod(_sensor_update)

    def __init__(self, noise_std=NANO17_NOISE_STD, resolution=NANO17_RESOLUTION, bias=0.0, seed=0,
                 limit=NANO17_RANGE, *, rate=None, offset=0, sample_time=None):
        if rate is None and sample_time is None:
            sample_time = 2e-4
        super().__init__(rate=1 if rate is None else rate, offset=offset, sample_time=sample_time)
        self.declare_param("noise_std", checks.per_axis(f"{_NAME} noise_std", noise_std, minimum=0, strict=False))
        self.declare_param("resolution", checks.per_axis(f"{_NAME} resolution", resolution, minimum=0))
        self.declare_param("bias", checks.per_axis(f"{_NAME} bias", bias))
        self.declare_param("limit", checks.per_axis(f"{_NAME} limit", limit, minimum=0, allow_inf=True))
        self.declare_param("seed", _seed(seed))
        self.declare_input("f", 3, unit="N")
        self.declare_output("y", 3, unit="N")
        _STATE.declare_states(self, count=np.zeros(1))
        self.declare_direct_feedthrough(("f", "y"))
        _PARAMS.check(self, "param")

    def pack_params(self, values, dt):
        return _PARAMS.pack(noise_std=checks.per_axis(f"{_NAME} noise_std", values["noise_std"], minimum=0, strict=False),
                            resolution=checks.per_axis(f"{_NAME} resolution", values["resolution"], minimum=0),
                            bias=checks.per_axis(f"{_NAME} bias", values["bias"]),
                            limit=checks.per_axis(f"{_NAME} limit", values["limit"], minimum=0, allow_inf=True),
                            seed=_seed(values["seed"]))

    @property
    def output_noise_std(self) -> np.ndarray:
        """Per-axis standard deviation of the reading's noise, quantization included."""
        return output_noise_std(self.params["noise_std"], self.params["resolution"])

    @staticmethod
    def reference_noise(seed: int, count: int, start: int = 0) -> np.ndarray:
        """The standard-normal draws of samples ``start .. start + count - 1``, shape (count, 3), in numpy.

        The sensor's noise on axis i at sample n is ``noise_std[i] * reference_noise(seed, ...)[n, i]``.
        """
        seed = int(_seed(seed))
        with np.errstate(over="ignore"):
            key = _splitmix(np.array([seed], dtype=np.uint64) + np.uint64(_GOLDEN))[0]
            n = np.arange(start, start + count, dtype=np.uint64)[:, None]
            c = n * np.uint64(4) + np.array([1, 3], dtype=np.uint64)[None, :]
            z1 = _splitmix(key + c * np.uint64(_GOLDEN))
            z2 = _splitmix(key + (c + np.uint64(1)) * np.uint64(_GOLDEN))
        u1 = ((z1 >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
        u2 = (z2 >> np.uint64(11)).astype(np.float64) * 2.0**-53
        r = np.sqrt(-2.0 * np.log(u1))
        phase = 2.0 * np.pi * u2
        return np.column_stack([r[:, 0] * np.cos(phase[:, 0]), r[:, 0] * np.sin(phase[:, 0]), r[:, 1] * np.cos(phase[:, 1])])


def _splitmix(z: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(_MIX1)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(_MIX2)
        return z ^ (z >> np.uint64(31))
