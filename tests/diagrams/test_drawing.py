"""Pictures of diagrams: DOT text with every block and connection, drawings with Graphviz and without it.

``python -m tests.diagrams.test_drawing --write`` rewrites the README's picture
(docs/readme_loop.dot and docs/readme_loop.png) after a change to the drawing or the README's loop.
"""

import hashlib
import re
import shutil
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pydot
import pytest

from palpate.diagrams import Diagram

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
DOT_FILE = ROOT / "docs" / "readme_loop.dot"
PNG_FILE = ROOT / "docs" / "readme_loop.png"
HAS_DOT = shutil.which("dot") is not None


def readme_loop() -> Diagram:
    """The diagram of the README's first example, built by the README's own lines (up to its compile)."""
    text = README.read_text(encoding="utf-8")
    code = re.search(r"<!-- tested: twenty-lines -->\n```python\n(.*?)\n```", text, re.S).group(1)
    building = code.split("sim = d.compile()")[0]
    namespace = {}
    exec(compile(building, "README.md", "exec"), namespace)
    return namespace["d"]


def nested() -> Diagram:
    from palpate.blocks import Gain, MovingAverage, Sine, Sum, UnitDelay

    inner = Diagram(name="filter")
    inner.add("ma", MovingAverage(3))
    inner.add("k", Gain(2.0, sample_time=2e-3))
    inner.connect("ma.y", "k.u")
    inner.export_input("x", "ma.u")
    inner.export_output("y", "k.y")
    d = Diagram(dt=1e-3, name="outer")
    d.add("src", Sine(amplitude=[1.0, 2.0], frequency=5.0))
    d.add("add", Sum("+-"))
    d.add("filt", inner)
    d.add("delay", UnitDelay(width=None))
    d.connect("src.y", "add.u1")
    d.connect("add.y", "filt.x")
    d.connect("filt.y", "delay.u")
    d.connect("delay.y", "add.u2")
    d.export_output("out", "filt.y")
    return d


def _parsed(dot: str):
    (graph,) = pydot.graph_from_dot_data(dot)
    return graph


def _all_nodes(graph) -> dict:
    out = {n.get_name().strip('"'): n for n in graph.get_nodes() if n.get_name() not in ("node", "edge", "graph")}
    for sub in graph.get_subgraphs():
        out.update(_all_nodes(sub))
    return out


def _edges(graph) -> list[tuple[str, str, str]]:
    return [(e.get_source().replace('"', ""), e.get_destination().replace('"', ""), e.get("label").strip('"'))
            for e in graph.get_edges()]


def test_the_dot_text_has_every_block_and_connection_with_widths_and_periods():
    d = readme_loop()
    graph = _parsed(d.to_dot())
    nodes = _all_nodes(graph)
    assert set(nodes) == set(d.blocks)
    for name, block in d.blocks.items():
        label = nodes[name].get("label")
        assert f"{name}\\n{type(block).__name__}\\nT = 1 ms" in label
        for port in list(block.inputs) + list(block.outputs):
            assert f"<{port}>" in label
    edges = _edges(graph)
    assert sorted((s, t) for s, t, _ in edges) == sorted((f"{src.block}:{src.port}", f"{dst.block}:{dst.port}")
                                                         for dst, src in d.connections.items())
    assert {w for _, _, w in edges} == {"1"}
    feedback = [e for e in graph.get_edges() if e.get("style") == "dashed"]
    assert len(feedback) == 1 and feedback[0].get("constraint") == "false"  # the filter's path back to the sum


def test_nested_diagrams_are_clusters_with_their_exported_ports():
    graph = _parsed(nested().to_dot())
    (cluster,) = graph.get_subgraphs()
    assert cluster.get_name().strip('"') == "cluster_filt"
    inner = _all_nodes(cluster)
    assert set(inner) == {"filt/ma", "filt/k", "filt/input:x", "filt/output:y"}
    assert "T = 2 ms" in inner["filt/k"].get("label")
    assert "T = 1 ms" in inner["filt/ma"].get("label")  # inherits the outer period
    top = set(_all_nodes(graph)) - set(inner)
    assert top == {"src", "add", "delay", "output:out"}
    edges = {(s, t): w for s, t, w in _edges(graph)}
    assert edges[("add:y", "filt/input:x")] == "2"          # into the cluster through its exported input
    assert edges[("filt/input:x", "filt/ma:u")] == "2"
    assert edges[("filt/k:y", "filt/output:y")] == "2"
    assert edges[("filt/output:y", "delay:u")] == "2"        # inherited widths, resolved
    assert edges[("filt/output:y", "output:out")] == "2"
    dashed = [(e.get_source(), e.get_destination()) for e in graph.get_edges() if e.get("style") == "dashed"]
    assert dashed == [('"delay":"y"', '"add":"u2"')]


def test_an_incomplete_diagram_still_draws_with_unknown_widths():
    from palpate.blocks import Gain, Sum

    d = Diagram(dt=1e-3, name="open")
    d.add("k", Gain(2.0))
    d.add("s", Sum("++"))
    d.connect("k.y", "s.u1")  # k.u and s.u2 are not driven: it would not compile
    assert _edges(_parsed(d.to_dot())) == [("k:y", "s:u1", "?")]


def test_the_matplotlib_drawing_needs_no_graphviz(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from palpate.diagrams import drawing

    monkeypatch.setattr(drawing, "graphviz_available", lambda: False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no dot anywhere
    for d in (readme_loop(), nested()):
        fig = d.draw()
        assert isinstance(fig, Figure)
        texts = {t.get_text().split(":")[0] for t in fig.axes[0].texts}
        assert set(d.blocks) <= texts  # a nested diagram's box is titled "filt: Diagram, T = 1 ms inherited"
        png = d.draw(tmp_path / f"{d.name}.png")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        svg = d.draw(tmp_path / f"{d.name}.svg", engine="matplotlib").read_text()
        assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    with pytest.raises(Exception, match="needs Graphviz's dot program on PATH"):
        readme_loop().draw(tmp_path / "x.svg", engine="graphviz")
    with pytest.raises(Exception, match=r"extension must be \.svg, \.png or \.pdf"):
        readme_loop().draw(tmp_path / "x.gif")


@pytest.mark.skipif(not HAS_DOT, reason="Graphviz's dot is not on PATH")
def test_the_graphviz_drawing(tmp_path):
    d = nested()
    svg = d.draw(tmp_path / "n.svg", engine="graphviz").read_text()
    assert "<svg" in svg
    for title in ("src", "add", "delay", "filt/ma", "filt/k", "output:out"):
        assert f"<title>{title}</title>" in svg
    png = d.draw(tmp_path / "n.png")  # auto: dot is there
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fig = d.draw(engine="graphviz")
    assert fig.axes[0].images


def _png_dot_hash(path: Path) -> str | None:
    from PIL import Image

    with Image.open(path) as image:
        return image.text.get("dot-sha256")


def test_the_readme_picture_is_drawn_from_the_readme_loop():
    """docs/readme_loop.dot is what to_dot() gives for the README's loop, and the PNG beside it was drawn from it."""
    dot = readme_loop().to_dot()
    assert DOT_FILE.read_text(encoding="utf-8") == dot, "run python -m tests.diagrams.test_drawing --write"
    assert _png_dot_hash(PNG_FILE) == hashlib.sha256(dot.encode()).hexdigest(), \
        "the PNG was drawn from another DOT text; run python -m tests.diagrams.test_drawing --write"


def write_readme_picture() -> None:
    """Rewrite docs/readme_loop.dot and docs/readme_loop.png (Graphviz) from the README's loop."""
    from PIL import Image, PngImagePlugin

    from palpate.diagrams.drawing import _render_dot
    from palpate.diagrams.io import write_text_atomically

    dot = readme_loop().to_dot()
    write_text_atomically(DOT_FILE, dot)
    import io

    image = Image.open(io.BytesIO(_render_dot(dot, "png")))
    info = PngImagePlugin.PngInfo()
    info.add_text("dot-sha256", hashlib.sha256(dot.encode()).hexdigest())
    image.save(PNG_FILE, pnginfo=info)


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        write_readme_picture()
