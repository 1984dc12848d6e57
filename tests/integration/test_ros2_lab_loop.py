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
from typing import Any

import pytest
from conftest import Router, ServiceProcess, bus_settings, free_port

from deploy.security.init import init, parse_hosts
from protocol import decode, unpack
from protocol.messages import RunAccepted, RunEnded, RunRequest
from services.runtime import Bus, SessionSettings
from services.runtime.credentials import session_fields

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


async def _run_on_the_lab(bus: Bus, request: RunRequest) -> tuple[RunEnded, Any]:
    """Start ``request`` on the lab bridge ``lab0``; its end and the tracker's result of it."""
    k = bus.keys
    async with bus.subscribe(k.run_end(request.run), maxsize=4) as end:
        await bus.wait_queryables(k.sim_run_start("lab0", request.run), timeout_s=20.0)
        replies = await bus.query(
            k.sim_run_start("lab0", request.run), payload=request, timeout_s=10.0
        )
        assert [decode(r.payload, [RunAccepted]) for r in replies if r.ok] == [
            RunAccepted(run=request.run, sim="lab0")
        ]
        ended = decode((await end.get(timeout_s=request.time_limit_s + 30.0)).payload, [RunEnded])
    record: dict[str, Any] | None = None
    async with asyncio.timeout(30.0):
        while record is None or record.get("status") != "ended":
            await asyncio.sleep(0.5)
            for r in await bus.query(k.tracker_run(request.run), timeout_s=5.0):
                if r.ok:
                    record = unpack(r.payload)
    return ended, record["result"]


async def test_agents_drive_the_emulated_fleet_through_the_lab_bridge(loop_system: Router) -> None:
    async with Bus(bus_settings(loop_system.endpoint, mode="client")) as bus:
        request = RunRequest(
            run="lab-a",
            field="S",
            method="bus",
            seed=5,
            clock="realtime",
            time_limit_s=TIME_LIMIT_S,
        )
        ended, result = await _run_on_the_lab(bus, request)
        assert ended.reason in ("all_home", "timeout")
        assert ended.dropped == []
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


@pytest.fixture
def secured_loop(spawn: Callable[..., ServiceProcess], tmp_path: Path) -> Path:
    """The loop with TLS, a user per role and the router's access control: the lab bridge as
    ``lab``, the emulated fleet as ``robots`` (the ROS 2 topics only), the agents with their own
    identity. Returns the secured deployment's folder."""
    port = free_port()
    secure = tmp_path / "secure"
    secure.mkdir()
    init(secure, parse_hosts(["localhost=127.0.0.1"]), router=f"tls/127.0.0.1:{port}")
    up = spawn(
        "deploy", "up", "-f", str(secure / "deployment.toml"),
        "--only", "router,tracker,robot_agent", "--log-dir", str(tmp_path / "logs"),
        wait_alive=False, cwd=tmp_path, name="cpt up",
    )  # fmt: skip
    up.wait_log("ready", timeout_s=120)
    lab = tmp_path / "lab.toml"
    fleet_args = ["--field", "S", "--seed", "5", "--robots", "4"]
    subprocess.run(
        [sys.executable, "-m", "services.ros2.fleet", *fleet_args, "--write-lab", str(lab)],
        check=True,
    )
    sec = ["--security", str(secure)]
    spawn("services.ros2.fleet", *sec, "--role", "robots", "--id", "f0", *fleet_args, name="fleet")
    spawn("services.ros2.lab_bridge", *sec, "--role", "lab", "--id", "b0", "--lab", str(lab))
    return secure


async def test_the_loop_runs_in_a_secured_deployment_with_the_lab_and_robots_roles(
    secured_loop: Path,
) -> None:
    """A role that lacked a key the loop needs would leave the robots standing or the run
    unrecorded."""
    secure = secured_loop
    operator = SessionSettings.model_validate(session_fields(secure, "operator", None))
    async with Bus(operator) as bus:
        request = RunRequest(
            run="lab-s", field="S", method="bus", seed=5, clock="realtime", time_limit_s=30.0
        )
        ended, result = await _run_on_the_lab(bus, request)
        assert (ended.reason, ended.dropped) == ("timeout", [])
    xy = result["trajectory"]["xy"]
    moved = [max(abs(p[0] - pts[0][0]) + abs(p[1] - pts[0][1]) for p in pts) for pts in xy.values()]
    assert max(moved) > 0.3  # the agents' commands reached the fleet through the bridge
    assert any(e["old"] == "wait" for e in result["events"])  # gas came through ROS 2
