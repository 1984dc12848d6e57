"""A policy (a callable obs -> action, named by import path in the run parameters) runs as the
``policy`` and ``cpolicy`` Track-Out methods in ``cpt campaign``, in process and over the bus
(the robot agent a process of its own that loads the policy itself): the same records."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Router, ServiceProcess

from services.experiments import cli

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return sorted(csv.DictReader(fh), key=lambda r: (r["run"], r["robot"], r["index"]))


def test_a_policy_gives_identical_records_in_process_and_over_the_bus(
    method_plugins: Path,
    router: Router,
    spawn: Callable[..., ServiceProcess],
    tmp_path: Path,
) -> None:
    bus = ["--mode", "client", "--connect", router.endpoint]
    spawn("services.vt_store", *bus, "--id", "r0", "--data", str(tmp_path / "vt.sqlite"))
    spawn("services.world_sim", *bus, "--id", "sim0")
    spawn("services.robot_agent", *bus, "--id", "a0", "--robots", "0-3")
    db = str(tmp_path / "tracker.sqlite")
    spawn("services.tracker", *bus, "--id", "t0", "--db", db, "--grace-s", "0.3")
    common = [
        "campaign",
        "--fields",
        "S",
        "--methods",
        "policy,cpolicy",
        "--runs",
        "1",
        "--seed",
        "40",
        "--set",
        "time_limit_s=120",
        "--no-progress",
        "--name",
        "pol",
        "--set",
        "policy=cpt_test_methods.policies:choose",
    ]
    assert cli.main([*common, "--out", str(tmp_path / "inproc"), "--transport", "inproc"]) == 0
    assert (
        cli.main(
            [
                *common,
                "--out",
                str(tmp_path / "zenoh"),
                "--transport",
                "zenoh",
                "--connect",
                router.endpoint,
                "--workers",
                "2",
            ]
        )
        == 0
    )
    a = _rows(tmp_path / "inproc" / "trackouts.csv")
    b = _rows(tmp_path / "zenoh" / "trackouts.csv")
    assert {r["method"] for r in a} == {"policy", "cpolicy"}
    # The policy chose more than one bias, and cpolicy's observations saw the shared trails.
    assert len({r["bias_deg"] for r in a if r["method"] == "policy"}) > 1
    assert any(int(r["n_nearby"]) > 0 for r in a if r["method"] == "cpolicy")
    assert a == b
    sa = json.loads((tmp_path / "inproc" / "summary.json").read_text())
    sb = json.loads((tmp_path / "zenoh" / "summary.json").read_text())
    assert sa["cells"] == sb["cells"]
