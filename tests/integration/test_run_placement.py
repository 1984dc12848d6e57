"""Run control spreads a campaign's runs over the live world simulators (real processes)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from bus_campaigns import start_services
from conftest import Router, ServiceProcess

from services.experiments import cli

pytestmark = pytest.mark.integration
Spawn = Callable[..., ServiceProcess]


def test_a_campaign_uses_every_simulator(router: Router, spawn: Spawn, tmp_path: Path) -> None:
    worlds = start_services(spawn, router, tmp_path, sims=2)
    args = ["campaign", "--fields", "M", "--methods", "bus", "--runs", "4", "--no-progress"]
    over_bus = ["--transport", "zenoh", "--connect", router.endpoint, "--out", str(tmp_path / "z")]
    assert cli.main([*args, *over_bus]) == 0
    # One run at a time: the runs alternate, two on each simulator.
    for world in worlds:
        world.wait_log("run accepted", count=2, timeout_s=10)
        assert sum(1 for rec in world.lines if rec.get("msg") == "run accepted") == 2
