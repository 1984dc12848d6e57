"""docs/results.md's generated tables against the committed summary files (issue 7).

The report's main table and its paired differences are parsed back, number by number, and
compared with docs/results/main/summary.json: a number edited by hand (or a stale table after a
rerun) fails here. Regenerate with ``cpt study --out docs/results --report docs/results.md
--render-only``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from services.experiments.study.tables import block, main_row

ROOT = Path(__file__).resolve().parents[2]
REPORT = ROOT / "docs" / "results.md"
SUMMARY = ROOT / "docs" / "results" / "main" / "summary.json"


def _rows(body: str) -> list[list[str]]:
    out = []
    for line in body.splitlines():
        if not line.startswith("| ") or line.startswith("|---"):
            continue
        cols = [c.strip() for c in line.strip().strip("|").split("|")]
        if cols[0] in ("field", "value"):
            continue
        out.append(cols)
    return out


def _num(text: str) -> float | None:
    return None if text == "–" else float(text.replace("%", "").strip())


def _close(shown: float | None, value: float | None, digits: int, scale: float = 1.0) -> bool:
    if value is None or shown is None:
        return shown is None and value is None
    return bool(abs(shown - scale * value) <= 0.5 * 10**-digits + 1e-9)


@pytest.fixture(scope="module")
def data() -> tuple[str, dict[str, Any]]:
    assert REPORT.exists(), "docs/results.md is committed"
    assert SUMMARY.exists(), "docs/results/main/summary.json is committed"
    return REPORT.read_text(), json.loads(SUMMARY.read_text())


def test_main_table_matches_summary_json_number_by_number(data: tuple[str, dict[str, Any]]) -> None:
    text, summary = data
    body = block(text, "main")
    assert body is not None, "docs/results.md has no <!-- study:main --> block"
    cells = {(c["field"], c["method"]): c for c in summary["cells"]}
    rows = _rows(body)
    assert {(r[0], r[1]) for r in rows} == set(cells)
    assert len(rows) == len(cells)
    for r in rows:
        c = cells[(r[0], r[1])]
        m = re.fullmatch(r"(–|[\d.]+ %) \((\d+)/(\d+)\)", r[3])
        assert m, r[3]
        assert int(r[2]) == c["runs"]
        assert (int(m.group(2)), int(m.group(3))) == (c["successes"], c["trackouts"])
        assert _close(_num(m.group(1)), c["sr"], 1, 100.0), (r, c["sr"])
        if c["sr_ci95"] is None:
            assert r[4] == "–"
        else:
            lo, hi = r[4].replace("%", "").split("–")
            assert _close(float(lo), c["sr_ci95"][0], 1, 100.0)
            assert _close(float(hi), c["sr_ci95"][1], 1, 100.0)
        assert _close(_num(r[6]), c["cys_mean"], 2)
        assert _close(_num(r[7]), c["cys_median"], 2)
        assert _close(_num(r[8]), c["rdo_mean"], 3)
        assert _close(_num(r[9]), c["rdo_median"], 3)
        assert _close(_num(r[10]), c["rdo_left_out_share"], 1, 100.0)
        assert _close(_num(r[11]), c["greedy_share"], 1, 100.0)
        assert [int(x) for x in r[12:15]] == [c["cut"], c["timeouts"], c["collisions"]]


def test_main_table_is_exactly_what_the_renderer_makes(data: tuple[str, dict[str, Any]]) -> None:
    text, summary = data
    body = block(text, "main")
    assert body is not None
    lines = [x for x in body.splitlines() if x.startswith("| ") and not x.startswith("| field")]
    assert lines == [main_row(c) for c in summary["cells"]]


def test_paired_differences_match_summary_json(data: tuple[str, dict[str, Any]]) -> None:
    text, summary = data
    body = block(text, "main_paired")
    assert body is not None
    paired = {(p["field"], p["a"], p["b"]): p for p in summary["paired"]}
    rows = _rows(body)
    assert rows
    for r in rows:
        a, b = (x.strip() for x in r[1].split("−"))
        p = paired[(r[0], a, b)]
        assert int(r[2]) == p["seeds"]
        assert _close(_num(r[3]), p["sr"]["diff"], 1, 100.0)
        lo, hi = (float(x) for x in r[4].split("…"))
        assert _close(lo, p["sr"]["ci95_lo"], 1, 100.0)
        assert _close(hi, p["sr"]["ci95_hi"], 1, 100.0)


HELDOUT = ROOT / "docs" / "results" / "heldout" / "summary.json"


@pytest.fixture(scope="module")
def heldout() -> tuple[str, dict[str, Any]]:
    assert HELDOUT.exists(), "docs/results/heldout/summary.json is committed (design §6.4)"
    return REPORT.read_text(), json.loads(HELDOUT.read_text())


def test_held_out_verdict_matches_the_family_recomputed_from_summary_json(
    heldout: tuple[str, dict[str, Any]],
) -> None:
    """Every number of the held-out verdict table, recomputed (Holm included) from the cells'
    sequence counts in docs/results/heldout/summary.json."""
    from services.experiments.study import learning

    text, summary = heldout
    body = block(text, "heldout_verdict")
    assert body is not None, "docs/results.md has no <!-- study:heldout_verdict --> block"
    family = {(r["field"], r["comparison"]): r for r in learning.family(summary)}
    rows = _rows(body)
    assert {(r[0], r[1]) for r in rows} == set(family)
    for r in rows:
        f = family[(r[0], r[1])]
        assert int(r[2]) == f["sequences"]
        assert _close(_num(r[3]), f["diff"], 1, 100.0)
        lo, hi = (float(x) for x in r[4].split("…"))
        assert _close(lo, f["ci95_lo"], 1, 100.0)
        assert _close(hi, f["ci95_hi"], 1, 100.0)
        assert _close(float(r[5]), f["p_le_0"], 4)
        assert _close(float(r[6]), f["p_holm"], 4)
        assert ("holds" in r[7] and "not" not in r[7]) == f["holds"]


def test_held_out_curves_match_summary_json(heldout: tuple[str, dict[str, Any]]) -> None:
    from services.experiments.study import learning

    text, summary = heldout
    body = block(text, "heldout_curves")
    assert body is not None
    want = {(r["field"], r["method"]): r for r in learning.curve_rows(summary)}
    rows = _rows(body)
    assert {(r[0], r[1]) for r in rows} == set(want)
    cells = {(c["field"], c["method"]): c for c in summary["cells"]}
    for r in rows:
        w, c = want[(r[0], r[1])], cells[(r[0], r[1])]
        assert int(r[2]) == w["sequences"]
        m = re.fullmatch(r"(–|[\d.]+ %) \((\d+)/(\d+)\)", r[3])
        assert m, r[3]
        assert (int(m.group(2)), int(m.group(3))) == (c["successes"], c["trackouts"])
        assert _close(_num(m.group(1)), c["sr"], 1, 100.0)
        assert _close(_num(r[4]), w["early"], 1, 100.0)
        assert _close(_num(r[5]), w["late"], 1, 100.0)
        assert _close(_num(r[6]), w["rise"]["diff"], 1, 100.0)
    by_index = _rows(block(text, "heldout_by_index") or "")
    assert len(by_index) == len(want)
    for r in by_index:
        curve = {p["index"]: p["sr"] for p in cells[(r[0], r[1])]["sr_by_index"]}
        assert [_num(x) for x in r[2:]] == [
            None if curve[i] is None else round(100.0 * curve[i]) for i in sorted(curve)
        ]
