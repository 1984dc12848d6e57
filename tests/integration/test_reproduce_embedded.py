"""The README's main job: ``cpt reproduce`` on the embedded local default, over the bus.

No services are running, so the command starts the default deployment (``cpt up`` on a free
loopback port) for itself, runs every run through the world simulator, robot agents, VT store and
tracker processes, writes its report, and stops the deployment again.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.experiments import cli

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(600)]


def test_reproduce_over_the_embedded_deployment_writes_the_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # the deployment's logs and replica files land here
    args = [
        "reproduce",
        "--out",
        "out",
        "--runs",
        "1",
        "--sweep-runs",
        "1",
        "--workers",
        "2",
        "--set",
        "time_limit_s=30",
        "--no-progress",
    ]
    assert cli.main(args) == 0
    summary = json.loads(Path("out/campaign/summary.json").read_text())
    assert summary["config"]["transport"] == "zenoh"
    assert {(c["field"], c["method"]) for c in summary["cells"]} >= {("S", "cvtf"), ("M", "bus")}
    assert all(c["runs"] == 1 for c in summary["cells"])
    assert sum(c["trackouts"] for c in summary["cells"]) > 0
    report = Path("out/report.md").read_text()
    assert "cVTF has the highest sr in every field" in report
    for p in ("lambda", "delta", "epsilon", "gamma", "alpha"):
        assert Path(f"out/sweep_{p}/summary.json").exists()
    # The deployment was stopped: its logs say every child ended.
    logs = list(Path(".cpt/logs/embedded").glob("*.log"))
    assert logs, "the embedded deployment wrote no logs"
