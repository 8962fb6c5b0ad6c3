"""A block made from a plain function: ``y = fn(u)``, compiled by numba like ``ODE.from_function``.

``fn`` takes one 1-D float64 array per input port and returns the output as a
tuple of floats or a 1-D array of ``outputs`` values; it must be
numba-compilable (a plain Python function is compiled with ``numba.njit`` once
per function object). A tuple costs nothing per call; an array is allocated
at every call.

At construction ``fn`` is called once with zeros of the input widths, so a
function that does not compile, raises, or returns the wrong number of values
is refused there, naming the block. Kernels are made once per
``(fn, widths, feedthrough)`` and shared by every block built from them.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit

from . import checks
from .base import Block
from .ode import jit_user_function

__all__ = ["Function"]

MAX_INPUT_PORTS = 8
"""The most input ports a :class:`Function` declares (``inputs`` given as a list of widths)."""

_kernels: dict[tuple, tuple] = {}


def _caller(fn, widths: tuple[int, ...]):
    """``call(u)``: ``fn`` applied to the slices of the concatenated input ``u``, one per port."""
    b = tuple(int(v) for v in np.cumsum((0,) + widths))
    n = len(widths)
    if n == 1:
        def call(u):
            return fn(u)
    elif n == 2:
        def call(u):
            return fn(u[b[0]:b[1]], u[b[1]:b[2]])
    elif n == 3:
        def call(u):
            return fn(u[b[0]:b[1]], u[b[1]:b[2]], u[b[2]:b[3]])
    elif n == 4:
        def call(u):
            return fn(u[b[0]:b[1]], u[b[1]:b[2]], u[b[2]:b[3]], u[b[3]:b[4]])
    elif n == 5:
        def call(u):
            return fn(u[b[0]:b[1]], u[b[1]:b[2]], u[b[2]:b[3]], u[b[3]:b[4]], u[b[4]:b[5]])
    elif n == 6:
        def call(u):
            return fn(u[b[0]:b[1]], u[b[1]:b[2]], u[b[2]:b[3]], u[b[3]:b[4]], u[b[4]:b[5]], u[b[5]:b[6]])
    elif n == 7:
        def call(u):
            return fn(u[b[0]:b[1]], u[b[1]:b[2]], u[b[2]:b[3]], u[b[3]:b[4]], u[b[4]:b[5]], u[b[5]:b[6]],
                      u[b[6]:b[7]])
    else:
        def call(u):
            return fn(u[b[0]:b[1]], u[b[1]:b[2]], u[b[2]:b[3]], u[b[3]:b[4]], u[b[4]:b[5]], u[b[5]:b[6]],
                      u[b[6]:b[7]], u[b[7]:b[8]])
    return call if numba.config.DISABLE_JIT else njit(call)


def _make_kernels(fn, widths: tuple[int, ...], q: int, feedthrough: bool):
    call = _caller(fn, widths)
    if feedthrough:
        def function_output(k, x, u, p, y):
            r = call(u)
            for i in range(q):
                y[i] = r[i]
        function_update = None
    else:
        def function_output(k, x, u, p, y):
            for i in range(q):
                y[i] = x[i]

        def function_update(k, x, u, p):
            r = call(u)
            for i in range(q):
                x[i] = r[i]
    if numba.config.DISABLE_JIT:
        return function_output, function_update
    return njit(function_output), (None if function_update is None else njit(function_update))


def _kernel_pair(fn, widths, q, feedthrough):
    key = (id(fn), widths, q, feedthrough)
    memo = _kernels.get(key)
    if memo is not None and memo[0] is fn:
        return memo[1]
    pair = _make_kernels(fn, widths, q, feedthrough)
    _kernels[key] = (fn, pair)
    return pair


class Function(Block):
    """``y = fn(u)``: a block from a plain numba-compilable function (see the module docstring).

    Args:
        fn: the function; it receives one float64 array per input port and returns
            ``outputs`` values (a tuple of floats or a 1-D array).
        inputs: the width of the one input port ``u``, or a list of widths for the ports
            ``u1`` ... ``un`` (n <= 8; ``fn`` then takes n arrays).
        outputs: the width of ``y`` (>= 1).
        feedthrough: True (default): ``y[k] = fn(u[k])``. False: ``y[k] = fn(u[k-1])``,
            ``y[0] = 0`` (the result is held in the state ``held`` for one sample), so
            the block breaks loops.
        label: the name in messages (default ``fn``'s name).
        rate, offset, sample_time: as every block.

    Stateless with feedthrough; state ``held`` (outputs) without.
    """

    def __init__(self, fn, inputs=1, outputs: int = 1, feedthrough: bool = True, *, label: str | None = None,
                 **kw):
        super().__init__(**kw)
        checks.callable_("Function fn", fn)
        name = label or getattr(getattr(fn, "py_func", fn), "__name__", "fn")
        owner = f"Function {name!r}"
        self.label = str(name)
        if isinstance(inputs, (list, tuple)):
            if not 1 <= len(inputs) <= MAX_INPUT_PORTS:
                raise ValueError(f"{owner} inputs must be a width or a list of 1 to {MAX_INPUT_PORTS} widths, "
                                 f"got {inputs!r}")
            widths = tuple(checks.count(f"{owner} inputs[{i}]", w, 1) for i, w in enumerate(inputs))
            ports = [f"u{i + 1}" for i in range(len(widths))]
        else:
            widths = (checks.count(f"{owner} inputs", inputs, 1),)
            ports = ["u"]
        q = checks.count(f"{owner} outputs", outputs, 1)
        if not isinstance(feedthrough, (bool, np.bool_)):
            raise ValueError(f"{owner} feedthrough must be True or False, got {feedthrough!r}")
        self.feedthrough_declared = bool(feedthrough)
        self.widths, self.q = widths, q
        self._fn = jit_user_function(owner, "fn", fn)
        self._probe(owner, name)
        for port, w in zip(ports, widths):
            self.declare_input(port, w)
        self.declare_output("y", q)
        if self.feedthrough_declared:
            self.declare_direct_feedthrough(*((port, "y") for port in ports))
        else:
            self.declare_no_feedthrough()
            self.declare_state("held", np.zeros(q))
        self._pair = _kernel_pair(self._fn, widths, q, self.feedthrough_declared)

    def _probe(self, owner: str, name: str) -> None:
        args = [np.zeros(w) for w in self.widths]
        try:
            r = self._fn(*args)
        except Exception as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            if isinstance(exc, numba.core.errors.TypingError):
                detail = " ".join(str(exc).split())[:400]
                first = f"numba could not compile it: {detail}"
            raise ValueError(f"{owner} fn: calling {name}({', '.join(f'zeros({w})' for w in self.widths)}) "
                             f"failed: {type(exc).__name__}: {first}") from exc
        try:
            got = np.asarray(r, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{owner} fn must return numbers (a tuple of floats or a 1-D array), got "
                             f"{checks.show(r)}") from exc
        if got.ndim != 1 or got.size != self.q:
            raise ValueError(f"{owner} fn returned {got.size if got.ndim == 1 else got.shape} values, but outputs="
                             f"{self.q}; give outputs={got.size if got.ndim == 1 else '...'} or fix fn")

    @property
    def output(self):
        return self._pair[0]

    @property
    def update(self):
        return self._pair[1]

    def __repr__(self) -> str:
        return f"Function({self.label!r}: inputs={list(self.widths)}, outputs={self.q}, rate={self.rate})"
