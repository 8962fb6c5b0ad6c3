"""The graph of a picture (:class:`Node`, :class:`Edge`, :class:`Graph`; made by
:func:`palpate.diagrams.drawing.graph_of`) and its matplotlib drawing, which needs no Graphviz.

Layout, per diagram level (a nested diagram is laid out first and drawn as a box
holding its own drawing):

1. columns: the longest path from a source over the edges that are not feedback
   edges; the level's exported inputs in the first column, its exported outputs
   in the last;
2. order within a column: four sweeps of the barycentre rule (each node placed at
   the mean row of its neighbours in the column before, then after);
3. positions: columns left to right, each as wide as its widest box; boxes stacked
   in a column and the column centred;
4. edges: a forward edge is a cubic curve from an output port (a box's right side)
   to an input port (the left side); a feedback edge leaves to the right, runs
   back along a lane of its own below the level's boxes and enters from the left.

Lengths are in inches (8-point text).
"""

from __future__ import annotations

from dataclasses import dataclass, field

FEEDBACK_COLOUR = "#b22222"
"""The colour of feedback edges, in both pictures."""


@dataclass
class Node:
    """One box of a picture: a block, a nested diagram, or an exported port."""

    id: str                       # unique over the whole picture: "ctrl/pid", "ctrl/input:u"
    name: str
    kind: str                     # "block", "diagram", "input", "output"
    title: list[str]
    inputs: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    child: "Graph | None" = None


@dataclass
class Edge:
    source: tuple[str, str]       # (node id, output port)
    target: tuple[str, str]       # (node id, input port)
    width: str
    feedback: bool = False


@dataclass
class Graph:
    """One diagram's nodes and edges; a nested diagram is a node with a child graph."""

    name: str
    nodes: list[Node]
    edges: list[Edge]


CHAR = 0.075          # width of a character of 8-point text, in
LINE = 0.17           # height of a line of text, in
PORT = 0.2            # vertical spacing of ports, in
PAD = 0.12            # padding inside a box, in
COLUMN_GAP = 0.75     # between columns, in
ROW_GAP = 0.3         # between boxes of a column, in
LANE = 0.16           # between feedback lanes, in
TITLE = 0.3           # height of a nested diagram's title, in
WAYPOINT = 0.06       # the height a long edge takes in each column it crosses, in


@dataclass
class _Box:
    node: Node
    w: float
    h: float
    x: float = 0.0
    y: float = 0.0                                     # top left, y down
    inner: "_Level | None" = None
    port_y: dict = field(default_factory=dict)         # ("in" | "out", port) -> y offset from the top

    def port(self, side: str, name: str) -> tuple[float, float]:
        return (self.x if side == "in" else self.x + self.w), self.y + self.port_y[(side, name)]


@dataclass
class _Level:
    graph: Graph
    boxes: dict
    w: float
    h: float
    lanes: list = field(default_factory=list)          # (edge, lane y)
    routes: dict = field(default_factory=dict)         # id(edge) -> waypoint box ids


def _text_width(lines) -> float:
    return max((len(t) for t in lines), default=0) * CHAR


def _box(node: Node) -> _Box:
    if node.kind in ("input", "output"):
        box = _Box(node, _text_width(node.title) + 2 * PAD + 0.1, LINE + 2 * PAD * 0.6)
        side = "out" if node.kind == "input" else "in"
        box.port_y[(side, node.outputs[0] if node.kind == "input" else node.inputs[0])] = box.h / 2
        return box
    if node.kind == "diagram":
        inner = _layout(node.child)
        box = _Box(node, inner.w + 2 * PAD, inner.h + TITLE + PAD, inner=inner)
        for p in node.inputs:
            b = inner.boxes[f"{node.id}/input:{p}"]
            box.port_y[("in", p)] = TITLE + b.y + b.h / 2
        for p in node.outputs:
            b = inner.boxes[f"{node.id}/output:{p}"]
            box.port_y[("out", p)] = TITLE + b.y + b.h / 2
        return box
    ports = max(len(node.inputs), len(node.outputs), 1)
    labels = (max((len(p) for p in node.inputs), default=0) + max((len(p) for p in node.outputs), default=0)) * CHAR
    h = max(len(node.title) * LINE + 2 * PAD, ports * PORT + PAD)
    box = _Box(node, _text_width(node.title) + labels + 3 * PAD, h)
    for side, names in (("in", node.inputs), ("out", node.outputs)):
        for i, p in enumerate(names):
            box.port_y[(side, p)] = h * (i + 1) / (len(names) + 1)
    return box


def _layout(graph: Graph) -> _Level:
    boxes = {n.id: _box(n) for n in graph.nodes}
    ids = [n.id for n in graph.nodes]
    forward = [e for e in graph.edges if not e.feedback]
    column = {nid: 0 for nid in ids}
    for _ in range(len(ids)):
        changed = False
        for e in forward:
            s, t = e.source[0], e.target[0]
            if column[t] < column[s] + 1:
                column[t] = column[s] + 1
                changed = True
        if not changed:
            break
    inner_last = max((column[n.id] for n in graph.nodes if n.kind != "output"), default=0)
    for n in graph.nodes:
        if n.kind == "input":
            column[n.id] = 0
        elif n.kind == "output":
            column[n.id] = inner_last + 1
    n_columns = max(column.values(), default=0) + 1
    routes: dict[int, list[str]] = {}                  # a long edge's chain of waypoints, one per column crossed
    chained = []
    for e in forward:
        s, t = e.source[0], e.target[0]
        hops = [s]
        for c in range(column[s] + 1, column[t]):
            wid = f"~{len(boxes)}"
            boxes[wid] = _Box(None, 0.0, WAYPOINT)
            column[wid] = c
            ids.append(wid)
            hops.append(wid)
        routes[id(e)] = hops[1:]
        chained.extend(zip(hops, hops[1:] + [t]))
    columns = [[nid for nid in ids if column[nid] == c] for c in range(n_columns)]
    neighbours = {nid: ([], []) for nid in ids}
    for s, t in chained:
        neighbours[t][0].append(s)
        neighbours[s][1].append(t)
    for sweep in range(4):
        rank = {nid: i for col in columns for i, nid in enumerate(col)}
        before = sweep % 2 == 0
        for c in (range(1, n_columns) if before else range(n_columns - 2, -1, -1)):
            def centre(nid, c=c):
                near = [rank[m] for m in neighbours[nid][0 if before else 1] if column[m] == c + (-1 if before else 1)]
                return sum(near) / len(near) if near else rank[nid]
            columns[c].sort(key=centre)
            for i, nid in enumerate(columns[c]):
                rank[nid] = i
    heights = [sum(boxes[n].h for n in col) + ROW_GAP * max(len(col) - 1, 0) for col in columns]
    tallest = max(heights, default=0.0)
    x = 0.0
    for c, col in enumerate(columns):
        width = max((boxes[n].w for n in col), default=0.0)
        y = (tallest - heights[c]) / 2
        for nid in col:
            b = boxes[nid]
            if b.node is None:
                b.w = width
            b.x, b.y = x + (width - b.w) / 2, y
            y += b.h + ROW_GAP
        x += width + COLUMN_GAP
    level = _Level(graph, boxes, max(x - COLUMN_GAP, 0.0) + 0.3, tallest, routes=routes)
    for i, e in enumerate(e for e in graph.edges if e.feedback):
        level.lanes.append((e, tallest + LANE * (i + 1)))
    level.h = tallest + LANE * (len(level.lanes) + (1 if level.lanes else 0))
    return level


def _draw_level(ax, level: _Level, dx: float, dy: float, all_boxes: dict) -> None:
    from matplotlib.patches import FancyBboxPatch

    for box in level.boxes.values():
        box.x += dx
        box.y += dy
        if box.node is not None:
            all_boxes[box.node.id] = box
    for box in level.boxes.values():
        node = box.node
        if node is None:
            continue
        if node.kind == "diagram":
            ax.add_patch(FancyBboxPatch((box.x, box.y), box.w, box.h, boxstyle="round,pad=0,rounding_size=0.08",
                                        fc="#f6f6f6", ec="#7f7f7f", lw=0.8, zorder=0))
            ax.text(box.x + PAD, box.y + TITLE / 2, f"{node.title[0]}: {node.title[1]}", va="center", ha="left",
                    fontsize=8, fontweight="bold", color="#404040")
            _draw_level(ax, box.inner, box.x + PAD, box.y + TITLE, all_boxes)
            continue
        port_node = node.kind in ("input", "output")
        ax.add_patch(FancyBboxPatch((box.x, box.y), box.w, box.h,
                                    boxstyle=f"round,pad=0,rounding_size={box.h / 2 if port_node else 0.04}",
                                    fc="#e8eef7" if port_node else "white", ec="#333333", lw=0.8, zorder=2))
        if port_node:
            ax.text(box.x + box.w / 2, box.y + box.h / 2, node.name, ha="center", va="center", fontsize=8, zorder=3)
            continue
        top = box.y + (box.h - len(node.title) * LINE) / 2 + LINE / 2
        for i, line in enumerate(node.title):
            ax.text(box.x + box.w / 2, top + i * LINE, line, ha="center", va="center", zorder=3,
                    fontsize=8, fontweight="bold" if i == 0 else "normal", color="#000000" if i == 0 else "#555555")
        for (side, name), y in box.port_y.items():
            x = box.x + 0.04 if side == "in" else box.x + box.w - 0.04
            ax.text(x, box.y + y, name, ha="left" if side == "in" else "right", va="center", fontsize=6.5,
                    color="#1f4e9a", zorder=3)
    for e in level.graph.edges:
        _draw_edge(ax, e, all_boxes, dy, dict((id(f), lane) for f, lane in level.lanes), level)


def _draw_edge(ax, e, boxes, dy, lanes, level) -> None:
    from matplotlib.patches import FancyArrowPatch
    from matplotlib.path import Path as MplPath

    x0, y0 = boxes[e.source[0]].port("out", e.source[1])
    x1, y1 = boxes[e.target[0]].port("in", e.target[1])
    if e.feedback:
        lane = lanes[id(e)] + dy
        out, back = x0 + 0.18, x1 - 0.18
        verts = [(x0, y0), (out, y0), (out, lane), (back, lane), (back, y1), (x1, y1)]
        codes = [MplPath.MOVETO] + [MplPath.LINETO] * 5
        style = dict(color=FEEDBACK_COLOUR, linestyle=(0, (4, 2)))
        label_at = ((out + back) / 2, lane)
    else:
        points = [(x0, y0)]
        for wid in level.routes.get(id(e), []):
            b = level.boxes[wid]
            points += [(b.x, b.y + b.h / 2), (b.x + b.w, b.y + b.h / 2)]
        points.append((x1, y1))
        verts, codes = [points[0]], [MplPath.MOVETO]
        for i in range(0, len(points) - 1, 2):
            (a, ya), (b, yb) = points[i], points[i + 1]
            bend = max(0.12, (b - a) / 2)
            verts += [(a + bend, ya), (b - bend, yb), (b, yb)]
            codes += [MplPath.CURVE4] * 3
            if i + 2 < len(points):
                verts.append(points[i + 2])
                codes.append(MplPath.LINETO)
        style = dict(color="#333333")
        label_at = (x0 + 0.1, y0)
    ax.add_patch(FancyArrowPatch(path=MplPath(verts, codes), arrowstyle="-|>", mutation_scale=7, lw=0.8,
                                 shrinkA=0, shrinkB=0, zorder=1, **style))
    ax.text(label_at[0], label_at[1] - 0.05, e.width, fontsize=6.5, ha="left" if not e.feedback else "center",
            va="bottom", color=style["color"], zorder=3)


def layered_figure(graph: Graph):
    """A matplotlib Figure of ``graph`` laid out by the rules of the module docstring."""
    import matplotlib.pyplot as plt

    level = _layout(graph)
    margin = 0.3
    w, h = level.w + 2 * margin, level.h + 2 * margin + TITLE
    fig = plt.figure(figsize=(max(w, 2.0), max(h, 1.0)))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-margin, max(w, 2.0) - margin)
    ax.set_ylim(max(h, 1.0) - margin - TITLE, -margin - TITLE)
    ax.set_axis_off()
    ax.text(0, -TITLE / 2, graph.name, fontsize=9, fontweight="bold", va="center", ha="left")
    _draw_level(ax, level, 0.0, 0.0, {})
    return fig
