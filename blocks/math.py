"""Arithmetic blocks: gain, sum, element-wise product and quotient, saturation."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import checks
from .base import Block, StateSpaceLTI, as_float_array
from .layout import Fields

__all__ = ["Gain", "Sum", "Product", "Saturation"]


_GAIN = Fields("Gain kernel parameters", ("gain", ("rows", "columns"))).at
"""A scalar gain: 1 x 1; a matrix: row-major, row i at ``gain + i * columns`` (columns = the width of u)."""


@njit(cache=True)
def _scalar_gain_output(k, x, u, p, y):
    g = p[_GAIN.gain]
    for i in range(y.size):
        y[i] = g * u[i]


@njit(cache=True)
def _matrix_gain_output(k, x, u, p, y):
    n = u.size
    for i in range(y.size):
        acc = 0.0
        for j in range(n):
            acc += p[_GAIN.gain + i * n + j] * u[j]
        y[i] = acc


class Gain(Block):
    """``y = gain * u``: a scalar gain (any width) or a matrix (``y`` = matrix @ ``u``)."""

    passes_units = True

    def __init__(self, gain, **kw):
        super().__init__(**kw)
        g = as_float_array("Gain gain", gain)
        if g.ndim > 2 or (g.ndim == 1 and g.size != 1):
            raise ValueError(f"Gain gain must be a scalar or a 2-D matrix, got shape {g.shape}")
        self.matrix = g.ndim == 2
        if self.matrix:
            self.declare_input("u", g.shape[1])
            self.declare_output("y", g.shape[0])
        else:
            g = g.reshape(())
            self.declare_input("u")
            self.declare_output("y")
        self.declare_param("gain", g, finite=True)

    @property
    def output(self):
        return _matrix_gain_output if self.matrix else _scalar_gain_output

    def lti(self):
        n = self.input_width("u")
        g = self.params["gain"]
        D = g if self.matrix else float(g) * np.eye(n)
        return StateSpaceLTI(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((D.shape[0], 0)), D, None)


_SUM = Fields("Sum kernel parameters", ("signs", "n_inputs")).at
"""One sign per input; the inputs u1 .. un (w values each) are concatenated, input j at ``j * w``."""


@njit(cache=True)
def _sum_output(k, x, u, p, y):
    w = y.size
    for i in range(w):
        acc = 0.0
        for j in range(p.size):
            acc += p[_SUM.signs + j] * u[j * w + i]
        y[i] = acc


class Sum(Block):
    """``y = s1 u1 + s2 u2 + ...`` with the signs given as a string like ``"+-"``.

    Inputs ``u1, u2, ...`` (one per sign, equal widths, inherited); output ``y``.
    """

    output = staticmethod(_sum_output)
    passes_units = True

    def __init__(self, signs: str = "++", width: int | None = None, **kw):
        super().__init__(**kw)
        if not isinstance(signs, str) or not signs or set(signs) - {"+", "-"}:
            raise ValueError(f"Sum signs must be a non-empty string of '+' and '-', got {signs!r}")
        for i in range(len(signs)):
            self.declare_input(f"u{i + 1}", width)
        self.declare_output("y", width)
        self.declare_param("signs", [1.0 if s == "+" else -1.0 for s in signs])

    def configure(self, dt):
        _check_equal_widths(self)

    def lti(self):
        w = self.output_width("y")
        D = np.hstack([s * np.eye(w) for s in self.params["signs"]])
        return StateSpaceLTI(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((w, 0)), D, None)


def _check_equal_widths(block: Block) -> None:
    """Every input of an element-wise block has the width of its output ``y`` (the compiler names the block)."""
    w = block.output_width("y")
    widths = {name: port.width for name, port in block.inputs.items()}
    if any(v != w for v in widths.values()):
        listed = ", ".join(f"{n}: {v}" for n, v in widths.items())
        raise ValueError(f"inputs {', '.join(widths)} must have the width of y ({w}); got {listed}")


_PRODUCT = Fields("Product kernel parameters", ("ops", "n_inputs")).at
"""+1 (*) or -1 (/) per input; the inputs are concatenated as for Sum."""


@njit(cache=True)
def _product_output(k, x, u, p, y):
    w = y.size
    for i in range(w):
        acc = 1.0
        for j in range(p.size):
            v = u[j * w + i]
            if p[_PRODUCT.ops + j] > 0.0:
                acc *= v
            elif v != 0.0:
                acc /= v
            elif acc != acc or acc == 0.0:
                acc = math.nan
            else:
                acc = math.copysign(math.inf, acc) * math.copysign(1.0, v)
        y[i] = acc


class Product(Block):
    """Element-wise product and quotient: ``y = 1 op1 u1 op2 u2 ...`` with each op ``*`` or ``/``.

    Inputs ``u1 .. un`` (equal widths, inherited unless ``width`` is given); output ``y``
    of the same width. Evaluated left to right from 1: ``ops="*/"`` gives
    ``y_i = u1_i / u2_i``, ``ops="/*"`` gives ``(1 / u1_i) * u2_i``. Division follows
    IEEE 754 like numpy: ``a / 0 = +-inf`` (sign of ``a`` times the sign of the zero),
    ``0 / 0 = nan``; it never raises.

    Parameters:
        n_inputs: number of inputs (default 2, or ``len(ops)``); a string here is taken as ``ops``.
        ops: a string of ``*`` and ``/``, one per input (default all ``*``).
        width: the common width, if it should not be inherited.
    Kernel parameters: one entry per input, +1 for ``*`` and -1 for ``/``.
    """

    output = staticmethod(_product_output)

    def __init__(self, n_inputs: int | str | None = None, ops: str | None = None, width: int | None = None, **kw):
        super().__init__(**kw)
        if isinstance(n_inputs, str):
            if ops is not None:
                raise ValueError(f"Product got ops twice: n_inputs={n_inputs!r} and ops={ops!r}")
            n_inputs, ops = None, n_inputs
        if ops is not None:
            if not isinstance(ops, str) or not ops or set(ops) - {"*", "/"}:
                raise ValueError(f"Product ops must be a non-empty string of '*' and '/', got {ops!r}")
            if n_inputs is not None and n_inputs != len(ops):
                raise ValueError(f"Product n_inputs={n_inputs!r} does not match ops={ops!r} ({len(ops)} inputs)")
        else:
            if n_inputs is None:
                n_inputs = 2
            if isinstance(n_inputs, bool) or not isinstance(n_inputs, (int, np.integer)) or n_inputs < 1:
                raise ValueError(f"Product n_inputs must be a positive integer, got {n_inputs!r}")
            ops = "*" * int(n_inputs)
        self.ops = ops
        for i in range(len(ops)):
            self.declare_input(f"u{i + 1}", width)
        self.declare_output("y", width)
        self.declare_param("ops", [1.0 if op == "*" else -1.0 for op in ops])

    def configure(self, dt):
        _check_equal_widths(self)

    def pack_params(self, values, dt):
        ops = np.asarray(values["ops"], dtype=np.float64)
        if not np.all(np.abs(ops) == 1.0):
            raise ValueError(f"Product ops entries must be +1 (*) or -1 (/), got {ops.tolist()}")
        return ops


_SAT_PARAMS = Fields.headed("Saturation kernel parameters", ("lower", "w"), ("upper", "w"))
_SAT = _SAT_PARAMS.at


@njit(cache=True)
def _saturation_output(k, x, u, p, y):
    w = y.size
    upper = int(p[_SAT.at.upper])
    for i in range(w):
        v = u[i]
        lo = p[_SAT.lower + i]
        hi = p[upper + i]
        if v < lo:
            v = lo
        if v > hi:
            v = hi
        y[i] = v


class Saturation(Block):
    """Clip to bounds: ``y_i = min(max(u_i, lower_i), upper_i)``, like ``numpy.clip``.

    Input ``u``, output ``y`` of the same width. ``nan`` passes through unchanged.

    Parameters:
        lower: lower bound (scalar or vector; default -inf).
        upper: upper bound (scalar or vector; default +inf).
    A vector bound (more than one entry) fixes the width; scalar bounds apply to every
    element of an inherited width. ``lower > upper`` in any element is a ValueError,
    at construction and in ``set_param``; infinite bounds are allowed (one-sided:
    ``lower = -inf``, ``upper = +inf``), but ``lower = +inf`` or ``upper = -inf`` (a
    bound that clips everything to infinity) is refused. Equal bounds are legal.
    """

    output = staticmethod(_saturation_output)
    passes_units = True

    def __init__(self, lower=-np.inf, upper=np.inf, **kw):
        super().__init__(**kw)
        lo = np.atleast_1d(as_float_array("Saturation lower", lower))
        hi = np.atleast_1d(as_float_array("Saturation upper", upper))
        for name, a in (("lower", lo), ("upper", hi)):
            if a.ndim != 1 or a.size < 1:
                raise ValueError(f"Saturation {name} must be a scalar or a 1-D vector, got shape {a.shape}")
        sizes = {a.size for a in (lo, hi) if a.size > 1}
        if len(sizes) > 1:
            raise ValueError(f"Saturation lower has {lo.size} entries but upper has {hi.size}; expected equal sizes or a scalar")
        width = sizes.pop() if sizes else None
        self.declare_param("lower", lo if lo.size > 1 else lo.reshape(()))
        self.declare_param("upper", hi if hi.size > 1 else hi.reshape(()))
        self.declare_input("u", width)
        self.declare_output("y", width)
        self._bounds(self.params, width or 1)

    def _bounds(self, values, width: int) -> tuple[np.ndarray, np.ndarray]:
        return checks.limits("Saturation", values["lower"], values["upper"], width)

    def configure(self, dt):
        w = self.output_width("y")
        for name in ("lower", "upper"):
            if self.params[name].size not in (1, w):
                raise ValueError(f"Saturation {name} has {self.params[name].size} entries but the signal has width {w}")

    def pack_params(self, values, dt):
        w = self.output_width("y")
        lo, hi = self._bounds(values, w)
        return _SAT_PARAMS.pack(dims={"w": w}, at=_SAT_PARAMS.bases(w=w), lower=lo, upper=hi)
