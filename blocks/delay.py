"""An n-sample delay line."""

from __future__ import annotations

import numpy as np
from numba import njit

from . import checks
from .base import Block
from .control import _broadcast, _channel_values
from .layout import Fields

__all__ = ["Delay"]

MAX_DELAY = 2**24
"""The longest delay in samples (times the width: the ring buffer's entries, at most 128 MiB per channel)."""

_PARAMS = Fields("Delay parameters", ("n", 1))
_P = _PARAMS.at
_STATE = Fields("Delay state", ("index", 1), ("buffer", None))
_X = _STATE.at


@njit(cache=True)
def _delay_output(k, x, u, p, y):
    n = int(p[_P.n])
    w = y.size
    if n == 0:
        for c in range(w):
            y[c] = u[c]
        return
    at = _X.buffer + int(x[_X.index]) * w
    for c in range(w):
        y[c] = x[at + c]


@njit(cache=True)
def _delay_update(k, x, u, p):
    n = int(p[_P.n])
    if n == 0:
        return
    w = u.size
    i = int(x[_X.index])
    at = _X.buffer + i * w
    for c in range(w):
        x[at + c] = u[c]
    i += 1
    x[_X.index] = 0.0 if i == n else float(i)


class Delay(Block):
    """``y[k] = u[k - n]``, and ``initial`` for ``k < n`` (n of the block's own samples).

    ``n``: the delay, an integer >= 0 (0 is a direct feedthrough, ``y = u``; for
    ``n >= 1`` there is none, so the block breaks loops). ``initial``: the output
    before the first input arrives, a scalar or one value per channel (finite).

    Ports: input ``u``, output ``y``, any width (inherited unless ``width`` or a vector
    ``initial`` fixes it). States ``index`` (the ring position of the oldest sample)
    and ``buffer`` (n x w, the last n inputs). Units pass from ``u`` to ``y``.
    """

    output = staticmethod(_delay_output)
    update = staticmethod(_delay_update)
    passes_units = True

    def __init__(self, n: int, initial=0.0, width: int | None = None, **kw):
        super().__init__(**kw)
        self.n = checks.count("Delay n", n, 0, MAX_DELAY)
        init = _channel_values("Delay", "initial", initial)
        if not np.isfinite(init).all():
            raise ValueError(f"Delay initial must be finite, got {np.asarray(init).tolist()}")
        self._initial = init
        w = checks.width("Delay width", width)
        if init.ndim == 1:
            if w is not None and w != init.size:
                raise ValueError(f"Delay initial has {init.size} entries but width={w}")
            w = init.size
        self.declare_input("u", w)
        self.declare_output("y", w)
        if self.n > 0:
            self.declare_no_feedthrough()

    def configure(self, dt):
        w = self.output_width("y")
        if self.n * w > MAX_DELAY:
            raise ValueError(f"Delay n * width = {self.n * w} exceeds {MAX_DELAY} buffered values")
        self.declare_state("index", 0.0)
        self.declare_state("buffer", np.tile(_broadcast(self._initial, w), self.n))
        _STATE.check(self, "state", buffer=self.n * w)

    def pack_params(self, values, dt):
        return _PARAMS.pack(n=float(self.n))
