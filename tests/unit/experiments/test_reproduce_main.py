"""One run of the study's main campaign, recomputed in process, against the committed summary.

The full comparison (630 runs, minutes) is bench/reproduce_main.py; this checks the first seed
of two cells (a baseline and a learner sharing one database), through the same planning as
``cpt study --only main``, against the per-run lists of docs/results/main/summary.json.

The counts must be equal; the means within a billionth. numpy picks its SIMD kernels by the CPU
at import (AVX-512 or AVX2 here), and their results can differ in the last bits, so a run on
another host can end a few units in the last place away: measured on an AVX2 host (AMD EPYC, 2026-12-21),
this S cvtf run's rdo was 1.291984260655319 against the committed 1.2919842606553182 (computed
on an AVX-512 host), with every count equal.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.experiments import campaign, inproc
from services.experiments.campaign import Cell
from services.experiments.study import PLAN
from services.experiments.study.parts import part_execution

SUMMARY = Path(__file__).resolve().parents[3] / "docs" / "results" / "main" / "summary.json"


@pytest.mark.parametrize(("field", "method"), [("M", "bus"), ("S", "cvtf")])
def test_first_run_of_a_main_cell_matches_the_committed_summary(field: str, method: str) -> None:
    part = next(p for p in PLAN if p.name == "main")
    ex = part_execution(part, 30)
    committed = json.loads(SUMMARY.read_text())
    cell = next(c for c in committed["cells"] if (c["field"], c["method"]) == (field, method))
    name = committed["config"]["name"]
    planned = campaign.plan(name, [Cell(field=field, method=method)], 1, ex.seed, ex.overrides)  # type: ignore[arg-type]
    assert planned[0].request.seed == cell["seeds"][0]
    m = inproc.run(planned[0].request).metrics()
    assert (m.successes, m.trackouts) == (
        cell["successes_per_run"][0],
        cell["trackouts_per_run"][0],
    )
    assert m.cys == pytest.approx(cell["cys_per_run"][0], rel=1e-9)
    assert m.rdo == pytest.approx(cell["rdo_per_run"][0], rel=1e-9)
