"""The emulated ROS 2 fleet (``python -m services.ros2.fleet``): driven through ``cmd_vel``, it
moves, and its pose, gas and anemometer topics carry the world's state, over rmw_zenoh's keys.

The test is a ROS 2 node of its own (``ZenohNode``: tokens, keys and attachments as rmw_zenoh
lays them out) on the same router: it commands robot 0 forward and robot 1 to turn, and reads
the topics back with rosbags' decoder.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Any

import pytest
from conftest import Router, ServiceProcess, bus_settings

from services.ros2 import topics as tp
from services.ros2 import typestore as ts
from services.ros2.rmw_zenoh import Node
from services.ros2.zenoh_node import ZenohNode
from services.runtime import Bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


@pytest.fixture
def fleet(spawn: Callable[..., ServiceProcess], router: Router) -> ServiceProcess:
    return spawn(
        "services.ros2.fleet",
        "--connect",
        router.endpoint,
        "--id",
        "f0",
        "--robots",
        "2",
        "--field",
        "S",
        "--seed",
        "3",
        "--pose-hz",
        "4",
        name="fleet",
    )


async def latest(node: ZenohNode, topic: tp.Topic, n: int = 2) -> Any:
    async with node.subscribe(topic) as sub:
        got = [node.decode(topic, await sub.get(timeout_s=10.0)) for _ in range(n)]
    return got[-1].message


async def test_the_fleet_moves_on_cmd_vel_and_reports_its_state(
    fleet: ServiceProcess, router: Router
) -> None:
    async with Bus(bus_settings(router.endpoint, mode="client")) as bus:
        node = ZenohNode(bus, Node(0, "/cpt", "test_driver"))
        try:
            first = [await latest(node, tp.pose_topic(r)) for r in (0, 1)]
            forward = node.publisher(tp.cmd_vel_topic(0))
            turn = node.publisher(tp.cmd_vel_topic(1))
            both = asyncio.Event()  # the fleet's subscriptions are declared

            def check(_pub: object) -> None:
                if forward.matched and turn.matched:
                    both.set()

            forward.watch(check)
            turn.watch(check)
            check(None)
            async with asyncio.timeout(10.0):
                await both.wait()
            for _ in range(12):  # 3 s: six cycles
                forward.publish(ts.twist(0.1, 0.0))
                turn.publish(ts.twist(0.0, 1.0))
                await asyncio.sleep(0.25)
            after = [await latest(node, tp.pose_topic(r)) for r in (0, 1)]
            gas = await latest(node, tp.gas_topic(0))
            wind = await latest(node, tp.anemometer_topic(0))
        finally:
            node.close()
    p0, q0 = first[0].pose, after[0].pose
    moved = math.hypot(q0.position.x - p0.position.x, q0.position.y - p0.position.y)
    assert moved > 0.1  # 0.1 m/s for about 3 s, less the turn-in-place and the last cycle
    heading = ts.yaw_of(q0.orientation)
    direction = math.atan2(q0.position.y - p0.position.y, q0.position.x - p0.position.x)
    assert abs(math.atan2(math.sin(direction - heading), math.cos(direction - heading))) < 0.3
    p1, q1 = first[1].pose, after[1].pose
    turned = ts.yaw_of(q1.orientation) - ts.yaw_of(p1.orientation)
    assert abs(math.atan2(math.sin(turned), math.cos(turned))) > 0.3
    assert math.hypot(q1.position.x - p1.position.x, q1.position.y - p1.position.y) < 0.05
    assert gas.header.frame_id == "robot0/base_link"
    assert math.isfinite(gas.raw)
    assert wind.header.frame_id == "robot0/base_link"
    assert 0.0 <= wind.wind_speed < 5.0
