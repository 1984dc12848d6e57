"""The study's plan, its per-part analysis, the findings' verdicts and the table rendering."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pytest
from tracker.synthetic import fake_run

from deploy.security.init import init, parse_hosts
from services.experiments import campaign, cli
from services.experiments.campaign import Cell
from services.experiments.cli import register
from services.experiments.findings import NOISE, NOT, Comparison, Finding, findings
from services.experiments.overrides import Overrides, parse_value, route
from services.experiments.study import mechanism
from services.experiments.study import parts as study
from services.experiments.study import tables as study_tables
from services.experiments.sweep import sweep_cells
from services.tracker.records import RunResult


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cpt")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_plan_parts_are_unique_main_first_and_every_setting_routes() -> None:
    names = [p.name for p in study.PLAN]
    assert len(names) == len(set(names))
    assert names[0] == "main"
    assert study.PLAN[0].param is None
    for part in study.PLAN:
        assert part.seed == study.SEED
        if part.param is None:
            continue
        assert part.reference in part.values, part.name
        for v in part.values:
            route(part.param, v)  # raises on an unknown name
        assert not set(part.controls_from_main) & set(part.methods)


def test_each_parts_stated_command_parses_to_the_same_cells() -> None:
    parser = _parser()
    for part in study.PLAN:
        argv = part.command(20).split()[1:]
        args = parser.parse_args(argv)
        assert args.seed == part.seed
        assert args.runs == 20
        assert args.transport == "inproc"
        if part.param is None:
            assert args.fields.split(",") == list(part.fields)
            assert args.methods.split(",") == list(part.methods)
        else:
            assert args.param == part.param
            assert [parse_value(v) for v in args.values.split(",")] == list(part.values)
            assert args.method.split(",") == list(part.methods)


def test_select_keeps_plan_order_and_refuses_unknown_parts() -> None:
    got = study.select("n_robots,main")
    assert [p.name for p in got] == ["main", "n_robots"]
    assert len(study.select(None)) == len(study.PLAN)
    with pytest.raises(study.StudyError, match="nope"):
        study.select("main,nope")


def test_study_command_is_registered() -> None:
    args = _parser().parse_args(["study", "--out", "x", "--only", "main", "--render-only"])
    assert args.runs == 30
    assert args.sweep_runs == 20
    assert args.render_only


def test_study_takes_security_and_role_into_every_parts_session(tmp_path: Path) -> None:
    """``cpt study --security DIR --role R``, like the other commands: the role's credentials
    and the host's certificate reach the session each part's campaign or sweep runs over."""
    sec = tmp_path / "secure"
    init(sec, parse_hosts(["A=10.0.0.1", "B=10.0.0.2"]))
    argv = ["study", "--out", "x", "--only", "apex", "--transport", "zenoh", "--security",
            str(sec), "--role", "operator", "--host", "B", "--connect", "tls/10.0.0.1:7447"]  # fmt: skip
    args = _parser().parse_args(argv)
    settings = cli._secured(args)
    assert settings is not None
    assert settings.auth is not None
    assert settings.auth.user == "operator"
    assert settings.connect == ("tls/10.0.0.1:7447",)
    assert settings.tls is not None
    assert str(settings.tls.connect_certificate).endswith("B.pem")
    part = study.select(args.only)[0]
    ex = study.part_execution(part, 1, transport="zenoh", security=settings)
    assert ex.security == settings
    assert cli._secured(_parser().parse_args(["study", "--out", "x"])) is None


@pytest.mark.parametrize(
    ("deg", "name"), [(12.857, "13"), (-38.571, "39"), (64.286, "64"), (-90.0, "90"), (0.0, "13")]
)
def test_bias_bins_hold_one_eq5_action_each(deg: float, name: str) -> None:
    assert mechanism._bias_bin(math.radians(deg)) == name


def _sweep_results(part: study.Part, runs: int) -> list[RunResult]:
    assert part.param is not None
    cells = sweep_cells(part.param, list(part.values), list(part.fields), list(part.methods))
    planned = campaign.plan("t", cells, runs, part.seed, Overrides())
    return [fake_run(p.request) for p in planned]


def test_part_study_mechanism_counts_and_pairs_against_reference_and_main_controls() -> None:
    part = next(p for p in study.PLAN if p.name == "min_nearby")
    results = _sweep_results(part, 3)
    main_cells = [Cell(field="S", method=m) for m in ("bus", "stay")]
    main = [fake_run(p.request) for p in campaign.plan("m", main_cells, 5, part.seed, Overrides())]
    data = mechanism.part_study(part, results, seed=part.seed, main=main)
    assert len(data["mechanism"]) == len(part.values) * len(part.methods)
    total = sum(m["trackouts"] for m in data["mechanism"])
    assert total == sum(r.metrics().trackouts for r in results)
    for m in data["mechanism"]:
        assert sum(b["n"] for b in m["sr_by_branch"].values()) == m["trackouts"]
        assert sum(b["n"] for b in m["sr_by_abs_bias_deg"].values()) == m["trackouts"]
    # fake runs ignore the setting: every value equals the reference on every seed
    assert len(data["vs_reference"]) == (len(part.values) - 1) * len(part.methods)
    assert all(p["sr"]["diff"] == 0.0 and p["seeds"] == 3 for p in data["vs_reference"])
    # each cell against each control, on the 3 seeds both have
    assert len(data["vs_controls"]) == 2 * len(part.values) * len(part.methods)
    assert {p["b"] for p in data["vs_controls"]} == {"bus", "stay"}
    assert all(p["seeds"] == 3 for p in data["vs_controls"])


def test_comparison_states_and_finding_verdicts() -> None:
    up = Comparison("a", 0.1, 0.02, 0.2, True)
    noise = Comparison("b", 0.05, -0.02, 0.1, True)
    down = Comparison("c", -0.1, -0.2, -0.01, True)
    same = Comparison("d", 0.0, 0.0, 0.0, True)
    assert [c.state for c in (up, noise, down, same)] == ["holds", "noise", "reversed", "identical"]
    assert Finding("x", "", (up, up)).verdict == "holds"
    assert Finding("x", "", (up, noise)).verdict == NOISE
    assert Finding("x", "", (up, down)).verdict == NOT
    assert Finding("x", "", (up, same)).verdict == NOT
    assert Finding("x", "", (noise, same), sense="alike").verdict == "holds"
    assert Finding("x", "", (noise, up), sense="alike").verdict == NOT


def _main_summary(runs: int = 4) -> tuple[dict[str, object], list[RunResult]]:
    cells = [Cell(field=f, method=m) for f in ("M", "S", "N") for m in study.ALL_METHODS]
    planned = campaign.plan("t", cells, runs, study.SEED, Overrides())
    results = [fake_run(p.request) for p in planned]
    summary = campaign.summarize(
        {"command": "campaign", "runs": runs, "seed": study.SEED},
        planned,
        results,
        seed=study.SEED,
        wall_s=1.0,
        pairs=campaign.default_pairs(study.ALL_METHODS),
    )
    return summary, results


def test_findings_from_a_summary_judge_identical_cells_as_not_holding() -> None:
    summary, _ = _main_summary()
    cells = summary["cells"]
    assert isinstance(cells, list)
    # make VTF a copy of cVTF in every field: "cVTF highest" cannot hold (identical to VTF)
    for c in cells:
        if c["method"] == "vtf":
            twin = next(x for x in cells if x["field"] == c["field"] and x["method"] == "cvtf")
            c.update({k: v for k, v in twin.items() if k != "method"})
    got = {f.claim: f for f in findings(summary)}
    best = got["cVTF has the highest sr in every field"]
    assert best.verdict == NOT
    assert any(c.state == "identical" for c in best.comparisons)
    assert all(c.diff is not None for f in got.values() for c in f.comparisons)


def test_render_from_files_and_fill_only_the_marked_blocks(tmp_path: Path) -> None:
    summary, results = _main_summary()
    (tmp_path / "main").mkdir()
    (tmp_path / "main" / "summary.json").write_text(json.dumps(summary))
    data = mechanism.part_study(study.PLAN[0], results, seed=study.SEED)
    mechanism.write_study_json(tmp_path / "main" / "study.json", data)
    blocks = study_tables.render(tmp_path, study.PLAN)
    assert {"main", "main_paired", "main_rdo", "main_cys", "findings", "main_mechanism"} <= set(
        blocks
    )
    rows = [x for x in blocks["main"] if x.startswith("| ") and not x.startswith("| field")]
    assert len(rows) == 21
    assert "--runs 4 --seed 1000" in blocks["main"][0]
    report = tmp_path / "results.md"
    report.write_text(
        "intro 1.23\n<!-- study:main -->\nstale\n<!-- /study:main -->\n"
        "<!-- study:unknown -->\nkept\n<!-- /study:unknown -->\nend\n"
    )
    study_tables.write(tmp_path, blocks, report)
    text = report.read_text()
    assert "stale" not in text
    assert "kept" in text
    assert text.startswith("intro 1.23\n")
    assert study_tables.block(text, "main") == "\n".join(blocks["main"]) + "\n"
    study_tables.write(tmp_path, blocks, report)
    assert report.read_text() == text  # idempotent
    assert (tmp_path / "tables.md").exists()


def test_inline_quotes_are_filled_from_the_files_and_unknown_names_refused(
    tmp_path: Path,
) -> None:
    """A sentence's number between ``<!-- n:NAME -->`` and ``<!-- /n -->`` is rewritten from the
    summary; a name the files do not give is left alone and refused by ``--render-only``."""
    from services.experiments.study import StudyError, run_study
    from services.experiments.study.quotes import quotes

    summary, results = _main_summary()
    (tmp_path / "main").mkdir()
    (tmp_path / "main" / "summary.json").write_text(json.dumps(summary))
    mechanism.write_study_json(
        tmp_path / "main" / "study.json",
        mechanism.part_study(study.PLAN[0], results, seed=study.SEED),
    )
    cell = next(c for c in summary["cells"] if c["field"] == "S" and c["method"] == "bus")
    q = quotes(tmp_path, study.PLAN)
    assert q["main/S/bus/sr"] == f"{100 * cell['sr']:.1f} %"
    assert q["main/S/bus/counts"] == f"{cell['successes']}/{cell['trackouts']}"
    assert q["main/runs"] == str(summary["config"]["runs"])
    report = tmp_path / "results.md"
    good = "BUS in S: <!-- n:main/S/bus/sr -->99.9 %<!-- /n --> (<!-- n:main/S/bus/counts -->1/1<!-- /n -->).\n"
    report.write_text(good)
    run_study(tmp_path, study.PLAN, report=report, render_only=True, progress=False)
    text = report.read_text()
    assert text == (
        f"BUS in S: <!-- n:main/S/bus/sr -->{q['main/S/bus/sr']}<!-- /n --> "
        f"(<!-- n:main/S/bus/counts -->{q['main/S/bus/counts']}<!-- /n -->).\n"
    )
    assert study_tables.rendered(text, {}, q) == text  # idempotent
    report.write_text(text + "typo: <!-- n:main/S/bsu/sr -->12 %<!-- /n -->\n")
    with pytest.raises(StudyError, match="main/S/bsu/sr"):
        run_study(tmp_path, study.PLAN, report=report, render_only=True, progress=False)
    assert "<!-- n:main/S/bsu/sr -->12 %<!-- /n -->" in report.read_text()


def test_mechanism_travel_against_upwind_at_ldp_and_source_gain() -> None:
    from dataclasses import replace

    from tracker.records_factory import trackout

    base = _sweep_results(next(p for p in study.PLAN if p.name == "min_nearby"), 1)[0]
    recs = (
        # psi_L = 0 (wind blows to +x): upwind is -x; this one goes straight upwind, 0.5 m closer
        trackout(index=0, start=(3.0, 2.5), end=(2.5, 2.5)),
        # this one goes crosswind (+y, 90 deg off upwind) and ends farther from the source
        trackout(index=1, start=(3.0, 2.5), end=(3.0, 3.0), outcome="failure", t_l=18),
        # one that barely moved: no direction (not in the median), not "farther" (< 2 cm)
        trackout(index=2, start=(3.0, 2.5), end=(3.0, 2.55), outcome="failure", t_l=18),
    )
    m = mechanism.cell_mechanism([replace(base, trackouts=recs)])
    assert m["trackouts"] == 3
    assert m["off_upwind_l_median_deg"] == pytest.approx(45.0)  # median of 0 and 90
    assert m["away_share"] == pytest.approx(1 / 3)  # the still one is within 2 cm
    gain_cross = math.hypot(2.0, 0.0) - math.hypot(2.0, 0.5)
    gain_still = math.hypot(2.0, 0.0) - math.hypot(2.0, 0.05)
    assert m["source_gain_mean_m"] == pytest.approx((0.5 + gain_cross + gain_still) / 3)
    assert m["sr_by_branch"] == {"fixed": {"n": 3, "sr": pytest.approx(1 / 3)}}
    assert m["stored"] == 0
    assert m["stored_per_run"] == 0.0


def test_paired_rows_order_swept_values_by_size_not_as_text() -> None:
    def pair(value: object) -> dict[str, object]:
        d = {"diff": 0.0, "ci95_lo": 0.0, "ci95_hi": 0.0, "p_le_0": 1.0}
        return {
            "field": "S",
            "a": "cvtf",
            "b": "bus",
            "seeds": 2,
            "value": value,
            "sr": d,
            "cys": d,
        }

    rows = study_tables.paired_rows(
        [pair(48.0), pair(6.0), pair(12.0), pair("instant")], study_tables.KEY_PAIRS, tag=True
    )
    assert [r.split("|")[1].strip() for r in rows[2:]] == ["6.0", "12.0", "48.0", "instant"]


def test_a_second_campaign_part_renders_in_its_own_block(tmp_path: Path) -> None:
    summary, _ = _main_summary()
    for name in ("main", "main_m2"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps(summary))
    blocks = study_tables.render(tmp_path, study.PLAN)
    other = blocks["part_main_m2"]
    assert "--set detection_margin=2.0" in other[0]
    assert sum(1 for x in other if x.startswith("| M | bus |")) == 1
    assert blocks["main"][0] != other[0]
