"""Building diagrams: named blocks, connections between ports, exported ports, nesting.

A port is named ``"block.port"``; inside a nested diagram the exported ports
of the child are its ports (``"sensor.force"``) and its inner signals are
named with the child's name in front (``"sensor.ma1.y"``) when logging.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

from palpate.blocks import checks
from palpate.blocks.base import MAX_WIDTH, Block

from .compiler import build_layout
from .errors import DiagramError
from .runtime import Simulator

__all__ = ["Diagram", "BlockHandle", "PortRef"]


@dataclass(frozen=True)
class PortRef:
    """A port of a block in a diagram, by name."""

    block: str
    port: str

    def __str__(self) -> str:
        return f"{self.block}.{self.port}"


class BlockHandle:
    """What :meth:`Diagram.add` returns: ``handle.y`` or ``handle["y"]`` is the port ``name.y``."""

    def __init__(self, diagram: "Diagram", name: str, block):
        self._diagram = diagram
        self.name = name
        self.block = block

    def __getitem__(self, port: str) -> PortRef:
        known = self._diagram._port_names(self.name)
        if port not in known["inputs"] and port not in known["outputs"]:
            raise DiagramError(
                f"block {self.name!r} has no port {port!r}; inputs: {known['inputs']}, outputs: {known['outputs']}"
            )
        return PortRef(self.name, port)

    def __getattr__(self, port: str) -> PortRef:
        if port.startswith("_"):
            raise AttributeError(port)
        return self[port]

    def __repr__(self) -> str:
        return f"<block {self.name!r}: {self.block!r}>"


def _split(ref) -> tuple[str, str]:
    if isinstance(ref, PortRef):
        return ref.block, ref.port
    if isinstance(ref, str):
        block, dot, port = ref.rpartition(".")
        if dot and block and port:
            return block, port
        raise DiagramError(f"a port is named 'block.port', got {ref!r}")
    raise DiagramError(f"a port is a 'block.port' string or a port of a block handle, got {ref!r}")


class Diagram:
    """A diagram of discrete-time blocks on a base period ``dt`` (seconds).

    ``dt=None`` is allowed for a diagram that is only ever nested: it takes the
    parent's period. A nested diagram whose ``dt`` is an integer multiple of the
    parent's runs its blocks at that multiple of their rates.
    """

    def __init__(self, dt: float | None = None, name: str = "diagram"):
        if dt is not None and (isinstance(dt, bool) or not (isinstance(dt, numbers.Real) and 0 < dt < float("inf"))):
            raise DiagramError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = None if dt is None else float(dt)
        self.name = name
        self.blocks: dict[str, Block | Diagram] = {}
        self.connections: dict[PortRef, PortRef] = {}
        self.exported_inputs: dict[str, tuple[list[PortRef], int | None]] = {}
        self.exported_outputs: dict[str, PortRef] = {}

    # -- building -------------------------------------------------------------

    def add(self, name: str, block) -> BlockHandle:
        """Add ``block`` (a :class:`Block` or a nested :class:`Diagram`) as ``name``."""
        if not isinstance(name, str) or not name or "." in name or not name.replace("_", "a").isalnum():
            raise DiagramError(f"a block name is letters, digits and '_' without dots, got {name!r}")
        if name in self.blocks:
            raise DiagramError(f"a block named {name!r} is already in the diagram")
        if not isinstance(block, (Block, Diagram)):
            raise DiagramError(f"block {name!r} must be a Block or a Diagram, got {type(block).__name__}")
        for other_name, other in self.blocks.items():
            if other is block:
                raise DiagramError(
                    f"the same {type(block).__name__} object is already in the diagram as {other_name!r}; "
                    f"make a new instance for {name!r}"
                )
        if isinstance(block, Block) and not block.outputs and not block.inputs:
            raise DiagramError(f"block {name!r} ({type(block).__name__}) declares no ports")
        if isinstance(block, Diagram) and (block is self or block._contains(self)):
            where = "itself" if block is self else f"a diagram that contains it ({block.name!r})"
            raise DiagramError(f"diagram {self.name!r} cannot hold {where} as {name!r}: a diagram nests only "
                               "diagrams it does not contain")
        self.blocks[name] = block
        return BlockHandle(self, name, block)

    def _contains(self, other: "Diagram") -> bool:
        """Whether ``other`` is nested in this diagram, at any depth."""
        seen, todo = set(), [self]
        while todo:
            here = todo.pop()
            for child in here.blocks.values():
                if isinstance(child, Diagram) and id(child) not in seen:
                    if child is other:
                        return True
                    seen.add(id(child))
                    todo.append(child)
        return False

    def connect(self, source, *destinations) -> None:
        """Connect the output ``source`` to each input in ``destinations``."""
        if not destinations:
            raise DiagramError(f"connect({source!r}) needs at least one destination input")
        src = PortRef(*_split(source))
        self._check_port(src, want_input=False)
        for dest in destinations:
            dst = PortRef(*_split(dest))
            self._check_port(dst, want_input=True)
            if dst in self.connections:
                raise DiagramError(
                    f"input {dst} has two drivers: {self.connections[dst]} and {src}; an input takes one driver"
                )
            self.connections[dst] = src

    def export_input(self, name: str, *targets, width: int | None = None) -> None:
        """Make ``name`` an input of this diagram, feeding every port in ``targets``.

        At the top level it becomes an external input, set with ``sim.set_input``
        or ``sim.step(name=value)``; ``width`` is needed only when every target inherits.
        """
        self._check_export_name(name)
        if width is not None:
            try:
                width = checks.integer(f"exported input {name!r}: width", width, 1, MAX_WIDTH)
            except ValueError as exc:
                raise DiagramError(str(exc)) from None
        if not targets:
            raise DiagramError(f"exported input {name!r} needs at least one target input port")
        refs = []
        for target in targets:
            ref = PortRef(*_split(target))
            self._check_port(ref, want_input=True)
            if ref in self.connections:
                raise DiagramError(f"input {ref} is already driven by {self.connections[ref]}; it cannot be exported")
            for other, (other_refs, _) in self.exported_inputs.items():
                if ref in other_refs:
                    raise DiagramError(f"input {ref} is already fed by exported input {other!r}")
            refs.append(ref)
        self.exported_inputs[name] = (refs, width)

    def export_output(self, name: str, source) -> None:
        """Make the output ``source`` visible as ``name`` (``res[name]``, ``parent: "child.name"``)."""
        self._check_export_name(name)
        ref = PortRef(*_split(source))
        self._check_port(ref, want_input=False)
        self.exported_outputs[name] = ref

    def compile(self, log="all", log_every: int = 1, progress: bool | None = None, specialize: bool = False,
                check: bool = False):
        """Validate, lay out and compile the diagram; returns a :class:`~palpate.diagrams.runtime.Simulator`.

        log: ``"all"`` (every output), ``None`` (nothing) or a list of signal names
            (``"block.port"``, exported output names) to record during ``run``.
        log_every: record one sample every this many ticks.
        progress: show a progress bar on runs longer than about two seconds (default True).
        specialize: compile a loop for this diagram's exact layout instead of the loop
            shared by every diagram of the same block kinds. About twice as fast for
            small diagrams, but its compile time grows with the number of blocks
            (about 2 s for 5 blocks, cold) and every layout compiles anew: use it for
            a small diagram that runs long or many times. Both are cached on disk.
        check: compile a bounds-checked loop (slower) in which a kernel that reads or
            writes outside its own ``x``, ``u``, ``p`` or ``y`` raises a
            :class:`SimulationError` naming the block and the tick, instead of silently
            changing another block's values. (Functions a kernel calls are checked too
            when the environment sets ``NUMBA_BOUNDSCHECK=1``.)
        """
        return Simulator(build_layout(self), log=log, log_every=log_every, progress=progress,
                         specialize=specialize, check=check)

    # -- queries ----------------------------------------------------------------

    def _port_names(self, block_name: str) -> dict[str, list[str]]:
        block = self.blocks[block_name]
        if isinstance(block, Diagram):
            return {"inputs": list(block.exported_inputs), "outputs": list(block.exported_outputs)}
        return {"inputs": list(block.inputs), "outputs": list(block.outputs)}

    def _check_port(self, ref: PortRef, want_input: bool) -> None:
        if ref.block not in self.blocks:
            raise DiagramError(f"unknown block {ref.block!r} in port {ref}; blocks: {sorted(self.blocks)}")
        known = self._port_names(ref.block)
        mine, other = ("inputs", "outputs") if want_input else ("outputs", "inputs")
        if ref.port not in known[mine]:
            if ref.port in known[other]:
                role = "an output" if want_input else "an input"
                raise DiagramError(
                    f"{ref} is {role}; a connection goes from an output to an input "
                    f"({ref.block} {mine}: {known[mine]})"
                )
            raise DiagramError(
                f"block {ref.block!r} has no {mine[:-1]} port {ref.port!r}; {mine}: {known[mine]}, {other}: {known[other]}"
            )

    def _check_export_name(self, name: str) -> None:
        if not isinstance(name, str) or not name.isidentifier():
            raise DiagramError(f"an exported port name is an identifier without dots, got {name!r}")
        if name in self.exported_inputs or name in self.exported_outputs:
            raise DiagramError(f"port {name!r} is already exported by this diagram")

    # -- seeing and saving (diagrams/drawing.py, diagrams/files.py) ----------------

    def to_dot(self) -> str:
        """The diagram as Graphviz DOT text: :func:`palpate.diagrams.drawing.to_dot`."""
        from .drawing import to_dot

        return to_dot(self)

    def draw(self, path=None, *, engine: str = "auto"):
        """Draw the diagram: SVG or PNG by ``path``'s extension, or a matplotlib Figure (:mod:`.drawing`)."""
        from .drawing import draw

        return draw(self, path, engine=engine)

    def to_dict(self) -> dict:
        """The diagram as plain data (the schema of :mod:`palpate.diagrams.files`)."""
        from .files import diagram_to_dict

        return diagram_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Diagram":
        """The diagram that :meth:`to_dict` gave."""
        from .files import diagram_from_dict

        return diagram_from_dict(data, cls=cls)

    def save(self, path):
        """Write the diagram to ``path``, TOML or JSON by its extension (``.toml``, ``.json``)."""
        from .files import save_diagram

        return save_diagram(self, path)

    @classmethod
    def load(cls, path) -> "Diagram":
        """The diagram saved in ``path`` (``.toml`` or ``.json``)."""
        from .files import load_diagram

        return load_diagram(path, cls=cls)

    def __repr__(self) -> str:
        return f"Diagram(dt={self.dt}, blocks={list(self.blocks)})"
