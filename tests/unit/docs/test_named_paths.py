"""Every repository path the docs and the code's docstrings name exists.

A path is a word starting with one of the repository's top-level directories (``services/...``,
``docs/...``); a Markdown link is resolved against its file's directory. A path ending in a
pattern (``docs/figures/world_*.png``, ``trajectory_<field>.png``) must match something.
Test files are left out: they name paths of toy trees they build themselves.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
TOP = r"(?:protocol|services|deploy|docs|bench|tests|\.ci)"
PATH = re.compile(r"(?<![\w./<>{}-])(" + TOP + r"/[\w./-]*\w)([*<{]?)")
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")
# Made when the code runs (numba's cache), not kept in the repository.
GENERATED = {"services/world_sim/__pycache__"}


def _files() -> list[str]:
    names = subprocess.run(
        ["git", "ls-files", "README.md", "docs/*.md", "*.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return [n for n in names if not n.startswith("tests/") and (ROOT / n).exists()]


def missing_paths(name: str, text: str) -> list[str]:
    """The repository paths ``text`` (the file ``name``) names that do not exist."""
    out = []
    for m in PATH.finditer(text):
        path, pattern = m.group(1).rstrip("."), m.group(2)
        if path in GENERATED:
            continue
        found = any(ROOT.glob(path + "*")) if pattern else (ROOT / path).exists()
        if not found:
            out.append(path)
    if name.endswith(".md"):
        for m in LINK.finditer(text):
            target = m.group(1)
            if (
                not re.match(r"[a-z]+:", target)
                and not (ROOT / name).parent.joinpath(target).exists()
            ):
                out.append(target)
    return out


def test_every_named_path_exists() -> None:
    files = _files()
    assert "README.md" in files
    assert "docs/design.md" in files
    bad = {n: p for n in files if (p := missing_paths(n, (ROOT / n).read_text(encoding="utf-8")))}
    assert bad == {}


def test_the_check_finds_a_missing_path_and_a_broken_link() -> None:
    text = (
        "see services/research/envs and `docs/design.md`, [map](deploy.md#x), "
        "[gone](nowhere.md), docs/figures/world_*.png, services/nothing_*.py"
    )
    assert missing_paths("docs/x.md", text) == [
        "services/research/envs",
        "services/nothing_",
        "nowhere.md",
    ]
