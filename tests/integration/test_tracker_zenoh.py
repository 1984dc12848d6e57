"""The acceptance test of the two wirings: the same campaign in process and over the bus.

Every service runs as its own process on loopback (router, VT store replica, world simulator,
robot agents, tracker); ``cpt campaign --transport zenoh`` drives them through run control and the
tracker, ``--transport inproc`` runs the same cores in this process. The summaries' cells must be
identical, metric for metric.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from bus_campaigns import campaign_both, start_services, summary
from conftest import Router, ServiceProcess

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_inproc_and_zenoh_campaigns_give_identical_cells(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path
) -> None:
    start_services(spawn, router, tmp_path)
    args = ["--fields", "M,S", "--methods", "bus,vtf,cvtf", "--runs", "2", "--seed", "11"]
    args += ["--set", "time_limit_s=40", "--no-progress", "--name", "acc"]
    inproc, zenoh = campaign_both(router, tmp_path, args)
    a, b = summary(inproc), summary(zenoh)
    assert b["config"]["transport"] == "zenoh"
    assert a["cells"] == b["cells"]
    assert a["paired"] == b["paired"]
