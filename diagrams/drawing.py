"""Pictures of a diagram: :func:`to_dot` (Graphviz DOT text) and :func:`draw` (SVG, PNG or a matplotlib Figure).

What a picture shows (Drake's ``GetGraphvizString`` is the model):

- each block as a box with its input ports on the left and its outputs on the
  right, labelled with its name, its class and its period (``T = 1 ms``);
- each connection as an arrow from an output port to an input port, labelled
  with the signal's width (resolved as a compile would, when the diagram is
  complete; ``?`` where it is not known);
- feedback edges (those that close a loop, found by a depth-first search from the
  sources in the order the blocks were added) dashed and red, routed back;
- a nested diagram as a box (a DOT cluster) holding its blocks, with its
  exported inputs and outputs as small nodes of their own, as are the top
  diagram's exported ports.

:func:`draw` uses Graphviz's ``dot`` program when it is on PATH
(``engine="graphviz"``) and otherwise a layered drawing of its own in matplotlib
(``engine="matplotlib"``): blocks in columns by their longest path from a source,
ordered within a column to shorten the edges, feedback edges routed below.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from .errors import DiagramError
from .layered import FEEDBACK_COLOUR, Edge, Graph, Node, layered_figure

__all__ = ["to_dot", "draw", "graph_of", "Graph", "Node", "Edge"]


# -- the graph: what both pictures show (Node, Edge, Graph in :mod:`.layered`) ------------------


def _period_text(seconds) -> str:
    if seconds is None:
        return "T inherited"
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "\u00b5s")):
        if seconds >= scale * 0.9999999:
            return f"T = {seconds / scale:.4g} {unit}"
    return f"T = {seconds:.3g} s"


def _layout_or_none(diagram):
    from .compiler import build_layout

    try:
        return build_layout(diagram)
    except (DiagramError, ValueError, TypeError):
        return None


def graph_of(diagram) -> Graph:
    """The picture's nodes and edges for ``diagram`` (widths and periods resolved when it compiles)."""
    layout = _layout_or_none(diagram) if diagram.dt is not None else None
    return _graph(diagram, "", "", diagram.dt, layout)


def _graph(diagram, path: str, flat: str, dt, layout) -> Graph:
    from palpate.blocks.base import Block

    nodes: dict[str, Node] = {}
    for name, (targets, width) in diagram.exported_inputs.items():
        nodes[f"input:{name}"] = Node(f"{path}input:{name}", name, "input", [name], outputs=["y"])
    for name, block in diagram.blocks.items():
        nid = f"{path}{name}"
        if not isinstance(block, Block):  # a nested diagram
            here = dt if block.dt is None else block.dt
            child = _graph(block, f"{nid}/", f"{flat}{name}.", here, layout)
            period = _period_text(here) + (" inherited" if block.dt is None and here is not None else "")
            nodes[name] = Node(nid, name, "diagram", [name, f"Diagram, {period}"], list(block.exported_inputs),
                               list(block.exported_outputs), child)
            continue
        compiled = layout.by_name.get(f"{flat}{name}") if layout is not None else None
        try:
            seconds = compiled.block.period() if compiled is not None else (block.period(dt) if dt else
                                                                             block.period())
        except ValueError:
            seconds = None
        nodes[name] = Node(nid, name, "block", [name, type(block).__name__, _period_text(seconds)],
                           list(block.inputs), list(block.outputs))
    for name in diagram.exported_outputs:
        nodes[f"output:{name}"] = Node(f"{path}output:{name}", name, "output", [name], inputs=["u"])

    def width_into(block_name: str, port: str, deep_flat: str, deep_diagram):
        block = deep_diagram.blocks[block_name]
        if not isinstance(block, Block):
            targets, width = block.exported_inputs[port]
            if width is not None:
                return str(width)
            return width_into(targets[0].block, targets[0].port, f"{deep_flat}{block_name}.", block)
        if layout is not None and f"{deep_flat}{block_name}" in layout.by_name:
            return str(layout.by_name[f"{deep_flat}{block_name}"].block.inputs[port].width)
        declared = block.inputs[port].declared_width
        return "?" if declared is None else str(declared)

    def width_out_of(block_name: str, port: str, deep_flat: str, deep_diagram):
        block = deep_diagram.blocks[block_name]
        if not isinstance(block, Block):
            src = block.exported_outputs[port]
            return width_out_of(src.block, src.port, f"{deep_flat}{block_name}.", block)
        if layout is not None and f"{deep_flat}{block_name}" in layout.by_name:
            return str(layout.by_name[f"{deep_flat}{block_name}"].block.outputs[port].width)
        declared = block.outputs[port].declared_width
        return "?" if declared is None else str(declared)

    edges = []
    for name, (targets, width) in diagram.exported_inputs.items():
        for t in targets:
            w = str(width) if width is not None else width_into(t.block, t.port, flat, diagram)
            edges.append(Edge((f"{path}input:{name}", "y"), (f"{path}{t.block}", t.port), w))
    for dst, src in diagram.connections.items():
        edges.append(Edge((f"{path}{src.block}", src.port), (f"{path}{dst.block}", dst.port),
                          width_out_of(src.block, src.port, flat, diagram)))
    for name, src in diagram.exported_outputs.items():
        edges.append(Edge((f"{path}{src.block}", src.port), (f"{path}output:{name}", "u"),
                          width_out_of(src.block, src.port, flat, diagram)))
    graph = Graph(diagram.name, list(nodes.values()), edges)
    _mark_feedback(graph)
    return graph


def _mark_feedback(graph: Graph) -> None:
    """Mark the edges a depth-first search from the sources meets as back edges (they close the loops)."""
    order = [n.id for n in graph.nodes]
    after: dict[str, list[Edge]] = {nid: [] for nid in order}
    has_input = set()
    for e in graph.edges:
        after[e.source[0]].append(e)
        has_input.add(e.target[0])
    state: dict[str, int] = {}

    def visit(start: str) -> None:
        stack = [(start, iter(after[start]))]
        state[start] = 1
        while stack:
            nid, it = stack[-1]
            e = next(it, None)
            if e is None:
                state[nid] = 2
                stack.pop()
                continue
            nxt = e.target[0]
            if state.get(nxt) == 1:
                e.feedback = True
            elif nxt not in state:
                state[nxt] = 1
                stack.append((nxt, iter(after[nxt])))

    for nid in [n for n in order if n not in has_input] + order:
        if nid not in state:
            visit(nid)


# -- DOT ----------------------------------------------------------------------------------------


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _record_text(text: str) -> str:
    for ch in "\\{}|<>\"":
        text = text.replace(ch, "\\" + ch)
    return text


def _node_dot(node: Node, indent: str) -> list[str]:
    title = "\\n".join(_record_text(t) for t in node.title)
    if node.kind in ("input", "output"):
        shape = "cds" if node.kind == "input" else "rarrow"
        return [f"{indent}{_quote(node.id)} [shape={shape}, style=filled, fillcolor=\"#e8eef7\", "
                f"label={_quote(node.name)}];"]
    ins = "|".join(f"<{p}> {_record_text(p)}" for p in node.inputs)
    outs = "|".join(f"<{p}> {_record_text(p)}" for p in node.outputs)
    fields = ([f"{{{ins}}}"] if ins else []) + [title] + ([f"{{{outs}}}"] if outs else [])
    return [f"{indent}{_quote(node.id)} [label=\"{{{'|'.join(fields)}}}\"];"]


def _endpoint(graph_nodes: dict[str, Node], nid: str, port: str, incoming: bool) -> str:
    node = graph_nodes[nid]
    if node.kind == "diagram":
        inner = f"{nid}/{'input' if incoming else 'output'}:{port}"
        return _quote(inner)
    if node.kind in ("input", "output"):
        return _quote(nid)
    return f"{_quote(nid)}:{_quote(port)}"


def _graph_dot(graph: Graph, indent: str, lines: list[str], edges: list[str], all_nodes: dict) -> None:
    for node in graph.nodes:
        all_nodes[node.id] = node
    for node in graph.nodes:
        if node.kind == "diagram":
            lines.append(f"{indent}subgraph {_quote('cluster_' + node.id)} {{")
            lines.append(f"{indent}  label={_quote(' '.join(node.title[:1]) + ': ' + node.title[1])};")
            lines.append(f"{indent}  style=rounded; color=\"#7f7f7f\";")
            _graph_dot(node.child, indent + "  ", lines, edges, all_nodes)
            lines.append(f"{indent}}}")
        else:
            lines.extend(_node_dot(node, indent))
    for e in graph.edges:
        attrs = [f"label={_quote(e.width)}"]
        if e.feedback:
            attrs += ["style=dashed", f"color={_quote(FEEDBACK_COLOUR)}", f"fontcolor={_quote(FEEDBACK_COLOUR)}",
                      "constraint=false"]
        src = _endpoint(all_nodes, e.source[0], e.source[1], incoming=False)
        dst = _endpoint(all_nodes, e.target[0], e.target[1], incoming=True)
        edges.append(f"  {src} -> {dst} [{', '.join(attrs)}];")


def to_dot(diagram) -> str:
    """The diagram as Graphviz DOT text (the module docstring says what it shows)."""
    graph = graph_of(diagram)
    lines = [f"digraph {_quote(diagram.name)} {{", "  rankdir=LR;", "  graph [fontname=\"Helvetica\", fontsize=10];",
             "  node [shape=record, fontname=\"Helvetica\", fontsize=10];",
             "  edge [fontname=\"Helvetica\", fontsize=9];"]
    edges: list[str] = []
    _graph_dot(graph, "  ", lines, edges, {})
    return "\n".join(lines + edges + ["}"]) + "\n"


# -- draw -----------------------------------------------------------------------------------------


def graphviz_available() -> bool:
    """True when Graphviz's ``dot`` program is on PATH."""
    return shutil.which("dot") is not None


def _render_dot(dot: str, fmt: str) -> bytes:
    exe = shutil.which("dot")
    if exe is None:
        raise DiagramError("engine='graphviz' needs Graphviz's dot program on PATH (apt-get install graphviz, "
                           "brew install graphviz, or conda install graphviz); engine='matplotlib' needs nothing")
    done = subprocess.run([exe, f"-T{fmt}"], input=dot.encode("utf-8"), capture_output=True, timeout=120)
    if done.returncode != 0:
        raise DiagramError(f"dot -T{fmt} failed: {done.stderr.decode(errors='replace').strip()}")
    return done.stdout


def draw(diagram, path=None, *, engine: str = "auto"):
    """Draw ``diagram``: to ``path`` (``.svg``, ``.png`` or ``.pdf``; returns the path) or, without a
    path, as a matplotlib Figure.

    engine: ``"graphviz"`` (the ``dot`` program), ``"matplotlib"`` (a layered drawing of its own,
    needing nothing else), or ``"auto"``: Graphviz when ``dot`` is on PATH, else matplotlib.
    """
    if engine not in ("auto", "graphviz", "matplotlib"):
        raise DiagramError(f"engine must be 'auto', 'graphviz' or 'matplotlib', got {engine!r}")
    if engine == "auto":
        engine = "graphviz" if graphviz_available() else "matplotlib"
    fmt = None
    if path is not None:
        path = Path(path)
        fmt = path.suffix.lower().lstrip(".")
        if fmt not in ("svg", "png", "pdf"):
            raise DiagramError(f"draw: the file's extension must be .svg, .png or .pdf, got {path.name!r}")
    if engine == "graphviz":
        data = _render_dot(to_dot(diagram), fmt or "png")
        if path is not None:
            from .io import write_atomically

            write_atomically(path, lambda fh: fh.write(data))
            return path
        return _figure_of_png(data)
    fig = layered_figure(graph_of(diagram))
    if path is None:
        return fig
    from .io import write_atomically

    try:
        write_atomically(path, lambda fh: fig.savefig(fh, format=fmt, dpi=150))
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


def _figure_of_png(data: bytes):
    import io

    import matplotlib.pyplot as plt

    image = plt.imread(io.BytesIO(data), format="png")
    dpi = 96
    fig = plt.figure(figsize=(image.shape[1] / dpi, image.shape[0] / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(image)
    ax.set_axis_off()
    return fig
