"""Where an analysis looks: ports named by the user, and the blocks on the paths between them.

A *point* is a port of the flat (compiled) diagram, named the way the rest of
palpate names signals:

* ``"block.port"`` for an output port: the signal every reader of it sees;
* ``"block.port"`` for an input port: what that one block reads there;
* an exported output (``"force"``, or ``"chain.f_filtered"`` of a nested diagram at
  any depth), which is the output port it exports;
* an exported input of a nested diagram at any depth (``"ctrl.meas"``,
  ``"rig.ctrl.f_sensed"``), which is every inner input port it feeds (one
  signal: they all read the same driver);
* a top-level exported input (``"ref"``), which is the output of the constant
  block that holds it.

As a linearization *input*, a point adds a perturbation: at an output port to
the signal (all its readers see it), at an input port to that reader only (at a
nested diagram's exported input, to every inner port it feeds); the diagram's
loops stay closed. As an *output*, it is the value at the point (perturbations
injected there included). A *loop break* at a point cuts the connection there:
at an input port (or a nested exported input) the reader(s) take the break's
input instead of the driver; at an output port the signal is cut where it
leaves, so every reader takes the break's input; the driver's signal becomes
the break's output. Loops not cut stay closed.

python-control does not allow ``.`` in signal names, so the signals of a
linearized system are named by :func:`signal_label`: ``"pid.u"`` -> ``"pid_u[0]"``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

from ..compiler import Layout
from ..errors import DiagramError

__all__ = ["Point", "resolve", "signal_label", "path_blocks", "rate_groups"]


@dataclass(frozen=True)
class Point:
    """A port of the flat diagram: ``side`` is ``"out"`` (an output port) or ``"in"`` (an input port).

    ``targets``: for an input point, every flat input port it stands for (one for a block's
    port, all those a nested diagram's exported input feeds); ``(block, port)`` is the first.
    """

    side: str
    block: str
    port: str
    name: str
    width: int
    targets: tuple[tuple[str, str], ...] = ()

    @property
    def ref(self) -> tuple[str, str]:
        return (self.block, self.port)

    @property
    def refs(self) -> tuple[tuple[str, str], ...]:
        """The flat ports of the point: its targets (input), or its one port (output)."""
        return self.targets or (self.ref,)

    def __str__(self) -> str:
        return self.name


def signal_label(name: str, i: int) -> str:
    """The python-control signal name of entry ``i`` of the point ``name``: dots become ``_``."""
    return f"{name.replace('.', '_')}[{i}]"


def _known_names(layout: Layout) -> list[str]:
    names = list(layout.signals) + list(layout.exported_outputs) + list(layout.nested_outputs)
    names += list(layout.exported_inputs) + list(layout.nested_inputs)
    names += [f"{fb.name}.{p}" for fb in layout.blocks for p in fb.block.inputs]
    return names


def resolve(layout: Layout, name, role: str) -> Point:
    """The point named ``name`` (see the module docstring); ``role`` names it in errors ("input", ...)."""
    if not isinstance(name, str):
        raise DiagramError(f"{role} must be a port name like 'block.port', got {name!r}")
    if name in layout.exported_inputs:
        fb = layout.by_name[name]
        return Point("out", name, "y", name, fb.block.outputs["y"].width)
    if name in layout.nested_inputs:
        targets = tuple(layout.nested_inputs[name])
        block, port = targets[0]
        drivers = {layout.drivers[t] for t in targets}
        if len(drivers) != 1:  # a Diagram connects one source to an exported input; guard the assumption
            raise DiagramError(f"{role} {name!r}: its inner ports {targets} read different drivers {sorted(drivers)}")
        return Point("in", block, port, name, layout.by_name[block].block.inputs[port].width, targets)
    target = layout.exported_outputs.get(name) or layout.nested_outputs.get(name) or name
    block, dot, port = target.rpartition(".")
    fb = layout.by_name.get(block) if dot else None
    if fb is not None:
        if port in fb.block.outputs:
            return Point("out", block, port, name, fb.block.outputs[port].width)
        if port in fb.block.inputs:
            return Point("in", block, port, name, fb.block.inputs[port].width, ((block, port),))
        raise DiagramError(
            f"unknown {role} {name!r}: block {block!r} has no port {port!r}; "
            f"inputs: {list(fb.block.inputs)}, outputs: {list(fb.block.outputs)}"
        )
    close = difflib.get_close_matches(name, _known_names(layout), n=5)
    hint = f"; did you mean {close}?" if close else f"; blocks: {sorted(layout.by_name)[:30]}"
    raise DiagramError(f"unknown {role} {name!r}: no such port or exported signal{hint}")


def _readers(layout: Layout) -> dict[tuple[str, str], list[tuple[str, str]]]:
    readers: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for dst, src in layout.drivers.items():
        readers.setdefault(src, []).append(dst)
    return readers


def path_blocks(layout: Layout, inputs: list[Point], outputs: list[Point], breaks: list[Point]) -> list[str]:
    """Names of the blocks on a path from an input to an output, in the layout's order.

    A block is on a path when it is reachable from an input (through any
    connection not cut by a break) and an output is reachable from it. Raises
    DiagramError naming every input that reaches no output and every output that
    no input reaches.
    """
    readers = _readers(layout)
    cut_in = {t for p in breaks if p.side == "in" for t in p.refs}
    cut_out = {p.ref for p in breaks if p.side == "out"}

    def edge_cut(dst, src) -> bool:
        return dst in cut_in or src in cut_out

    def seeds_forward(p: Point) -> set[str]:
        if p.side == "in":
            return {t[0] for t in p.refs}
        return {dst[0] for dst in readers.get(p.ref, [])}

    def forward(start: set[str]) -> set[str]:
        seen, stack = set(start), list(start)
        while stack:
            b = stack.pop()
            for port in layout.by_name[b].block.outputs:
                for dst in readers.get((b, port), []):
                    if not edge_cut(dst, (b, port)) and dst[0] not in seen:
                        seen.add(dst[0])
                        stack.append(dst[0])
        return seen

    def seeds_backward(p: Point) -> set[str]:
        if p.side == "out":
            return {p.block}
        return {layout.drivers[p.ref][0]}

    def backward(start: set[str]) -> set[str]:
        seen, stack = set(start), list(start)
        while stack:
            b = stack.pop()
            for port in layout.by_name[b].block.inputs:
                src = layout.drivers[(b, port)]
                if not edge_cut((b, port), src) and src[0] not in seen:
                    seen.add(src[0])
                    stack.append(src[0])
        return seen

    def direct(i: Point, o: Point) -> bool:
        """The output sees the input without passing through a block."""
        if i.side == o.side and set(o.refs) <= set(i.refs):
            return True
        return i.side == "out" and o.side == "in" and layout.drivers[o.ref] == i.ref and o.ref not in cut_in

    loop_mode = not inputs and not outputs
    sources = breaks if loop_mode else inputs
    sinks = breaks if loop_mode else outputs
    reach = {p.name: forward(seeds_forward(p)) for p in sources}
    found = {p.name: backward(seeds_backward(p)) for p in sinks}
    if not loop_mode:
        lonely_in = [i.name for i in inputs if not any(reach[i.name] & found[o.name] or direct(i, o) for o in outputs)]
        lonely_out = [o.name for o in outputs if not any(reach[i.name] & found[o.name] or direct(i, o) for i in inputs)]
        if lonely_in or lonely_out:
            parts = []
            if lonely_in:
                parts.append(f"input(s) {lonely_in} reach none of the outputs {[o.name for o in outputs]}")
            if lonely_out:
                parts.append(f"output(s) {lonely_out} are reached by none of the inputs {[i.name for i in inputs]}")
            cut = f" (with the loop cut at {[b.name for b in breaks]})" if breaks else ""
            raise DiagramError("ports not on a path: " + "; ".join(parts) + cut)
    else:
        for b in breaks:
            if not reach[b.name] & found[b.name]:
                raise DiagramError(
                    f"loop_break {b.name!r}: no loop passes through it (nothing it feeds comes back to it)"
                )
    fwd = set().union(*reach.values()) if reach else set()
    bwd = set().union(*found.values()) if found else set()
    on_path = fwd & bwd
    return [fb.name for fb in layout.blocks if fb.name in on_path]


def rate_groups(layout: Layout, names: list[str]) -> dict[tuple[int, int], list[str]]:
    """Blocks by their (period in base ticks, offset); a Decimate's period is its rate times its factor."""
    from palpate.blocks.filters import Decimate

    groups: dict[tuple[int, int], list[str]] = {}
    for name in names:
        fb = layout.by_name[name]
        period = fb.rate * (fb.block.factor if isinstance(fb.block, Decimate) else 1)
        offset = fb.offset if fb.rate > 1 else 0
        groups.setdefault((period, offset), []).append(name)
    return groups
