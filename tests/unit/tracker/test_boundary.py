"""The tracker service depends on protocol/ and services/runtime/ only (issue 10, item 1).

Read from the source (no import): every ``import`` / ``from ... import`` of services/tracker/ names
the standard library, a third-party package, ``protocol``, ``services.runtime`` or the tracker
itself; experiments, the agent, the world and the store are never imported from here.
"""

from __future__ import annotations

import ast
from pathlib import Path

TRACKER = Path(__file__).resolve().parents[3] / "services" / "tracker"
OURS = ("protocol", "services", "deploy", "bench")
ALLOWED = ("protocol", "services.runtime", "services.tracker")


def imported(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_tracker_imports_only_protocol_and_runtime() -> None:
    files = sorted(TRACKER.glob("*.py"))
    assert files
    bad = {
        f"{path.name}: {name}"
        for path in files
        for name in imported(path)
        if name.split(".")[0] in OURS
        and not any(name == a or name.startswith(a + ".") for a in ALLOWED)
    }
    assert not bad, sorted(bad)
