"""The ROS 2 gateway over rmw_zenoh's layout, as a ROS 2 tool on the same Zenoh network sees it.

Real processes: a router, the world simulator, the robot agents and ``python -m services.ros2``.
The test is a plain Zenoh client: it subscribes to the key a ROS 2 subscriber under rmw_zenoh
would (``0/cpt/robot0/pose/geometry_msgs::msg::dds_::PoseStamped_/<RIHS01 hash rosbags
computes>``), decodes the payloads with rosbags' own typestore (not ours), reads rmw_zenoh's
attachment, and lists the liveliness tokens. Before it subscribes the gateway takes no feed.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import pytest
from conftest import Router, ServiceProcess, bus_settings
from rosbags.typesys import Stores, get_typestore

from protocol import decode
from protocol.messages import RunAccepted, RunRequest
from services.ros2.rmw_zenoh import gid_of, parse_token
from services.runtime import Bus
from services.runtime.zext import parse_rmw_attachment

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

POSE = "geometry_msgs/msg/PoseStamped"


@pytest.fixture
def system(spawn: Callable[..., ServiceProcess], router: Router) -> ServiceProcess:
    spawn("services.world_sim", "--connect", router.endpoint, "--id", "simg", name="world_sim")
    spawn("services.robot_agent", "--robots", "0-3", "--connect", router.endpoint, "--id", "rg")
    return spawn("services.ros2", "--connect", router.endpoint, "--id", "g0", name="gateway")


async def test_a_zenoh_client_reads_robot_poses_and_the_ros2_graph(
    system: ServiceProcess, router: Router
) -> None:
    rosbags = get_typestore(Stores.ROS2_JAZZY)
    key = f"0/cpt/robot0/pose/geometry_msgs::msg::dds_::PoseStamped_/{rosbags.hash_rihs01(POSE)}"
    settings = bus_settings(router.endpoint, mode="client")
    async with Bus(settings) as bus:
        # The graph: the node's token and its publishers', whatever the gateway's zid (declared
        # one after the other at its start: wait for the last robot's too).
        want = {"/tf", "/cpt/markers", "/cpt/robot0/pose", "/cpt/robot3/cmd_vel", "/cpt/robot3/gas"}
        async with asyncio.timeout(10.0):
            while True:
                tokens = await bus.alive("@ros2_lv/0/**")
                pubs = [parse_token(t) for t in tokens if "/MP/" in t]
                node_tokens = [t for t in tokens if t.endswith("/NN/%/%cpt/cpt_gateway")]
                if node_tokens and want <= {p.topic for p in pubs}:
                    break
                await asyncio.sleep(0.1)
        node = parse_token(node_tokens[0])
        pose_pub = next(p for p in pubs if p.topic == "/cpt/robot0/pose")
        assert pose_pub.zid == node.zid
        assert (pose_pub.ros_type, pose_pub.type_hash) == (POSE, rosbags.hash_rihs01(POSE))
        assert pose_pub.qos is not None
        assert not pose_pub.qos.reliable  # a sensor stream: best effort
        assert all(p.zid == node.zid and p.node_name == "cpt_gateway" for p in pubs)
        assert len({p.entity_id for p in pubs}) == len(pubs)  # one id per entity
        pose_token = next(t for t in tokens if "/MP/" in t and "%cpt%robot0%pose/" in t)
        assert not any(r.get("msg") == "watched: taking the run's feeds" for r in system.lines)

        async with bus.subscribe(key, policy="block", attachments=True) as sub:
            system.wait_log("watched: taking the run's feeds", timeout_s=10.0)
            request = RunRequest(
                run="ros2g", field="M", method="bus", seed=11, time_limit_s=30.0, pace=4.0
            )
            await bus.wait_queryables(bus.keys.run_start(request.run), timeout_s=10.0)
            replies = await bus.query(
                bus.keys.run_start(request.run), payload=request, timeout_s=10.0, target="best"
            )
            assert [decode(r.payload, [RunAccepted]) for r in replies if r.ok] == [
                RunAccepted(run="ros2g", sim="simg")
            ]
            samples = [await sub.get(timeout_s=30.0) for _ in range(3)]
    seqs = []
    for s in samples:
        assert s.key == key
        msg = rosbags.deserialize_cdr(s.payload, POSE)
        assert msg.header.frame_id == "map"
        p = msg.pose.position
        assert 0.0 <= p.x <= 7.0
        assert 0.0 <= p.y <= 5.0
        q = msg.pose.orientation
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-9)
        assert s.attachment is not None
        att = parse_rmw_attachment(s.attachment)
        assert att.source_gid == gid_of(pose_token)
        seqs.append(att.sequence_number)
    assert seqs == sorted(seqs)
    assert seqs[0] >= 1
    assert len(set(seqs)) == 3
    # Nobody watches any more: the gateway drops its feeds.
    system.wait_log("unwatched: dropping the feeds", timeout_s=10.0)
