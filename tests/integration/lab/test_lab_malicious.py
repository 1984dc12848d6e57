"""The fault campaign's malicious-robot nemesis (issue 24), briefly: ``bench/fault_campaign.py
--nemesis malicious`` on the secured four-host placement, a robot-agent's credentials used by
a malicious robot on host B beside the real one while runs go on from A. Its checker must find
no acknowledged write lost, no run's result changed (each is run again in process), no forged
record or token accepted, no huge-order write acknowledged, and the replicas agreeing; and the
attacks must have been made and refused where the checks are (not lost on the way)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.lab.hosts import REPO

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(600)]


def test_malicious_robot_beside_real_runs_changes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "fig.json"
    done = subprocess.run(
        [sys.executable, "bench/fault_campaign.py", "--nemesis", "malicious", "--minutes", "0.4",
         "--seed", "5", "--json", str(out)],
        capture_output=True, text=True, timeout=540, cwd=REPO,
    )  # fmt: skip
    assert out.exists(), done.stdout[-2000:] + done.stderr[-3000:]
    fig = json.loads(out.read_text())
    assert done.returncode == 0, {k: v for k, v in fig.items() if k not in ("outcomes", "verify")}
    assert fig["writes_acknowledged"] > 0
    assert fig["writes_lost"] == 0
    assert fig["replicas_equal_on_writer_db"]
    assert fig["replicas_converged_all_dbs"]
    assert fig["runs_compared_in_process"] >= 1
    assert fig["runs_aborted"] == 0
    assert fig["runs_hung"] == 0
    assert fig["results_changed"] == 0
    assert fig["forged_records_accepted"] == 0
    assert fig["forged_tokens_visible"] == []
    assert fig["real_token_visible"]
    # Every huge-order write was answered by the replicas, each with a refusal.
    replies = fig["freeze_replies"]
    assert fig["freeze_acknowledged"] == 0
    assert replies.get("refused_out_of_window", 0) >= fig["attacks_sent"]["freeze_writes"]
    sent = fig["attacks_sent"]
    assert sent["forged_events"] > 0
    assert sent["forged_commands"] > 0
    assert sent["flood_wrong_cycle"] > 0
    refused = fig["refusals_in_log_lines"]
    # forged on its own robots' keys: refused by the world and the tracker, not by the router
    assert refused["world"].get("wrong_channel", 0) > 0
    assert refused["world"].get("foreign_robot", 0) > 0
    assert refused["tracker"].get("wrong_channel", 0) > 0
    # a flood of thousands of refusals writes a handful of lines (one per reason per 10 s)
    assert fig["logs"]["world"]["refusal_lines"] < 100 < sent["flood_wrong_cycle"]
