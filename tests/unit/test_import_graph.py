"""No module of protocol/, services/ or deploy/ imports itself through others (issue 10), and
only ``services/runtime`` imports zenoh (docs/runtime.md).

The graph is read from the source with ``ast``: one node per module (a package is its
``__init__``), one edge per import that runs, at the top of a module or inside a function;
imports under ``if TYPE_CHECKING:`` do not run and are left out. ``from pkg import name`` is an
edge to ``pkg`` (its ``__init__`` runs) and, where ``name`` is a submodule, to that module too:
so a package ``__init__`` that re-exports from a module which imports the package back is a
circle, and the cure is to import from the concrete module.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TREES = ("protocol", "services", "deploy")
# Benchmarks that measure bare zenoh-python as the baseline our adapter is compared with, and the
# flood that attacks as a raw client would, checked by a raw subscriber outside our adapter
# (docs/deploy.md, The 0xbc sample): the only zenoh imports outside services/runtime (bench/ is
# no part of the system, nothing imports it).
ZENOH_BASELINES = frozenset(
    {
        "bench/bus_latency.py",
        "bench/cycle_breakdown.py",
        "bench/handover_floor.py",
        "bench/cmd_flood.py",
    }
)


def modules(root: Path = ROOT) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for tree in TREES:
        for path in sorted((root / tree).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _running(body: Iterable[ast.stmt]) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements of ``body`` and of everything nested in it, bar TYPE_CHECKING."""
    for node in body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from _running(node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.stmt):
                yield from _running([child])
            elif isinstance(child, ast.ExceptHandler | ast.match_case):
                yield from _running(child.body)


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    mods = modules(root)
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        edges: set[str] = set()
        for node in _running(ast.parse(path.read_text(encoding="utf-8")).body):
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names if a.name in mods}
                continue
            base = here[: len(here) - node.level + 1] if node.level else []
            source = ".".join([*base, *([node.module] if node.module else [])])
            if source in mods:
                edges.add(source)
            edges |= {f"{source}.{a.name}" for a in node.names if f"{source}.{a.name}" in mods}
        edges.discard(name)
        graph[name] = edges
    return graph


def circles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_circles_are_found() -> None:
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_the_graph_sees_lazy_and_package_imports_but_not_type_checking_ones(
    tmp_path: Path,
) -> None:
    files = {
        "protocol/__init__.py": "from protocol.keys import Keys\n",
        "protocol/keys.py": "def f():\n    from protocol import codec\n",
        "protocol/codec.py": (
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from protocol.keys import Keys\n"
        ),
        "services/__init__.py": "",
        "services/a.py": "from .b import x\nimport protocol.codec\n",
        "services/b.py": "try:\n    import deploy\nexcept ImportError:\n    pass\n",
        "deploy/__init__.py": "",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    graph = import_graph(tmp_path)
    assert graph["protocol.keys"] == {"protocol", "protocol.codec"}
    assert graph["protocol.codec"] == set()
    assert graph["services.a"] == {"services.b", "protocol.codec"}
    assert graph["services.b"] == {"deploy"}
    assert circles(graph) == [["protocol", "protocol.keys"]]


def test_no_module_imports_itself_through_others() -> None:
    assert circles(import_graph()) == []


def zenoh_importers(root: Path = ROOT) -> set[str]:
    """Files of protocol/, services/, deploy/ and bench/ with any import of zenoh (TYPE_CHECKING
    ones too: an annotation in a zenoh type leaks it as surely as a call)."""
    out: set[str] = set()
    for tree in (*TREES, "bench"):
        for path in sorted((root / tree).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                    names = [node.module]
                else:
                    continue
                if any(n == "zenoh" or n.startswith("zenoh.") for n in names):
                    out.add(path.relative_to(root).as_posix())
    return out


def test_the_zenoh_rule_sees_every_kind_of_import(tmp_path: Path) -> None:
    files = {
        "services/runtime/bus.py": "import zenoh\n",
        "services/a.py": "def f():\n    from zenoh import Session\n",
        "services/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import zenoh.ext\n",
        "services/c.py": "import zenohlike\nfrom .zenoh import x\n",
        "deploy/d.py": "",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    assert zenoh_importers(tmp_path) == {
        "services/runtime/bus.py",
        "services/a.py",
        "services/b.py",
    }


def test_only_the_runtime_imports_zenoh() -> None:
    found = zenoh_importers()
    outside = {f for f in found if not f.startswith("services/runtime/")} - ZENOH_BASELINES
    assert outside == set(), "import zenoh only in services/runtime (docs/runtime.md)"
    assert found >= ZENOH_BASELINES  # a baseline that stopped importing zenoh leaves the list
