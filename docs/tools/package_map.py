"""The package map of docs/contracts.md: which of the project's packages imports which.

Walks every module of ``protocol``, ``services`` and ``deploy`` with ``ast`` (imports inside
functions count too: a lazy import is still a dependency) and folds modules into the packages
below. A string literal that is exactly the dotted name of one of our modules (what
``importlib.import_module`` or ``python -m`` is given) is a dependency by name: drawn dashed. Prints an ASCII table and a mermaid graph; ``tests/unit/docs/test_package_map.py`` asserts
that the graph has no cycle and that the tracker depends on the wire and the runtime alone.

    python docs/tools/package_map.py            # ASCII table, and any cycle on stderr
    python docs/tools/package_map.py --mermaid  # the graph as a mermaid flowchart
    python docs/tools/package_map.py --write    # renew the block of docs/contracts.md
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# Longest prefix wins; order is the order of the printed table (wire first, shells last).
PACKAGES = (
    "protocol",
    "services.seeding",
    "services.runtime",
    "services.world_sim",
    "services.vt_store",
    "services.robot_agent",
    "services.tracker",
    "services.experiments",
    "services.research",
    "deploy",
)
TOP = ("protocol", "services", "deploy")
CONTRACTS = ROOT / "docs" / "contracts.md"
BEGIN, END = "<!-- package-map -->", "<!-- /package-map -->"


def package_of(module: str) -> str | None:
    """The package a dotted module name belongs to, or None when it is not one of ours."""
    best = None
    for pkg in PACKAGES:
        inside = module == pkg or module.startswith(pkg + ".")
        if inside and (best is None or len(pkg) > len(best)):
            best = pkg
    return best


def modules(root: Path = ROOT) -> Iterator[tuple[str, Path]]:
    """(dotted name, path) of every module under the top-level packages."""
    for top in TOP:
        for path in sorted((root / top).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            yield ".".join(parts), path


def named(path: Path, known: set[str]) -> Iterator[str]:
    """Our module names a module holds as string literals (dynamic imports, child processes)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in known:
            yield node.value


def imported(module: str, path: Path) -> Iterator[str]:
    """Dotted names a module imports (relative imports resolved against its package)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                stem = ".".join([*base, node.module] if node.module else base)
            else:
                stem = node.module or ""
            yield stem
            # ``from services import seeding`` names a module, not an attribute.
            yield from (f"{stem}.{alias.name}" for alias in node.names)


def package_graph(root: Path = ROOT, by_name: bool = True) -> dict[str, set[str]]:
    """Package -> the other packages it imports (and, with ``by_name``, names as modules)."""
    graph: dict[str, set[str]] = {}
    found = list(modules(root))
    known = {module for module, _ in found}
    for module, path in found:
        src = package_of(module)
        if src is None:
            continue
        deps = graph.setdefault(src, set())
        names = list(imported(module, path))
        if by_name:
            names += named(path, known)
        for name in names:
            dst = package_of(name)
            if dst is not None and dst != src:
                deps.add(dst)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary cycle found by depth-first search (each reported once per entry point)."""
    found: list[list[str]] = []
    seen: set[frozenset[str]] = set()

    def visit(node: str, path: list[str]) -> None:
        for nxt in sorted(graph.get(node, ())):
            if nxt in path:
                loop = path[path.index(nxt) :]
                if frozenset(loop) not in seen:
                    seen.add(frozenset(loop))
                    found.append([*loop, nxt])
            elif len(path) < len(graph) + 1:
                visit(nxt, [*path, nxt])

    for start in sorted(graph):
        visit(start, [start])
    return found


def ascii_table(graph: dict[str, set[str]], imports: dict[str, set[str]]) -> str:
    """One line per package; a dependency by name only is marked with ``*``."""
    order = [p for p in PACKAGES if p in graph]
    width = max(len(p) for p in order)
    lines = [f"{'package'.ljust(width)}  imports (* by name only: importlib, python -m)"]
    for pkg in order:
        deps = [p + ("" if p in imports[pkg] else "*") for p in PACKAGES if p in graph[pkg]]
        lines.append(f"{pkg.ljust(width)}  {', '.join(deps) or '-'}")
    return "\n".join(lines)


def mermaid(graph: dict[str, set[str]], imports: dict[str, set[str]]) -> str:
    """A mermaid flowchart: solid arrows import, dashed ones name a module."""
    order = [p for p in PACKAGES if p in graph]
    ids = {p: p.replace(".", "_") for p in order}
    lines = ["graph TD", *(f"    {ids[p]}[{p}]" for p in order)]
    for pkg in order:
        for dep in (p for p in PACKAGES if p in graph[pkg]):
            arrow = "-->" if dep in imports[pkg] else "-.->"
            lines.append(f"    {ids[pkg]} {arrow} {ids[dep]}")
    return "\n".join(lines)


def block(root: Path = ROOT) -> str:
    """The generated block of docs/contracts.md, markers included."""
    graph = package_graph(root)
    imports = package_graph(root, by_name=False)
    return "\n".join(
        [
            BEGIN,
            "```",
            ascii_table(graph, imports),
            "```",
            "",
            "```mermaid",
            mermaid(graph, imports),
            "```",
            END,
        ]
    )


def renew(text: str, new_block: str) -> str:
    """``text`` with its package-map block replaced by ``new_block``."""
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + new_block + tail


def main(argv: list[str]) -> int:
    graph = package_graph()
    imports = package_graph(by_name=False)
    if "--write" in argv:
        CONTRACTS.write_text(
            renew(CONTRACTS.read_text(encoding="utf-8"), block()), encoding="utf-8"
        )
    print(mermaid(graph, imports) if "--mermaid" in argv else ascii_table(graph, imports))
    loops = cycles(imports)
    for loop in loops:
        print("import cycle: " + " -> ".join(loop), file=sys.stderr)
    for loop in cycles(graph):
        if loop not in loops:
            print("cycle by name (not an import): " + " -> ".join(loop), file=sys.stderr)
    return 1 if loops else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
