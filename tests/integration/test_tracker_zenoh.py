"""The acceptance test of the two wirings: the same campaign in process and over the bus.

Every service runs as its own process on loopback (router, VT store replica, world simulator,
robot agents, tracker); ``cpt campaign --transport zenoh`` drives them through run control and the
tracker, ``--transport inproc`` runs the same cores in this process. The summaries' cells must be
identical, metric for metric.
"""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Router, ServiceProcess

from services.experiments import cli

pytestmark = [pytest.mark.integration, pytest.mark.slow]

needs_world_service = pytest.mark.skipif(
    importlib.util.find_spec("services.world_sim.__main__") is None,
    reason="the world simulator service (python -m services.world_sim) does not exist yet",
)


def _services(spawn: Callable[..., ServiceProcess], router: Router, tmp: Path) -> None:
    bus = ["--mode", "client", "--connect", router.endpoint]
    spawn("services.vt_store", *bus, "--id", "r0", "--data", str(tmp / "vt.sqlite"))
    spawn("services.world_sim", *bus, "--id", "sim0")
    spawn("services.robot_agent", *bus, "--id", "a0", "--robots", "0-3")
    spawn(
        "services.tracker",
        *bus,
        "--id",
        "t0",
        "--db",
        str(tmp / "tracker.sqlite"),
        "--grace-s",
        "0.3",
    )


@needs_world_service
def test_inproc_and_zenoh_campaigns_give_identical_cells(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    _services(spawn, router, tmp_path)
    common = [
        "campaign",
        "--fields",
        "M,S",
        "--methods",
        "bus,vtf,cvtf",
        "--runs",
        "2",
        "--seed",
        "11",
        "--set",
        "time_limit_s=40",
        "--no-progress",
        "--name",
        "acc",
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
    a = json.loads((tmp_path / "inproc" / "summary.json").read_text())
    b = json.loads((tmp_path / "zenoh" / "summary.json").read_text())
    assert b["config"]["transport"] == "zenoh"
    assert a["cells"] == b["cells"]
    assert a["paired"] == b["paired"]
