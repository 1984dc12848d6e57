"""Every design citation resolves: the repository stands alone (issue 10 item 6).

Code and docs cite docs/design.md by section ("design §3.5", or a link to ``design.md#s3.5``);
each cited section must exist, and no citation of a document outside the repository (the
requirements it was built from: a SPEC, an ARCHITECTURE page, research notes) may remain.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
DESIGN = ROOT / "docs" / "design.md"
CITE = re.compile(r"design §(\d+(?:\.\d+)*)")
LINK = re.compile(r"design\.md#(s[\d.]+)")
OUTSIDE = re.compile(r"SPEC \d|SPEC\.md|ARCHITECTURE|notes/zenoh|notes/plume|/work/shared")


def _tracked() -> dict[str, str]:
    names = subprocess.run(
        ["git", "ls-files", "*.py", "*.md", "*.toml"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    this = Path(__file__).resolve().relative_to(ROOT).as_posix()
    return {
        n: (ROOT / n).read_text(encoding="utf-8")
        for n in names
        if n != this and (ROOT / n).exists()
    }


def _sections() -> set[str]:
    return set(re.findall(r'<a id="s([\d.]+)"></a>', DESIGN.read_text(encoding="utf-8")))


def test_design_has_the_sections_the_code_was_numbered_by() -> None:
    # One-to-one with the numbering the citations were rewritten from.
    for n in (
        "1",
        "2",
        "3",
        "3.1",
        "3.2",
        "3.3",
        "3.4",
        "3.5",
        "3.6",
        "3.7",
        "4",
        "5",
        "6",
        "6.1",
        "6.2",
        "6.3",
        "6.4",
    ):
        assert n in _sections(), n


def test_every_design_citation_resolves() -> None:
    sections = _sections()
    missing = {
        (name, n)
        for name, text in _tracked().items()
        for n in [*CITE.findall(text), *(a[1:] for a in LINK.findall(text))]
        if n not in sections
    }
    assert not missing, sorted(missing)


def test_no_citation_of_a_file_outside_the_repository() -> None:
    found = sorted(
        f"{name}:{i}: {line.strip()}"
        for name, text in _tracked().items()
        for i, line in enumerate(text.splitlines(), 1)
        if OUTSIDE.search(line)
    )
    assert not found, "\n".join(found)
