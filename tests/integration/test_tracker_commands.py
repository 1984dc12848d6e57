"""The experiment commands end to end in process: campaign, sweep and reproduce write their outputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.experiments import cli

SHORT = ["--set", "time_limit_s=40", "--no-progress", "--transport", "inproc"]


def test_campaign_with_two_workers_equals_one_worker(tmp_path: Path) -> None:
    args = [
        "campaign",
        "--fields",
        "M,N",
        "--methods",
        "bus,cvtf",
        "--runs",
        "2",
        "--seed",
        "7",
        *SHORT,
    ]
    assert cli.main([*args, "--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert cli.main([*args, "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["cells"] == b["cells"]
    assert [c["seeds"] for c in a["cells"]] == [[7, 8]] * 4
    assert a["config"]["overrides"]["request"] == {"time_limit_s": 40}
    assert {p.name for p in (tmp_path / "a" / "figures").iterdir()} >= {"sr.png", "cys.png"}


def test_sweep_of_a_world_parameter(tmp_path: Path) -> None:
    args = [
        "sweep",
        "--param",
        "fan_period_s",
        "--values",
        "6,48",
        "--field",
        "S",
        "--method",
        "bus,stay",
        "--runs",
        "1",
        "--out",
        str(tmp_path),
        *SHORT,
    ]
    assert cli.main(args) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert [(c["value"], c["method"]) for c in s["cells"]] == [
        (6, "bus"),
        (6, "stay"),
        (48, "bus"),
        (48, "stay"),
    ]
    assert (tmp_path / "figures" / "sweep_fan_period_s.png").exists()


@pytest.mark.slow
def test_reproduce_writes_the_report(tmp_path: Path) -> None:
    args = ["reproduce", "--runs", "1", "--workers", "2", "--out", str(tmp_path), *SHORT]
    assert cli.main(args) == 0
    text = (tmp_path / "report.md").read_text()
    assert "cVTF has the highest sr in every field" in text
    for p in ("lambda", "delta", "epsilon", "gamma", "alpha"):
        assert (tmp_path / f"sweep_{p}" / "summary.json").exists()
        assert f"### {p}" in text
    cells = json.loads((tmp_path / "campaign" / "summary.json").read_text())["cells"]
    assert len(cells) == 21  # 3 fields x 7 methods
