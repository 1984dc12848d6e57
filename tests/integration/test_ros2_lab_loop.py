"""The closed loop through ROS 2: agents -> lab bridge -> ROS 2 topics -> emulated fleet, and back.

Real processes on one router: the emulated fleet (``python -m services.ros2.fleet``: the world
simulator behind cmd_vel / pose / gas / anemometer, over rmw_zenoh's keys, or over DDS alone in
a DDS domain of its own on loopback), the lab bridge
(``python -m services.ros2.lab_bridge`` with the fleet's own lab TOML), the robot agents and the
tracker, unchanged. A real-time run is started as any run is; it must end, the tracker must have
recorded it from the tracked poses, and the agents' behaviours must show they sensed the plume
through the ROS 2 topics (a Wait ends only at a detection).
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Router, ServiceProcess, bus_settings

from protocol import decode, unpack
from protocol.messages import RunAccepted, RunEnded, RunRequest
from services.runtime import Bus

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(300)]

TIME_LIMIT_S = 60.0


@pytest.fixture(params=["zenoh", "dds"])
def loop_system(
    request: pytest.FixtureRequest,
    spawn: Callable[..., ServiceProcess],
    router: Router,
    tmp_path: Path,
) -> Router:
    lab = tmp_path / "lab.toml"
    domain = 1 + (router.port + os.getpid()) % 200  # DDS: a domain no other test uses
    fleet_args = ["--field", "S", "--seed", "5", "--robots", "4", "--domain", str(domain)]
    ros = ["--dds-only"] if request.param == "dds" else []
    bridge_ros = ["--ros", request.param]
    subprocess.run(
        [sys.executable, "-m", "services.ros2.fleet", *fleet_args, "--write-lab", str(lab)],
        check=True,
    )
    bus = ["--connect", router.endpoint]
    spawn("services.tracker", *bus, "--id", "t0", "--db", str(tmp_path / "t.sqlite"))
    spawn("services.ros2.fleet", *bus, "--id", "f0", *fleet_args, *ros, name="fleet")
    spawn(
        "services.ros2.lab_bridge",
        *bus,
        "--id",
        "b0",
        "--lab",
        str(lab),
        *bridge_ros,
        name="bridge",
    )
    spawn("services.robot_agent", "--robots", "0-3", *bus, "--id", "ra")
    return router


async def test_agents_drive_the_emulated_fleet_through_the_lab_bridge(loop_system: Router) -> None:
    async with Bus(bus_settings(loop_system.endpoint, mode="client")) as bus:
        k = bus.keys
        request = RunRequest(
            run="lab-a",
            field="S",
            method="bus",
            seed=5,
            clock="realtime",
            time_limit_s=TIME_LIMIT_S,
        )
        async with bus.subscribe(k.run_end(request.run), maxsize=4) as end:
            await bus.wait_queryables(k.sim_run_start("lab0", request.run), timeout_s=10.0)
            replies = await bus.query(
                k.sim_run_start("lab0", request.run), payload=request, timeout_s=10.0
            )
            assert [decode(r.payload, [RunAccepted]) for r in replies if r.ok] == [
                RunAccepted(run="lab-a", sim="lab0")
            ]
            ended = decode((await end.get(timeout_s=TIME_LIMIT_S + 30.0)).payload, [RunEnded])
        assert ended.reason in ("all_home", "timeout")
        assert ended.dropped == []
        record = None
        async with asyncio.timeout(30.0):
            while record is None or record.get("status") != "ended":
                await asyncio.sleep(0.5)
                for r in await bus.query(k.tracker_run(request.run), timeout_s=5.0):
                    if r.ok:
                        record = unpack(r.payload)
    result = record["result"]
    frames = len(result["trajectory"]["k"])
    assert frames >= 0.8 * ended.k  # the tracked poses, cycle by cycle
    xy = result["trajectory"]["xy"]
    assert sorted(int(r) for r in xy) == [0, 1, 2, 3]
    moved = [max(abs(p[0] - pts[0][0]) + abs(p[1] - pts[0][1]) for p in pts) for pts in xy.values()]
    assert max(moved) > 0.5  # the agents' commands reached the fleet
    events = result["events"]
    assert any(e["old"] == "wait" for e in events)  # a detection: gas came through ROS 2
    print(
        f"lab loop: {ended.reason} at k={ended.k}, {len(result['trackouts'])} Track-Outs, "
        f"{len(events)} behaviour changes"
    )
