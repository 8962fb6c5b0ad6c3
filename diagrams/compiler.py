"""From a diagram to a schedule: flattening, rates, widths, loops, order, memory layout.

Everything here happens once per ``compile()``; nothing here runs per tick.
The result is a :class:`Layout`: the flat blocks in output order, their slices
of the state ``X``, parameter ``P`` and signal ``S`` arrays, their input
gathers, and the block kinds for the generated loop (see ``codegen``).
"""

from __future__ import annotations

import dis
import heapq
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from palpate.blocks.base import Block, kernels_of, working_copy
from palpate.blocks.sources import Constant

from .cache import Fingerprint, kernel_cachable, kernel_fingerprint, safe_name
from .errors import DiagramError

if TYPE_CHECKING:
    from .diagram import Diagram, PortRef

# Columns of a schedule row. MODE: 0 no update, 1 update right after the output
# (every input already computed this tick), 2 update after all outputs.
# DISPATCH: the row's variant (a kind with its slice sizes, see ``Variant``).
KIND, RATE, OFFSET, XLO, XHI, PLO, PHI, YLO, YHI, ULO, UHI, GLO, GHI, MODE, DISPATCH = range(15)
N_COLUMNS = 15
NO_UPDATE, UPDATE_INLINE, UPDATE_LATE = 0, 1, 2

LITERAL_MAX = 16
"""Slices of at most this many values whose size a kernel reads get it written into the table loop's source."""
MAX_VARIANTS = 3
"""At most this many size variants per kind in the table loop; further blocks of the kind share one with sizes as data."""


@dataclass
class FlatBlock:
    name: str
    block: Block
    rate: int
    offset: int
    x: slice = field(default_factory=lambda: slice(0, 0))
    p: slice = field(default_factory=lambda: slice(0, 0))
    y: slice = field(default_factory=lambda: slice(0, 0))
    u: slice = field(default_factory=lambda: slice(0, 0))
    gather: slice = field(default_factory=lambda: slice(0, 0))
    kind: int = -1
    param_names: list[str] = field(default_factory=list)


@dataclass
class Flattened:
    blocks: list[FlatBlock]
    drivers: dict[tuple[str, str], tuple[str, str]]
    aliases: dict[str, tuple[str, str]]
    exported_inputs: dict[str, tuple[list[tuple[str, str]], int | None]]
    exported_outputs: dict[str, tuple[str, str]]
    nested_inputs: dict[str, list[tuple[str, str]]] = field(default_factory=dict)


@dataclass
class Kind:
    """One block kind of the generated loop: the kernels every block of it shares."""

    index: int
    name: str
    output: object
    update: object
    can_stop: bool
    output_key: str = "-"
    update_key: str = "-"
    cachable: bool = True
    identities: Fingerprint | None = None


@dataclass(frozen=True)
class Variant:
    """One branch of the table loop: a kind, and the sizes of x, u, p, y as literals (None: read from the table).

    With the sizes in the source, numba unrolls a kernel's loops over its small
    slices; a size above :data:`LITERAL_MAX` (a table, recorded data) stays data,
    so diagrams that differ only in such sizes share one loop.
    """

    kind: int
    nx: int | None
    nu: int | None
    npar: int | None
    ny: int | None


def _literal(n: int, read: bool) -> int | None:
    return n if read and n <= LITERAL_MAX else None


INLINE_MAX = int(os.environ.get("PALPATE_INLINE_MAX", "160"))
"""Kernels of at most this many bytecode instructions are inlined into the loop; larger ones are called.

A called kernel is its own compiled function (``cache.compiled_copy``), compiled once
per identity and cached on disk for every loop that uses it, instead of being
copied into each branch of every loop: numba's inlining, SSA reconstruction and
typing of the loop grow faster than linearly with its size. A call costs a few
nanoseconds, which a kernel of this size does not notice; small kernels, where it
would dominate, stay inlined. A called kernel reads no literal size (:func:`sizes_read`).
"""


def instruction_count(fn) -> int | None:
    """The number of bytecode instructions of kernel ``fn``'s own body (None without Python code)."""
    code = getattr(getattr(fn, "py_func", fn), "__code__", None)
    return None if code is None else sum(1 for _ in dis.get_instructions(code))


_SIZE_ATTRIBUTES = ("size", "shape")


def sizes_read(fn) -> set[str]:
    """The array arguments (``x``, ``u``, ``p``, ``y``) whose size kernel ``fn`` reads in its own body.

    ``a.size``, ``a.shape`` or ``len(a)``; only those sizes are worth a literal. A kernel
    too large to be inlined (:data:`INLINE_MAX`) reads none: it is compiled on its own.
    """
    code = getattr(getattr(fn, "py_func", fn), "__code__", None)
    if code is None:
        return set()
    ins = list(dis.get_instructions(code))
    if len(ins) > INLINE_MAX:
        return set()
    args = dict(zip(code.co_varnames[1:code.co_argcount], "xupy"))
    found = set()
    for prev, cur, nxt in zip([None, *ins], ins, [*ins[1:], None]):
        if cur.opname != "LOAD_FAST" or cur.argval not in args:
            continue
        if nxt is not None and nxt.opname == "LOAD_ATTR" and nxt.argval in _SIZE_ATTRIBUTES:
            found.add(args[cur.argval])
        elif prev is not None and prev.opname == "LOAD_GLOBAL" and prev.argval == "len":
            found.add(args[cur.argval])
    return found


def assign_variants(rows: list[list[int]], kinds: list[Kind] | None = None) -> list[Variant]:
    """The table loop's variants for these schedule rows, and each row's ``DISPATCH`` (set in place).

    A size becomes a literal when it is at most :data:`LITERAL_MAX` and the kind's
    kernels read it (:func:`sizes_read`; every size without ``kinds``). Per kind, the
    :data:`MAX_VARIANTS` most common size signatures get their own branch; the kind's
    other rows share one with every size as data.
    """
    read = {}
    for kind in kinds or ():
        read[kind.index] = sizes_read(kind.output) | sizes_read(kind.update)
    every = set("xupy")

    def sig(r):
        used = read.get(r[KIND], every)
        return Variant(r[KIND], _literal(r[XHI] - r[XLO], "x" in used), _literal(r[UHI] - r[ULO], "u" in used),
                       _literal(r[PHI] - r[PLO], "p" in used), _literal(r[YHI] - r[YLO], "y" in used))

    signature = [sig(r) for r in rows]
    counts: dict[Variant, int] = {}
    for v in signature:
        counts[v] = counts.get(v, 0) + 1
    key = lambda v: (v.kind, *(-1 if n is None else n for n in (v.nx, v.nu, v.npar, v.ny)))  # noqa: E731
    kept: set[Variant] = set()
    for kind in sorted({v.kind for v in counts}):
        ranked = sorted((v for v in counts if v.kind == kind), key=lambda v: (-counts[v], key(v)))
        kept.update(ranked[:MAX_VARIANTS])
    chosen = [v if v in kept else Variant(v.kind, None, None, None, None) for v in signature]
    variants = sorted(set(chosen), key=key)
    index = {v: i for i, v in enumerate(variants)}
    for r, v in zip(rows, chosen):
        r[DISPATCH] = index[v]
    return variants


@dataclass
class Layout:
    dt: float
    blocks: list[FlatBlock]
    by_name: dict[str, FlatBlock]
    kinds: list[Kind]
    variants: list[Variant]
    sched: np.ndarray
    late: np.ndarray
    x0: np.ndarray
    p0: np.ndarray
    n_signals: int
    n_gather_scratch: int
    gather_index: np.ndarray
    signals: dict[str, slice]
    drivers: dict[tuple[str, str], tuple[str, str]]
    exported_inputs: dict[str, str]
    exported_outputs: dict[str, str]
    nested_outputs: dict[str, str]
    nested_inputs: dict[str, list[tuple[str, str]]] = field(default_factory=dict)


# -- memory -----------------------------------------------------------------------

STATE_MEMORY_FRACTION = 0.5
"""A block's state and parameters may take at most this fraction of the memory available at compile."""


def available_memory() -> int | None:
    """Bytes of memory available now (Linux: MemAvailable), or None where it cannot be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def format_bytes(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def _check_memory(name: str, block: Block, free: list) -> None:
    """Refuse a block whose state and parameters exceed :data:`STATE_MEMORY_FRACTION` of the available memory.

    ``free`` holds the available memory, read once per compile (and only for a block over 16 MiB).
    """
    need = sum(int(v.nbytes) for v in block.states.values()) + sum(int(v.nbytes) for v in block.params.values())
    if need <= 16 * 2**20:
        return
    if not free:
        free.append(available_memory())
    if free[0] is not None and need > STATE_MEMORY_FRACTION * free[0]:
        raise DiagramError(
            f"block {name!r} ({type(block).__name__}): its state and parameters take {format_bytes(need)}, more "
            f"than {STATE_MEMORY_FRACTION:.0%} of the {format_bytes(free[0])} of memory available; make it smaller")


# -- flattening -------------------------------------------------------------------


def _ratio(child_dt: float, parent_dt: float, where: str) -> int:
    ratio = child_dt / parent_dt
    m = round(ratio)
    if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
        raise DiagramError(
            f"{where}: period {child_dt:g} s is not an integer multiple of the enclosing period {parent_dt:g} s"
        )
    return m


def _flatten(diagram: Diagram, prefix: str, dt_here: float, multiple: int, base_dt: float,
             out: list[FlatBlock], aliases: dict[str, tuple[str, str]], nested_in: dict | None = None,
             memory: list | None = None):
    """Append this diagram's blocks to ``out`` and the exported outputs of nested
    diagrams to ``aliases``; return its (drivers, exported inputs, exported outputs)."""
    drivers: dict[tuple[str, str], tuple[str, str]] = {}
    child_inputs: dict[str, dict[str, list[tuple[str, str]]]] = {}
    child_outputs: dict[str, dict[str, tuple[str, str]]] = {}
    for name, block in diagram.blocks.items():
        flat_name = prefix + name
        if not isinstance(block, Block):  # a nested Diagram (Diagram.add admits nothing else)
            child_dt = dt_here if block.dt is None else block.dt
            m = _ratio(child_dt, dt_here, f"nested diagram {flat_name!r}")
            sub_drivers, sub_in, sub_out = _flatten(block, flat_name + ".", child_dt, multiple * m, base_dt, out, aliases,
                                                    nested_in, memory)
            if nested_in is not None:
                nested_in.update({f"{flat_name}.{k}": v[0] for k, v in sub_in.items()})
            aliases.update({f"{flat_name}.{k}": v for k, v in sub_out.items()})
            drivers.update(sub_drivers)
            child_inputs[name] = {k: v[0] for k, v in sub_in.items()}
            child_outputs[name] = sub_out
            continue
        if block.sample_time is not None:
            rate = _ratio(block.sample_time, base_dt, f"block {flat_name!r} ({type(block).__name__})")
            offset = block.offset
        else:
            rate, offset = block.rate * multiple, block.offset * multiple
        for what, value in (("rate", rate), ("offset", offset)):
            if value >= 2**31:
                raise DiagramError(f"block {flat_name!r} ({type(block).__name__}): {what} {value} base ticks is more "
                                   f"than the schedule table holds (at most {2**31 - 1})")
        _check_memory(flat_name, block, [] if memory is None else memory)
        out.append(FlatBlock(flat_name, working_copy(block), rate, offset))

    def source(ref: PortRef) -> tuple[str, str]:
        if ref.block in child_outputs:
            return child_outputs[ref.block][ref.port]
        return (prefix + ref.block, ref.port)

    def targets(ref: PortRef) -> list[tuple[str, str]]:
        if ref.block in child_inputs:
            return child_inputs[ref.block][ref.port]
        return [(prefix + ref.block, ref.port)]

    for dst, src in diagram.connections.items():
        for target in targets(dst):
            drivers[target] = source(src)
    exported_in = {
        name: ([t for ref in refs for t in targets(ref)], width)
        for name, (refs, width) in diagram.exported_inputs.items()
    }
    exported_out = {name: source(ref) for name, ref in diagram.exported_outputs.items()}
    return drivers, exported_in, exported_out


def flatten(diagram: Diagram) -> Flattened:
    if diagram.dt is None:
        raise DiagramError("the top-level diagram needs a base period: Diagram(dt=...)")
    blocks: list[FlatBlock] = []
    aliases: dict[str, tuple[str, str]] = {}
    nested_in: dict[str, list[tuple[str, str]]] = {}
    drivers, exported_in, exported_out = _flatten(diagram, "", diagram.dt, 1, diagram.dt, blocks, aliases, nested_in,
                                                  [])
    return Flattened(blocks, drivers, aliases, exported_in, exported_out, nested_in)


# -- widths -----------------------------------------------------------------------


def _resolve_widths(blocks: list[FlatBlock], drivers) -> None:
    by_name = {fb.name: fb for fb in blocks}
    for fb in blocks:
        for port in list(fb.block.inputs.values()) + list(fb.block.outputs.values()):
            port.width = port.declared_width

    def out_port(ref):
        return by_name[ref[0]].block.outputs[ref[1]]

    changed = True
    while changed:
        changed = False
        for fb in blocks:
            for name, port in fb.block.inputs.items():
                src = drivers.get((fb.name, name))
                if port.width is None and src is not None and out_port(src).width is not None:
                    port.width = out_port(src).width
                    changed = True
            if any(p.width is None for p in fb.block.outputs.values()):
                try:
                    widths = fb.block.infer_output_widths({n: p.width for n, p in fb.block.inputs.items()})
                except (ValueError, TypeError) as exc:
                    raise DiagramError(f"block {fb.name!r} ({type(fb.block).__name__}): {exc}") from exc
                for name, width in widths.items():
                    port = fb.block.outputs[name]
                    if port.width is None and width is not None:
                        port.width = int(width)
                        changed = True
    unknown = [f"{fb.name}.{n}" for fb in blocks for n, p in {**fb.block.inputs, **fb.block.outputs}.items() if p.width is None]
    if unknown:
        raise DiagramError(
            f"cannot infer the width of {', '.join(unknown)}; give a width where the loop or chain starts "
            "(e.g. UnitDelay(width=...), export_input(..., width=...))"
        )
    for fb in blocks:
        for name, port in fb.block.inputs.items():
            src = drivers[(fb.name, name)]
            w_src = out_port(src).width
            if w_src != port.width:
                raise DiagramError(
                    f"width mismatch: {src[0]}.{src[1]} has width {w_src} but {fb.name}.{name} expects width {port.width}"
                )
    _resolve_units(blocks, drivers)


def _resolve_units(blocks: list[FlatBlock], drivers) -> None:
    """Give outputs that declare no unit the one their block infers from its inputs' (``Block.infer_output_units``)."""
    by_name = {fb.name: fb for fb in blocks}
    changed = True
    while changed:
        changed = False
        for fb in blocks:
            if all(p.unit is not None for p in fb.block.outputs.values()):
                continue
            units = {}
            for name in fb.block.inputs:
                src = drivers.get((fb.name, name))
                units[name] = None if src is None else by_name[src[0]].block.outputs[src[1]].unit
            for name, unit in fb.block.infer_output_units(units).items():
                port = fb.block.outputs[name]
                if port.unit is None and unit is not None:
                    port.unit = unit
                    changed = True


# -- loops and order ------------------------------------------------------------


def _find_cycle(nodes, successors) -> list | None:
    """A cycle of the directed graph as a list of nodes (first repeated last), or None."""
    white, grey, black = 0, 1, 2
    color = {n: white for n in nodes}
    for start in nodes:
        if color[start] != white:
            continue
        stack = [(start, iter(successors(start)))]
        path = [start]
        color[start] = grey
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                color[node] = black
                stack.pop()
                path.pop()
            elif color[nxt] == grey:
                return path[path.index(nxt):] + [nxt]
            elif color[nxt] == white:
                color[nxt] = grey
                stack.append((nxt, iter(successors(nxt))))
                path.append(nxt)
    return None


def _check_algebraic_loops(blocks: list[FlatBlock], drivers) -> None:
    readers: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for dst, src in drivers.items():
        readers.setdefault(src, []).append(dst)
    by_name = {fb.name: fb for fb in blocks}
    nodes = []
    for fb in blocks:
        nodes += [("in", fb.name, n) for n in fb.block.inputs] + [("out", fb.name, n) for n in fb.block.outputs]

    def successors(node):
        side, block, port = node
        if side == "out":
            return [("in",) + r for r in readers.get((block, port), [])]
        b = by_name[block].block
        return [("out", block, o) for o in b.outputs if b.has_feedthrough(port, o)]

    cycle = _find_cycle(nodes, successors)
    if cycle is not None:
        path = " -> ".join(f"{b}.{p}" for _, b, p in cycle)
        raise DiagramError(
            f"algebraic loop: {path}; every block on it feeds its input straight through to its output. "
            "Break it with a UnitDelay or a block without direct feedthrough"
        )


def _output_order(blocks: list[FlatBlock], drivers) -> list[FlatBlock]:
    """Blocks in an order where every feedthrough input is computed before its reader."""
    index = {fb.name: i for i, fb in enumerate(blocks)}
    deps: dict[int, set[int]] = {i: set() for i in range(len(blocks))}
    for i, fb in enumerate(blocks):
        for name in fb.block.inputs:
            if any(fb.block.has_feedthrough(name, o) for o in fb.block.outputs):
                src = index[drivers[(fb.name, name)][0]]
                if src != i:
                    deps[i].add(src)
                elif fb.block.outputs:
                    raise DiagramError(
                        f"algebraic loop: {fb.name} feeds its own input {fb.name}.{name} through to its outputs"
                    )
    users: dict[int, list[int]] = {i: [] for i in deps}
    for i, ds in deps.items():
        for d in ds:
            users[d].append(i)
    waiting = {i: len(ds) for i, ds in deps.items()}
    ready = [i for i, n in waiting.items() if n == 0]
    heapq.heapify(ready)
    order = []
    while ready:
        i = heapq.heappop(ready)
        order.append(i)
        for j in users[i]:
            waiting[j] -= 1
            if waiting[j] == 0:
                heapq.heappush(ready, j)
    if len(order) != len(blocks):
        stuck = [i for i in deps if waiting[i] > 0]
        cycle = _find_cycle(stuck, lambda i: [d for d in deps[i] if waiting[d] > 0])
        names = " <- ".join(blocks[i].name for i in cycle)
        raise DiagramError(
            f"blocks {names} depend on each other's outputs within one tick; no output port cycle exists, "
            "but each block computes all of its outputs in one call. Split the block whose outputs are "
            "needed at different points of the loop"
        )
    return [blocks[i] for i in order]


# -- kinds and layout -------------------------------------------------------------


def _check_kernels(fb: FlatBlock) -> None:
    cls = type(fb.block)
    output, update = kernels_of(fb.block)
    has_outputs = any(p.width for p in fb.block.outputs.values())
    if has_outputs and output is None:
        raise DiagramError(f"block {fb.name!r} ({cls.__name__}) has outputs but its class defines no output kernel")
    for role, fn in (("output", output), ("update", update)):
        if fn is not None and not callable(fn):
            raise DiagramError(f"{cls.__name__}.{role} must be a numba-compiled function, got {fn!r}")
    if fb.block.can_stop and update is None:
        raise DiagramError(f"{cls.__name__} sets can_stop but defines no update kernel to return the stop flag")


def _kind_name(fn) -> str:
    if fn is None:
        return "-"
    return safe_name(getattr(getattr(fn, "py_func", fn), "__qualname__", "?")).rsplit(".", 1)[-1]


def _assign_kinds(blocks: list[FlatBlock]) -> list[Kind]:
    """One kind per distinct (output, update, can_stop) code, ordered by identity (stable across processes)."""
    memo = Fingerprint()
    keys = {}
    block_keys = []
    for fb in blocks:
        output, update = kernels_of(fb.block)
        key = (kernel_fingerprint(output, memo), kernel_fingerprint(update, memo), bool(fb.block.can_stop))
        keys.setdefault(key, (output, update, f"{_kind_name(output)}|{_kind_name(update)}"))
        block_keys.append(key)
    kinds = []
    for i, key in enumerate(sorted(keys)):
        output, update, name = keys[key]
        cachable = kernel_cachable(output, memo) and kernel_cachable(update, memo)
        kinds.append(Kind(i, name, output, update, key[2], key[0], key[1], cachable, memo))
    kind_of = {key: i for i, key in enumerate(sorted(keys))}
    for fb, key in zip(blocks, block_keys):
        fb.kind = kind_of[key]
    return kinds


def _flat_param(fb: FlatBlock, values: dict[str, np.ndarray], dt: float) -> np.ndarray:
    try:
        packed = fb.block.pack_params(values, dt)
    except (ValueError, TypeError) as exc:
        raise DiagramError(f"block {fb.name!r} ({type(fb.block).__name__}): {exc}") from exc
    packed = np.ascontiguousarray(packed, dtype=np.float64)
    if packed.ndim != 1:
        raise DiagramError(f"{type(fb.block).__name__}.pack_params must return a 1-D array, got shape {packed.shape}")
    return packed


def build_layout(diagram: Diagram) -> Layout:

    flat = flatten(diagram)
    blocks = flat.blocks
    names = {fb.name for fb in blocks}
    drivers = dict(flat.drivers)
    exported_inputs = {}
    for name, (targets, width) in flat.exported_inputs.items():
        if name in names:
            raise DiagramError(f"exported input {name!r} has the name of a block; rename one of them")
        if width is None:
            declared = {fb_w for fb_w in (_declared_input_width(blocks, t) for t in targets) if fb_w is not None}
            if len(declared) != 1:
                raise DiagramError(
                    f"exported input {name!r}: give its width, export_input({name!r}, ..., width=n); "
                    f"its targets {', '.join(f'{b}.{p}' for b, p in targets)} do not fix one"
                )
            width = declared.pop()
        try:
            source = Constant(np.zeros(width))
        except (ValueError, TypeError, MemoryError) as exc:
            raise DiagramError(f"exported input {name!r} of width {width}: {exc}") from None
        blocks.append(FlatBlock(name, source, 1, 0))
        for target in targets:
            drivers[target] = (name, "y")
        exported_inputs[name] = name

    for fb in blocks:
        for port_name in fb.block.inputs:
            if (fb.name, port_name) not in drivers:
                raise DiagramError(
                    f"input {fb.name}.{port_name} has no driver; connect an output to it or export it"
                )
    for fb in blocks:
        if fb.offset >= fb.rate and fb.rate > 1:
            raise DiagramError(f"block {fb.name!r}: offset {fb.offset} must be smaller than its rate {fb.rate}")
        _check_kernels(fb)

    _resolve_widths(blocks, drivers)
    free: list = []
    for fb in blocks:
        fb.block._base_dt = diagram.dt
        fb.block._effective_rate = fb.rate
        try:
            fb.block.configure(diagram.dt)
        except (ValueError, TypeError) as exc:
            raise DiagramError(f"block {fb.name!r} ({type(fb.block).__name__}): {exc}") from exc
        _check_memory(fb.name, fb.block, free)
    _check_algebraic_loops(blocks, drivers)
    blocks = _output_order(blocks, drivers)
    kinds = _assign_kinds(blocks)

    signals: dict[str, slice] = {}
    s = 0
    for fb in blocks:
        start = s
        for name, port in fb.block.outputs.items():
            signals[f"{fb.name}.{name}"] = slice(s, s + port.width)
            s += port.width
        fb.y = slice(start, s)
    n_signals = s

    gather_index: list[int] = []
    scratch = 0
    x_parts, p_parts = [], []
    xo = po = 0
    for fb in blocks:
        idx: list[int] = []
        for name in fb.block.inputs:
            src = drivers[(fb.name, name)]
            sl = signals[f"{src[0]}.{src[1]}"]
            idx.extend(range(sl.start, sl.stop))
        if not idx or all(b == a + 1 for a, b in zip(idx, idx[1:])):
            fb.u = slice(idx[0], idx[-1] + 1) if idx else slice(0, 0)
            fb.gather = slice(0, 0)
        else:
            fb.u = slice(scratch, scratch + len(idx))
            fb.gather = slice(len(gather_index), len(gather_index) + len(idx))
            gather_index.extend(idx)
            scratch += len(idx)
        xs = [np.ravel(v).astype(np.float64) for v in fb.block.states.values()]
        x = np.concatenate(xs) if xs else np.zeros(0)
        fb.x = slice(xo, xo + x.size)
        xo += x.size
        x_parts.append(x)
        p = _flat_param(fb, dict(fb.block.params), diagram.dt)
        fb.p = slice(po, po + p.size)
        fb.param_names = list(fb.block.params)
        po += p.size
        p_parts.append(p)

    position = {fb.name: i for i, fb in enumerate(blocks)}

    def update_mode(i: int, fb: FlatBlock) -> int:
        if kernels_of(fb.block)[1] is None:
            return NO_UPDATE
        if all(position[drivers[(fb.name, n)][0]] <= i for n in fb.block.inputs):
            return UPDATE_INLINE
        return UPDATE_LATE

    rows = [
        [fb.kind, fb.rate, fb.offset, fb.x.start, fb.x.stop, fb.p.start, fb.p.stop, fb.y.start, fb.y.stop,
         fb.u.start, fb.u.stop, fb.gather.start, fb.gather.stop, update_mode(i, fb), 0]
        for i, fb in enumerate(blocks)
    ]
    variants = assign_variants(rows, kinds)
    for fb, r in zip(blocks, rows):
        if max(r) >= 2**31:
            raise DiagramError(f"block {fb.name!r} ({type(fb.block).__name__}): the diagram is too large for the "
                               f"schedule table (an offset into its arrays passes 2**31 - 1 = {2**31 - 1})")
    sched = np.ascontiguousarray(np.array(rows, dtype=np.int32).reshape(len(rows), N_COLUMNS))
    late = np.array([i for i, r in enumerate(rows) if r[MODE] == UPDATE_LATE], dtype=np.int64)

    for name, src in flat.exported_outputs.items():
        if name in signals or name in exported_inputs:
            raise DiagramError(f"exported output {name!r} clashes with a signal of the same name")
    exported_outputs = {name: f"{src[0]}.{src[1]}" for name, src in flat.exported_outputs.items()}
    nested_outputs = {name: f"{src[0]}.{src[1]}" for name, src in flat.aliases.items()}
    return Layout(
        dt=diagram.dt,
        blocks=blocks,
        by_name={fb.name: fb for fb in blocks},
        kinds=kinds,
        variants=variants,
        sched=sched,
        late=late,
        x0=np.concatenate(x_parts) if x_parts else np.zeros(0),
        p0=np.concatenate(p_parts) if p_parts else np.zeros(0),
        n_signals=n_signals,
        n_gather_scratch=scratch,
        gather_index=np.array(gather_index, dtype=np.int64),
        signals=signals,
        drivers=drivers,
        exported_inputs=exported_inputs,
        exported_outputs=exported_outputs,
        nested_outputs=nested_outputs,
        nested_inputs=flat.nested_inputs,
    )


def _declared_input_width(blocks: list[FlatBlock], target: tuple[str, str]) -> int | None:
    for fb in blocks:
        if fb.name == target[0]:
            return fb.block.inputs[target[1]].declared_width
    return None


__all__ = ["build_layout", "kernel_fingerprint", "kernels_of", "Layout", "FlatBlock", "Kind", "Variant"]
