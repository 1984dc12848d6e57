"""The DDS side's types: generated from rosbags' definitions, serialised by Cyclone DDS exactly as
rosbags serialises them (so a DDS peer and an rmw_zenoh peer get the same CDR)."""

from __future__ import annotations

from typing import Any

import pytest

from services.ros2 import dds
from services.ros2 import typestore as ts
from services.ros2.rmw_zenoh import Node
from services.ros2.topics import TF_TOPIC, pose_topic

MESSAGES: list[tuple[str, Any]] = [
    (ts.TWIST, ts.twist(0.1, -0.3)),
    (ts.POSE, ts.pose_stamped(1.0, 2.0, 0.3, 1_700_000_000_000_000_001)),
    (ts.GAS, ts.gas_sensor(37.0, 5, "robot0/base_link")),
    (ts.ANEMOMETER, ts.anemometer(0.4, -2.0, 5, "robot0/base_link", "robot0/anemometer")),
    (ts.STRING, ts.string("track_out")),
    (ts.TF, ts.tf_message([ts.transform("map", "robot0/base_link", 1.0, 2.0, 3.0, 4)])),
    (
        ts.MARKERS,
        ts.marker_array(
            [ts.marker("plume", 0, "CUBE_LIST", 5, points=[(0, 0), (1, 1)], colors=["#ff0000"] * 2)]
        ),
    ),
]


@pytest.mark.parametrize(("ros_type", "message"), MESSAGES)
def test_cyclone_and_rosbags_write_the_same_cdr(ros_type: str, message: Any) -> None:
    sample = dds.to_idl(message, ros_type)
    assert sample.serialize() == ts.encode(message, ros_type)
    back = dds.from_idl(sample, ros_type)
    assert ts.encode(back, ros_type) == ts.encode(message, ros_type)


def test_dds_names() -> None:
    assert dds.idl_type(ts.POSE).__idl_typename__ == "geometry_msgs::msg::dds_::PoseStamped_"
    node = Node(0, "/cpt", "cpt_gateway")
    assert dds.dds_topic_name(node, pose_topic(0)) == "rt/cpt/robot0/pose"
    assert dds.dds_topic_name(node, TF_TOPIC) == "rt/tf"


def test_discovery_is_unicast_on_the_given_interface() -> None:
    xml = dds.loopback_config(["127.0.0.1", "127.0.0.2"])
    assert "<AllowMulticast>false</AllowMulticast>" in xml
    assert '<NetworkInterface address="127.0.0.1"/>' in xml
    assert '<Peer address="127.0.0.1"/><Peer address="127.0.0.2"/>' in xml
