"""The learner section of ``cpt reproduce``'s report (reproduction.learner_lines): the shared
learner's cells beside the campaign's, paired on the campaign's seeds."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

from services.experiments.findings import sr_diff
from services.experiments.reproduction import LEARNER_METHODS, learner_lines

MAIN = Path(__file__).resolve().parents[3] / "docs" / "results" / "main" / "summary.json"


def _learner_from(main: dict[str, Any], like: str) -> dict[str, Any]:
    """A learner summary whose cvtf-ctx cells are ``like``'s and whose frozen cells are stay's."""
    cells = []
    for c in main["cells"]:
        if c["method"] == like:
            cells.append(copy.deepcopy(c) | {"method": LEARNER_METHODS[0]})
        if c["method"] == "stay":
            cells.append(copy.deepcopy(c) | {"method": LEARNER_METHODS[1]})
    return {"config": main["config"] | {"sequence": 30}, "cells": cells}


def test_the_learner_section_pairs_on_the_campaign_seeds() -> None:
    main = json.loads(MAIN.read_text())
    lines = learner_lines(main, _learner_from(main, "cvtf"))
    rows = [line for line in lines if line.startswith("| M ") or line.startswith("| S ")]
    assert len(rows) == 2
    cols = [c.strip() for c in rows[1].strip("|").split("|")]
    by = {(c["field"], c["method"]): c for c in main["cells"]}
    assert cols[1].startswith(f"{100 * by[('S', 'cvtf')]['sr']:.1f} %")
    assert cols[2].startswith(f"{100 * by[('S', 'stay')]['sr']:.1f} %")
    # a learner that is cVTF run for run: against cVTF exactly 0, against BUS cVTF's own gap
    assert cols[5] == "+0.0 [+0.0, +0.0]"
    want = sr_diff(main["cells"], "S", "cvtf", "S", "bus", int(main["config"]["seed"]))
    assert want.diff is not None
    assert cols[3].startswith(f"{100 * want.diff:+.1f} ")
    assert "sequence of 30 runs" in " ".join(lines)


def test_a_different_learner_shows_a_difference() -> None:
    main = json.loads(MAIN.read_text())
    rows = [ln for ln in learner_lines(main, _learner_from(main, "bus")) if ln.startswith("| S ")]
    cols = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cols[3] == "+0.0 [+0.0, +0.0]"  # against BUS: itself
    assert cols[5] != "+0.0 [+0.0, +0.0]"  # against cVTF: the S gap of section 3


def test_a_single_run_has_no_sequence() -> None:
    """``cpt reproduce --runs 1`` runs the learner as a plain campaign: no ``sequence`` key."""
    main = json.loads(MAIN.read_text())
    learner = _learner_from(main, "cvtf")
    del learner["config"]["sequence"]
    assert "one run (no memory to carry over)" in " ".join(learner_lines(main, learner))
