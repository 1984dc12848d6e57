"""A world simulator that dies mid-run: the tracker closes its run ``aborted`` with the reason and
``cpt run`` returns with it, instead of waiting for the run's time limit plus run control's margin.

Real processes on a test router: world, one robot-agent process, the tracker, and ``cpt run``
(``python -m deploy run --connect``). The run is on the real-time clock with a 300 s limit, so it
is certainly under way when the world is SIGKILLed; before the tracker watched the simulators,
``cpt run`` waited 300 + 120 s, far past this test's waits.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Router, ServiceProcess, bus_settings

from protocol.codec import unpack
from services.runtime import Bus

pytestmark = pytest.mark.integration

RUN_ARGS = ["--field", "S", "--method", "bus", "--seed", "3", "--set", "time_limit_s=300",
            "--set", "clock=realtime", "--no-progress"]  # fmt: skip


@pytest.mark.parametrize("restart", [False, True], ids=["gone", "restarted"])
def test_world_killed_mid_run_ends_the_run_aborted_with_its_reason(
    router: Router, spawn: Callable[..., ServiceProcess], tmp_path: Path, restart: bool
) -> None:
    bus = ["--mode", "client", "--connect", router.endpoint]
    world = spawn("services.world_sim", *bus, "--id", "sim0")
    spawn("services.robot_agent", *bus, "--id", "a0", "--robots", "0-3")
    tracker = spawn(
        "services.tracker", *bus, "--id", "t0", "--db", str(tmp_path / "t.sqlite"),
        "--grace-s", "0.3", "--world-grace-s", "20" if restart else "2",
    )  # fmt: skip
    name = f"wloss{int(restart)}"
    run = f"{name}-S-bus"
    cpt = spawn(
        "deploy", "run", *RUN_ARGS, "--name", name, "--connect", router.endpoint,
        "--out", str(tmp_path / "run"), wait_alive=False, name="cpt run",
    )  # fmt: skip
    world.wait_log("run announced", run=run, timeout_s=60)
    asyncio.run(_tracker_records(router.endpoint, run))  # else nobody knows the run is lost
    world.kill()
    if restart:  # what a supervisor does: the same id, a new process that knows no run
        # (the tracker's grace outlasts its start, so it must tell by asking, not by absence)
        spawn("services.world_sim", *bus, "--id", "sim0")
    lost = tracker.wait_log("run lost with its simulator", run=run, timeout_s=60)
    assert lost["sim"] == "sim0"
    code = cpt.proc.wait(timeout=60)
    out = cpt.stderr()
    assert code != 0, out
    assert f"run {run} aborted" in out, out
    why = "no longer runs it" if restart else "died mid-run"
    assert f"world simulator sim0 {why}" in out, out
    assert not (tmp_path / "run" / "run.json").exists()  # an aborted run is not a result


async def _tracker_records(endpoint: str, run: str, timeout_s: float = 30.0) -> None:
    """Until the tracker has the run's announcement (the world's announce may be in flight when
    its log says announced; a run the tracker never heard of is not the tracker's to close)."""
    deadline = time.monotonic() + timeout_s
    async with Bus(bus_settings(endpoint, mode="client")) as bus:
        while True:
            for r in await bus.query(bus.keys.tracker_run(run), timeout_s=2.0):
                if r.ok and unpack(r.payload).get("status") == "running":
                    return
            assert time.monotonic() < deadline, f"the tracker never recorded {run} as running"
            await asyncio.sleep(0.05)  # the tracker announces no "recorded": ask again
