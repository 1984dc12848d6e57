"""Keys only from ``protocol.keys``: no module outside ``protocol/`` splits a key on ``/`` or
writes a ``<root>/v1/...`` string (docs/contracts.md). Checked on the syntax tree, so docstrings
and comments may still show key layouts."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
CHECKED = ("services", "deploy", "bench")
SPLITTERS = {"split", "rsplit", "partition", "rpartition"}
# Modules that own another layout than ours, so they split on "/" by right: rmw_zenoh's key
# expressions and liveliness tokens (docs/ros2.md), and ROS type names ``pkg/msg/Name``. They may
# still write no ``<root>/v1/...`` string.
OTHER_LAYOUTS = {"services/ros2/rmw_zenoh.py", "services/ros2/typestore.py"}


def _sources() -> list[Path]:
    return sorted(p for d in CHECKED for p in (REPO / d).rglob("*.py"))


def _violations(tree: ast.AST, *, may_split: bool = False) -> list[str]:
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    out = []
    for node in ast.walk(tree):
        if (
            not may_split
            and isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in SPLITTERS
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and node.args[0].value == "/"
        ):
            out.append(f"line {node.lineno}: .{node.func.attr}('/')")
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and id(node) not in docstrings
            and ("/v1/" in node.value or node.value.startswith("v1/"))
        ):
            out.append(f"line {node.lineno}: key string {node.value!r}")
    return out


def test_the_check_catches_what_it_forbids() -> None:
    bad = 'def f(key):\n    """<root>/v1/alive is fine here."""\n    return key.rsplit("/", 1)[-1], "cpt/v1/x"\n'
    assert len(_violations(ast.parse(bad))) == 2


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(REPO)))
def test_no_key_strings_or_key_splitting_outside_protocol(path: Path) -> None:
    may_split = str(path.relative_to(REPO)) in OTHER_LAYOUTS
    assert _violations(ast.parse(path.read_text(), str(path)), may_split=may_split) == []


def test_the_other_layouts_exist() -> None:
    assert all((REPO / p).is_file() for p in OTHER_LAYOUTS)
