"""Every committed part report (docs/results/<part>/report.md) is what report.py renders from
the part's committed summary.json: the report text, its number formats and intervals, unchanged."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from services.experiments.report import report_lines

RESULTS = Path(__file__).resolve().parents[3] / "docs" / "results"
PARTS = sorted(p.parent.name for p in RESULTS.glob("*/report.md"))
FIGURE = re.compile(r"^!\[([^\]]+)\]\(figures/\1\)$", re.MULTILINE)


def test_there_are_committed_parts() -> None:
    assert "main" in PARTS


@pytest.mark.parametrize("part", PARTS)
def test_report_renders_from_its_summary(part: str) -> None:
    text = (RESULTS / part / "report.md").read_text()
    summary = json.loads((RESULTS / part / "summary.json").read_text())
    title = text.splitlines()[0].removeprefix("# ")
    names = FIGURE.findall(text)
    assert "\n".join(report_lines(summary, names, title)) == text
