"""The block contract.

A block is a discrete-time system that declares, in its constructor, everything
it is: named input and output ports with widths, named float64 parameters,
named float64 discrete state (initial values only: the running state lives in
arrays the framework owns), a rate and offset in base ticks, and which inputs
feed directly through to which outputs. Its behaviour is two numba kernels,
shared by every instance of the class (the block's *kind*)::

    output(k, x, u, p, y)   write the outputs y at tick k
    update(k, x, u, p)      write the next state into x, in place

``k`` is the global integer tick (time ``k * dt`` seconds, ``dt`` the diagram's
base period); ``x``, ``u``, ``p`` and ``y`` are 1-D float64 arrays holding all
of the block's states, inputs, parameters and outputs, each concatenated in
declaration order. ``update`` reads the state from before the tick: every
update of tick k runs after every output of tick k. A block whose class sets
``can_stop = True`` returns an integer from ``update`` on every path: nonzero
ends the run after this tick (an early stop, e.g. a playback that ran out).

A block with no feedthrough must not read ``u`` in ``output``: it may be stale.

Widths: a port declared with ``width=None`` inherits its width at compile time.
Inherited output widths come from :meth:`Block.infer_output_widths` (by default
the width of the block's first input whose width is known); blocks whose state
or parameters depend on widths or on the sample period size them in
:meth:`Block.configure`, which the compiler calls once widths are known.

Parameters are changeable between runs without recompiling. What a user sets
is the declared value; what the kernel sees is :meth:`Block.pack_params` of the
declared values and the sample period (by default their concatenation), so a
block may derive kernel coefficients from physical parameters.
"""

from __future__ import annotations

import copy
import numbers
import types

import numpy as np

from . import checks, symbol_names  # noqa: F401 - process-unique compiled names before any compile
from .arguments import RecordsArguments

__all__ = ["Block", "Port", "StateSpaceLTI"]


class Port:
    """One input or output of a block: a name, a width (None while inherited) and an optional unit ("m", "N")."""

    __slots__ = ("block", "name", "width", "declared_width", "is_input", "unit", "finite")

    def __init__(self, block: "Block", name: str, width: int | None, is_input: bool, unit: str | None = None,
                 finite: bool = True):
        self.block = block
        self.name = name
        self.width = width
        self.declared_width = width
        self.is_input = is_input
        self.unit = unit
        self.finite = finite

    def __repr__(self) -> str:
        kind = "input" if self.is_input else "output"
        return f"<{kind} port {self.name!r} width={self.width}>"


def _check_name(field: str, name: str) -> str:
    return checks.identifier(field, name)


MAX_WIDTH = checks.MAX_WIDTH


def _check_width(field: str, width) -> int | None:
    return checks.width(field, width)


def check_finite_values(field: str, arr: np.ndarray) -> np.ndarray:
    """``arr`` unchanged if every entry is finite, else a ValueError naming ``field`` (see :mod:`.checks`)."""
    checks.finite_array(field, arr)
    return arr


def _check_unit(port: str, unit) -> str | None:
    if unit is not None and not (isinstance(unit, str) and unit.strip()):
        raise ValueError(f"unit of port {port!r} must be a non-empty string such as 'm' or 'N', or None; got {unit!r}")
    return unit


def as_float_array(field: str, value, shape=None) -> np.ndarray:
    """``value`` as a float64 array without NaN (infinities allowed), one value filling ``shape``.

    :func:`palpate.blocks.checks.finite_or_inf` with ``broadcast=True``.
    """
    return checks.finite_or_inf(field, value, shape, broadcast=True)


class StateSpaceLTI(tuple):
    """(A, B, C, D, dt) of a block's linear behaviour, over its concatenated x, u, y."""

    def __new__(cls, A, B, C, D, dt):
        return super().__new__(cls, (np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D), dt))


class Block(RecordsArguments):
    """Base class of every block. Subclass it, declare in ``__init__``, give kernels.

    Class attributes of a block kind:
        output: numba kernel ``output(k, x, u, p, y)`` or None (no outputs).
        update: numba kernel ``update(k, x, u, p)`` or None (stateless).
        can_stop: ``update`` returns an int, nonzero to end the run after this tick.

    Constructor arguments of every block:
        rate: positive integer divisor of the base tick; the block runs at ticks
            ``offset, offset + rate, offset + 2 rate, ...`` and holds its outputs in between.
        offset: first tick, ``0 <= offset < rate``.
        sample_time: alternatively the period in seconds; the compiler turns it into a
            rate and refuses one that is not an integer multiple of the diagram's dt.
    """

    output = None
    update = None
    can_stop = False
    passes_units = False

    def __init__(self, *, rate: int = 1, offset: int = 0, sample_time: float | None = None):
        if isinstance(rate, bool) or not isinstance(rate, numbers.Integral) or rate < 1:
            raise ValueError(f"rate must be a positive integer number of base ticks, got {rate!r}")
        if isinstance(offset, bool) or not isinstance(offset, numbers.Integral) or not 0 <= offset < rate:
            raise ValueError(f"offset must be an integer in [0, rate={rate}), got {offset!r}")
        if sample_time is not None and (isinstance(sample_time, bool) or not isinstance(sample_time, numbers.Real)
                                        or not (np.isfinite(sample_time) and sample_time > 0)):
            raise ValueError(f"sample_time must be a positive number of seconds, got {sample_time!r}")
        self.rate = int(rate)
        self.offset = int(offset)
        self.sample_time = sample_time
        self.inputs: dict[str, Port] = {}
        self.outputs: dict[str, Port] = {}
        self.params: dict[str, np.ndarray] = {}
        self.states: dict[str, np.ndarray] = {}
        self.finite_params: set[str] = set()
        self.nonfinite_states: set[str] = set()
        self.feedthrough: set[tuple[str, str]] | None = None
        self._base_dt: float | None = None
        self._effective_rate: int | None = None

    # -- declarations -----------------------------------------------------

    def declare_input(self, name: str, width: int | None = None, unit: str | None = None) -> Port:
        """An input port; ``width=None`` inherits the width of its driver; ``unit`` labels plots ("m", "N")."""
        _check_name("input port name", name)
        if name in self.inputs or name in self.outputs:
            raise ValueError(f"port {name!r} is declared twice on {type(self).__name__}")
        port = Port(self, name, _check_width(f"width of input {name!r}", width), True, _check_unit(name, unit))
        self.inputs[name] = port
        return port

    def declare_output(self, name: str, width: int | None = None, unit: str | None = None, *,
                       finite: bool = True) -> Port:
        """An output port; ``width=None`` is inferred at compile time; ``unit`` labels plots ("m", "N").

        ``finite=False`` declares that the output may be NaN or infinite by design (an
        undefined ratio, "no value yet"), so ``run(check_finite=True)`` does not flag it.
        """
        _check_name("output port name", name)
        if name in self.inputs or name in self.outputs:
            raise ValueError(f"port {name!r} is declared twice on {type(self).__name__}")
        port = Port(self, name, _check_width(f"width of output {name!r}", width), False, _check_unit(name, unit),
                    bool(finite))
        self.outputs[name] = port
        return port

    def declare_param(self, name: str, value, *, finite: bool = False) -> np.ndarray:
        """A float64 parameter (any shape; the kernel sees it flattened, row-major).

        NaN is always refused; ``finite=True`` refuses infinities too, here and in ``set_param``
        (a gain or a frequency; leave it False for limits, where inf means none).
        """
        _check_name("parameter name", name)
        arr = as_float_array(f"parameter {name!r} of {type(self).__name__}", value)
        if finite:
            check_finite_values(f"{type(self).__name__} {name}", arr)
            self.finite_params.add(name)
        self.params[name] = arr
        return arr

    def declare_state(self, name: str, initial, *, finite: bool = True) -> np.ndarray:
        """A float64 discrete state with its initial value (the framework owns the running copy).

        ``finite=False``: the state may hold infinities or NaN by design (``run(check_finite=True)``
        does not flag it).
        """
        _check_name("state name", name)
        arr = as_float_array(f"initial value of state {name!r} of {type(self).__name__}", initial)
        self.states[name] = arr
        if not finite:
            self.nonfinite_states.add(name)
        else:
            self.nonfinite_states.discard(name)
        return arr

    def declare_direct_feedthrough(self, *pairs: tuple[str, str]) -> None:
        """Exactly these ``(input, output)`` pairs feed through directly: ``output`` reads ``u`` of that input.

        Without a feedthrough declaration every input is taken to feed every
        output (conservative). Pairs not named here do not feed through, so a
        loop through them needs no delay.
        """
        if not pairs:
            raise ValueError(f"{type(self).__name__}: declare_direct_feedthrough needs at least one (input, output) "
                             "pair; a block whose outputs read no input calls declare_no_feedthrough()")
        self._set_feedthrough(pairs)

    def declare_no_feedthrough(self) -> None:
        """No input feeds any output directly: ``output`` never reads ``u``, so the block breaks loops."""
        self._set_feedthrough(())

    def _set_feedthrough(self, pairs) -> None:
        for pair in pairs:
            if not (isinstance(pair, tuple) and len(pair) == 2):
                raise ValueError(f"{type(self).__name__}: a feedthrough pair is (input name, output name), got {pair!r}")
            inp, out = pair
            if inp not in self.inputs:
                raise ValueError(f"feedthrough names unknown input {inp!r}; inputs: {list(self.inputs)}")
            if out not in self.outputs:
                raise ValueError(f"feedthrough names unknown output {out!r}; outputs: {list(self.outputs)}")
        self.feedthrough = set(pairs)

    # -- compile-time hooks -------------------------------------------------

    def has_feedthrough(self, inp: str, out: str) -> bool:
        return self.feedthrough is None or (inp, out) in self.feedthrough

    def infer_output_widths(self, input_widths: dict[str, int | None]) -> dict[str, int]:
        """Widths of inherited outputs from the input widths known so far.

        Default: every inherited output takes the width of the first input whose
        width is known. Return only the widths that can be determined now.
        """
        known = [w for w in input_widths.values() if w is not None]
        if not known:
            return {}
        return {name: known[0] for name, port in self.outputs.items() if port.width is None}

    def infer_output_units(self, input_units: dict[str, str | None]) -> dict[str, str]:
        """Units of outputs that declare none, from the units of the signals driving the inputs.

        Default: none, unless the class sets ``passes_units = True`` (a unit-agnostic
        block: a gain, a sum, a filter, a delay), whose outputs then take the unit of
        its inputs when every input has the same one. The compiler calls this once
        widths are resolved, so ``res.plot`` labels the axes of a loop whose plants
        and sensors declare units.
        """
        units = set(input_units.values())
        if not self.passes_units or len(units) != 1 or None in units:
            return {}
        unit = units.pop()
        return {name: unit for name, port in self.outputs.items() if port.unit is None}

    def configure(self, dt: float) -> None:
        """Called once every port width is known; ``dt`` is the diagram's base period in s.

        Size width-dependent state and parameters here. The block's own period
        is :meth:`period` (which accounts for nesting and ``sample_time``).
        """

    def pack_params(self, values: dict[str, np.ndarray], dt: float) -> np.ndarray:
        """The kernel's parameter array from declared parameter values (default: concatenation)."""
        if not values:
            return np.zeros(0)
        return np.concatenate([np.ravel(v) for v in values.values()]).astype(np.float64)

    def period(self, dt: float | None = None) -> float:
        """The block's own sample period in seconds.

        After a compile: the diagram's base period times the rate the loop really
        runs the block at (its ``rate``, times the multiple of a nested diagram's
        period, or derived from ``sample_time``). Before one: ``dt * rate``.
        """
        if self._effective_rate is not None and (dt is None or dt == self._base_dt):
            return self._base_dt * self._effective_rate
        if dt is None:
            if self.sample_time is not None:
                return float(self.sample_time)
            raise ValueError(f"{type(self).__name__}: the period is not known before the block is compiled")
        if self.sample_time is not None:
            return float(dt) * max(1, round(self.sample_time / dt))
        return float(dt) * self.rate

    def lti(self) -> StateSpaceLTI | None:
        """(A, B, C, D, dt) over the concatenated x, u, y, or None if not linear time-invariant."""
        return None

    # -- conveniences --------------------------------------------------------

    def input_width(self, name: str) -> int:
        return self.inputs[name].width

    def output_width(self, name: str) -> int:
        return self.outputs[name].width

    def __repr__(self) -> str:
        ins = ", ".join(f"{n}[{p.width}]" for n, p in self.inputs.items())
        outs = ", ".join(f"{n}[{p.width}]" for n, p in self.outputs.items())
        return f"{type(self).__name__}(in: {ins or '-'}; out: {outs or '-'}; rate={self.rate})"


def _port_copy(owner: Block, port: Port) -> Port:
    twin = Port(owner, port.name, port.width, port.is_input, port.unit, port.finite)
    twin.declared_width = port.declared_width
    return twin


def working_copy(block: Block) -> Block:
    """The copy a compile (or :func:`palpate.blocks.testing.run_block`) works on: own ports, parameters, states.

    Resolving widths, ``configure`` and the period then change only the copy, never the user's block.
    """
    twin = copy.copy(block)
    twin.inputs = {n: _port_copy(twin, p) for n, p in block.inputs.items()}
    twin.outputs = {n: _port_copy(twin, p) for n, p in block.outputs.items()}
    twin.params = {n: np.array(v, copy=True) for n, v in block.params.items()}
    twin.states = {n: np.array(v, copy=True) for n, v in block.states.items()}
    twin.feedthrough = None if block.feedthrough is None else set(block.feedthrough)
    twin.finite_params = set(block.finite_params)
    twin.nonfinite_states = set(block.nonfinite_states)
    twin._base_dt = None
    twin._effective_rate = None
    return twin


def kernels_of(block: Block) -> tuple[object, object]:
    """The (output, update) kernels of a block: class attributes, or per-instance properties."""
    found = []
    for role in ("output", "update"):
        fn = getattr(block, role)
        if isinstance(fn, types.MethodType):
            fn = fn.__func__
        found.append(fn)
    return found[0], found[1]
