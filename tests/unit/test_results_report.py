"""docs/results.md against the committed study files (issues 7 and 19).

The whole report is rendered again from docs/results/ (every ``<!-- study:NAME -->`` block and
every inline quote ``<!-- n:NAME -->...<!-- /n -->``, as ``cpt study --render-only`` does) and must
come out unchanged: a number edited by hand anywhere, in a table or in a sentence, or a stale
report after a rerun, fails here (and in .ci/run, which runs the command and ``git diff``). The
main table, its paired differences and the held-out tables are also parsed back, number by
number, against the summary files. Regenerate with ``cpt study --out docs/results --report
docs/results.md --render-only``.
"""

from __future__ import annotations

import difflib
import json
import re
from pathlib import Path
from typing import Any

import pytest

from services.experiments.study.parts import PLAN
from services.experiments.study.quotes import quotes
from services.experiments.study.tables import block, main_row, quote_names, render, rendered

ROOT = Path(__file__).resolve().parents[2]
REPORT = ROOT / "docs" / "results.md"
RESULTS = ROOT / "docs" / "results"
SUMMARY = RESULTS / "main" / "summary.json"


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


@pytest.fixture(scope="module")
def made() -> tuple[str, dict[str, list[str]], dict[str, str]]:
    """The committed report, and the blocks and quotes the committed study files make."""
    return REPORT.read_text(), render(RESULTS, PLAN), quotes(RESULTS, PLAN)


def _first_difference(a: str, b: str) -> str:
    diff = difflib.unified_diff(a.splitlines(), b.splitlines(), "docs/results.md", "rendered", n=1)
    return "\n".join(list(diff)[:12])


def test_the_whole_report_is_what_render_only_makes(
    made: tuple[str, dict[str, list[str]], dict[str, str]],
) -> None:
    text, blocks, quoted = made
    again = rendered(text, blocks, quoted)
    assert again == text, "docs/results.md differs from `cpt study --render-only`:\n" + (
        _first_difference(text, again)
    )


def test_every_block_and_quote_of_the_report_is_generated(
    made: tuple[str, dict[str, list[str]], dict[str, str]],
) -> None:
    """No block the renderer does not make, no quote name it does not know (a typo, a part
    whose files are missing): those would be left as typed, unchecked."""
    text, blocks, quoted = made
    names = re.findall(r"<!-- study:([a-z_0-9]+) -->", text)
    assert names
    assert len(names) == len(set(names))
    assert sorted(set(names) - set(blocks)) == []
    used = quote_names(text)
    assert len(used) >= 100, "the prose quotes its numbers through inline blocks"
    assert sorted(set(used) - set(quoted)) == []
    # every marker is well formed: each opening (bar the one quoted in `...` by the report's
    # introduction) is closed on its own line
    openings = len(re.findall(r"(?<!`)<!-- n:", text))
    assert openings == len(used) == len(re.findall(r"(?<!…)<!-- /n -->", text))


def _edit_number(text: str, start: int) -> str:
    """``text`` with the first number at or after ``start`` changed by one in its last digit."""
    m = re.compile(r"\d+(\.\d+)?").search(text, start)
    assert m is not None
    digits = m.group(0)
    last = str((int(digits[-1]) + 1) % 10)
    return text[: m.start()] + digits[:-1] + last + text[m.end() :]


@pytest.mark.parametrize(
    "where",
    [
        "<!-- study:part_paper_literal -->",  # the §9.3 table
        "<!-- n:heldout/M/vs/stay/diff -->",  # a number in §9.5's prose
        "<!-- n:heldout_paper/S/vtf/counts -->",  # §9.6's prose
        "<!-- study:paper_gate -->",  # §5.1's second table
        "<!-- study:part_main_cfd -->",  # §10.1, the main campaign in CFD air
        "<!-- study:cfd_sr -->",  # §10.2, both airs side by side
        "<!-- study:calibration_defaults -->",  # §11, the two default worlds scored
    ],
)
def test_a_number_edited_by_hand_is_caught(
    made: tuple[str, dict[str, list[str]], dict[str, str]], where: str
) -> None:
    text, blocks, quoted = made
    at = text.find(where)
    assert at >= 0, where
    # an inline quote's own text, or a table's first row under its header
    inline = where.startswith("<!-- n:")
    body = at + len(where) if inline else text.find("\n| ", text.find("\n|---", at))
    edited = _edit_number(text, body)
    assert edited != text
    assert rendered(edited, blocks, quoted) == text
