"""The package map of docs/contracts.md (docs/tools/package_map.py): no import cycle, and the
tracker service depends on the wire and the runtime alone (design §7.3: experiments live apart)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[3]


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("package_map", ROOT / "docs/tools/package_map.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["package_map"] = module
    spec.loader.exec_module(module)
    return module


package_map = _tool()


def test_the_map_sees_every_package_and_resolves_relative_imports(tmp_path: Path) -> None:
    graph = package_map.package_graph(by_name=False)
    for pkg in (
        "protocol",
        "services.runtime",
        "services.world_sim",
        "services.robot_agent",
        "services.vt_store",
        "services.tracker",
        "deploy",
    ):
        assert pkg in graph
    assert "protocol" in graph["services.runtime"]
    # A toy tree: a relative import inside a function is found and folded into its package.
    (tmp_path / "protocol").mkdir()
    (tmp_path / "protocol/__init__.py").write_text("")
    (tmp_path / "services/runtime").mkdir(parents=True)
    (tmp_path / "services/__init__.py").write_text("")
    (tmp_path / "services/runtime/__init__.py").write_text("")
    (tmp_path / "services/runtime/bus.py").write_text(
        "def f():\n    from ..seeding import robot_rng\n    return robot_rng\n"
    )
    (tmp_path / "deploy").mkdir()
    (tmp_path / "deploy/__init__.py").write_text("NAME = 'services.runtime.bus'\n")
    toy = package_map.package_graph(tmp_path)
    assert toy["services.runtime"] == {"services.seeding"}
    assert toy["deploy"] == {"services.runtime"}  # by name
    assert package_map.package_graph(tmp_path, by_name=False)["deploy"] == set()


def test_cycles_are_found() -> None:
    assert package_map.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert package_map.cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_packages() -> None:
    assert package_map.cycles(package_map.package_graph(by_name=False)) == []


def test_tracker_depends_on_protocol_and_runtime_alone() -> None:
    deps = package_map.package_graph()["services.tracker"]
    assert deps <= {"protocol", "services.runtime"}, sorted(deps)


def test_the_block_in_docs_contracts_is_current() -> None:
    text = (ROOT / "docs/contracts.md").read_text(encoding="utf-8")
    assert package_map.block() in text, "run: python docs/tools/package_map.py --write"
