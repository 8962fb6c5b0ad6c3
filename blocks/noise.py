"""Noise sources: Gaussian white noise and Simulink's band-limited white noise.

Both draw from a counter-based generator in the kernel: the draws of the
block's sample ``n`` (its own ticks, counted in the state ``count``, back to 0 on
``reset()``) are a function of ``(seed, n)`` only, so a run reproduces after a
reset, a recompile, a saved and loaded diagram, at any base period and whatever
else uses ``np.random``. The generator is ForceSensor's (``palpate.plants.sensor``):
``key = mix(seed + G)`` with ``G = 0x9E3779B97F4A7C15`` and ``mix`` the splitmix64
finalizer; the pair ``j`` of sample ``n`` (channels ``2 j`` and ``2 j + 1``) takes
the two counters ``c = 2 (n J + j) + 1`` and ``c + 1`` (``J = ceil(width / 2)``),
``u1 = (mix(key + c G) >> 11 + 1/2) 2^-53`` in (0, 1) and
``u2 = (mix(key + (c + 1) G) >> 11) 2^-53``, and Box-Muller gives
``r cos(2 pi u2)`` to channel ``2 j`` and ``r sin(2 pi u2)`` to ``2 j + 1``, with
``r = sqrt(-2 ln u1)``: independent standard normal draws across channels and
samples. :func:`reference_normals` computes the same numbers in numpy.

``seed=None`` draws a seed from the operating system's entropy at construction
and records it in ``block.seed`` (and the parameter ``seed``): blocks built with
``seed=None`` get distinct streams; two blocks given the same seed draw the same.
"""

from __future__ import annotations

import inspect
import secrets

import numpy as np
from numba import njit

from . import checks
from .arguments import _CALL, _Call   # the recorded call is rewritten with a drawn seed (_record_seed)
from .base import Block
from .layout import Fields

__all__ = ["WhiteNoise", "BandLimitedNoise", "reference_normals"]

_GOLDEN = 0x9E3779B97F4A7C15
_MIX1 = 0xBF58476D1CE4E5B9
_MIX2 = 0x94D049BB133111EB
SEED_LIMIT = 2**53
"""Seeds are integers in ``[0, 2**53)`` (exact in the float64 parameter array)."""

_HEADER = Fields("noise parameter header", ("seed", 1), ("width", 1))
_PARAMS = Fields("noise parameters", ("header", _HEADER), ("std", None), ("mean", None))
_P = _PARAMS.at
_STATE = Fields("noise state", ("count", 1))
_X = _STATE.at


@njit(cache=True)
def stream_key(seed):
    """The splitmix64 key of a stream: the finalizer of ``seed + golden gamma`` (``seed`` an exact float64)."""
    z = np.uint64(int(seed)) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def normal_pair(key, c):
    """Two independent standard normals from counters ``c`` and ``c + 1`` of stream ``key`` (Box-Muller).

    Each counter gives a uniform from the splitmix64 finalizer of ``key + counter * gamma`` (53 bits;
    the first shifted by half a step so that it is never 0).
    """
    z = key + c * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    u1 = (np.float64(z >> np.uint64(11)) + 0.5) * 1.1102230246251565e-16
    z = key + (c + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    u2 = np.float64(z >> np.uint64(11)) * 1.1102230246251565e-16
    r = np.sqrt(-2.0 * np.log(u1))
    return r * np.cos(2.0 * np.pi * u2), r * np.sin(2.0 * np.pi * u2)


@njit(cache=True)
def _noise_output(k, x, u, p, y):
    w = y.size
    key = stream_key(p[_P.header.seed])
    pairs = (w + 1) // 2
    mean0 = _P.std + w
    base = np.uint64(int(x[_X.count])) * np.uint64(pairs)
    for j in range(pairs):
        g0, g1 = normal_pair(key, (base + np.uint64(j)) * np.uint64(2) + np.uint64(1))
        i = 2 * j
        y[i] = p[mean0 + i] + p[_P.std + i] * g0
        if i + 1 < w:
            y[i + 1] = p[mean0 + i + 1] + p[_P.std + i + 1] * g1


@njit(cache=True)
def _noise_update(k, x, u, p):
    x[_X.count] += 1.0


def _splitmix(z: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(_MIX1)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(_MIX2)
        return z ^ (z >> np.uint64(31))


def reference_normals(seed: int, width: int, count: int, start: int = 0) -> np.ndarray:
    """The standard normal draws of samples ``start .. start + count - 1``, shape (count, width), in numpy.

    A noise block's output at its sample n is ``mean + std * reference_normals(seed, width, ...)[n]``.
    """
    seed = checks.integer("reference_normals seed", seed, 0, SEED_LIMIT - 1)
    width = checks.count("reference_normals width", width)
    pairs = (width + 1) // 2
    with np.errstate(over="ignore"):
        key = _splitmix(np.array([seed], dtype=np.uint64) + np.uint64(_GOLDEN))[0]
        n = np.arange(start, start + count, dtype=np.uint64)[:, None]
        c = (n * np.uint64(pairs) + np.arange(pairs, dtype=np.uint64)[None, :]) * np.uint64(2) + np.uint64(1)
        z1 = _splitmix(key + c * np.uint64(_GOLDEN))
        z2 = _splitmix(key + (c + np.uint64(1)) * np.uint64(_GOLDEN))
    u1 = ((z1 >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
    u2 = (z2 >> np.uint64(11)).astype(np.float64) * 2.0**-53
    r = np.sqrt(-2.0 * np.log(u1))
    out = np.empty((count, 2 * pairs))
    out[:, 0::2] = r * np.cos(2.0 * np.pi * u2)
    out[:, 1::2] = r * np.sin(2.0 * np.pi * u2)
    return out[:, :width]


def _seed(owner: str, seed) -> int:
    if seed is None:
        return secrets.randbits(53)
    return checks.integer(f"{owner} seed", seed, 0, SEED_LIMIT - 1)


def _record_seed(block) -> None:
    """Put the drawn seed into the block's recorded constructor call, so a saved diagram rebuilds the same stream."""
    call = block.__dict__.get(_CALL)
    if call is None or call.lost is not None:
        return
    bound = inspect.signature(type(block).__init__).bind(block, *call.args, **call.kw)
    bound.arguments["seed"] = block.seed
    block.__dict__[_CALL] = _Call(bound.args[1:], bound.kwargs, call.lost)


def _channels(field: str, value, *, minimum_zero: bool) -> np.ndarray:
    arr = checks.finite_array(field, value)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.size == 0):
        raise ValueError(f"{field} must be a scalar or a 1-D vector (one per channel), got shape {arr.shape}")
    if minimum_zero and np.any(arr < 0):
        raise ValueError(f"{field} must be non-negative, got {checks.show(arr)}")
    return arr.reshape(-1) if arr.ndim else arr


def _width(owner: str, width, *arrays: np.ndarray) -> int:
    sizes = {a.size for a in arrays if a.ndim == 1 and a.size != 1}
    w = checks.width(f"{owner} width", width)
    if w is not None:
        if w < 1:
            raise ValueError(f"{owner} width must be an integer >= 1 or None, got {width!r}")
        sizes.add(w)
    if len(sizes) > 1:
        raise ValueError(f"{owner}: the per-channel values and width disagree on the width: {sorted(sizes)}")
    return sizes.pop() if sizes else 1


class _Noise(Block):
    """Shared machinery: seed, count state, the kernel's parameters."""

    output = staticmethod(_noise_output)
    update = staticmethod(_noise_update)

    def _declare(self, owner: str, seed, w: int, unit) -> None:
        self.seed = _seed(owner, seed)
        if seed is None:
            _record_seed(self)
        self.declare_param("seed", float(self.seed))
        self.declare_output("y", w, unit)
        _STATE.declare_states(self, count=0.0)
        self.width = w

    def _pack(self, owner: str, seed, std: np.ndarray, mean: np.ndarray) -> np.ndarray:
        s = checks.real(f"{owner} seed", seed)
        if not (s == int(s) and 0 <= s < SEED_LIMIT):
            raise ValueError(f"{owner} seed must be an integer in [0, 2**53), got {s!r}")
        w = self.width
        return _PARAMS.pack(header=_HEADER.pack(seed=s, width=float(w)),
                            std=np.broadcast_to(std, (w,)), mean=np.broadcast_to(mean, (w,)))


class WhiteNoise(_Noise):
    """Gaussian white noise: ``y[n] = mean + std * g[n]``, ``g[n]`` independent standard normal per channel.

    ``n`` counts the block's own samples (one per period); the generator is
    counter-based (module docstring), so runs reproduce across ``reset()``,
    recompiles and saved diagrams.

    Args:
        std: standard deviation per sample, a scalar or one per channel (>= 0, finite).
        seed: an integer in ``[0, 2**53)``, or None: one drawn now and recorded in ``block.seed``.
        width: the number of channels (default: from a vector ``std``/``mean``, else 1).
        mean: the mean, a scalar or one per channel (default 0).
        unit: the unit of ``y`` for plots (e.g. "N"), or None.

    Output ``y`` (width). Parameters ``std``, ``mean``, ``seed`` (changeable by
    ``set_param``). State ``count`` (samples drawn). No inputs.
    """

    def __init__(self, std, seed=None, width: int | None = None, mean=0.0, *, unit: str | None = None, **kw):
        super().__init__(**kw)
        owner = "WhiteNoise"
        std_a = _channels(f"{owner} std", std, minimum_zero=True)
        mean_a = _channels(f"{owner} mean", mean, minimum_zero=False)
        w = _width(owner, width, std_a, mean_a)
        self.declare_param("std", std_a)
        self.declare_param("mean", mean_a)
        self._declare(owner, seed, w, unit)

    def pack_params(self, values, dt):
        owner = "WhiteNoise"
        std = _channels(f"{owner} std", values["std"], minimum_zero=True)
        mean = _channels(f"{owner} mean", values["mean"], minimum_zero=False)
        for field, arr in (("std", std), ("mean", mean)):
            if arr.size not in (1, self.width):
                raise ValueError(f"{owner} {field} must have 1 or {self.width} entries, got {arr.size}")
        return self._pack(owner, values["seed"], std, mean)


class BandLimitedNoise(_Noise):
    """Simulink's band-limited white noise: ``y[n] = sqrt(power / T) * g[n]``, ``T`` the block's period in s.

    White noise of power spectral density ``power`` (units^2/Hz, two-sided in
    Simulink's sense: the variance of each sample is ``power / T``), held over the
    block's period; a continuous system driven by it sees the intensity
    ``power`` whatever the period, as long as the period is short against its
    time constants (Simulink's rule: ``T`` about 1/100 of the smallest). ``g[n]``
    as for :class:`WhiteNoise`.

    Args:
        power: the noise power, a scalar or one per channel (>= 0).
        seed, width: as :class:`WhiteNoise`. ``unit``: the unit of ``y``.

    Output ``y``. Parameters ``power``, ``seed``. State ``count``.
    """

    def __init__(self, power, seed=None, width: int | None = None, *, unit: str | None = None, **kw):
        super().__init__(**kw)
        owner = "BandLimitedNoise"
        power_a = _channels(f"{owner} power", power, minimum_zero=True)
        w = _width(owner, width, power_a)
        self.declare_param("power", power_a)
        self._declare(owner, seed, w, unit)

    def pack_params(self, values, dt):
        owner = "BandLimitedNoise"
        power = _channels(f"{owner} power", values["power"], minimum_zero=True)
        if power.size not in (1, self.width):
            raise ValueError(f"{owner} power must have 1 or {self.width} entries, got {power.size}")
        T = self.period(dt) if dt is not None else None
        if T is None:
            return self._pack(owner, values["seed"], np.zeros(1), np.zeros(1))
        std = np.sqrt(power / T)
        if not np.isfinite(std).all():
            raise ValueError(f"{owner} power / period gives a non-finite std {checks.show(std)} (power "
                             f"{checks.show(power)}, period {T:g} s)")
        return self._pack(owner, values["seed"], std, np.zeros(1))
