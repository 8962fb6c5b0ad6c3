"""Signal routing: concatenate (Mux), split (Demux), pick elements (Selector).

All three are linear and stateless with direct feedthrough; :meth:`lti` gives
their selection matrices. Mux and Demux share one kernel (a copy: the engine
already lays a block's inputs, and its outputs, side by side in declaration
order), so together they add a single kind to the compiled loop.
"""

from __future__ import annotations

import numbers

import numpy as np
from numba import njit

from .base import Block, StateSpaceLTI
from .layout import Fields

__all__ = ["Mux", "Demux", "Selector"]


@njit(cache=True)
def _copy_input_output(k, x, u, p, y):
    for i in range(y.size):
        y[i] = u[i]


def _stateless_lti(D: np.ndarray) -> StateSpaceLTI:
    return StateSpaceLTI(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D, None)


def _known_width(block: Block, port: str) -> int:
    ports = block.outputs if port in block.outputs else block.inputs
    w = ports[port].width
    if w is None:
        raise ValueError(
            f"{type(block).__name__}.lti(): the width of {port!r} is inherited and not known yet; "
            "compile the diagram first or give the widths"
        )
    return w


def _widths(owner: str, widths, allow_none: bool) -> list[int | None]:
    """``widths`` as a list: an int n means n ports of inherited width; a sequence gives each width."""
    if isinstance(widths, numbers.Integral) and not isinstance(widths, bool):
        if widths < 1:
            raise ValueError(f"{owner} widths: the number of ports must be a positive integer, got {widths!r}")
        return [None] * int(widths)
    try:
        items = list(widths)
    except TypeError:
        raise ValueError(f"{owner} widths must be a number of ports or a list of widths, got {widths!r}") from None
    if not items:
        raise ValueError(f"{owner} widths must name at least one port, got {widths!r}")
    out: list[int | None] = []
    for i, w in enumerate(items):
        if w is None and allow_none:
            out.append(None)
        elif isinstance(w, numbers.Integral) and not isinstance(w, bool) and w >= 1:
            out.append(int(w))
        else:
            what = "a positive integer or None (inherit)" if allow_none else "a positive integer"
            raise ValueError(f"{owner} widths[{i}] must be {what}, got {w!r}")
    return out


class Mux(Block):
    """Concatenate inputs into one vector: ``y = [u1, u2, ..., un]``.

    Inputs ``u1 .. un``, output ``y`` of width ``sum`` of the input widths.

    Parameters:
        widths: a list with one width per input (``None`` = inherited from the driver),
            or an integer n for n inputs of inherited width.
    """

    output = staticmethod(_copy_input_output)
    passes_units = True

    def __init__(self, widths=2, **kw):
        super().__init__(**kw)
        ws = _widths("Mux", widths, allow_none=True)
        for i, w in enumerate(ws):
            self.declare_input(f"u{i + 1}", w)
        self.declare_output("y", sum(ws) if all(w is not None for w in ws) else None)

    def infer_output_widths(self, input_widths):
        if any(w is None for w in input_widths.values()):
            return {}
        return {"y": sum(input_widths.values())}

    def lti(self):
        return _stateless_lti(np.eye(_known_width(self, "y")))


class Demux(Block):
    """Split a vector into consecutive parts: ``y1 = u[0:w1]``, ``y2 = u[w1:w1+w2]``, ...

    Input ``u``, outputs ``y1 .. yn``.

    Parameters:
        widths: a list with one positive width per output (the input width is then their
            sum), or an integer n for n equal parts of an inherited input width (which
            must then be divisible by n; checked at compile).
    """

    output = staticmethod(_copy_input_output)
    passes_units = True

    def __init__(self, widths=2, **kw):
        super().__init__(**kw)
        ws = _widths("Demux", widths, allow_none=False)
        self.n_outputs = len(ws)
        fixed = all(w is not None for w in ws)
        self.declare_input("u", sum(ws) if fixed else None)
        for i, w in enumerate(ws):
            self.declare_output(f"y{i + 1}", w)

    def infer_output_widths(self, input_widths):
        w = input_widths.get("u")
        if w is None:
            return {}
        n = self.n_outputs
        if w % n:
            raise ValueError(
                f"Demux widths: an input of width {w} does not split into {n} equal outputs; "
                "give the output widths as a list"
            )
        return {name: w // n for name, port in self.outputs.items() if port.width is None}

    def lti(self):
        return _stateless_lti(np.eye(_known_width(self, "u")))


_SELECTOR_PARAMS = Fields("Selector kernel parameters", ("indices", "w"))
"""One index into u per output element (normalized: 0 <= index < the width of u)."""
_SELECTOR = _SELECTOR_PARAMS.at


@njit(cache=True)
def _selector_output(k, x, u, p, y):
    for i in range(y.size):
        y[i] = u[int(p[_SELECTOR.indices + i])]


class Selector(Block):
    """Pick elements of a vector: ``y = u[indices]`` (numpy fancy indexing, 0-based).

    Input ``u`` (width ``input_width``, or inherited), output ``y`` of width ``len(indices)``.
    Indices may repeat and may be negative (counted from the end, ``-1`` the last element).

    Parameters:
        indices: a non-empty sequence of integers (or a single integer); changeable with
            ``set_param`` to as many other valid indices.
        input_width: the width of ``u``, if it should not be inherited. An index outside
            ``[-width, width)`` is a ValueError: at construction when ``input_width`` is
            given, else when the diagram compiles.
    """

    output = staticmethod(_selector_output)
    passes_units = True

    def __init__(self, indices, input_width: int | None = None, **kw):
        super().__init__(**kw)
        if isinstance(indices, numbers.Integral) and not isinstance(indices, bool):
            indices = [indices]
        try:
            items = list(indices)
        except TypeError:
            raise ValueError(f"Selector indices must be a sequence of integers, got {indices!r}") from None
        if not items:
            raise ValueError("Selector indices must name at least one element, got an empty sequence")
        for i, v in enumerate(items):
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise ValueError(f"Selector indices[{i}] must be an integer, got {v!r}")
        if input_width is not None and (
            isinstance(input_width, bool) or not isinstance(input_width, numbers.Integral) or input_width < 1
        ):
            raise ValueError(f"Selector input_width must be a positive integer or None (inherit), got {input_width!r}")
        self.declare_param("indices", np.array(items, dtype=np.float64))
        self.declare_input("u", input_width)
        self.declare_output("y", len(items))
        if input_width is not None:
            self._normalized(self.params["indices"], int(input_width))

    @staticmethod
    def _normalized(indices: np.ndarray, width: int) -> np.ndarray:
        idx = np.ravel(indices)
        bad = [i for i, v in enumerate(idx) if v != np.round(v)]
        if bad:
            raise ValueError(f"Selector indices[{bad[0]}] must be an integer, got {idx[bad[0]]}")
        out = [i for i, v in enumerate(idx) if not -width <= v < width]
        if out:
            raise ValueError(
                f"Selector indices out of range for an input of width {width}: "
                + ", ".join(f"indices[{i}] = {int(idx[i])}" for i in out)
                + f" (valid: {-width} .. {width - 1})"
            )
        return np.where(idx < 0, idx + width, idx).astype(np.float64)

    def configure(self, dt):
        self._normalized(self.params["indices"], self.input_width("u"))

    def pack_params(self, values, dt):
        return _SELECTOR_PARAMS.pack(indices=self._normalized(values["indices"], self.input_width("u")))

    def selection_matrix(self) -> np.ndarray:
        """The matrix ``M`` with ``y = M u``."""
        width = _known_width(self, "u")
        idx = self._normalized(self.params["indices"], width).astype(np.int64)
        M = np.zeros((idx.size, width))
        M[np.arange(idx.size), idx] = 1.0
        return M

    def lti(self):
        return _stateless_lti(self.selection_matrix())
