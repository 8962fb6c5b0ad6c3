"""The one compiled loop: generated per set of block kinds, cached on disk.

The loop walks a schedule table (one row per block, in output order) and
dispatches on the block's variant (its kind, with the sizes of its small
slices written into the source as literals so numba unrolls the kernels'
loops; ``compiler.Variant``) to that kind's kernels, so what numba compiles
grows with the number of kinds (at most ``compiler.MAX_VARIANTS`` branches
each), never with the number of blocks: every diagram made of the same kinds
and slice sizes shares one compiled loop, in this process and, through numba's
disk cache, in the next.

One tick: for each block due at tick k, in order, its output and, when every
input it reads is already computed this tick, its update; then the log; then
the remaining ("late") updates. Updates write only their own block's state, so
this is the two-phase tick exactly: every update reads the state from before
the tick. Kernels get borrowed views (``palpate.diagrams.views``), never
reference-counted slices; small kernels are inlined into the loop, large ones
(``compiler.INLINE_MAX``) are called as their own compiled functions. Either
way the loop binds the kernel's compiled copy (:func:`palpate.diagrams.cache.compiled_copy`),
never the user's dispatcher.

The generated source is written to ``<cache>/loops/palpate_loop_<hash>.py``,
where the hash covers the source, which names every kernel by its identity
(:func:`palpate.diagrams.cache.kernel_fingerprint`: code, closure cells,
global values read, source file and callees), and the numba version; so a
changed kernel, or a changed value it reads, gets a new file and never a stale
cache entry, in this process (``_loaded`` is keyed by the same hash) and in the
next. ``<cache>`` is ``$PALPATE_CACHE_DIR``, else ``~/.cache/palpate``
(:mod:`palpate.diagrams.cache`).
"""

from __future__ import annotations

import hashlib
import importlib.util
import linecache
import sys
from pathlib import Path

import numba
import numpy as np

from palpate.blocks import symbol_names

from . import compiler
from .cache import (
    CacheWarning, cache_dir, compiled_copy, drop_entries, is_cache_error, kernel_fingerprint, safe_name, write_source,
    GuardedCache,
)
from .compiler import (
    DISPATCH, GHI, GLO, KIND, MODE, OFFSET, PHI, PLO, RATE, UHI, ULO, UPDATE_INLINE, XHI, XLO, YHI, YLO, Kind,
    Variant,
)

__all__ = ["load_loop", "generate_source", "generate_specialized_source", "CacheWarning", "cache_dir",
           "drop_cache_entry", "is_cache_error", "stack_fits"]

CODEGEN_VERSION = "8"

_loaded: dict[str, object] = {}

SIZED_LOOPS_PER_KINDS = 2
"""New (not yet on disk) table loops with literal sizes one process generates per set of kinds.

Diagrams of the same kinds whose small sizes differ each need their own such loop;
beyond this many new ones, a process gives further diagrams of those kinds the loop
with every size as data (dispatched on the kind, so it runs any of their layouts),
which computes the same values. A sweep over port widths thus compiles at most this
many loops plus one, not one per width; loops already on disk always load.
"""
_new_sized_loops: dict[str, int] = {}


def drop_cache_entry(loop, exc: BaseException) -> None:
    """Delete the on-disk compiled code of ``loop`` (a broken entry) and forget it here, with a warning."""
    module_name = loop.py_func.__module__
    cache = getattr(loop, "_cache", None)
    folder = Path(getattr(cache, "_cache_path", "") or cache_dir() / "loops" / "__pycache__")
    drop_entries(folder, module_name, exc)
    _loaded.pop(module_name.removeprefix("palpate_loop_"), None)
    sys.modules.pop(module_name, None)


def _header(kinds: list[Kind], check: bool = False, segmented: bool = False) -> list[str]:
    """Comment lines naming the kinds and their identities: generated names and hex digests only."""
    lines = [
        *[f"# kernel {k.index} ({safe_name(k.name)}): {_identity(k, 'output')} | {_identity(k, 'update')}"
          for k in kinds],
        f"# numba {numba.__version__}, codegen {CODEGEN_VERSION}, inline max {compiler.INLINE_MAX}, "
        f"symbols {symbol_names.SCHEME}",
    ]
    called = [f"{role}_{k.index}" for k in kinds for role in ("output", "update")
              if _called(getattr(k, role), check, segmented)]
    if segmented and not check:
        lines.append("# every kernel called, not inlined by numba (LLVM inlines the small ones)")
    elif called:
        lines.append(f"# called, not inlined: {', '.join(called)}")
    if not _cachable(kinds):
        lines.append("# no disk cache: a kernel comes from a module that is not registered in sys.modules")
    return lines


def _cachable(kinds: list[Kind]) -> bool:
    return all(getattr(k, "cachable", True) for k in kinds)


def _decorator(kinds: list[Kind], check: bool = False) -> str:
    return f"@njit(cache={_cachable(kinds)}, nogil=True{', boundscheck=True' if check else ''})"


def _identity(kind: Kind, role: str) -> str:
    key = getattr(kind, f"{role}_key", "-")
    fn = getattr(kind, role)
    if fn is not None and key == "-":
        key = kernel_fingerprint(fn)
    return key


def _size(literal: int | None, lo: str, hi_column: int) -> str:
    return f"{lo} + {literal}" if literal is not None else f"sched[i, {hi_column}]"


def _views(variant: Variant, indent: str, with_y: bool) -> list[str]:
    """The borrowed views of row ``i``, their sizes literal where the variant has them."""
    v = variant
    lines = [
        f"{indent}ulo = sched[i, {ULO}]",
        f"{indent}glo = sched[i, {GLO}]",
        f"{indent}if sched[i, {GHI}] > glo:",
        f"{indent}    for j in range({v.nu if v.nu is not None else f'sched[i, {UHI}] - ulo'}):",
        f"{indent}        U[ulo + j] = S[G[glo + j]]",
        f"{indent}    u = view(U, ulo, {_size(v.nu, 'ulo', UHI)})",
        f"{indent}else:",
        f"{indent}    u = view(S, ulo, {_size(v.nu, 'ulo', UHI)})",
        f"{indent}xlo = sched[i, {XLO}]",
        f"{indent}x = view(X, xlo, {_size(v.nx, 'xlo', XHI)})",
        f"{indent}plo = sched[i, {PLO}]",
        f"{indent}p = view(P, plo, {_size(v.npar, 'plo', PHI)})",
    ]
    if with_y:
        lines += [f"{indent}ylo = sched[i, {YLO}]", f"{indent}y = view(S, ylo, {_size(v.ny, 'ylo', YHI)})"]
    return lines


def _gate(indent: str) -> list[str]:
    return [
        f"{indent}rate = sched[i, {RATE}]",
        f"{indent}if rate != 1:",
        f"{indent}    d = k - sched[i, {OFFSET}]",
        f"{indent}    if d < 0 or d % rate != 0:",
        f"{indent}        continue",
    ]


def _update_call(kind: Kind, indent: str) -> list[str]:
    if kind.can_stop:
        return [f"{indent}if update_{kind.index}(k, x, u, p) != 0:", f"{indent}    stop = i"]
    return [f"{indent}update_{kind.index}(k, x, u, p)"]


def generic_variants(kinds: list[Kind]) -> list[Variant]:
    """One variant per kind with every size as data (the loop of :func:`generate_source` without a layout)."""
    return [Variant(k.index, None, None, None, None) for k in kinds]


def generate_source(kinds: list[Kind], check: bool = False, variants: list[Variant] | None = None) -> str:
    """The table loop for these kinds and variants (the schedule's ``DISPATCH`` values index ``variants``).

    ``check``: bounds-checked, with the running block's row in ``status[3]``.
    Without ``variants``, one branch per kind with every size read from the table,
    dispatched on the ``KIND`` column: it runs any layout of these kinds.
    """
    column = DISPATCH
    if variants is None:
        variants, column = generic_variants(kinds), KIND
    current = [" " * 16 + "status[3] = i"] if check else []
    sizes = "; ".join(f"{j}: kind {v.kind} x{v.nx} u{v.nu} p{v.npar} y{v.ny}" for j, v in enumerate(variants))
    lines = [
        f"# Generated by palpate (palpate.diagrams.codegen); {len(kinds)} kinds{'; checked' if check else ''}",
        *_header(kinds, check),
        f"# variants (literal sizes, None: from the table): {sizes}",
        "from numba import njit",
        "",
        "",
        _decorator(kinds, check),
        "def run_ticks(k0, n_ticks, sched, late, X, P, S, U, G, log_idx, LOG, log_every, status):",
        "    n_blocks = sched.shape[0]",
        "    n_late = late.shape[0]",
        "    n_log = log_idx.shape[0]",
        "    max_rows = LOG.shape[0]",
        "    row = status[1]",
        "    next_log = (k0 + log_every - 1) // log_every * log_every",
        "    for k in range(k0, k0 + n_ticks):",
        "        stop = -1",
        "        for i in range(n_blocks):",
        *_gate(" " * 12),
        f"            dispatch = sched[i, {column}]",
        f"            inline = sched[i, {MODE}] == {UPDATE_INLINE}",
    ]
    branches = [(j, v) for j, v in enumerate(variants)
                if kinds[v.kind].output is not None or kinds[v.kind].update is not None]
    for n, (j, v) in enumerate(branches):
        kind = kinds[v.kind]
        lines.append(f"            {'if' if n == 0 else 'elif'} dispatch == {j}:")
        lines += _views(v, " " * 16, kind.output is not None)
        lines += current
        if kind.output is not None:
            lines.append(f"                output_{kind.index}(k, x, u, p, y)")
        if kind.update is not None:
            lines.append("                if inline:")
            lines += _update_call(kind, " " * 20)
    lines += [
        "        if k == next_log:",
        "            next_log += log_every",
        "            if n_log > 0 and row < max_rows:",
        "                for j in range(n_log):",
        "                    LOG[row, j] = S[log_idx[j]]",
        "                row += 1",
        "                status[1] = row",
        "        for m in range(n_late):",
        "            i = late[m]",
        *_gate(" " * 12),
        f"            dispatch = sched[i, {column}]",
    ]
    branches = [(j, v) for j, v in enumerate(variants) if kinds[v.kind].update is not None]
    for n, (j, v) in enumerate(branches):
        kind = kinds[v.kind]
        lines.append(f"            {'if' if n == 0 else 'elif'} dispatch == {j}:")
        lines += _views(v, " " * 16, False)
        lines += current
        lines += _update_call(kind, " " * 16)
    if not branches:
        lines.append("            pass")
    lines += [
        "        status[0] = k + 1",
        "        status[1] = row",
        "        if stop >= 0:",
        "            status[2] = stop",
        "            return",
        "",
    ]
    return "\n".join(lines)


STACK_MAX = 32768
"""The specialized loop keeps working copies on its stack when state, signals and scratch total at most this many values."""
STACK_PARAM_MAX = 256
"""A block's parameters of at most this many values are copied to the stack; larger ones (recorded data) stay on the heap."""
SEGMENT_BLOCKS = 48
"""A specialized loop of more blocks runs them in segments of at most this many, each its own compiled function.

numba compiles a function of n kernel calls in time growing faster than n (LLVM's SROA
pass on numba's allocas: 0.35 s at 48 blocks, 6.7 s at 200 in one function), while n/48
segments of 48 cost about n/48 times one. Measured on 2 shared cores (load 6), chains of
low-pass blocks at 200 blocks: 16, 48 and 100 blocks a segment compiled in 23, 19 and
18 s and ran alike; at 1,000 blocks 48 and 100 compiled in 79 and 90 s
(``benchmarks/large_specialized.py``).
"""


def stack_fits(layout) -> bool:
    """Whether the specialized loop of ``layout`` works on stack copies (:data:`STACK_MAX`)."""
    return layout.x0.size + layout.n_signals + layout.n_gather_scratch <= STACK_MAX


COPY_UNROLL_MAX = 8
"""A stack copy of at most this many values is written as that many assignments, not as a loop."""


def _copy(target: str, at_target: int, source: str, at_source: int, n: int, index: str) -> list[str]:
    """Lines copying ``source[at_source:at_source + n]`` to ``target[at_target:...]``, unrolled when short."""
    if n <= COPY_UNROLL_MAX:
        return [f"{target}[{at_target + j}] = {source}[{at_source + j}]" for j in range(n)]
    return [f"for {index} in range({n}):", f"    {target}[{at_target} + {index}] = {source}[{at_source} + {index}]"]


class _Specialized:
    """The pieces of one layout's specialized source: where each block's slices are, and its code.

    On the stack (``stack``), in one function: the signals ``s_``, the gather scratch ``g_``
    and each block's state ``x{i}_`` and small parameters ``p{i}_``, arrays of their own, so
    LLVM keeps them in registers (one array for all costs W1 12 %). In segments: one working
    array ``w_`` (signals, scratch, state, small parameters, in that order), so LLVM sees that
    any two blocks' slices are disjoint offsets of one array inside a segment function that gets
    it as an argument (as separate arrays it reloaded every value: 1.5 us a tick at 200 blocks
    instead of 0.97). Off the stack: the heap arrays ``S``, ``U``, ``X``, ``P``.
    """

    def __init__(self, layout, check: bool, segmented: bool):
        self.layout, self.check = layout, check
        self.rows = [[int(v) for v in r] for r in layout.sched]
        self.stack = not check and stack_fits(layout)
        self.one_array = self.stack and segmented
        self.n_signals, self.n_scratch = int(layout.n_signals), int(layout.n_gather_scratch)
        self.n_state = int(layout.x0.size)
        self.p_at: dict[int, int] = {}
        at = 0
        if self.stack:
            for i, r in enumerate(self.rows):
                if 0 < r[PHI] - r[PLO] <= STACK_PARAM_MAX:
                    self.p_at[i], at = at, at + r[PHI] - r[PLO]
        self.n_params = at
        self.at_s = self.at_u = self.at_x = self.at_p = 0
        if self.one_array:
            self.S = self.U = self.X = self.P = "w_"
            self.at_u = self.n_signals
            self.at_x = self.n_signals + self.n_scratch
            self.at_p = self.at_x + self.n_state
            self.arrays = "w_, P"
        elif self.stack:
            self.S, self.U, self.X, self.P = "s_", "g_", "X", "P"
            self.arrays = "s_, g_, X, P"
        else:
            self.S, self.U, self.X, self.P = "S", "U", "X", "P"
            self.arrays = "S, U, X, P"

    def own_x(self, i: int) -> bool:
        r = self.rows[i]
        return self.stack and not self.one_array and r[XHI] > r[XLO]

    def own_p(self, i: int) -> bool:
        return self.stack and not self.one_array and i in self.p_at

    def views(self, i: int) -> tuple[str, str, str, str]:
        r = self.rows[i]
        x = f"x{i}_" if self.own_x(i) else f"view({self.X}, {self.at_x + r[XLO]}, {self.at_x + r[XHI]})"
        if r[GHI] > r[GLO]:
            u = f"view({self.U}, {self.at_u + r[ULO]}, {self.at_u + r[UHI]})"
        else:
            u = f"view({self.S}, {self.at_s + r[ULO]}, {self.at_s + r[UHI]})"
        if self.own_p(i):
            p = f"p{i}_"
        elif i in self.p_at:
            p = f"view({self.P}, {self.at_p + self.p_at[i]}, {self.at_p + self.p_at[i] + r[PHI] - r[PLO]})"
        else:
            p = f"view(P, {r[PLO]}, {r[PHI]})"
        return x, u, p, f"view({self.S}, {self.at_s + r[YLO]}, {self.at_s + r[YHI]})"

    def copies_in(self) -> list[str]:
        """The loop's first lines: its working copies made and filled from the heap arrays."""
        if not self.stack:
            return []
        if self.one_array:
            lines = [f"w_ = stack_array({self.at_p + self.n_params})",
                     *_copy("w_", 0, "S", 0, self.n_signals, "js"),
                     *_copy("w_", self.at_x, "X", 0, self.n_state, "jx")]
            runs: list[list[int]] = []  # [P start, P stop, w_ start]: contiguous small parameters, one copy
            for i, at in self.p_at.items():
                r = self.rows[i]
                if runs and runs[-1][1] == r[PLO] and runs[-1][2] + runs[-1][1] - runs[-1][0] == at:
                    runs[-1][1] = r[PHI]
                else:
                    runs.append([r[PLO], r[PHI], at])
            for n, (lo, hi, at) in enumerate(runs):
                lines += _copy("w_", self.at_p + at, "P", lo, hi - lo, f"jp{n}")
            return lines
        lines = [f"s_ = stack_array({self.n_signals})", *_copy("s_", 0, "S", 0, self.n_signals, "js"),
                 f"g_ = stack_array({self.n_scratch})"]
        for i, r in enumerate(self.rows):
            nx, npar = r[XHI] - r[XLO], r[PHI] - r[PLO]
            if self.own_x(i):
                lines += [f"x{i}_ = stack_array({nx})", *_copy(f"x{i}_", 0, "X", r[XLO], nx, f"jx{i}")]
            if self.own_p(i):
                lines += [f"p{i}_ = stack_array({npar})", *_copy(f"p{i}_", 0, "P", r[PLO], npar, f"jp{i}")]
        return lines

    def copies_back(self, tag: str) -> list[str]:
        """Lines writing the working copies of the signals and the state back to ``S`` and ``X``."""
        if not self.stack:
            return []
        if self.one_array:
            return [*_copy("S", 0, "w_", 0, self.n_signals, f"j{tag}s"),
                    *_copy("X", 0, "w_", self.at_x, self.n_state, f"j{tag}x")]
        lines = _copy("S", 0, "s_", 0, self.n_signals, f"j{tag}s")
        for i, r in enumerate(self.rows):
            if self.own_x(i):
                lines += _copy("X", r[XLO], f"x{i}_", 0, r[XHI] - r[XLO], f"j{tag}x{i}")
        return lines

    def body(self, items: list[tuple[int, bool, bool, int]], indent: str, stop: str) -> list[str]:
        """The code of ``items`` (block, its output?, its update?, the stop code it sets), in order.

        Consecutive blocks of one rate and offset share one gate; a block that asks to stop
        sets ``stop`` to its code.
        """
        kinds, lines, gate = self.layout.kinds, [], None
        for i, with_output, with_update, code in items:
            r = self.rows[i]
            kind = kinds[r[KIND]]
            due = None if r[RATE] == 1 else (r[RATE], r[OFFSET])
            if due != gate:
                if lines and lines[-1].endswith(":"):
                    lines.append(indent + "    pass")
                gate = due
                if due is not None:
                    lines.append(f"{indent}if k >= {due[1]} and (k - {due[1]}) % {due[0]} == 0:")
            at = indent + ("    " if gate is not None else "")
            x, u, p, y = self.views(i)
            for j in range(r[GLO], r[GHI]):
                lines.append(f"{at}{self.U}[{self.at_u + r[ULO] + j - r[GLO]}] = "
                             f"{self.S}[{self.at_s + int(self.layout.gather_index[j])}]")
            if self.check:
                lines.append(f"{at}status[3] = {i}")
            if with_output and kind.output is not None:
                lines.append(f"{at}output_{kind.index}(k, {x}, {u}, {p}, {y})")
            if with_update and kind.update is not None:
                if kind.can_stop:
                    lines += [f"{at}if update_{kind.index}(k, {x}, {u}, {p}) != 0:", f"{at}    {stop} = {code}"]
                else:
                    lines.append(f"{at}update_{kind.index}(k, {x}, {u}, {p})")
        if not lines or lines[-1].endswith(":"):
            lines.append(indent + ("    " if gate is not None else "") + "pass")
        return lines


def generate_specialized_source(layout, check: bool = False) -> str:
    """A loop for one layout: every block's kernel call in order, offsets and sizes as constants.

    With the sizes known, numba/LLVM unrolls the kernels' loops and sees that
    the blocks' slices do not overlap, which roughly halves the cost of a small
    diagram; but what is compiled now grows with the number of blocks, and
    every layout compiles on its own (once: it is cached on disk like the table loop).

    A diagram of more than :data:`SEGMENT_BLOCKS` blocks runs in segments: compiled
    functions of at most that many blocks over the shared arrays, called in order (the
    output phase's, then after the log the late updates'). A segment returns the code of
    the last block in it that asked to stop (its position in the tick: ``i`` in the output
    phase, ``n_blocks + m`` for the late update ``late[m]``), so the loop's ``max`` of the
    codes names the last one, as one function would. A segment calls its kernels (unless
    ``check``), each its own compiled copy, which LLVM inlines where small: numba's inlining
    cost 54 s of a 238 s compile of 200 blocks in one function. Up to that size small
    kernels are inlined by numba, as in the table loop (called, PID's and MovingAverage's
    updates stayed calls, and W1 ran 40 ns a tick instead of 24). The source keeps
    numba's SSA pass shallow: every variable the loop body assigns more than once
    (``row``, ``next_log``, ``stop``) is assigned outside any long chain of branches.

    Unless ``check``, and when they fit (:data:`STACK_MAX`), the state, the small
    parameters (up to :data:`STACK_PARAM_MAX` values a block), the signals and the
    gather scratch are worked on in copies on the loop's stack (:class:`_Specialized`,
    :func:`palpate.diagrams.views.stack_array`), copied in at entry and back at
    the end or an early stop. If a kernel raises, nothing is copied back and
    the status is not written: the heap arrays still hold the state of the
    call's first tick, and the simulator replays the call in the table loop,
    which raises the kernel's exception at the same tick and leaves the state
    as the table loop leaves it.
    """
    sched, kinds = layout.sched, layout.kinds
    segmented = _segmented(layout)
    sp = _Specialized(layout, check, segmented)
    n_blocks = sched.shape[0]
    first = [(i, True, int(sched[i, MODE]) == UPDATE_INLINE, i) for i in range(n_blocks)]
    late = [(int(i), False, True, n_blocks + m) for m, i in enumerate(layout.late)]
    head = [
        "# Generated by palpate (palpate.diagrams.codegen), specialized to one layout of "
        f"{n_blocks} blocks; {len(kinds)} kinds{'; checked' if check else ''}"
        f"{'; working copies on the stack' if sp.stack else ''}"
        f"{f'; in segments of at most {SEGMENT_BLOCKS} blocks' if segmented else ''}",
        *_header(kinds, check, segmented),
        "from numba import njit",
        "",
        "",
    ]
    t = " " * 8
    if segmented:
        calls_first, calls_late = [], []
        for phase, items, calls in (("outputs", first, calls_first), ("late", late, calls_late)):
            for s in range(0, len(items), SEGMENT_BLOCKS):
                name = f"{phase}_{s // SEGMENT_BLOCKS}"
                head += [_decorator(kinds, check), f"def {name}(k, {sp.arrays}, status):", "    stop = -1",
                         *sp.body(items[s:s + SEGMENT_BLOCKS], "    ", "stop"), "    return stop", "", ""]
                calls.append(f"{t}stop = max(stop, {name}(k, {sp.arrays}, status))")
    else:
        calls_first, calls_late = sp.body(first, t, "stop"), sp.body(late, t, "stop") if late else []
    head += [_decorator(kinds, check),
             "def run_ticks(k0, n_ticks, sched, late, X, P, S, U, G, log_idx, LOG, log_every, status):",
             "    n_log = log_idx.shape[0]",
             "    max_rows = LOG.shape[0]"]
    head += ["    " + line for line in sp.copies_in()]
    head += ["    row = status[1]",
             "    next_log = (k0 + log_every - 1) // log_every * log_every",
             "    for k in range(k0, k0 + n_ticks):",
             f"{t}stop = -1"]
    body = [
        *calls_first,
        f"{t}if k == next_log:",
        f"{t}    next_log += log_every",
        f"{t}    if n_log > 0 and row < max_rows:",
        f"{t}        for jl in range(n_log):",
        f"{t}            LOG[row, jl] = {sp.S}[log_idx[jl]]",
        f"{t}        row += 1",
    ]
    if not sp.stack:
        body.append(f"{t}        status[1] = row")
    body += calls_late
    stopped = [f"{t}if stop >= 0:"]
    if late:
        stopped += [f"{t}    if stop >= {n_blocks}:", f"{t}        stop = late[stop - {n_blocks}]"]
    if sp.stack:
        tail = [
            *stopped,
            *[t + "    " + line for line in sp.copies_back("stop")],
            f"{t}    status[0] = k + 1",
            f"{t}    status[1] = row",
            f"{t}    status[2] = stop",
            f"{t}    return",
            *["    " + line for line in sp.copies_back("end")],
            "    status[0] = k0 + n_ticks",
            "    status[1] = row",
            "",
        ]
    else:
        tail = [f"{t}status[0] = k + 1", *stopped, f"{t}    status[2] = stop", f"{t}    return", ""]
    return "\n".join(head + body + tail)


def _segmented(layout) -> bool:
    """Whether the specialized loop of ``layout`` runs in segments (:data:`SEGMENT_BLOCKS`)."""
    return layout.sched.shape[0] > SEGMENT_BLOCKS


def _called(fn, check: bool = False, segmented: bool = False) -> bool:
    """Whether the loop calls ``fn`` (a large compiled kernel) instead of inlining it (``compiler.INLINE_MAX``).

    The bounds-checked loop (``check``) inlines every kernel, so its bounds checks cover them;
    a segmented loop (``segmented``) calls every other one (:func:`generate_specialized_source`).
    """
    if check or fn is None or numba.config.DISABLE_JIT or not isinstance(fn, numba.core.dispatcher.Dispatcher):
        return False
    if segmented:
        return True
    n = compiler.instruction_count(fn)
    return n is not None and n > compiler.INLINE_MAX


def _bound(kind: Kind, role: str, check: bool = False, segmented: bool = False):
    """What the loop's ``output_i``/``update_i`` name is bound to: the kernel's compiled copy, called or inlined.

    A copy (:func:`palpate.diagrams.cache.compiled_copy`), never the user's own
    dispatcher, so what runs is what the kind's identity describes.
    """
    fn = getattr(kind, role)
    return compiled_copy(fn, "call" if _called(fn, check, segmented) else "inline", kind.identities)


def _python_view(array, start, stop):
    return array[start:stop]


def _python_stack_array(size):
    return np.empty(size)


def load_loop(kinds: list[Kind], layout=None, check: bool = False, variants: list[Variant] | None = None):
    """The compiled ``run_ticks`` for this set of kinds (generated, or reused from memory or disk).

    ``variants``: the table loop's branches (``Layout.variants``; default one per kind, sizes as data).
    With ``layout``, the loop specialized to that layout (:func:`generate_specialized_source`);
    ``check``: the bounds-checked loop that records the running block (``compile(check=True)``).
    """
    if layout is None:
        source = generate_source(kinds, check, variants)
    else:
        source = generate_specialized_source(layout, check)
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    if digest in _loaded:
        return _loaded[digest]
    module_name = f"palpate_loop_{digest}"
    path = cache_dir() / "loops" / f"{module_name}.py"
    if layout is None and variants is not None and not path.exists():
        family = hashlib.sha256(generate_source(kinds, check).encode()).hexdigest()[:20]
        if _new_sized_loops.get(family, 0) >= SIZED_LOOPS_PER_KINDS:
            return load_loop(kinds, None, check, None)
        _new_sized_loops[family] = _new_sized_loops.get(family, 0) + 1
    on_disk = write_source(path, source)
    if on_disk:
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
    else:
        module = type(sys)(module_name)
    if numba.config.DISABLE_JIT:
        module.__dict__["view"] = _python_view
        module.__dict__["stack_array"] = _python_stack_array
    else:
        from .views import stack_array, view

        module.__dict__["view"] = view
        module.__dict__["stack_array"] = stack_array
    segmented = layout is not None and _segmented(layout)
    for kind in kinds:
        module.__dict__[f"output_{kind.index}"] = _bound(kind, "output", check, segmented)
        module.__dict__[f"update_{kind.index}"] = _bound(kind, "update", check, segmented)
    sys.modules[module_name] = module
    if on_disk:
        spec.loader.exec_module(module)
    else:
        text = source.replace("@njit(cache=True,", "@njit(cache=False,")
        filename = f"<palpate loop {digest}>"
        linecache.cache[filename] = (len(text), None, text.splitlines(True), filename)
        exec(compile(text, filename, "exec"), module.__dict__)
    loop = module.run_ticks
    for name, fn in list(module.__dict__.items()):  # the loop and its segments
        if (name == "run_ticks" or name.startswith(("outputs_", "late_"))) \
                and type(getattr(fn, "_cache", None)).__name__ == "FunctionCache":
            fn._cache = GuardedCache(fn.py_func)
    _loaded[digest] = loop
    return loop


def kernel_error(layout, exc: BaseException):
    """The :class:`DiagramError` naming the block, its class and the kernel behind numba error ``exc``, or None.

    Called when compiling the loop failed: each kind's kernels are compiled on their
    own with the loop's argument types until one fails the same way.
    """
    from numba.core import types
    from numba.core.errors import NumbaError

    from .errors import DiagramError

    if not isinstance(exc, NumbaError) or numba.config.DISABLE_JIT:
        return None
    array = types.Array(types.float64, 1, "C")
    for kind in layout.kinds:
        for role in ("output", "update"):
            fn = getattr(kind, role)
            if fn is None:
                continue
            args = (types.int64, array, array, array, array) if role == "output" else (types.int64, array, array, array)
            try:
                compiled_copy(fn, "call", kind.identities).compile(args)
            except NumbaError as found:
                fb = next(fb for fb in layout.blocks if fb.kind == kind.index)
                others = [b.name for b in layout.blocks if b.kind == kind.index and b is not fb]
                also = f" (also used by {', '.join(repr(n) for n in others[:5])})" if others else ""
                qualname = getattr(getattr(fn, "py_func", fn), "__qualname__", "?")
                text = str(found).strip()
                return DiagramError(f"block {fb.name!r} ({type(fb.block).__name__}){also}: its {role} kernel "
                                    f"{qualname} does not compile with numba:\n{text}")
    return None
