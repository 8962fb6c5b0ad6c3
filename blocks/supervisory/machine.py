"""The builder of a state machine's description: :class:`Machine` (modes, ports, registers, parameters,
transitions with guards and latches, outputs per mode), in the expression language of
:mod:`palpate.blocks.supervisory.expressions`."""

from __future__ import annotations

import math
import numbers

import numpy as np

from ..base import as_float_array
from .expressions import CLOCK, ONE, TIME, Condition, Expr, Sym, _as_condition, _as_expr
from .kernel import INFO

__all__ = ["Machine", "INFO_OUTPUTS"]


def _names(field: str, names) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    out = tuple(names)
    for n in out:
        if not isinstance(n, str) or not n.isidentifier():
            raise ValueError(f"{field}: names must be identifiers, got {n!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"{field}: duplicate names in {out}")
    return out


def _widths(field: str, spec) -> dict[str, int]:
    if spec is None:
        return {}
    if not isinstance(spec, dict):
        raise ValueError(f"{field}: expected a dict of name -> width, got {spec!r}")
    out = {}
    for name, w in spec.items():
        _names(field, (name,))
        if isinstance(w, bool) or not isinstance(w, numbers.Integral) or w < 1:
            raise ValueError(f"{field}: width of {name!r} must be a positive integer, got {w!r}")
        out[name] = int(w)
    return out


INFO_OUTPUTS = INFO.names
"""The StateMachine's built-in outputs, after the machine's own (no output of a Machine may take these names)."""


class Machine:
    """The description of a state machine, turned into a block by :class:`StateMachine`.

    Args:
        modes: mode names (the mode output is the index in this order).
        initial: the initial mode (default the first).
        inputs: ``{name: width}`` of the block's input ports.
        outputs: ``{name: width}`` of the block's (user) output ports.
        registers: ``{name: width}`` of memory written by transition latches.
        register_initial: ``{name: value}`` initial register values (default 0).
        params: ``{name: value}`` named parameters (scalars or arrays), changeable
            between runs with ``sim.set_param("<block>.<name>", value)``.
        frequencies: Hz, the waveform frequencies of :meth:`sin` / :meth:`cos`
            (a changeable parameter named ``frequencies``).
        terminal: modes whose entry ends the run.

    Then declare :meth:`transition` s (priority = declaration order) and per-mode
    :meth:`output` s, and make the block with ``StateMachine(machine, ...)``.
    """

    def __init__(self, modes, initial=None, inputs=None, outputs=None, registers=None, register_initial=None,
                 params=None, frequencies=(), terminal=()):
        self.modes = _names("modes", modes)
        if not self.modes:
            raise ValueError("modes: give at least one mode")
        self.initial = self.modes[0] if initial is None else initial
        self._mode_index("initial", self.initial)
        self.inputs = _widths("inputs", inputs)
        self.outputs = _widths("outputs", outputs)
        self.registers = _widths("registers", registers)
        for name in self.outputs:
            if name in INFO_OUTPUTS:
                raise ValueError(f"outputs: {name!r} is a built-in output of every StateMachine; rename it")
        clash = set(self.inputs) & set(self.outputs)
        if clash:
            raise ValueError(f"inputs and outputs share the port names {sorted(clash)}")
        self.register_initial = {}
        for name, value in (register_initial or {}).items():
            if name not in self.registers:
                raise ValueError(f"register_initial: unknown register {name!r}; registers: {list(self.registers)}")
            arr = np.atleast_1d(as_float_array(f"register_initial {name!r}", value)).ravel()
            if arr.size == 1:
                arr = np.full(self.registers[name], arr[0])
            if arr.size != self.registers[name]:
                raise ValueError(f"register_initial {name!r}: {arr.size} values for width {self.registers[name]}")
            self.register_initial[name] = arr
        self.params = {}
        for name, value in (params or {}).items():
            _names("params", (name,))
            if name == "frequencies":
                raise ValueError("params: 'frequencies' is reserved for the waveform frequencies")
            self.params[name] = np.asarray(as_float_array(f"parameter {name!r}", value), dtype=np.float64)
        freqs = np.atleast_1d(as_float_array("frequencies", list(frequencies) if len(frequencies) else []))
        if freqs.ndim != 1 or not np.all(np.isfinite(freqs)):
            raise ValueError(f"frequencies: expected finite frequencies in Hz, got {frequencies!r}")
        self.frequencies = freqs.astype(np.float64)
        self.terminal = _names("terminal", terminal)
        for m in self.terminal:
            self._mode_index("terminal", m)
        self.transitions: list[tuple] = []  # (name, src tuple, dst, Condition, latch dict)
        self.mode_outputs: dict[str, dict[str, Expr]] = {}
        self.default_outputs: dict[str, Expr] = {}
        self._input_offset = {}
        off = 0
        for name, w in self.inputs.items():
            self._input_offset[name] = off
            off += w
        self.n_inputs = off
        self._register_offset = {}
        off = 0
        for name, w in self.registers.items():
            self._register_offset[name] = off
            off += w
        self.n_registers = off

    def _mode_index(self, field: str, mode: str) -> int:
        if mode not in self.modes:
            raise ValueError(f"{field}: unknown mode {mode!r}; modes: {list(self.modes)}")
        return self.modes.index(mode)

    # -- signals ---------------------------------------------------------------------

    def input(self, name: str) -> Expr:
        """The input port ``name`` as an expression (width as declared)."""
        if name not in self.inputs:
            raise ValueError(f"unknown input {name!r}; inputs: {list(self.inputs)}")
        o = self._input_offset[name]
        return Expr(self, self.inputs[name], {(i, ("u", o + i)): 1.0 for i in range(self.inputs[name])})

    def register(self, name: str) -> Expr:
        """The register ``name`` (its value before this tick's latches)."""
        if name not in self.registers:
            raise ValueError(f"unknown register {name!r}; registers: {list(self.registers)}")
        o = self._register_offset[name]
        return Expr(self, self.registers[name], {(i, ("r", o + i)): 1.0 for i in range(self.registers[name])})

    def param(self, name: str) -> Expr:
        """The named parameter as a constant expression (flattened, row-major)."""
        if name not in self.params:
            raise ValueError(f"unknown parameter {name!r}; params: {list(self.params)}")
        n = self.params[name].size
        return Expr(self, n, {(i, ONE): Sym("p", name, i) for i in range(n)})

    def const(self, value) -> Expr:
        """A numeric constant (scalar or vector) as an expression."""
        return _as_expr(self, value, 1)

    @property
    def time(self) -> Expr:
        """``t``: the time in the current mode, s (0 at the mode's first tick)."""
        return Expr(self, 1, {(0, TIME): 1.0})

    @property
    def dwell(self) -> Expr:
        """``t + T``: how long the mode will have lasted if a transition fires at this tick, s."""
        return Expr(self, 1, {(0, TIME): 1.0, (0, ONE): Sym("T")})

    @property
    def period(self) -> Expr:
        """The block's period T, s, as a constant."""
        return Expr(self, 1, {(0, ONE): Sym("T")})

    @property
    def clock(self) -> Expr:
        """``k dt``: the absolute time of the tick, s."""
        return Expr(self, 1, {(0, CLOCK): 1.0})

    def _wave(self, kind, index):
        if isinstance(index, bool) or not isinstance(index, numbers.Integral) or not 0 <= index < self.frequencies.size:
            raise ValueError(f"{kind}: frequency index {index!r} out of range; {self.frequencies.size} frequencies declared")
        return Expr(self, 1, {(0, (kind, int(index))): 1.0})

    def sin(self, index: int) -> Expr:
        """``sin(2 pi f_index t)`` with t the time in mode."""
        return self._wave("sin", index)

    def cos(self, index: int) -> Expr:
        """``cos(2 pi f_index t)`` with t the time in mode."""
        return self._wave("cos", index)

    def omega(self, index: int) -> Sym:
        """``2 pi f_index`` (rad/s) as a coefficient (for derivatives of the waveforms)."""
        self._wave("omega", index)
        return Sym("*", 2.0 * math.pi, Sym("p", "frequencies", int(index)))

    # -- behaviour ---------------------------------------------------------------------

    def transition(self, src, dst: str, when=None, latch=None, name: str | None = None) -> int:
        """Declare a transition; returns its index (the ``transition`` output).

        src: a mode, a sequence of modes, or ``"*"`` (every non-terminal mode but dst).
        dst: the target mode. when: a Condition (None: always). latch:
        ``{register: Expr or number}`` actions, evaluated on this tick's z.
        Transitions leaving one mode are tried in declaration order.
        """
        self._mode_index("transition dst", dst)
        if isinstance(src, str) and src == "*":
            srcs = tuple(m for m in self.modes if m not in self.terminal and m != dst)
        else:
            srcs = _names("transition src", src)
            for m in srcs:
                self._mode_index("transition src", m)
        cond = _as_condition(when)
        latches = {}
        for reg, value in (latch or {}).items():
            if reg not in self.registers:
                raise ValueError(f"latch: unknown register {reg!r}; registers: {list(self.registers)}")
            e = _as_expr(self, value, 1)
            if e.width not in (1, self.registers[reg]):
                raise ValueError(f"latch {reg!r}: expression of width {e.width} for a register of width {self.registers[reg]}")
            latches[reg] = e._broadcast(self.registers[reg])
        for clause in cond.clauses:
            for atom in clause:
                if atom.expr.machine is not self:
                    raise ValueError("transition: a condition built from another Machine")
        index = len(self.transitions)
        self.transitions.append((name or f"{'|'.join(srcs)}->{dst}", srcs, dst, cond, latches))
        return index

    def output(self, modes, **values) -> None:
        """Set outputs in ``modes`` (a mode, a sequence, or ``"*"`` for the default of every mode)."""
        for out, value in values.items():
            if out not in self.outputs:
                raise ValueError(f"output: unknown output {out!r}; outputs: {list(self.outputs)}")
            e = _as_expr(self, value, 1)
            if e.width not in (1, self.outputs[out]):
                raise ValueError(f"output {out!r}: expression of width {e.width} for an output of width {self.outputs[out]}")
            e = e._broadcast(self.outputs[out])
            if isinstance(modes, str) and modes == "*":
                self.default_outputs[out] = e
            else:
                for m in _names("output modes", modes):
                    self._mode_index("output modes", m)
                    self.mode_outputs.setdefault(m, {})[out] = e


