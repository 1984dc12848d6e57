"""The product describes itself, never the issues it was built from.

No README, doc, help text, message, docstring or comment outside the tests names an issue
("issue 7", "issues 6 and 7"): a reader of the repository has no such issues to look up.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
ISSUE = re.compile(r"\bissues? #?\d+", re.IGNORECASE)


def issue_mentions(text: str) -> list[str]:
    return [m.group(0) for m in ISSUE.finditer(text)]


def test_no_issue_numbers_outside_the_tests() -> None:
    names = subprocess.run(
        ["git", "ls-files", "*.md", "*.py", "*.toml", "*.txt"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    found = {
        n: hits
        for n in names
        if not n.startswith("tests/")
        and (ROOT / n).exists()
        and (hits := issue_mentions((ROOT / n).read_text(encoding="utf-8")))
    }
    assert found == {}


def test_the_pattern_sees_the_forms_used() -> None:
    assert issue_mentions('help="the study of issue 7"') == ["issue 7"]
    assert issue_mentions("(Issue 12: ...) and issues 6") == ["Issue 12", "issues 6"]
    assert issue_mentions("no tissue 3 here, an issue of timing") == []
