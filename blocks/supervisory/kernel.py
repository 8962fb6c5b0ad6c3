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
H_NIN, H_NREG, H_NOUT, H_NMODES, H_NFREQ, H_NTRANS, H_DT, H_RATE, H_NZ = HEADER.offset(
    "n_inputs", "n_registers", "n_outputs", "n_modes", "n_frequencies", "n_transitions", "dt", "rate", "n_z")
H_FREQ, H_TERM, H_OUTIDX, H_OUT, H_TRANS, H_ATOM, H_AENT, H_LATCH = HEADER.offset(*_SECTIONS)
H_SIZE = HEADER.size
ENTRY = Fields("StateMachine table entry", ("row", 1), ("column", 1), ("coefficient", 1))
E_ROW, E_COL, E_COEF = ENTRY.offset("row", "column", "coefficient")
E_SIZE = ENTRY.size
ATOM = Fields("StateMachine atom row", ("kind", 1), ("op", 1), ("entry_lo", 1), ("entry_hi", 1), ("threshold", 1))
A_KIND, A_OP, A_LO, A_HI, A_THRESHOLD = ATOM.offset("kind", "op", "entry_lo", "entry_hi", "threshold")
A_SIZE = ATOM.size
TRANSITION = Fields("StateMachine transition row", ("src", 1), ("dst", 1), ("atom_lo", 1), ("atom_hi", 1),
                    ("latch_lo", 1), ("latch_hi", 1), ("index", 1))
T_SRC, T_DST, T_ATOM_LO, T_ATOM_HI, T_LATCH_LO, T_LATCH_HI, T_INDEX = TRANSITION.offset(
    "src", "dst", "atom_lo", "atom_hi", "latch_lo", "latch_hi", "index")
T_SIZE = TRANSITION.size
Z_TAIL = Fields("StateMachine signal vector after u and r", ("one", 1), ("t", 1), ("clock", 1), ("waves", None))
Z_ONE, Z_T, Z_CLOCK, Z_WAVES = Z_TAIL.offset("one", "t", "clock", "waves")
WAVE = Fields("StateMachine waveform pair", ("sin", 1), ("cos", 1))
W_SIN, W_COS = WAVE.offset("sin", "cos")
W_SIZE = WAVE.size
INFO = Fields("StateMachine built-in outputs", ("mode", 1), ("t_mode", 1), ("t_transition", 1), ("transition", 1),
              ("n_transitions", 1), ("entry_times", None))
I_MODE, I_T_MODE, I_T_TRANSITION, I_TRANSITION, I_COUNT, I_ENTRY = INFO.offset(
    "mode", "t_mode", "t_transition", "transition", "n_transitions", "entry_times")
STATE = Fields("StateMachine state", ("mode", 1), ("k_entry", 1), ("last", 1), ("t_last", 1), ("count", 1),
               ("registers", None), ("entry_times", None), ("scratch", None))
S_MODE, S_KENTRY, S_LAST, S_TLAST, S_COUNT, S_REG = STATE.offset("mode", "k_entry", "last", "t_last", "count",
                                                                 "registers")
_TOL = 1e-9


@njit(cache=True)
def _fill_z(k, x, u, p, z):
    n_in = int(p[H_NIN])
    n_reg = int(p[H_NREG])
    n_freq = int(p[H_NFREQ])
    dt = p[H_DT]
    for i in range(n_in):
        z[i] = u[i]
    for i in range(n_reg):
        z[n_in + i] = x[S_REG + i]
    j = n_in + n_reg
    t = (k - x[S_KENTRY]) * dt
    z[j + Z_ONE] = 1.0
    z[j + Z_T] = t
    z[j + Z_CLOCK] = k * dt
    fo = int(p[H_FREQ])
    for i in range(n_freq):
        wt = 2.0 * np.pi * p[fo + i] * t
        z[j + Z_WAVES + W_SIZE * i + W_SIN] = np.sin(wt)
        z[j + Z_WAVES + W_SIZE * i + W_COS] = np.cos(wt)
    return t


@njit(cache=True)
def _state_machine_output(k, x, u, p, y):
    n_reg = int(p[H_NREG])
    n_out = int(p[H_NOUT])
    n_modes = int(p[H_NMODES])
    nz = int(p[H_NZ])
    z_off = S_REG + n_reg + n_modes
    z = x[z_off:z_off + nz]
    t = _fill_z(k, x, u, p, z)
    mode = int(x[S_MODE])
    for i in range(n_out):
        y[i] = 0.0
    idx = int(p[H_OUTIDX])
    base = int(p[H_OUT])
    for e in range(int(p[idx + mode]), int(p[idx + mode + 1])):
        q = base + E_SIZE * e
        y[int(p[q + E_ROW])] += p[q + E_COEF] * z[int(p[q + E_COL])]
    y[n_out + I_MODE] = x[S_MODE]
    y[n_out + I_T_MODE] = t
    y[n_out + I_T_TRANSITION] = x[S_TLAST]
    y[n_out + I_TRANSITION] = x[S_LAST]
    y[n_out + I_COUNT] = x[S_COUNT]
    for m in range(n_modes):
        y[n_out + I_ENTRY + m] = x[S_REG + n_reg + m]


@njit(cache=True)
def _atom_holds(p, z, a):
    kind = p[a + A_KIND]
    op = int(p[a + A_OP])
    base = int(p[H_AENT])
    lo = int(p[a + A_LO])
    hi = int(p[a + A_HI])
    if kind == 0.0:
        s = 0.0
        scale = 0.0
        for e in range(lo, hi):
            q = base + E_SIZE * e
            v = p[q + E_COEF] * z[int(p[q + E_COL])]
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
            if p[q + E_ROW] != row:
                ss += acc * acc
                acc = 0.0
                row = p[q + E_ROW]
            acc += p[q + E_COEF] * z[int(p[q + E_COL])]
        ss += acc * acc
        s = np.sqrt(ss)
        c = p[a + A_THRESHOLD]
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
    n_reg = int(p[H_NREG])
    n_modes = int(p[H_NMODES])
    nz = int(p[H_NZ])
    z_off = S_REG + n_reg + n_modes
    z = x[z_off:z_off + nz]
    scratch = x[z_off + nz:z_off + nz + n_reg]
    _fill_z(k, x, u, p, z)
    mode = int(x[S_MODE])
    term = int(p[H_TERM])
    if p[term + mode] != 0.0:
        return 1
    tr = int(p[H_TRANS])
    atom_base = int(p[H_ATOM])
    latch_base = int(p[H_LATCH])
    for i in range(int(p[H_NTRANS])):
        q = tr + T_SIZE * i
        if int(p[q + T_SRC]) != mode:
            continue
        ok = True
        for a in range(int(p[q + T_ATOM_LO]), int(p[q + T_ATOM_HI])):
            if not _atom_holds(p, z, atom_base + A_SIZE * a):
                ok = False
                break
        if not ok:
            continue
        lo = int(p[q + T_LATCH_LO])
        hi = int(p[q + T_LATCH_HI])
        for e in range(lo, hi):
            scratch[int(p[latch_base + E_SIZE * e + E_ROW])] = 0.0
        for e in range(lo, hi):
            L = latch_base + E_SIZE * e
            scratch[int(p[L + E_ROW])] += p[L + E_COEF] * z[int(p[L + E_COL])]
        for e in range(lo, hi):
            r = int(p[latch_base + E_SIZE * e + E_ROW])
            x[S_REG + r] = scratch[r]
        dst = int(p[q + T_DST])
        rate = p[H_RATE]
        x[S_MODE] = dst
        x[S_KENTRY] = k + rate
        x[S_LAST] = p[q + T_INDEX]
        x[S_TLAST] = (k + rate) * p[H_DT]
        x[S_COUNT] += 1.0
        x[S_REG + n_reg + dst] = (k + rate) * p[H_DT]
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
