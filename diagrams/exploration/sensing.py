"""The paper's force-sensing chain as a reusable nested diagram (paper Sec. 5).

``sensor_chain()`` returns a ``Diagram(dt=None)`` to nest in a diagram whose
base period divides 0.2 ms (the intended one is ``Diagram(dt=2e-4)``, 5 kHz)::

    f --> ForceSensor (5 kHz) --> MovingAverage(40) (5 kHz) --> Decimate(5) --> MovingAverage(30) (1 kHz) --> f_filtered
              |                          |
              +--> f_raw                 +--> f_fast

Rates are given as ``sample_time`` (0.2 ms for the sensor, the 40-tap average
and the decimator; 1 ms for the 30-tap average), so on a 0.2 ms base tick the
blocks run at ``rate=1, 1, 1, 5``, and on a 0.1 ms tick at ``2, 2, 2, 10``; a
base period that does not divide 0.2 ms is refused when compiling. All offsets
are 0: the decimator emits at base ticks ``0, 5, 10, ...`` (on 0.2 ms), the
ticks of the 30-tap average and of a 1 kHz controller (``ComputedTorque``'s
default ``sample_time=1e-3``), which therefore reads a value computed in the
same tick. ``decimate_mode="sample"`` (default) keeps every fifth 40-tap
average, as the paper's "downsampling"; ``"average"`` averages the five.

Group delay (every stage is a symmetric FIR, so the delay is exact and the
same at every frequency): an ``N``-tap moving average at period T delays by
``(N - 1) T / 2``: 19.5 x 0.2 ms = 3.9 ms for the 40-tap average at 5 kHz and
14.5 x 1 ms = 14.5 ms for the 30-tap average at 1 kHz; decimation by sampling
adds nothing at the 1 kHz sample instants (a 5 kHz reader of the held value
sees on average 0.4 ms more), decimation by averaging adds 0.4 ms. Total at
the controller: 18.4 ms (18.8 ms averaging); :func:`chain_group_delay`.
Magnitude: -3 dB at about 0.443 / (N T): 55 Hz for the 40-tap stage, 14.8 Hz
for the 30-tap stage (first null at 33.3 Hz): the chain is a ~14 Hz low-pass.

Where the delay matters: (1) force control. A pure delay tau costs
``360 f tau`` degrees of phase at frequency f: 33 degrees at 5 Hz, 66 degrees at
10 Hz, so a force loop (hybrid controller's force space, the admittance
corrector) closed through this chain must cross over below about 3-5 Hz, and
its gain must be set with the delay in the loop; contact is detected about
20 ms late (at 10 mm/s, 0.2 mm of extra indentation). (2) Impedance
estimation: a force that lags the position by 18.4 ms looks like negative
damping/mass terms in ``f = K p + B p' + M p''``; align the positions with the
same delay (or filter them with the same chain) before regressing. The motion
loop (``ComputedTorque`` on ``p``, ``v``) does not see this delay.

Noise through the chain (white input of variance ``s^2`` at 5 kHz): the output
at a 1 kHz instant is ``sum_n h[n] u[k - n]`` with ``h = box_40 / 40`` convolved
with ``comb_30 / 30`` (30 unit impulses 5 samples apart; for "average" also
convolved with ``box_5 / 5``). For "sample", ``h[n] = c(n) / 1200`` with ``c(n)``
the number of (i, j), ``0 <= i < 30``, ``0 <= j < 40``, with ``5 i + j = n``:
``c`` rises 1..7 (each 5 times), stays 8 for 115 samples and falls 7..1, so
``sum c = 1200``, ``sum c^2 = 2 * 5 * (1 + 4 + ... + 49) + 115 * 64 = 8760`` and the
variance gain is ``8760 / 1200^2 = 0.006083`` (std gain 0.0780; 0.0779 when
averaging). The sensor's output noise (Gaussian plus quantization,
``s^2 + q^2 / 12``, see ``palpate.plants.sensor``) passes with that gain:
:func:`predicted_noise_std`. With the Nano17 defaults (``s = q = 1/160 N``):
5.1e-4 N. The paper's 0.01 N needs about 0.13 N of raw noise
(:func:`raw_noise_for`).
"""

from __future__ import annotations

import numpy as np

from palpate.blocks import checks
from palpate.blocks.filters import Decimate, MovingAverage
from palpate.plants.sensor import NANO17_NOISE_STD, NANO17_RANGE, NANO17_RESOLUTION, ForceSensor, output_noise_std

from palpate.diagrams.diagram import Diagram

__all__ = [
    "sensor_chain", "chain_impulse_response", "chain_noise_gain", "predicted_noise_std", "raw_noise_for",
    "chain_group_delay", "FAST_TAPS", "SLOW_TAPS", "DECIMATION", "SAMPLE_PERIOD",
]

SAMPLE_PERIOD = 2e-4
FAST_TAPS = 40
DECIMATION = 5
SLOW_TAPS = 30
MODES = ("sample", "average")


def _chain_sizes(fast_taps, decimation, slow_taps, mode) -> tuple[int, int, int, str]:
    """The chain's tap counts, decimation factor and decimation mode, through :mod:`palpate.blocks.checks`."""
    return (checks.count("sensor_chain fast_taps", fast_taps), checks.count("sensor_chain decimation", decimation),
            checks.count("sensor_chain slow_taps", slow_taps), checks.one_of("sensor_chain decimate_mode", mode, MODES))


def sensor_chain(noise_std=NANO17_NOISE_STD, resolution=NANO17_RESOLUTION, bias=0.0, seed=0, limit=NANO17_RANGE,
                 *, sample_period: float = SAMPLE_PERIOD, fast_taps: int = FAST_TAPS, decimation: int = DECIMATION,
                 slow_taps: int = SLOW_TAPS, decimate_mode: str = "sample") -> Diagram:
    """The sensor and the paper's filter chain as a nested diagram (see the module docstring).

    Exported input ``f`` (3, N: the true force). Exported outputs ``f_filtered``
    (3, N, at 1 kHz, held in between), ``f_raw`` (the sensor reading at 5 kHz) and
    ``f_fast`` (after the 40-tap average, 5 kHz). Inner blocks: ``sensor``
    (:class:`palpate.plants.sensor.ForceSensor`, its parameters are this function's
    first five arguments), ``ma_fast``, ``decimate``, ``ma_slow``; e.g.
    ``sim.set_param("chain.sensor.noise_std", ...)`` when nested as ``"chain"``.
    """
    fast_taps, decimation, slow_taps, decimate_mode = _chain_sizes(fast_taps, decimation, slow_taps, decimate_mode)
    sample_period = checks.positive("sensor_chain sample_period (s)", sample_period)
    d = Diagram(dt=None, name="sensor_chain")
    d.add("sensor", ForceSensor(noise_std, resolution, bias, seed, limit, sample_time=sample_period))
    d.add("ma_fast", MovingAverage(fast_taps, sample_time=sample_period))
    d.add("decimate", Decimate(decimation, mode=decimate_mode, sample_time=sample_period))
    d.add("ma_slow", MovingAverage(slow_taps, sample_time=sample_period * decimation))
    d.connect("sensor.y", "ma_fast.u")
    d.connect("ma_fast.y", "decimate.u")
    d.connect("decimate.y", "ma_slow.u")
    d.export_input("f", "sensor.f", width=3)
    d.export_output("f_filtered", "ma_slow.y")
    d.export_output("f_raw", "sensor.y")
    d.export_output("f_fast", "ma_fast.y")
    return d


def chain_impulse_response(fast_taps: int = FAST_TAPS, decimation: int = DECIMATION, slow_taps: int = SLOW_TAPS,
                           decimate_mode: str = "sample") -> np.ndarray:
    """Weights ``h[n]`` of the filtered output at a 1 kHz instant on the sensor samples ``n`` samples before it."""
    fast_taps, decimation, slow_taps, decimate_mode = _chain_sizes(fast_taps, decimation, slow_taps, decimate_mode)
    h = np.ones(fast_taps) / fast_taps
    if decimate_mode == "average":
        h = np.convolve(h, np.ones(decimation) / decimation)
    comb = np.zeros((slow_taps - 1) * decimation + 1)
    comb[::decimation] = 1.0 / slow_taps
    return np.convolve(h, comb)


def chain_noise_gain(fast_taps: int = FAST_TAPS, decimation: int = DECIMATION, slow_taps: int = SLOW_TAPS,
                     decimate_mode: str = "sample") -> float:
    """Ratio of the output to the input noise standard deviation for white input: ``sqrt(sum h^2)``."""
    h = chain_impulse_response(fast_taps, decimation, slow_taps, decimate_mode)
    return float(np.sqrt(np.sum(h**2)))


def predicted_noise_std(noise_std=NANO17_NOISE_STD, resolution=NANO17_RESOLUTION, **chain) -> np.ndarray:
    """Standard deviation (N) of ``f_filtered`` around its mean: gain x ``sqrt(noise_std^2 + resolution^2 / 12)``."""
    return chain_noise_gain(**chain) * output_noise_std(noise_std, resolution)


def raw_noise_for(filtered_std: float, resolution=NANO17_RESOLUTION, **chain) -> np.ndarray:
    """The sensor ``noise_std`` (N) that gives ``filtered_std`` (N) at the chain's output (e.g. 0.01: the paper)."""
    g = chain_noise_gain(**chain)
    q = np.asarray(resolution, dtype=np.float64)
    var = (float(filtered_std) / g) ** 2 - q**2 / 12.0
    if np.any(var < 0):
        raise ValueError(f"filtered_std {filtered_std} is below what quantization alone gives ({g * q / np.sqrt(12)} N)")
    return np.sqrt(var)


def chain_group_delay(sample_period: float = SAMPLE_PERIOD, fast_taps: int = FAST_TAPS, decimation: int = DECIMATION,
                      slow_taps: int = SLOW_TAPS, decimate_mode: str = "sample") -> float:
    """Group delay (s) of ``f_filtered`` at its 1 kHz instants: the centroid of the impulse response."""
    h = chain_impulse_response(fast_taps, decimation, slow_taps, decimate_mode)
    return float(np.sum(np.arange(h.size) * h) / np.sum(h) * sample_period)
