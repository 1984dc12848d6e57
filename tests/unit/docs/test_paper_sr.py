"""The paper's own arithmetic (services/experiments/study/arithmetic.py, docs/results.md §5.1):
the smallest Track-Out counts behind the paper's printed sr values, and the gate model."""

from __future__ import annotations

from pathlib import Path

from services.experiments.study import arithmetic as paper_sr

ROOT = Path(__file__).resolve().parents[3]
STUDY = ROOT / "docs" / "results" / "main" / "study.json"


def test_smallest_counts_of_the_paper_values() -> None:
    smallest = {p: paper_sr.consistent(p, 2000)[0] for _, _, p in paper_sr.PAPER_SR_PCT}
    assert smallest == {"58.57": (41, 70), "48.91": (45, 92), "50.13": (186, 371)}


def test_rounding_is_half_up_at_two_decimals() -> None:
    assert paper_sr.rounds_to(1, 8, "12.50")
    assert not paper_sr.rounds_to(1, 7, "14.28")  # 14.2857 rounds up to 14.29
    assert paper_sr.rounds_to(1, 3, "33.33")
    assert paper_sr.rounds_to(2, 3, "66.67")
    # Every listed pair really prints as the value, and no smaller n does.
    hits = paper_sr.consistent("50.13", 400)
    assert all(paper_sr.rounds_to(k, n, "50.13") for k, n in hits)
    assert all(not paper_sr.rounds_to(k, n, "50.13") for n in range(1, 371) for k in range(n + 1))


def test_gate_model_reproduces_the_measured_shares() -> None:
    import json

    cells = json.loads(STUDY.read_text())["mechanism"]
    cell = next(c for c in cells if c["field"] == "N" and c["method"] == "cvtf")
    model = paper_sr.GateModel(cell, runs=30)
    model_ge4, measured_ge4 = model.check
    assert abs(model_ge4 - measured_ge4) < 0.005
    expected, chance = model.cell_chance(37, 186 / 371)
    assert 0.0 < chance < 0.5
    assert expected < 1.0
