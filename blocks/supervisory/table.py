"""The :class:`StateMachine` block: a :class:`~palpate.blocks.supervisory.machine.Machine` compiled into the
float tables of :mod:`palpate.blocks.supervisory.kernel`, which its shared numba kernel interprets."""

from __future__ import annotations

import math

import numpy as np

from ..base import Block
from .expressions import _OPS, ONE, Sym, _ev
from .kernel import (
    ATOM, ENTRY, HEADER, H_SIZE, INFO, STATE, TRANSITION, W_SIZE, WAVE, Z_TAIL, _SECTIONS, _state_machine_output,
    _state_machine_update, pack_rows,
)
from .machine import Machine

__all__ = ["StateMachine"]


def _values_of(c, flat) -> dict:
    """The parameter entries coefficient ``c`` reads, by name (for a message)."""
    names = c.params() if isinstance(c, Sym) else set()
    return {name: flat[name].tolist() for name in sorted(names) if name in flat}


class StateMachine(Block):
    """A table-driven supervisory state machine (see the package docstring of
    :mod:`palpate.blocks.supervisory` for the exact semantics).

    Args:
        machine: the :class:`Machine` description (copied into tables here; later
            changes to it do not affect this block).
        rate, offset, sample_time: as for every block (a 1 kHz supervisor on a 5 kHz
            diagram: ``sample_time=1e-3``).

    Ports: the machine's inputs; its outputs, then the built-in ``mode``,
    ``t_mode``, ``t_transition``, ``transition``, ``n_transitions``, ``entry_times``.
    Direct feedthrough exactly from the inputs some mode's output reads to the
    outputs that read them (guards and latches act through the state only).

    Parameters: the machine's named ``params`` and ``frequencies`` (Hz).
    States: ``mode``, ``k_entry`` (tick of entry into the mode), ``last``
    (transition), ``t_last`` (s), ``count``, ``registers``, ``entry_times`` (s),
    ``scratch`` (z and latch workspace, not a state in its own right).
    """

    output = staticmethod(_state_machine_output)
    update = staticmethod(_state_machine_update)
    can_stop = True

    def __init__(self, machine: Machine, **kw):
        super().__init__(**kw)
        if not isinstance(machine, Machine):
            raise ValueError(f"machine: expected a blocks.supervisory.Machine, got {type(machine).__name__}")
        m = machine
        self.modes = m.modes
        self.transition_names = tuple(t[0] for t in m.transitions)
        self.input_names = tuple(m.inputs)
        self.output_names = tuple(m.outputs)
        self.register_widths = dict(m.registers)
        self._register_offset = dict(m._register_offset)
        n_freq = m.frequencies.size
        nz = m.n_inputs + m.n_registers + Z_TAIL.at.waves + W_SIZE * n_freq
        self._nz = nz
        self._n_freq = n_freq

        def column(key) -> int:
            kind = key[0]
            if kind == "u":
                return key[1]
            if kind == "r":
                return m.n_inputs + key[1]
            j = m.n_inputs + m.n_registers
            if kind == "one":
                return j + Z_TAIL.at.one
            if kind == "t":
                return j + Z_TAIL.at.t
            if kind == "clock":
                return j + Z_TAIL.at.clock
            return j + Z_TAIL.at.waves + W_SIZE * key[1] + (WAVE.at.sin if kind == "sin" else WAVE.at.cos)

        out_offset, off = {}, 0
        for name, w in m.outputs.items():
            out_offset[name] = off
            off += w
        self._n_out = off
        # outputs per mode: entries (row, col, coef)
        out_entries, out_index = [], [0]
        feed = set()
        for mode in m.modes:
            chosen = dict(m.default_outputs)
            chosen.update(m.mode_outputs.get(mode, {}))
            for name, e in chosen.items():
                for (i, key), c in sorted(e.terms.items(), key=lambda kv: (kv[0][0], column(kv[0][1]))):
                    out_entries.append((out_offset[name] + i, column(key), c))
                    if key[0] == "u":
                        feed.add((self._input_of(m, key[1]), name))
            out_index.append(len(out_entries))
        # transitions, atoms and latches
        trans_rows, atoms, atom_entries, latch_entries = [], [], [], []
        for t_index, (_name, srcs, dst, cond, latches) in enumerate(m.transitions):
            lat_lo = len(latch_entries)
            for reg, e in latches.items():
                r0 = m._register_offset[reg]
                for i in range(m.registers[reg]):
                    row_terms = [(column(key), c) for (r, key), c in e.terms.items() if r == i]
                    if not row_terms:
                        row_terms = [(column(ONE), 0.0)]
                    for col, c in sorted(row_terms, key=lambda x: x[0]):
                        latch_entries.append((r0 + i, col, c))
            lat_hi = len(latch_entries)
            for clause in cond.clauses:
                a_lo = len(atoms)
                for atom in clause:
                    e_lo = len(atom_entries)
                    for (i, key), c in sorted(atom.expr.terms.items(), key=lambda kv: (kv[0][0], column(kv[0][1]))):
                        atom_entries.append((i, column(key), c))
                    atoms.append(dict(kind=0.0 if atom.kind == "lin" else 1.0, op=_OPS[atom.op], entry_lo=e_lo,
                                      entry_hi=len(atom_entries), threshold=atom.threshold))
                a_hi = len(atoms)
                for src in srcs:
                    trans_rows.append(dict(src=m.modes.index(src), dst=m.modes.index(dst), atom_lo=a_lo, atom_hi=a_hi,
                                           latch_lo=lat_lo, latch_hi=lat_hi, index=t_index))
        self._out_entries, self._out_index = out_entries, out_index
        self._trans_rows, self._atoms = trans_rows, atoms
        self._atom_entries, self._latch_entries = atom_entries, latch_entries
        self._terminal = [1.0 if mode in m.terminal else 0.0 for mode in m.modes]
        self._n_modes = len(m.modes)
        self._n_inputs, self._n_registers = m.n_inputs, m.n_registers
        used = set()
        for entries in (out_entries, atom_entries, latch_entries):
            for e in entries:
                if isinstance(e[2], Sym):
                    used |= e[2].params()
        for a in atoms:
            if isinstance(a["threshold"], Sym):
                used |= a["threshold"].params()
        for name in used - set(m.params) - {"frequencies"}:
            raise ValueError(f"an expression uses parameter {name!r}, which the Machine does not declare")

        for name, w in m.inputs.items():
            self.declare_input(name, w)
        for name, w in m.outputs.items():
            self.declare_output(name, w)
        for name in INFO.names:  # after the machine's outputs, at n_out + the INFO offsets
            self.declare_output(name, self._n_modes if name == "entry_times" else 1)
        for name, value in m.params.items():
            self.declare_param(name, value)
        self.declare_param("frequencies", m.frequencies.copy())
        self._param_shapes = {name: v.shape for name, v in self.params.items()}
        if feed:
            self.declare_direct_feedthrough(*sorted(feed))
        else:
            self.declare_no_feedthrough()
        initial = m.modes.index(m.initial)
        regs = np.zeros(m.n_registers)
        for name, arr in m.register_initial.items():
            o = m._register_offset[name]
            regs[o:o + arr.size] = arr
        entry = -np.ones(self._n_modes)
        entry[initial] = 0.0
        STATE.declare_states(self, mode=float(initial), k_entry=0.0, last=-1.0, t_last=-1.0, count=0.0,
                             registers=regs, entry_times=entry, scratch=np.zeros(nz + m.n_registers))
        self.pack_params(self.params, 1.0)  # validate every coefficient now

    @staticmethod
    def _input_of(m: Machine, flat_index: int) -> str:
        for name, off in m._input_offset.items():
            if off <= flat_index < off + m.inputs[name]:
                return name
        raise AssertionError(flat_index)

    def pack_params(self, values, dt):
        for name, shape in self._param_shapes.items():
            if np.shape(values[name]) != shape:
                raise ValueError(f"StateMachine parameter {name!r} must keep its shape {shape}")
        period = self.period(dt)
        rate = max(1.0, float(round(period / dt)))
        flat = {name: np.ravel(np.asarray(v, dtype=np.float64)) for name, v in values.items()}

        def ev(c):
            try:
                v = _ev(c, flat, period)
            except ZeroDivisionError:
                raise ValueError(f"StateMachine coefficient {c!r} divides by zero with the parameters "
                                 f"{_values_of(c, flat)}; coefficients must be finite") from None
            if not math.isfinite(v):
                raise ValueError(f"StateMachine coefficient {c!r} evaluates to {v!r}; coefficients must be finite")
            return v

        def entries(rows):
            return pack_rows(ENTRY, len(rows), row=[r for r, _, _ in rows], column=[c for _, c, _ in rows],
                             coefficient=[ev(v) for _, _, v in rows])

        freqs = flat["frequencies"]
        sections = [
            freqs,
            np.array(self._terminal),
            np.array(self._out_index, dtype=np.float64),
            entries(self._out_entries),
            pack_rows(TRANSITION, len(self._trans_rows),
                      **{name: [row[name] for row in self._trans_rows] for name in TRANSITION.names}),
            pack_rows(ATOM, len(self._atoms), **{name: [a[name] if name != "threshold" else ev(a[name])
                                                        for a in self._atoms] for name in ATOM.names}),
            entries(self._atom_entries),
            entries(self._latch_entries),
        ]
        starts = H_SIZE + np.concatenate([[0], np.cumsum([sec.size for sec in sections])[:-1]])
        header = HEADER.pack(n_inputs=self._n_inputs, n_registers=self._n_registers, n_outputs=self._n_out,
                             n_modes=self._n_modes, n_frequencies=self._n_freq, n_transitions=len(self._trans_rows),
                             dt=dt, rate=rate, n_z=self._nz, **dict(zip(_SECTIONS, starts)))
        return np.concatenate([header] + sections).astype(np.float64)

    # -- reading results -------------------------------------------------------------

    def mode_index(self, name: str) -> int:
        if name not in self.modes:
            raise ValueError(f"unknown mode {name!r}; modes: {list(self.modes)}")
        return self.modes.index(name)

    def registers_of(self, state: dict) -> dict[str, np.ndarray]:
        """``{register: value}`` from ``sim.get_state(<block>)``."""
        regs = np.asarray(state["registers"]).ravel()
        return {name: regs[o:o + self.register_widths[name]].copy() for name, o in self._register_offset.items()}

    def timeline(self, t, mode) -> list[tuple[float, str]]:
        """[(time s, mode name), ...]: the start of every mode in a logged ``mode`` signal."""
        t = np.asarray(t, dtype=np.float64).ravel()
        mode = np.asarray(mode, dtype=np.float64).ravel()
        if t.size == 0:
            return []
        starts = np.flatnonzero(np.r_[True, mode[1:] != mode[:-1]])
        return [(float(t[i]), self.modes[int(mode[i])]) for i in starts]

    def __repr__(self) -> str:
        return (f"StateMachine({len(self.modes)} modes, {len(self.transition_names)} transitions, "
                f"in: {list(self.input_names)}, out: {list(self.output_names)}, rate={self.rate})")
