"""A signal-driven switch: the output is the input chosen by a select signal."""

from __future__ import annotations

import numpy as np
from numba import njit

from . import checks
from .base import Block
from .layout import Fields

__all__ = ["Switch"]

MAX_INPUTS = 64
"""The most data inputs a :class:`Switch` takes."""

_PARAMS = Fields("Switch parameters", ("n_inputs", 1))
_P = _PARAMS.at


@njit(cache=True)
def _switch_output(k, x, u, p, y):
    w = y.size
    n = int(p[_P.n_inputs])
    s = u[n * w]
    if not s == s:
        for c in range(w):
            y[c] = np.nan
        return
    i = np.rint(s)
    if i < 0.0:
        i = 0.0
    elif i > n - 1.0:
        i = n - 1.0
    at = int(i) * w
    for c in range(w):
        y[c] = u[at + c]


class Switch(Block):
    """``y = u_(i+1)`` with ``i = clip(round(select), 0, n - 1)``: the 0-based input chosen by ``select``.

    ``round`` is to the nearest integer, halves to even (``numpy.rint``): ``select``
    0.4 picks ``u1``, 0.6 and 1.5 pick ``u2``, -3 picks ``u1`` and 99 ``un``. A NaN
    ``select`` gives NaN on every channel (never a silent choice).

    Args:
        n: the number of data inputs, 1 to 64.
        width: the width of every data input and of ``y`` (default inherited from ``u1``).

    Ports: inputs ``u1`` ... ``un`` (all of one width) and ``select`` (width 1); output
    ``y``; direct feedthrough from every input. Stateless. Units: ``y`` takes the
    unit of the data inputs when they all have the same one.
    """

    output = staticmethod(_switch_output)
    passes_units = True

    def __init__(self, n: int, width: int | None = None, **kw):
        super().__init__(**kw)
        self.n = checks.count("Switch n", n, 1, MAX_INPUTS)
        w = checks.width("Switch width", width)
        if w == 0:
            raise ValueError(f"Switch width must be an integer >= 1 or None (inherit), got {width!r}")
        for i in range(1, self.n + 1):
            self.declare_input(f"u{i}", w)
        self.declare_input("select", 1)
        self.declare_output("y", w)

    def infer_output_widths(self, input_widths):
        known = [input_widths[f"u{i}"] for i in range(1, self.n + 1) if input_widths[f"u{i}"] is not None]
        return {"y": known[0]} if known and self.outputs["y"].width is None else {}

    def infer_output_units(self, input_units):
        units = {input_units.get(f"u{i}") for i in range(1, self.n + 1)}
        return {"y": units.pop()} if len(units) == 1 and None not in units else {}

    def configure(self, dt):
        w = self.output_width("y")
        wrong = {name: port.width for name, port in self.inputs.items() if name != "select" and port.width != w}
        if wrong:
            raise ValueError(f"Switch inputs must all have the width of y ({w}), got {wrong}")

    def pack_params(self, values, dt):
        return _PARAMS.pack(n_inputs=float(self.n))
