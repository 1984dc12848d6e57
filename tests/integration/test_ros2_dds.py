"""The gateway with ``--dds``: a Cyclone DDS participant receives the run's poses on
``rt/cpt/robot0/pose`` (type ``geometry_msgs::msg::dds_::PoseStamped_``), discovery on loopback
only, in a domain of its own so that no other test's DDS traffic meets it."""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable

import pytest
from conftest import Router, ServiceProcess, bus_settings
from rosbags.typesys import Stores, get_typestore

from protocol import decode
from protocol.messages import RunAccepted, RunRequest
from services.ros2 import dds
from services.ros2.rmw_zenoh import Node
from services.ros2.topics import pose_topic
from services.runtime import Bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]


@pytest.fixture
def domain(router: Router) -> int:
    return 1 + (router.port + os.getpid()) % 200  # DDS domain ids: 0..232


@pytest.fixture
def system(spawn: Callable[..., ServiceProcess], router: Router, domain: int) -> ServiceProcess:
    spawn("services.world_sim", "--connect", router.endpoint, "--id", "simd", name="world_sim")
    spawn("services.robot_agent", "--robots", "0-3", "--connect", router.endpoint, "--id", "rd")
    return spawn(
        "services.ros2",
        "--connect",
        router.endpoint,
        "--id",
        "gd",
        "--dds",
        "--domain",
        str(domain),
        name="gateway",
    )


async def test_a_cyclone_participant_receives_the_poses(
    system: ServiceProcess, router: Router, domain: int
) -> None:
    peer = dds.DdsNode(Node(domain, "/cpt", "test_listener"))
    try:
        reader = peer.reader(pose_topic(0))
        # A matched DDS reader alone wakes the gateway: no Zenoh subscriber exists.
        system.wait_log("watched: taking the run's feeds", timeout_s=20.0)
        async with Bus(bus_settings(router.endpoint, mode="client")) as bus:
            request = RunRequest(
                run="ros2d", field="M", method="bus", seed=12, time_limit_s=30.0, pace=4.0
            )
            await bus.wait_queryables(bus.keys.run_start(request.run), timeout_s=10.0)
            replies = await bus.query(
                bus.keys.run_start(request.run), payload=request, timeout_s=10.0, target="best"
            )
            assert [decode(r.payload, [RunAccepted]) for r in replies if r.ok] == [
                RunAccepted(run="ros2d", sim="simd")
            ]
            got: list[object] = []
            async with asyncio.timeout(30.0):
                while len(got) < 3:
                    got.extend(reader.take(N=10))
                    await asyncio.sleep(0.05)
        rosbags = get_typestore(Stores.ROS2_JAZZY)
        for sample in got:
            # Decoded by rosbags from the CDR Cyclone received.
            msg = rosbags.deserialize_cdr(sample.serialize(), "geometry_msgs/msg/PoseStamped")
            assert msg.header.frame_id == "map"
            assert 0.0 <= msg.pose.position.x <= 7.0
            assert 0.0 <= msg.pose.position.y <= 5.0
    finally:
        peer.close()
