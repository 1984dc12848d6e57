"""The same campaign in both wirings, for the tests that compare them.

``start_services`` spawns the system as real processes on the test's router (a VT store replica
unless the test starts its own, the world simulator, one robot-agent process for robots 0-3, the
tracker); ``campaign_both`` runs one ``cpt campaign`` argument list with ``--transport inproc``
and again over the bus, into ``tmp/inproc`` and ``tmp/zenoh``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from conftest import Router, ServiceProcess

from services.experiments import cli


def start_services(
    spawn: Callable[..., ServiceProcess],
    router: Router,
    tmp: Path,
    *,
    replica: bool = True,
    sims: int = 1,
    tracker: bool = True,
) -> list[ServiceProcess]:
    """The system's processes (the tracker unless the test starts its own); returns the world
    simulators (``sim0`` ...)."""
    bus = ["--mode", "client", "--connect", router.endpoint]
    if replica:
        spawn("services.vt_store", *bus, "--id", "r0", "--data", str(tmp / "vt.sqlite"))
    worlds = [spawn("services.world_sim", *bus, "--id", f"sim{i}") for i in range(sims)]
    spawn("services.robot_agent", *bus, "--id", "a0", "--robots", "0-3")
    if tracker:
        db = str(tmp / "tracker.sqlite")
        spawn("services.tracker", *bus, "--id", "t0", "--db", db, "--grace-s", "10")
    return worlds


def campaign_both(router: Router, tmp: Path, args: list[str]) -> tuple[Path, Path]:
    """``cpt campaign ARGS`` in process, then over the bus (2 workers); their output folders."""
    inproc, zenoh = tmp / "inproc", tmp / "zenoh"
    assert cli.main(["campaign", *args, "--out", str(inproc), "--transport", "inproc"]) == 0
    over_bus = ["--transport", "zenoh", "--connect", router.endpoint, "--workers", "2"]
    assert cli.main(["campaign", *args, "--out", str(zenoh), *over_bus]) == 0
    return inproc, zenoh


def summary(out: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return data


def trackout_rows(out: Path) -> list[dict[str, str]]:
    """A campaign's trackouts.csv, in a stable order (run, robot, index)."""
    with (out / "trackouts.csv").open() as fh:
        return sorted(csv.DictReader(fh), key=lambda r: (r["run"], r["robot"], r["index"]))
