"""Running a compiled diagram: ``run``, ``step``, ``reset``, parameters and inputs.

The simulator owns every array the blocks work on: the state ``X``, the
parameters ``P``, the signals ``S`` (every output port's latest value) and the
log. One call of the compiled loop runs many ticks with no Python in between;
long runs are cut into chunks only to drive a progress bar and to stay
responsive to Ctrl-C.
"""

from __future__ import annotations

import difflib
import math
import os
import time

import numpy as np

from palpate.blocks import checks
from palpate.blocks.base import as_float_array, check_finite_values

from .codegen import drop_cache_entry, is_cache_error, kernel_error, load_loop, stack_fits
from .compiler import Layout, available_memory, format_bytes as _bytes
from .errors import DiagramError, SimulationError, SimulationInterrupted
from .results import Results

_PROGRESS_AFTER_S = 2.0
_AS_COMPILED = object()
_CHUNK_S = 0.25
_CHECK_CHUNK = 65536

MAX_STEPS = 10**12
"""The most ticks one ``run`` call takes (about 14 hours of compute at 50 ns a tick); split longer runs."""
LOG_MEMORY_FRACTION = 0.5
"""A run's log may take at most this fraction of the memory available when it starts."""
_SMALL_LOG_BYTES = 16 * 2**20
"""A log of at most this many bytes is not checked against the available memory (reading it costs ~20 us a run)."""


def check_finite_default() -> bool:
    """``run(check_finite=None)`` means this: True unless ``$PALPATE_CHECK_FINITE`` is 0."""
    return os.environ.get("PALPATE_CHECK_FINITE", "1") != "0"


class _NonFinite(Exception):
    """Raised inside a checked run where an output or state went NaN or infinite."""


def _all_finite(values: np.ndarray) -> bool:
    """Whether every entry is finite: a finite sum of squares (one BLAS call) has only finite terms; a sum
    that overflows is looked at value by value."""
    flat = values.ravel()
    return math.isfinite(flat.dot(flat)) or bool(np.isfinite(flat).all())


def check_log_every(value) -> int:
    """``log_every`` as a positive integer of at most :data:`MAX_STEPS` ticks, or DiagramError."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_STEPS:
        raise DiagramError(f"log_every must be a positive integer of at most {MAX_STEPS:.0e} ticks, got {value!r}")
    return int(value)


def _fast_value(value, shape: tuple, finite: bool) -> np.ndarray | None:
    """``value`` as the new float64 parameter array when it needs no conversion, else None (the full path).

    A float or int (not bool) for a shape of one value; a float64 ndarray of exactly
    ``shape``. None also for NaN, and for an infinity when ``finite``, so the full
    path raises its message.
    """
    kind = type(value)
    if kind is np.ndarray and value.ndim == 0 and value.dtype.char == "d" and shape == ():
        value, kind = value.item(), float
    if kind is float or kind is int:
        if len(shape) > 1 or (shape and shape[0] != 1):
            return None
        v = float(value)
        if v != v or (finite and (v == math.inf or v == -math.inf)):
            return None
        return np.array(v) if not shape else np.full(shape, v)
    if kind is np.ndarray and value.dtype.char == "d" and value.shape == shape:
        if finite:
            if not np.isfinite(value).all():
                return None
        elif np.isnan(value).any():
            return None
        return value.copy()
    return None


_NUMBERS = frozenset({float, int, np.float64, np.float32, np.float16, np.longdouble, np.int8, np.int16, np.int32,
                      np.int64, np.uint8, np.uint16, np.uint32, np.uint64, np.intc, np.uintc, np.longlong,
                      np.ulonglong})
"""The scalar types :func:`_fast_input` takes (bool and numpy bool are not numbers here)."""


def _fast_input(value, width: int):
    """An input value that needs no checking beyond this: a float (one value; fills the width) or a float64 array.

    Numbers of :data:`_NUMBERS`, 0-d arrays of them, 1-d integer or float arrays,
    lists and tuples of exactly ``width`` numbers. None (the full path and its
    message) for anything else, NaN and a wrong width included.
    """
    kind = type(value)
    if kind in _NUMBERS:
        try:
            v = float(value)
        except OverflowError:
            return None
        return v if v == v else None
    if kind is np.ndarray:
        if value.size == 1 and (width == 1 or value.ndim == 0):
            v = value.item()
            if type(v) is float or type(v) is int:
                v = float(v)
                return v if v == v else None
            return None
        if value.ndim != 1 or value.shape[0] != width or value.dtype.kind not in "fiu":
            return None
        arr = value.astype(np.float64)
        return None if np.isnan(arr).any() else arr
    if kind is list or kind is tuple:
        if len(value) != width:
            return None
        for item in value:
            if type(item) not in _NUMBERS:
                return None
        try:
            if width == 1:
                v = float(value[0])
                return v if v == v else None
            arr = np.array(value, dtype=np.float64)
        except OverflowError:
            return None
        return None if np.isnan(arr).any() else arr
    return None


SPECIALIZE_MAX_BLOCKS = math.inf
"""The most blocks ``compile(specialize=True)`` specializes: no limit (issue 28; kept for callers comparing with it).

It was 48: above about 60 blocks the generated loop never compiled (numba's SSA pass recursed once
per dominator level of its many small copy loops, past Python's recursion limit), and the
replay meant for a kernel's exception ran every call in the table loop after a failed compile
of some 8 s, which looked like 0.2-0.45 s per tick. A large diagram now runs in segments
(``codegen.SEGMENT_BLOCKS``), and a loop that failed to compile raises."""


class PerformanceWarning(UserWarning):
    """A request that palpate serves another way because the requested way would be much slower."""


class Simulator:
    """A compiled diagram, made by ``Diagram.compile()``.

    Attributes:
        dt: base period in seconds.
        k: the next tick to run (0 after compile or reset).
        stopped_by: the block that stopped the last run or step early, or None.
    """

    def __init__(self, layout: Layout, log="all", log_every: int = 1, progress: bool | None = None,
                 specialize: bool = False, check: bool = False):
        self.layout = layout
        self.dt = layout.dt
        self.specialized = bool(specialize)
        self.checked = bool(check)
        self._loop = load_loop(layout.kinds, layout if specialize else None, self.checked, layout.variants)
        self._replay = None
        self._stacked = self.specialized and not self.checked and stack_fits(layout)
        self._declared = {fb.name: {n: v.copy() for n, v in fb.block.params.items()} for fb in layout.blocks}
        self.P = layout.p0.copy()
        self._aliases = dict(layout.nested_outputs)
        self._aliases.update(layout.exported_outputs)
        self._aliases.update({name: f"{name}.y" for name in layout.exported_inputs})
        self._units = {f"{fb.name}.{name}": port.unit for fb in layout.blocks
                       for name, port in fb.block.outputs.items() if port.unit}
        self._checked_signals, self._checked_states = self._finite_indices()
        self._input_slots = self._bind_inputs()
        self._inputs_pending = False
        self._param_slots = self._bind_params()
        self._output_slices = [(name, self._signal(name)) for name in layout.exported_outputs]
        self._output_index = np.array([i for _, sl in self._output_slices for i in range(sl.start, sl.stop)],
                                      dtype=np.int64)
        self._output_views, at = [], 0
        for name, sl in self._output_slices:
            self._output_views.append((name, slice(at, at + sl.stop - sl.start)))
            at += sl.stop - sl.start
        self._single_output = self._output_slices[0][0] if len(self._output_slices) == 1 else None
        self._no_log = np.zeros(0, dtype=np.int64)
        self._no_rows = np.zeros((0, 0))
        check_log_every(log_every)
        self._log_columns(log)
        self._log_default = (log, log_every)
        self.progress = True if progress is None else bool(progress)
        self.reset()
        try:
            self._call(0, 0, self._no_log, self._no_rows, 1)  # compiles, or loads from the disk cache
        except Exception as exc:
            if not is_cache_error(exc):
                named = kernel_error(layout, exc)
                if named is not None:
                    raise named from None
                raise
            drop_cache_entry(self._loop, exc)
            self._loop = load_loop(layout.kinds, layout if specialize else None, self.checked, layout.variants)
            self._call(0, 0, self._no_log, self._no_rows, 1)

    # -- state ------------------------------------------------------------------

    def reset(self) -> None:
        """Back to tick 0 with the initial state; parameters and inputs keep their values."""
        self.X = self.layout.x0.copy()
        self.S = np.zeros(self.layout.n_signals)
        self.U = np.zeros(self.layout.n_gather_scratch)
        self.k = 0
        self.stopped_by = None
        self._status = np.array([0, 0, -1, 0], dtype=np.int64)
        self._failed: str | None = None
        lay = self.layout
        self._tick_args = (lay.sched, lay.late, self.X, self.P, self.S, self.U, lay.gather_index, self._no_log,
                           self._no_rows, 1, self._status)

    def _call(self, k0, n, log_idx, log_rows, log_every) -> None:
        lay = self.layout
        status = self._status
        row0 = status[1]
        try:
            self._loop(k0, n, lay.sched, lay.late, self.X, self.P, self.S, self.U,
                       lay.gather_index, log_idx, log_rows, log_every, status)
        except Exception as exc:
            if not self._stacked or is_cache_error(exc) or getattr(self._loop, "signatures", True) == []:
                raise  # not a kernel's exception: the loop itself failed to compile
            # a kernel raised inside the specialized loop's working copies: X, S and the status are as at k0
            status[0], status[1] = k0, row0
            if self._replay is None:
                self._replay = load_loop(lay.kinds, None, self.checked, lay.variants)
            self._replay(k0, n, lay.sched, lay.late, self.X, self.P, self.S, self.U,
                         lay.gather_index, log_idx, log_rows, log_every, status)

    # -- names ------------------------------------------------------------------

    def _signal(self, name: str) -> slice:
        key = self._aliases.get(name, name)
        if key in self.layout.signals:
            return self.layout.signals[key]
        known = list(self.layout.signals) + list(self._aliases)
        close = difflib.get_close_matches(name, known, n=5)
        raise DiagramError(f"unknown signal {name!r}" + (f"; did you mean {close}?" if close else f"; signals: {known[:30]}"))

    def _block_param(self, name: str):
        block, dot, param = name.rpartition(".")
        if not dot or block not in self.layout.by_name:
            raise DiagramError(f"a parameter is named 'block.param'; unknown block in {name!r}; blocks: {list(self.layout.by_name)}")
        values = self._values[block]
        if param not in values:
            raise DiagramError(f"block {block!r} has no parameter {param!r}; parameters: {list(values)}")
        return self.layout.by_name[block], values, param

    @property
    def signals(self) -> list[str]:
        return list(self.layout.signals)

    @property
    def inputs(self) -> list[str]:
        return list(self.layout.exported_inputs)

    @property
    def outputs(self) -> list[str]:
        return list(self.layout.exported_outputs)

    # -- parameters and inputs ----------------------------------------------------

    def block(self, name: str):
        """The block ``name`` as this simulator compiled it: widths resolved, ``configure`` run, its period known.

        It is the simulator's own copy (compiling never changes the block you added), so
        ``sim.block("pid").lti()`` or ``.period()`` answer for this diagram.
        """
        if name not in self.layout.by_name:
            raise DiagramError(f"unknown block {name!r}; blocks: {list(self.layout.by_name)}")
        return self.layout.by_name[name].block

    @property
    def params(self) -> list[str]:
        """Every parameter, named ``"block.param"`` as :meth:`get_param` and :meth:`set_param` take it."""
        return [f"{block}.{name}" for block, values in self._values.items() for name in values]

    @property
    def states(self) -> list[str]:
        """Every state, named ``"block.state"`` as :meth:`get_state` and :meth:`set_state` take it."""
        return [f"{fb.name}.{name}" for fb in self.layout.blocks for name in fb.block.states]

    def get_param(self, name: str):
        """Parameter ``"block.param"`` as declared (a copy); ``"block"`` alone: all its parameters by name."""
        if name in self._values:
            return {param: value.copy() for param, value in self._values[name].items()}
        _, values, param = self._block_param(name)
        return values[param].copy()

    def set_param(self, name: str, value) -> None:
        """Change parameter ``"block.param"`` for the ticks to come, without recompiling.

        A plain float (or int) for a parameter of one value, or a float64 array of the
        declared shape, takes a fast path (a few microseconds plus the block's
        ``pack_params``) that checks what the full path checks: no NaN, no infinity where
        the parameter is declared finite, the packed size; anything else, and every
        value the fast path would refuse, goes through the full validation and its message.
        """
        if self._inputs_pending:
            self._sync_inputs()
        slot = self._param_slots.get(name)
        if slot is not None:
            new = _fast_value(value, slot[3], slot[4])
            if new is not None:
                fb, values, param = slot[0], slot[1], slot[2]
                trial = dict(values)
                trial[param] = new
                packed = fb.block.pack_params(trial, self.dt)
                if type(packed) is np.ndarray and packed.dtype.char == "d" and packed.shape == slot[5]:
                    values[param] = new
                    self.P[fb.p] = packed
                    return
        fb, values, param = self._block_param(name)
        new = as_float_array(f"parameter {name!r}", value, shape=values[param].shape)
        if param in fb.block.finite_params:
            check_finite_values(f"parameter {name!r}", new)
        trial = dict(values)
        trial[param] = new
        packed = np.ascontiguousarray(fb.block.pack_params(trial, self.dt), dtype=np.float64)
        if packed.shape != (fb.p.stop - fb.p.start,):
            raise DiagramError(
                f"parameter {name!r}: the new value changes the kernel's parameter size "
                f"from {fb.p.stop - fb.p.start} to {packed.size}; that needs a new compile"
            )
        values[param] = new
        self.P[fb.p] = packed

    def save_params(self, path):
        """Write every parameter (:attr:`params`) to ``path`` as JSON ``{name: [values...]}`` (:mod:`.files`)."""
        from .files import save_params

        return save_params(self, path)

    def load_params(self, path) -> list[str]:
        """Set the parameters :meth:`save_params` wrote; unknown names and wrong widths refused, naming them."""
        from .files import load_params

        return load_params(self, path)

    def _bind_params(self) -> dict[str, tuple]:
        """Per ``"block.param"``: (flat block, its declared values, name, declared shape, finite, packed shape)."""
        slots = {}
        for fb in self.layout.blocks:
            values = self._declared[fb.name]
            for param, value in values.items():
                slots[f"{fb.name}.{param}"] = (fb, values, param, value.shape, param in fb.block.finite_params,
                                               (fb.p.stop - fb.p.start,))
        return slots

    def set_input(self, name: str, value) -> None:
        """Set the external input ``name`` (held until set again); ``get_param(name + ".value")`` then reads it.

        Takes what :meth:`step` takes, validated the same way.
        """
        self._apply_inputs(self._prepare_inputs({name: value}))

    def _bind_inputs(self) -> dict[str, tuple[int, int]]:
        """Per exported input: where its value sits in P, and its width."""
        slots = {}
        for name in self.layout.exported_inputs:
            fb = self.layout.by_name[name]
            slots[name] = (fb.p.start, fb.p.stop - fb.p.start)
        return slots

    def _input_value(self, name: str, value, width: int):
        """``value`` validated for input ``name`` of ``width`` values: a float (filling the width) or a float64 array.

        The full path behind :func:`_fast_input`; a clear :class:`ValueError` for NaN, a
        non-number or a wrong width.
        """
        field = f"input {name!r}"
        if isinstance(value, (list, tuple, np.ndarray)) and np.ndim(value) >= 1 and np.size(value) != width:
            raise DiagramError(f"{field} has width {width}; got {np.size(value)} values: {checks.show(value)}")
        arr = as_float_array(field, value, shape=(width,))
        return float(arr[0]) if width == 1 else arr

    def _prepare_inputs(self, inputs: dict) -> list:
        """Every input validated and converted, nothing applied yet: [(start, width, value), ...]."""
        prepared = []
        slots = self._input_slots
        for name, value in inputs.items():
            slot = slots.get(name)
            if slot is None:
                raise DiagramError(f"unknown external input {name!r}; inputs: {self.inputs}")
            v = _fast_input(value, slot[1])
            if v is None:
                v = self._input_value(name, value, slot[1])
            prepared.append((slot[0], slot[1], v))
        return prepared

    def _apply_inputs(self, prepared: list) -> None:
        P = self.P
        for start, width, v in prepared:
            if width == 1:
                P[start] = v
            else:
                P[start:start + width] = v
        if prepared:
            self._inputs_pending = True

    @property
    def _values(self) -> dict[str, dict[str, np.ndarray]]:
        """Every block's parameters as declared, by name; exported inputs as the run reads them."""
        if self._inputs_pending:
            self._sync_inputs()
        return self._declared

    def _sync_inputs(self) -> None:
        """The declared ``value`` of every exported input from P, where :meth:`step` writes it."""
        self._inputs_pending = False
        for name, (start, width) in self._input_slots.items():
            declared = self._declared[name]["value"]
            declared[...] = self.P[start:start + width].reshape(declared.shape)

    def read(self, name: str) -> np.ndarray:
        """The latest value of a signal (``"block.port"`` or an exported name)."""
        return self.S[self._signal(name)].copy()

    def _state_slices(self, block: str) -> dict[str, tuple[slice, tuple]]:
        fb = self.layout.by_name[block]
        out, i = {}, fb.x.start
        for name, init in fb.block.states.items():
            out[name] = (slice(i, i + init.size), init.shape)
            i += init.size
        return out

    def _block_state(self, name: str) -> tuple[slice, tuple]:
        block, dot, state = name.rpartition(".")
        if not dot or block not in self.layout.by_name:
            raise DiagramError(f"a state is named 'block.state' (or 'block' for all of them); unknown block in "
                               f"{name!r}; blocks: {list(self.layout.by_name)}")
        slices = self._state_slices(block)
        if state not in slices:
            raise DiagramError(f"block {block!r} has no state {state!r}; states: {list(slices)}")
        return slices[state]

    def get_state(self, name: str):
        """State ``"block.state"`` now (a copy, shaped as declared); ``"block"`` alone: all its states by name."""
        if name in self.layout.by_name:
            return {state: self.X[sl].reshape(shape).copy() for state, (sl, shape) in self._state_slices(name).items()}
        sl, shape = self._block_state(name)
        return self.X[sl].reshape(shape).copy()

    def set_state(self, name: str, value) -> None:
        """Overwrite state ``"block.state"`` for the ticks to come (same shape as declared); ``reset`` undoes it."""
        sl, shape = self._block_state(name)
        self.X[sl] = as_float_array(f"state {name!r}", value, shape=shape).ravel()

    # -- running --------------------------------------------------------------------

    def _refuse_if_failed(self) -> None:
        if self._failed is not None:
            raise SimulationError(f"{self._failed}; its state may be part-way through that tick, so the simulator "
                                  "refuses to go on: call reset() first", None)

    def _fail(self, where: str, exc: Exception) -> str:
        what = f"{type(exc).__name__}: {exc}"
        if self.checked and isinstance(exc, IndexError) and 0 <= self._status[3] < len(self.layout.blocks):
            fb = self.layout.blocks[int(self._status[3])]
            what = (f"block {fb.name!r} ({type(fb.block).__name__}) indexed outside its own x, u, p or y "
                    f"(compile(check=True): {exc})")
        self._failed = f"the simulator failed at tick {where}: {what}"
        return self._failed

    def step(self, **inputs) -> dict[str, np.ndarray]:
        """Run one tick with the given external inputs; returns the exported outputs of that tick.

        An input is a number (Python or numpy, float or integer of any width; it fills the
        input's width), a 0-d array, or a 1-d array, list or tuple of exactly the input's
        width. Every input is validated before any is applied: a bad one (NaN, a wrong
        width, not a number) raises and leaves every input and the tick as they were.
        """
        if self._failed is not None:
            self._refuse_if_failed()
        if inputs:
            if len(inputs) == 1:
                ((name, value),) = inputs.items()
                slot = self._input_slots.get(name)
                if slot is None:
                    self._prepare_inputs(inputs)  # raises, naming the known inputs
                start, width = slot
                kind = type(value)
                if width != 1:
                    v = _fast_input(value, width)
                elif kind is float:
                    v = value if value == value else None
                elif kind in _NUMBERS:
                    try:
                        v = float(value)
                    except OverflowError:  # an int beyond float's range
                        v = None
                    else:
                        v = v if v == v else None
                elif kind is np.ndarray and value.size == 1 and (value.dtype.kind == "f" or value.dtype.kind in "iu"):
                    v = float(value.item())
                    v = v if v == v else None
                elif (kind is list or kind is tuple) and len(value) == 1 and type(value[0]) is float:
                    v = value[0] if value[0] == value[0] else None
                else:
                    v = _fast_input(value, 1)
                if v is None:
                    self._apply_inputs(self._prepare_inputs(inputs))
                elif width == 1:
                    self.P[start] = v
                else:
                    self.P[start:start + width] = v
            else:
                self._apply_inputs(self._prepare_inputs(inputs))
            self._inputs_pending = True
        k = self.k
        try:
            self._loop(k, 1, *self._tick_args)
        except Exception as exc:
            self._step_failed(k, exc)
        self.k = k + 1
        if self._status.item(2) >= 0:
            self.stopped_by = self.layout.blocks[self._status[2]].name
            self._status[2] = -1
        values = self.S[self._output_index]
        if self._single_output is not None:
            return {self._single_output: values}
        return {name: values[sl] for name, sl in self._output_views}

    def _step_failed(self, k: int, exc: Exception) -> None:
        """After the loop raised in :meth:`step`: the table loop's replay of a specialized tick, else the error."""
        self._status[0] = k
        try:
            if not self._stacked or is_cache_error(exc):
                raise exc
            self._call(k, 1, self._no_log, self._no_rows, 1)
        except Exception as again:
            raise SimulationError(self._fail(str(k), again), None) from again

    def _log_columns(self, log):
        if log is None:
            return {}, self._no_log
        names = list(self.layout.signals) if (isinstance(log, str) and log == "all") else [log] if isinstance(log, str) else list(log)
        columns, idx = {}, []
        for name in names:
            sl = self._signal(name)
            key = self._aliases.get(name, name)
            columns[key] = slice(len(idx), len(idx) + sl.stop - sl.start)
            idx.extend(range(sl.start, sl.stop))
        return columns, np.array(idx, dtype=np.int64)

    def _steps(self, steps, duration) -> int:
        if (steps is None) == (duration is None):
            raise DiagramError("run() takes exactly one of steps= (ticks) or duration= (seconds)")
        if duration is not None:
            if isinstance(duration, bool) or not isinstance(duration, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(duration) or duration < 0:
                raise DiagramError(f"duration must be a non-negative finite number of seconds, got {duration!r}")
            ticks = duration / self.dt
            if ticks > MAX_STEPS:
                raise DiagramError(f"duration={duration:.6g} s is {ticks:.3g} ticks of dt={self.dt!r} s, more than "
                                   f"one run takes (MAX_STEPS = {MAX_STEPS:.0e}); run in parts or use a larger dt")
            steps = int(round(ticks))
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise DiagramError(f"steps must be a non-negative integer, got {steps!r}")
        if steps > MAX_STEPS:
            raise DiagramError(f"steps={steps} is more than one run takes (MAX_STEPS = {MAX_STEPS:.0e}); "
                               "run in parts")
        return int(steps)

    def _check_log_size(self, n_rows: int, n_columns: int, every: int) -> None:
        need = 8.0 * n_rows * n_columns
        if need <= _SMALL_LOG_BYTES:
            return
        free = available_memory()
        if free is None or need <= LOG_MEMORY_FRACTION * free:
            return
        raise DiagramError(
            f"the log of this run would take {_bytes(need)} ({n_rows} samples x {n_columns} values), more than "
            f"{LOG_MEMORY_FRACTION:.0%} of the {_bytes(free)} available: log fewer signals (log=[\"block.port\", ...]) "
            f"or fewer samples (log_every={max(every, 1) * max(2, math.ceil(need / (LOG_MEMORY_FRACTION * free)))})")

    def run(self, steps: int | None = None, duration: float | None = None, *, log=_AS_COMPILED,
            log_every: int | None = None, progress: bool | None = None, check_finite: bool | None = None) -> Results:
        """Run ``steps`` ticks (or ``duration`` seconds) from the current tick.

        log, log_every: override, for this run, what ``compile`` chose to log
            (``"all"``, ``None`` for nothing, or a list of signal names).
        check_finite: after every chunk of ticks (at most 65,536, about a quarter of a second),
            check that every logged value, output and state is finite; if not, replay the
            chunk with every output logged at every tick to find the first tick and block whose
            output (or state) went NaN or infinite, whatever ``log_every``, and raise
            :class:`SimulationError` naming them, with the results up to that tick. On by
            default (``None``: :func:`check_finite_default`); ``False`` turns it off. Outputs
            and states declared ``finite=False`` are not checked.
        A block may end the run early (``res.stopped_by``); a failure raises
        :class:`SimulationError` and Ctrl-C :class:`SimulationInterrupted`, both
        carrying the results up to that point in ``.result``. After a failure inside
        a tick the simulator refuses to run until :meth:`reset`.
        Refused before any work (:class:`DiagramError`): more than :data:`MAX_STEPS`
        ticks, or a log larger than :data:`LOG_MEMORY_FRACTION` of the available memory.
        """
        self._refuse_if_failed()
        steps = self._steps(steps, duration)
        log_spec, every = self._log_default
        if log is not _AS_COMPILED:
            log_spec = log
        if log_every is not None:
            every = log_every
        every = check_log_every(every)
        columns, log_idx = self._log_columns(log_spec)
        k0 = self.k
        if check_finite is not False and log_idx.size:
            if self._every_signal_checked:
                self._log_checked, self._log_all_checked = log_idx, True
            else:
                checked = self._signal_checked[log_idx]
                self._log_checked, self._log_all_checked = np.flatnonzero(checked), bool(checked.all())
        else:
            self._log_checked, self._log_all_checked = self._no_log, True
        first = -(-k0 // every) * every
        n_rows = max(0, -(-(k0 + steps - first) // every)) if steps else 0
        if log_idx.size:
            self._check_log_size(n_rows, log_idx.size, every)
        rows = np.zeros((n_rows, log_idx.size)) if log_idx.size else np.zeros((0, 0))
        self._status[:] = (k0, 0, -1, 0)
        self.stopped_by = None
        show = self.progress if progress is None else progress
        check = check_finite_default() if check_finite is None else bool(check_finite)
        try:
            self._run_chunks(k0, steps, log_idx, rows, every, show, check)
            return self._results(k0, columns, rows, every, complete=True)
        except KeyboardInterrupt:
            raise SimulationInterrupted(self._results(k0, columns, rows, every, complete=False)) from None
        except _NonFinite as found:
            res = self._results(k0, columns, rows, every, complete=False)
            raise SimulationError(str(found), res) from None
        except Exception as exc:
            res = self._results(k0, columns, rows, every, complete=False)
            raise SimulationError(self._fail(f"{self._status[0]} (run failed)", exc), res) from exc
        finally:
            self._status[2] = -1  # read by the results; step() relies on it being -1 between calls

    def _run_chunks(self, k0, steps, log_idx, rows, every, show, check=False) -> None:
        end = k0 + steps
        probe = min(steps, 2000)
        start = time.perf_counter()
        region = self._region_start() if check else None
        self._advance(probe, log_idx, rows, every)
        if self._status[2] >= 0 or self.k >= end:
            if check:
                self._check_region(region, rows)
            return
        per_tick = max(time.perf_counter() - start, 1e-9) / max(probe, 1)
        remaining = end - self.k
        chunk = max(1, int(_CHUNK_S / per_tick))
        if remaining * per_tick < _PROGRESS_AFTER_S:
            if check and remaining + probe > _CHECK_CHUNK:
                self._check_region(region, rows)
                region = self._region_start()
            self._advance(remaining, log_idx, rows, every)
            if check:
                self._check_region(region, rows)
            return
        if check:
            self._check_region(region, rows)
            chunk = min(chunk, _CHECK_CHUNK)
        bar = None
        if show:
            from tqdm.auto import tqdm

            bar = tqdm(total=steps, initial=self.k - k0, unit="tick", unit_scale=True, mininterval=0.5, leave=False)
        try:
            while self.k < end and self._status[2] < 0:
                before = self.k
                region = self._region_start() if check else None
                self._advance(min(chunk, end - self.k), log_idx, rows, every)
                if check:
                    self._check_region(region, rows)
                if bar is not None:
                    bar.update(self.k - before)
        finally:
            if bar is not None:
                bar.close()

    def _advance(self, n, log_idx, rows, every) -> None:
        try:
            self._call(self.k, n, log_idx, rows, every)
        finally:
            self.k = int(self._status[0])

    # -- finite checks --------------------------------------------------------------

    def _snapshot(self):
        """What a replay from here needs: state, signals (held between a slow block's ticks), tick, log row.

        Not the gather scratch ``U``: every tick fills it before a kernel reads it.
        """
        return self.X.copy(), self.S.copy(), self.k, int(self._status[1])

    def _restore(self, snap) -> None:
        X, S, k, row = snap
        self.X[:], self.S[:] = X, S
        self.k = k
        self._status[0], self._status[1], self._status[2] = k, row, -1

    def _finite_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """Where in S and X the finite check looks: every output and state not declared ``finite=False``."""
        signals, states = [], []
        for fb in self.layout.blocks:
            for name, port in fb.block.outputs.items():
                sl = self.layout.signals.get(f"{fb.name}.{name}")
                if port.finite and sl is not None:
                    signals.extend(range(sl.start, sl.stop))
            i = fb.x.start
            for name, init in fb.block.states.items():
                if name not in fb.block.nonfinite_states:
                    states.extend(range(i, i + init.size))
                i += init.size
        self._every_signal_checked = len(signals) == self.layout.n_signals
        self._signal_checked = np.zeros(self.layout.n_signals, dtype=bool)
        self._signal_checked[signals] = True
        self._every_state_checked = len(states) == self.layout.x0.size
        return np.array(signals, dtype=np.int64), np.array(states, dtype=np.int64)

    def _all_finite(self) -> bool:
        S = self.S if self._every_signal_checked else self.S[self._checked_signals]
        X = self.X if self._every_state_checked else self.X[self._checked_states]
        return _all_finite(S) and _all_finite(X)

    def _region_start(self):
        """What :meth:`_check_region` needs of the ticks about to run: the state before them, the log row."""
        return self._snapshot(), int(self._status[1])

    def _rows_finite(self, rows, row0: int, row1: int) -> bool:
        if row1 <= row0 or not self._log_checked.size:
            return True
        part = rows[row0:row1] if self._log_all_checked else rows[row0:row1][:, self._log_checked]
        return _all_finite(part)

    def _check_region(self, region, rows) -> None:
        """After ticks ran from ``region``: every logged value, output and state finite, else :class:`_NonFinite`.

        Cost when all is finite: a sum over the outputs, the states and the rows logged.
        Otherwise the ticks are replayed from the region's start with every checked output
        logged at every tick (:meth:`_first_nonfinite_tick`), which names the first tick
        whose outputs or state are non-finite at its end, whatever ``log_every``. A value
        non-finite only inside the region, neither at its end nor in a logged row, is not seen.
        """
        snap, row0 = region
        rows_written = int(self._status[1])
        if self._rows_finite(rows, row0, rows_written) and self._all_finite():
            return
        end = self.k
        self._restore(snap)
        tick = self._first_nonfinite_tick(end)
        self._status[1] = rows_written
        raise _NonFinite(self._describe_nonfinite(tick))

    def _first_nonfinite_tick(self, end: int) -> int:
        """From the current state, the first tick before ``end`` whose outputs or state end non-finite; the
        simulator is left just after it (its values there, for the message)."""
        signals = self._checked_signals
        width = max(1, signals.size)
        while self.k < end:
            n = min(end - self.k, max(1, 2**21 // width), _CHECK_CHUNK)
            sub = self._snapshot()
            log = np.zeros((n, signals.size))
            self._status[1] = 0
            self._advance(n, signals, log, 1)
            written = int(self._status[1])
            bad_rows = ~np.isfinite(log[:written]).all(axis=1) if signals.size else np.zeros(written, bool)
            first_signal = sub[2] + int(np.argmax(bad_rows)) if bad_rows.any() else None
            states_bad = not self._all_finite()
            if first_signal is None and not states_bad:
                continue
            self._restore(sub)
            if first_signal is not None:
                self._advance(first_signal - self.k, self._no_log, self._no_rows, 1)
                if self._all_finite():
                    self._advance(1, self._no_log, self._no_rows, 1)
                    return self.k - 1
                self._restore(sub)
            while True:  # a state went non-finite before any output did: tick by tick
                self._advance(1, self._no_log, self._no_rows, 1)
                if not self._all_finite():
                    return self.k - 1
        return end - 1

    def _describe_nonfinite(self, tick: int) -> str:
        when = f"at tick {tick} (t = {tick * self.dt:.6g} s)"
        for fb in self.layout.blocks:
            for name, port in fb.block.outputs.items():
                sl = self.layout.signals.get(f"{fb.name}.{name}")
                if port.finite and sl is not None and not np.isfinite(self.S[sl]).all():
                    return f"block {fb.name!r} output {name!r} went non-finite {when}: {self.S[sl]}"
        for fb in self.layout.blocks:
            for name, (sl, _) in self._state_slices(fb.name).items():
                if name not in fb.block.nonfinite_states and not np.isfinite(self.X[sl]).all():
                    return f"block {fb.name!r} state {name!r} went non-finite {when}: {self.X[sl]}"
        return f"a signal went non-finite {when}"

    def _results(self, k0, columns, rows, every, complete) -> Results:
        n = int(self._status[1])
        first = -(-k0 // every) * every
        k = np.arange(first, first + every * n, every, dtype=np.int64)
        if not complete:
            n = int(np.searchsorted(k, self._status[0]))
            k = k[:n]
        stopped_by = stop_tick = None
        if self._status[2] >= 0:
            stopped_by = self.layout.blocks[self._status[2]].name
            stop_tick = int(self._status[0]) - 1
            self.stopped_by = stopped_by
        return Results(self.dt, k, rows[:n], columns, self._aliases, stopped_by, stop_tick, complete, self._units)

    def __repr__(self) -> str:
        return f"<Simulator: {len(self.layout.blocks)} blocks, {len(self.layout.kinds)} kinds, dt={self.dt}, k={self.k}>"
