"""The layout shows the architecture: the engine and the generic blocks never import the paper's
packages, and no module imports itself through a circle (not even from inside a function).

The graph is read from the source with ``ast`` (every ``import`` and ``from ... import`` statement,
at any depth, relative ones resolved), so an import hidden in a function counts like any other;
only imports for type checkers (under ``if TYPE_CHECKING:``, never run) are left out.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("blocks", "diagrams", "plants")
PAPER = ("palpate.blocks.paper", "palpate.plants", "palpate.diagrams.exploration")
"""The paper's packages: its blocks, the simulated robot, sensor and tissue, and its experiments."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["palpate", *parts])


def _sources() -> dict[str, Path]:
    found = {}
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "__pycache__" not in path.parts:
                found[_module_name(path)] = path
    return found


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    if level == 0:
        return target or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _runtime_nodes(tree: ast.AST):
    """Every node of ``tree`` except the bodies of ``if TYPE_CHECKING:``."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))


def import_graph(sources: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """module -> the palpate modules it imports (a name imported from a package counts as its
    submodule when one of that name exists)."""
    sources = _sources() if sources is None else sources
    graph: dict[str, set[str]] = {}
    for module, path in sources.items():
        is_package = path.name == "__init__.py"
        edges: set[str] = set()
        for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(module, is_package, node.level, node.module)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in sources else base for a in node.names]
            else:
                continue
            edges.update(t for t in targets if t in sources and t != module)
        graph[module] = edges
    return graph


def _in(module: str, packages) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of more than one module (Tarjan), each as a closed cycle."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(_a_cycle(graph, set(component)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _a_cycle(graph, component: set[str]) -> list[str]:
    start = min(component)
    path, seen = [start], {start}
    while True:
        nxt = sorted(w for w in graph[path[-1]] if w in component)
        back = [w for w in nxt if w == start]
        if back and len(path) > 1:
            return path + [start]
        fresh = [w for w in nxt if w not in seen]
        if not fresh:
            i = path.index(nxt[0])
            return path[i:] + [nxt[0]]
        path.append(fresh[0])
        seen.add(fresh[0])


def test_nothing_outside_the_paper_packages_imports_from_them():
    graph = import_graph()
    offenders = sorted(f"{m} imports {t}" for m, targets in graph.items() if not _in(m, PAPER)
                       for t in targets if _in(t, PAPER))
    assert not offenders, "the engine and generic blocks must not import the paper's packages:\n" + "\n".join(offenders)


def test_the_generic_blocks_export_no_paper_block_and_the_engine_no_paper_name():
    import palpate.blocks as blocks
    import palpate.blocks.paper as paper
    import palpate.diagrams as diagrams

    for name in paper.__all__:
        assert name not in vars(blocks), f"palpate.blocks exports the paper's {name}"
    assert "sensor_chain" not in diagrams.__all__ and not hasattr(diagrams, "sensor_chain")


def test_a_moved_paper_block_says_where_it_went():
    with pytest.raises(ImportError, match=r"from palpate\.blocks\.paper import HybridForceMotion"):
        from palpate.blocks import HybridForceMotion  # noqa: F401
    import palpate.blocks as blocks

    with pytest.raises(AttributeError):
        blocks.NoSuchBlock


def test_no_package_attribute_shadows_its_submodule():
    """``import palpate.x.y as m`` gives the module y, never a function of x's __init__ named y."""
    import importlib
    import types

    shadowed = []
    for module in _sources():
        parent, _, last = module.rpartition(".")
        if parent in ("", "palpate") or last == "__main__":
            continue
        importlib.import_module(module)
        if not isinstance(getattr(importlib.import_module(parent), last), types.ModuleType):
            shadowed.append(module)
    assert not shadowed, f"package attributes hide these submodules: {shadowed}"


NAMED_LIKE_A_FUNCTION: set[str] = set()
"""Modules that still define a function of their own name (none: each was renamed, see the CHANGELOG)."""


def test_no_module_defines_a_function_or_class_of_its_own_name():
    """A function named like its module would be hidden by the submodule once that is imported."""
    same = []
    for module, path in _sources().items():
        last = module.rpartition(".")[2]
        names = {n.name for n in ast.parse(path.read_text(encoding="utf-8")).body
                 if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
        if last in names and module not in NAMED_LIKE_A_FUNCTION:
            same.append(module)
    assert not same, f"these modules define a function or class of their own name: {same}"


def test_the_exploration_functions_import_from_the_package():
    import subprocess
    import sys
    import types

    from palpate.diagrams.exploration import active_search, explore, follow_cleft, kernel_search, palpate

    for f in (kernel_search, active_search, explore, palpate, follow_cleft):
        assert isinstance(f, types.FunctionType), f
    code = ("import types\n"
            "import palpate.diagrams.exploration.kernel, palpate.diagrams.exploration.active\n"
            "import palpate.diagrams.exploration.pipeline, palpate.diagrams.exploration.cleft\n"
            "from palpate.diagrams.exploration import kernel_search, active_search, explore, palpate, follow_cleft\n"
            "assert all(isinstance(f, types.FunctionType) for f in (kernel_search, active_search, explore, palpate,"
            " follow_cleft))\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_no_import_circles():
    found = cycles(import_graph())
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_the_checks_see_what_they_should(tmp_path):
    for name, text in {"blocks/__init__.py": "", "blocks/a.py": "def f():\n    from .b import x\n",
                       "blocks/b.py": "from palpate.blocks import a\n",
                       "blocks/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import a\n",
                       "blocks/paper/__init__.py": "", "blocks/paper/p.py": "from ..a import f\n",
                       "diagrams/__init__.py": "", "diagrams/d.py": "from palpate.blocks.paper.p import g\n",
                       "plants/__init__.py": ""}.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        graph = import_graph(_sources())
    finally:
        ROOT = saved
    assert graph["palpate.blocks.a"] == {"palpate.blocks.b"}
    assert graph["palpate.blocks.b"] == {"palpate.blocks.a"}
    assert graph["palpate.blocks.c"] == set()
    assert graph["palpate.blocks.paper.p"] == {"palpate.blocks.a"}
    assert graph["palpate.diagrams.d"] == {"palpate.blocks.paper.p"}
    assert [sorted(set(c)) for c in cycles(graph)] == [["palpate.blocks.a", "palpate.blocks.b"]]


@pytest.mark.parametrize("module", ["palpate.diagrams", "palpate.diagrams.analysis", "palpate.blocks"])
def test_engine_packages_import_without_the_paper(module):
    import subprocess
    import sys

    code = (f"import sys, {module}\n"
            f"bad = sorted(m for m in sys.modules if m.startswith({PAPER!r}))\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
