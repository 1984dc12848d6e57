"""docs/tools/paper_sr.py: the smallest Track-Out counts behind the paper's printed sr values."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
_spec = importlib.util.spec_from_file_location("paper_sr", ROOT / "docs/tools/paper_sr.py")
assert _spec is not None
assert _spec.loader is not None
paper_sr = importlib.util.module_from_spec(_spec)
sys.modules["paper_sr"] = paper_sr
_spec.loader.exec_module(paper_sr)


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

    cells = json.loads(paper_sr.STUDY.read_text())["mechanism"]
    cell = next(c for c in cells if c["field"] == "N" and c["method"] == "cvtf")
    model = paper_sr.GateModel(cell)
    model_ge4, measured_ge4 = model.check
    assert abs(model_ge4 - measured_ge4) < 0.005
    expected, chance = model.cell_chance(37, 186 / 371)
    assert 0.0 < chance < 0.5
    assert expected < 1.0
