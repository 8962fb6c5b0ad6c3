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


def _header(kinds: list[Kind], check: bool = False) -> list[str]:
    """Comment lines naming the kinds and their identities: generated names and hex digests only."""
    lines = [
        *[f"# kernel {k.index} ({safe_name(k.name)}): {_identity(k, 'output')} | {_identity(k, 'update')}"
          for k in kinds],
        f"# numba {numba.__version__}, codegen {CODEGEN_VERSION}, inline max {compiler.INLINE_MAX}",
    ]
    called = [f"{role}_{k.index}" for k in kinds for role in ("output", "update")
              if _called(getattr(k, role), check)]
    if called:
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


def stack_fits(layout) -> bool:
    """Whether the specialized loop of ``layout`` works on stack copies (:data:`STACK_MAX`)."""
    return layout.x0.size + layout.n_signals + layout.n_gather_scratch <= STACK_MAX


def generate_specialized_source(layout, check: bool = False) -> str:
    """A loop for one layout: every block's kernel call in order, offsets and sizes as constants.

    With the sizes known, numba/LLVM unrolls the kernels' loops and sees that
    the blocks' slices do not overlap, which roughly halves the cost of a small
    diagram; but what is compiled now grows with the number of blocks, and
    every layout compiles on its own (once: it is cached on disk like the table loop).

    Unless ``check``, and when they fit (:data:`STACK_MAX`), each block's state,
    its parameters (up to :data:`STACK_PARAM_MAX` values), the signals and the
    gather scratch are worked on in copies on the loop's stack
    (:func:`palpate.diagrams.views.stack_array`), copied in at entry and back at
    the end or an early stop. If a kernel raises, nothing is copied back and
    the status is not written: the heap arrays still hold the state of the
    call's first tick, and the simulator replays the call in the table loop,
    which raises the kernel's exception at the same tick and leaves the state
    as the table loop leaves it.
    """
    sched, kinds = layout.sched, layout.kinds
    stack = not check and stack_fits(layout)
    n_signals, n_scratch = int(layout.n_signals), int(layout.n_gather_scratch)
    head = [
        "# Generated by palpate (palpate.diagrams.codegen), specialized to one layout of "
        f"{sched.shape[0]} blocks; {len(kinds)} kinds{'; checked' if check else ''}"
        f"{'; working copies on the stack' if stack else ''}",
        *_header(kinds, check),
        "from numba import njit",
        "",
        "",
        _decorator(kinds, check),
        "def run_ticks(k0, n_ticks, sched, late, X, P, S, U, G, log_idx, LOG, log_every, status):",
        "    n_log = log_idx.shape[0]",
        "    max_rows = LOG.shape[0]",
        "    row = status[1]",
        "    next_log = (k0 + log_every - 1) // log_every * log_every",
    ]
    rows = [[int(v) for v in r] for r in sched]
    names = {"S": "S", "U": "U"}
    local_x: dict[int, str] = {}
    local_p: dict[int, str] = {}
    copy_back: list[str] = []
    if stack:
        names = {"S": "s_", "U": "g_"}
        head += [f"    s_ = stack_array({n_signals})", f"    for j in range({n_signals}):", "        s_[j] = S[j]",
                 f"    g_ = stack_array({n_scratch})"]
        copy_back += [f"for j in range({n_signals}):", "    S[j] = s_[j]"]
        for i, r in enumerate(rows):
            nx, npar = r[XHI] - r[XLO], r[PHI] - r[PLO]
            if nx > 0:
                local_x[i] = f"x{i}_"
                head += [f"    x{i}_ = stack_array({nx})", f"    for j in range({nx}):",
                         f"        x{i}_[j] = X[{r[XLO]} + j]"]
                copy_back += [f"for j in range({nx}):", f"    X[{r[XLO]} + j] = x{i}_[j]"]
            if 0 < npar <= STACK_PARAM_MAX:
                local_p[i] = f"p{i}_"
                head += [f"    p{i}_ = stack_array({npar})", f"    for j in range({npar}):",
                         f"        p{i}_[j] = P[{r[PLO]} + j]"]
    base = " " * 4
    head += [f"{base}for k in range(k0, k0 + n_ticks):", f"{base}    stop = -1"]
    S_, U_ = names["S"], names["U"]

    def block(i: int, with_output: bool, with_update: bool) -> list[str]:
        r = rows[i]
        kind = kinds[r[KIND]]
        lines = []
        indent = base + " " * 4
        if r[RATE] != 1:
            lines.append(f"{indent}if k >= {r[OFFSET]} and (k - {r[OFFSET]}) % {r[RATE]} == 0:")
            indent += " " * 4
        if r[GHI] > r[GLO]:
            for j in range(r[GLO], r[GHI]):
                lines.append(f"{indent}{U_}[{r[ULO] + j - r[GLO]}] = {S_}[{int(layout.gather_index[j])}]")
            u = f"view({U_}, {r[ULO]}, {r[UHI]})"
        else:
            u = f"view({S_}, {r[ULO]}, {r[UHI]})"
        if check:
            lines.append(f"{indent}status[3] = {i}")
        lines.append(f"{indent}x = {local_x[i] if i in local_x else f'view(X, {r[XLO]}, {r[XHI]})'}")
        lines.append(f"{indent}u = {u}")
        lines.append(f"{indent}p = {local_p[i] if i in local_p else f'view(P, {r[PLO]}, {r[PHI]})'}")
        if with_output and kind.output is not None:
            lines.append(f"{indent}output_{kind.index}(k, x, u, p, view({S_}, {r[YLO]}, {r[YHI]}))")
        if with_update and kind.update is not None:
            if kind.can_stop:
                lines += [f"{indent}if update_{kind.index}(k, x, u, p) != 0:", f"{indent}    stop = {i}"]
            else:
                lines.append(f"{indent}update_{kind.index}(k, x, u, p)")
        return lines

    body = []
    for i in range(sched.shape[0]):
        body += block(i, True, int(sched[i, MODE]) == UPDATE_INLINE)
    t = base + " " * 4
    body += [
        f"{t}if k == next_log:",
        f"{t}    next_log += log_every",
        f"{t}    if n_log > 0 and row < max_rows:",
        f"{t}        for j in range(n_log):",
        f"{t}            LOG[row, j] = {S_}[log_idx[j]]",
        f"{t}        row += 1",
    ]
    if not stack:
        body.append(f"{t}        status[1] = row")
    for i in layout.late:
        body += block(int(i), False, True)
    if stack:
        back = [t + "    " + line for line in copy_back]
        tail = [
            f"{t}if stop >= 0:",
            *back,
            f"{t}    status[0] = k + 1",
            f"{t}    status[1] = row",
            f"{t}    status[2] = stop",
            f"{t}    return",
            *["    " + line for line in copy_back],
            "    status[0] = k0 + n_ticks",
            "    status[1] = row",
            "",
        ]
    else:
        tail = [
            f"{t}status[0] = k + 1",
            f"{t}if stop >= 0:",
            f"{t}    status[2] = stop",
            f"{t}    return",
            "",
        ]
    return "\n".join(head + body + tail)


def _called(fn, check: bool = False) -> bool:
    """Whether the loop calls ``fn`` (a large compiled kernel) instead of inlining it (``compiler.INLINE_MAX``).

    The bounds-checked loop (``check``) inlines every kernel, so its bounds checks cover them.
    """
    if check or fn is None or numba.config.DISABLE_JIT or not isinstance(fn, numba.core.dispatcher.Dispatcher):
        return False
    n = compiler.instruction_count(fn)
    return n is not None and n > compiler.INLINE_MAX


def _bound(kind: Kind, role: str, check: bool = False):
    """What the loop's ``output_i``/``update_i`` name is bound to: the kernel's compiled copy, called or inlined.

    A copy (:func:`palpate.diagrams.cache.compiled_copy`), never the user's own
    dispatcher, so what runs is what the kind's identity describes.
    """
    fn = getattr(kind, role)
    return compiled_copy(fn, "call" if _called(fn, check) else "inline", kind.identities)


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
    for kind in kinds:
        module.__dict__[f"output_{kind.index}"] = _bound(kind, "output", check)
        module.__dict__[f"update_{kind.index}"] = _bound(kind, "update", check)
    sys.modules[module_name] = module
    if on_disk:
        spec.loader.exec_module(module)
    else:
        text = source.replace("@njit(cache=True,", "@njit(cache=False,")
        filename = f"<palpate loop {digest}>"
        linecache.cache[filename] = (len(text), None, text.splitlines(True), filename)
        exec(compile(text, filename, "exec"), module.__dict__)
    loop = module.run_ticks
    if type(getattr(loop, "_cache", None)).__name__ == "FunctionCache":
        loop._cache = GuardedCache(loop.py_func)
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
