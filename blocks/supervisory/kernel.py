"""The table kernel of :class:`~palpate.blocks.supervisory.StateMachine`: the layout of its parameter
tables and state, and the one shared numba kernel that interprets them (package docstring).

The kernel parameters ``p`` are a header (:data:`HEADER`: counts and the offsets of the sections
that follow it) and eight sections: the frequencies (Hz), a terminal flag per mode, per mode the
index of its first output entry, the output entries, the transition rows, the atom rows, the atom
entries and the latch entries. An entry (:data:`ENTRY`) is ``row, column, coefficient`` (one term
``coefficient * z[column]`` of row ``row``); an atom (:data:`ATOM`) is its kind (0 affine, 1 norm),
its comparison, the range of its entries and its threshold; a transition (:data:`TRANSITION`) is its
source and destination modes, the range of its atoms, the range of its latch entries and the index
of the declared transition. The strides of the sections are the layouts' sizes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..layout import Fields

__all__ = ["HEADER", "STATE", "ENTRY", "ATOM", "TRANSITION", "Z_TAIL", "WAVE", "INFO", "pack_rows"]

# the kernel parameters: a header of counts and of the offsets of the sections that follow it
_SECTIONS = ("frequencies", "terminal", "output_index", "output_entries", "transitions", "atoms", "atom_entries",
             "latch_entries")
HEADER = Fields("StateMachine kernel header", ("n_inputs", 1), ("n_registers", 1), ("n_outputs", 1), ("n_modes", 1),
                ("n_frequencies", 1), ("n_transitions", 1), ("dt", 1), ("rate", 1), ("n_z", 1),
                *((name, 1) for name in _SECTIONS))
_H = HEADER.at
H_SIZE = HEADER.size
ENTRY = Fields("StateMachine table entry", ("row", 1), ("column", 1), ("coefficient", 1))
_E = ENTRY.at
E_SIZE = ENTRY.size
ATOM = Fields("StateMachine atom row", ("kind", 1), ("op", 1), ("entry_lo", 1), ("entry_hi", 1), ("threshold", 1))
_A = ATOM.at
A_SIZE = ATOM.size
TRANSITION = Fields("StateMachine transition row", ("src", 1), ("dst", 1), ("atom_lo", 1), ("atom_hi", 1),
                    ("latch_lo", 1), ("latch_hi", 1), ("index", 1))
_T = TRANSITION.at
T_SIZE = TRANSITION.size
Z_TAIL = Fields("StateMachine signal vector after u and r", ("one", 1), ("t", 1), ("clock", 1), ("waves", None))
_Z = Z_TAIL.at
WAVE = Fields("StateMachine waveform pair", ("sin", 1), ("cos", 1))
_W = WAVE.at
W_SIZE = WAVE.size
INFO = Fields("StateMachine built-in outputs", ("mode", 1), ("t_mode", 1), ("t_transition", 1), ("transition", 1),
              ("n_transitions", 1), ("entry_times", None))
_I = INFO.at
STATE = Fields("StateMachine state", ("mode", 1), ("k_entry", 1), ("last", 1), ("t_last", 1), ("count", 1),
               ("registers", None), ("entry_times", None), ("scratch", None))
_S = STATE.at
_TOL = 1e-9


@njit(cache=True)
def _fill_z(k, x, u, p, z):
    n_in = int(p[_H.n_inputs])
    n_reg = int(p[_H.n_registers])
    n_freq = int(p[_H.n_frequencies])
    dt = p[_H.dt]
    for i in range(n_in):
        z[i] = u[i]
    for i in range(n_reg):
        z[n_in + i] = x[_S.registers + i]
    j = n_in + n_reg
    t = (k - x[_S.k_entry]) * dt
    z[j + _Z.one] = 1.0
    z[j + _Z.t] = t
    z[j + _Z.clock] = k * dt
    fo = int(p[_H.frequencies])
    for i in range(n_freq):
        wt = 2.0 * np.pi * p[fo + i] * t
        z[j + _Z.waves + W_SIZE * i + _W.sin] = np.sin(wt)
        z[j + _Z.waves + W_SIZE * i + _W.cos] = np.cos(wt)
    return t


@njit(cache=True)
def _state_machine_output(k, x, u, p, y):
    n_reg = int(p[_H.n_registers])
    n_out = int(p[_H.n_outputs])
    n_modes = int(p[_H.n_modes])
    nz = int(p[_H.n_z])
    z_off = _S.registers + n_reg + n_modes
    z = x[z_off:z_off + nz]
    t = _fill_z(k, x, u, p, z)
    mode = int(x[_S.mode])
    for i in range(n_out):
        y[i] = 0.0
    idx = int(p[_H.output_index])
    base = int(p[_H.output_entries])
    for e in range(int(p[idx + mode]), int(p[idx + mode + 1])):
        q = base + E_SIZE * e
        y[int(p[q + _E.row])] += p[q + _E.coefficient] * z[int(p[q + _E.column])]
    y[n_out + _I.mode] = x[_S.mode]
    y[n_out + _I.t_mode] = t
    y[n_out + _I.t_transition] = x[_S.t_last]
    y[n_out + _I.transition] = x[_S.last]
    y[n_out + _I.n_transitions] = x[_S.count]
    for m in range(n_modes):
        y[n_out + _I.entry_times + m] = x[_S.registers + n_reg + m]


@njit(cache=True)
def _atom_holds(p, z, a):
    kind = p[a + _A.kind]
    op = int(p[a + _A.op])
    base = int(p[_H.atom_entries])
    lo = int(p[a + _A.entry_lo])
    hi = int(p[a + _A.entry_hi])
    if kind == 0.0:
        s = 0.0
        scale = 0.0
        for e in range(lo, hi):
            q = base + E_SIZE * e
            v = p[q + _E.coefficient] * z[int(p[q + _E.column])]
            s += v
            scale += abs(v)
        c = 0.0
    else:
        # norm: rows are numbered 0..w-1 in the entries, sorted by row
        ss = 0.0
        row = -1.0
        acc = 0.0
        for e in range(lo, hi):
            q = base + E_SIZE * e
            if p[q + _E.row] != row:
                ss += acc * acc
                acc = 0.0
                row = p[q + _E.row]
            acc += p[q + _E.coefficient] * z[int(p[q + _E.column])]
        ss += acc * acc
        s = np.sqrt(ss)
        c = p[a + _A.threshold]
        scale = s + abs(c)
    tol = _TOL * scale
    if np.isnan(s):
        return False
    if op == 0:
        return s > c + tol
    if op == 1:
        return s >= c - tol
    if op == 2:
        return s < c - tol
    return s <= c + tol


@njit(cache=True)
def _state_machine_update(k, x, u, p):
    n_reg = int(p[_H.n_registers])
    n_modes = int(p[_H.n_modes])
    nz = int(p[_H.n_z])
    z_off = _S.registers + n_reg + n_modes
    z = x[z_off:z_off + nz]
    scratch = x[z_off + nz:z_off + nz + n_reg]
    _fill_z(k, x, u, p, z)
    mode = int(x[_S.mode])
    term = int(p[_H.terminal])
    if p[term + mode] != 0.0:
        return 1
    tr = int(p[_H.transitions])
    atom_base = int(p[_H.atoms])
    latch_base = int(p[_H.latch_entries])
    for i in range(int(p[_H.n_transitions])):
        q = tr + T_SIZE * i
        if int(p[q + _T.src]) != mode:
            continue
        ok = True
        for a in range(int(p[q + _T.atom_lo]), int(p[q + _T.atom_hi])):
            if not _atom_holds(p, z, atom_base + A_SIZE * a):
                ok = False
                break
        if not ok:
            continue
        lo = int(p[q + _T.latch_lo])
        hi = int(p[q + _T.latch_hi])
        for e in range(lo, hi):
            scratch[int(p[latch_base + E_SIZE * e + _E.row])] = 0.0
        for e in range(lo, hi):
            L = latch_base + E_SIZE * e
            scratch[int(p[L + _E.row])] += p[L + _E.coefficient] * z[int(p[L + _E.column])]
        for e in range(lo, hi):
            r = int(p[latch_base + E_SIZE * e + _E.row])
            x[_S.registers + r] = scratch[r]
        dst = int(p[q + _T.dst])
        rate = p[_H.rate]
        x[_S.mode] = dst
        x[_S.k_entry] = k + rate
        x[_S.last] = p[q + _T.index]
        x[_S.t_last] = (k + rate) * p[_H.dt]
        x[_S.count] += 1.0
        x[_S.registers + n_reg + dst] = (k + rate) * p[_H.dt]
        if p[term + dst] != 0.0:
            return 1
        return 0
    return 0




def pack_rows(layout: Fields, n: int, **columns) -> np.ndarray:
    """``n`` rows of ``layout`` (one value per field per row, by name), flattened row after row."""
    if set(columns) != set(layout.names):
        raise ValueError(f"{layout.owner}: expected the fields {list(layout.names)}, got {sorted(columns)}")
    out = np.empty((n, layout.size), dtype=np.float64)
    for name, values in columns.items():
        out[:, layout.offset(name)] = values
    return out.reshape(-1)
