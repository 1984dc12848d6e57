"""Records round trip, SQLite storage, campaign orchestration and outputs on synthetic runs."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from tracker.synthetic import fake_run

from services.experiments import campaign, report
from services.experiments.campaign import Cell
from services.experiments.overrides import Overrides
from services.tracker.storage import RunStore

FIELDS = ("M", "S")
METHODS = ("bus", "cvtf")


def _plan(runs: int = 3, seed: int = 0) -> list[campaign.Planned]:
    cells = [Cell(field=f, method=m) for f in FIELDS for m in METHODS]  # type: ignore[arg-type]
    return campaign.plan("t", cells, runs, seed, Overrides(world={"fan_period_s": 48.0}))


def test_run_i_of_every_cell_has_seed_base_plus_i_and_overrides_are_applied() -> None:
    planned = _plan(runs=3, seed=10)
    assert len(planned) == 12
    seeds = {(p.cell.field, p.cell.method): [] for p in planned}
    for p in planned:
        seeds[(p.cell.field, p.cell.method)].append(p.request.seed)
        assert p.request.world == {"fan_period_s": 48.0}
    assert all(s == [10, 11, 12] for s in seeds.values())
    assert len({p.request.run for p in planned}) == 12


def test_store_keeps_results_and_resumes_without_rerunning(tmp_path: Path) -> None:
    planned = _plan(runs=2)
    reqs = [p.request for p in planned]
    store = RunStore(tmp_path / "runs.sqlite")
    first = campaign.execute(reqs, fake_run, store=store, progress=False)
    store.close()
    calls: list[str] = []

    def counting(req):  # type: ignore[no-untyped-def]
        calls.append(req.run)
        return fake_run(req)

    store = RunStore(tmp_path / "runs.sqlite")
    again = campaign.execute(reqs, counting, store=store, resume=True, progress=False)
    assert calls == []
    assert again == first
    assert [r["status"] for r in store.runs("t-M")] == ["ended"] * 4


def test_process_pool_gives_the_same_results_as_one_process() -> None:
    reqs = [p.request for p in _plan(runs=2)]
    serial = campaign.execute(reqs, fake_run, workers=1, progress=False)
    pooled = campaign.execute(reqs, fake_run, workers=2, progress=False)
    assert pooled == serial


def test_campaign_outputs(tmp_path: Path) -> None:
    planned = _plan(runs=4)
    results = campaign.execute([p.request for p in planned], fake_run, progress=False)
    config = {
        "fields": FIELDS,
        "methods": METHODS,
        "runs": 4,
        "seed": 0,
        "overrides": {"world": {"fan_period_s": 48.0}},
    }
    summary = campaign.summarize(
        config, planned, results, seed=0, wall_s=1.0, pairs=campaign.default_pairs(METHODS)
    )
    report.write_outputs(tmp_path, summary, results)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert set(data) >= {"config", "cells", "wall_s", "version", "paired"}
    schema = {
        "field",
        "method",
        "runs",
        "trackouts",
        "successes",
        "sr",
        "sr_ci95",
        "cys_mean",
        "cys_median",
        "cys_per_run",
        "rdo_mean",
        "rdo_per_run",
        "collisions",
        "timeouts",
        "greedy_share",
        "rdo_median",
        "rdo_left_out_share",
    }
    assert len(data["cells"]) == 4
    for cell in data["cells"]:
        assert schema <= set(cell)
        assert (cell["runs"], len(cell["cys_per_run"])) == (4, 4)
    assert [p["a"] + "-" + p["b"] for p in data["paired"]] == ["cvtf-bus", "cvtf-bus"]
    with (tmp_path / "trackouts.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == sum(len(r.trackouts) for r in results)
    assert sum(c["trackouts"] + c["cut"] for c in data["cells"]) == len(rows)
    figs = {p.name for p in (tmp_path / "figures").iterdir()}
    assert {"sr.png", "cys.png", "trajectory_M_bus.png", "trajectory_S_cvtf.png"} <= figs
    text = (tmp_path / "report.md").read_text()
    assert "Table 1" in text
    assert "cvtf − bus" in text
    assert "fan_period_s" in text  # the overrides are recorded
    assert "(1.265)" in text  # the paper's rdo for M / cVTF beside ours


def test_sweep_outputs(tmp_path: Path) -> None:
    cells = [
        Cell(
            field="S",
            method="cvtf",
            overrides=Overrides(params={"lambda": v}),
            param="lambda",
            value=v,
        )
        for v in (10, 18, 26)
    ]
    planned = campaign.plan("sw", cells, 2, 0, Overrides())
    assert {p.request.params["lambda"] for p in planned} == {10, 18, 26}
    results = campaign.execute([p.request for p in planned], fake_run, progress=False)
    summary = campaign.summarize({"param": "lambda"}, planned, results, seed=0, wall_s=0.5)
    report.write_outputs(tmp_path, summary, results)
    assert [c["value"] for c in summary["cells"]] == [10, 18, 26]
    assert (tmp_path / "figures" / "sweep_lambda.png").stat().st_size > 1000


def test_planning_refuses_an_unknown_field() -> None:
    with pytest.raises(ValueError, match="field"):
        campaign.plan("x", [Cell(field="Q", method="bus")], 1, 0, Overrides())  # type: ignore[arg-type]


def test_figures_of_cells_without_any_trackout_draw_without_warnings(tmp_path: Path) -> None:
    from services.experiments import figures
    from services.tracker.metrics import cell_summary, run_metrics

    empty = run_metrics("e", 0, [], collisions=0, end_reason="timeout")
    cells = [cell_summary("S", m, [empty]) for m in ("bus", "stay")]
    figures.sr_bars(cells, tmp_path / "sr.png")
    figures.cys_boxes(cells, tmp_path / "cys.png")
    figures.sweep_bars(
        [{**c, "param": "lambda", "value": 10} for c in cells], tmp_path / "sw.png", "lambda"
    )
    assert all((tmp_path / n).stat().st_size > 1000 for n in ("sr.png", "cys.png", "sw.png"))
