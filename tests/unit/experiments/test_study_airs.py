"""The study in two airs (services/experiments/study/airs.py): each side of a table is what its
own summary says, and a difference between the airs shows in its column only."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from services.experiments.findings import findings
from services.experiments.study import airs
from services.experiments.study.learning import family

RESULTS = Path(__file__).resolve().parents[3] / "docs" / "results"


def _load(part: str) -> dict[str, Any]:
    return json.loads((RESULTS / part / "summary.json").read_text())  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def main() -> dict[str, Any]:
    return _load("main")


def _cols(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_findings_beside_gives_each_summary_its_own_verdicts(main: dict[str, Any]) -> None:
    other = copy.deepcopy(main)
    # VTF in S never re-contacts in the second summary: "VTF beats BUS and rBUS" is reversed
    # there, and so is "learning beats stay" (findings recompute from the per-run counts);
    # "cVTF highest" already does not hold in the first
    for c in other["cells"]:
        if (c["field"], c["method"]) == ("S", "vtf"):
            c["successes_per_run"] = [0] * len(c["successes_per_run"])
    lines = airs.findings_beside([("kinematic air", main), ("CFD air", other)])
    rows = [_cols(x) for x in lines[2:]]
    assert [r[0] for r in rows] == [f.claim for f in findings(main)]
    assert [r[2] for r in rows] == [f"**{f.verdict}**" for f in findings(main)]
    assert [r[3] for r in rows] == [f"**{f.verdict}**" for f in findings(other)]
    changed = [r[0] for r in rows if r[2] != r[3]]
    assert changed == [
        "VTF beats BUS and rBUS in S and N",
        "learning beats the stay control (design §3.7; not in the paper)",
    ]


def test_paired_beside_reads_each_air_from_its_own_pairs(main: dict[str, Any]) -> None:
    other = copy.deepcopy(main)
    for p in other["paired"]:
        p["sr"] = {**p["sr"], "diff": p["sr"]["diff"] + 0.01}
    rows = [_cols(x) for x in airs.paired_beside(main, other)[2:]]
    assert rows, "the claim pairs are in the main campaign"
    want = {(p["field"], f"{p['a']} − {p['b']}"): p["sr"]["diff"] for p in main["paired"]}
    for f, ab, kin, cfd in rows:
        k, c = float(kin.split()[0]), float(cfd.split()[0])
        assert k == pytest.approx(100 * want[(f, ab)], abs=0.051)
        assert c == pytest.approx(k + 1.0, abs=0.11)


def test_sr_beside_has_every_cell_of_both_airs(main: dict[str, Any]) -> None:
    rows = [_cols(x) for x in airs.sr_beside(main, main)[2:]]
    assert len(rows) == len(main["cells"])
    assert all(r[2] == r[3] for r in rows)


def test_heldout_beside_matches_each_family() -> None:
    kin = _load("heldout")
    rows = [_cols(x) for x in airs.heldout_beside(kin, kin)[2:]]
    fam = family(kin)
    assert len(rows) == len(fam)
    for r, f in zip(rows, fam, strict=True):
        assert r[1] == f["comparison"]
        assert r[3] == r[5] == ("**holds**" if f["holds"] else "does not hold")
    # a CFD family without field M leaves M's CFD side empty, not filled from the other air
    cfd = copy.deepcopy(kin)
    cfd["cells"] = [c for c in cfd["cells"] if c["field"] != "M"]
    rows = [_cols(x) for x in airs.heldout_beside(kin, cfd)[2:]]
    assert {r[4] for r in rows if r[0] == "M"} == {"–"}
    assert all(r[4] != "–" for r in rows if r[0] != "M")
