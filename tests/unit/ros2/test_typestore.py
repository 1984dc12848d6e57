"""The ROS 2 message layer: rosbags' hashes, DDS names, CDR round trips, our builders."""

from __future__ import annotations

import math

import pytest
from rosbags.typesys import Stores

from services.ros2 import typestore as ts

# Computed on this machine by rosbags 0.11.9 and stated in the project's issue 20; a ROS 2
# talker under rmw_zenoh publishes std_msgs/msg/String with this hash in its key.
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_string_hash_is_the_one_ros2_announces() -> None:
    assert ts.type_hash("std_msgs/msg/String") == STRING_HASH


@pytest.mark.parametrize(
    "ros_type",
    [ts.POSE, ts.TWIST, ts.STRING, ts.TF, ts.MARKERS, ts.GAS, ts.ANEMOMETER],
)
def test_jazzy_and_kilted_hash_our_types_alike(ros_type: str) -> None:
    h = ts.type_hash(ros_type)
    assert h.startswith("RIHS01_")
    assert len(h) == 7 + 64
    assert ts.type_hash(ros_type, Stores.ROS2_KILTED) == h


def test_olfaction_msgs_are_registered_from_the_shipped_definitions() -> None:
    gas = ts.msg(ts.GAS)
    assert gas.TECH_MOX == 1
    assert gas.UNITS_VOLT == 1
    fields = [name for name, _ in ts.typestore().fielddefs[ts.GAS][1]]
    assert fields == [
        "header",
        "technology",
        "manufacturer",
        "mpn",
        "raw",
        "raw_units",
        "raw_air",
        "calib_a",
        "calib_b",
    ]
    assert [n for n, _ in ts.typestore().fielddefs[ts.ANEMOMETER][1]] == [
        "header",
        "sensor_label",
        "wind_speed",
        "wind_direction",
    ]
    # Hashes differ per definition: a changed field list would change them.
    assert ts.type_hash(ts.GAS) != ts.type_hash(ts.ANEMOMETER)


def test_dds_names() -> None:
    assert ts.dds_type_name("std_msgs/msg/String") == "std_msgs::msg::dds_::String_"
    assert ts.dds_type_name(ts.POSE) == "geometry_msgs::msg::dds_::PoseStamped_"
    assert ts.ros_type_of_dds("geometry_msgs::msg::dds_::Twist_") == ts.TWIST
    with pytest.raises(ValueError, match="not a ROS 2 DDS type"):
        ts.ros_type_of_dds("geometry_msgs::msg::Twist")


def test_string_cdr_is_the_standard_layout() -> None:
    # encapsulation CDR_LE (00 01 00 00), uint32 length 6 with the NUL, "hello\0"
    assert ts.encode(ts.string("hello"), ts.STRING).hex() == "000100000600000068656c6c6f00"


@pytest.mark.parametrize("theta", [0.0, 0.7, -2.5, math.pi])
def test_pose_round_trip(theta: float) -> None:
    t_ns = 1_700_000_000_123_456_789
    data = ts.encode(ts.pose_stamped(3.25, 1.5, theta, t_ns), ts.POSE)
    back = ts.decode(data, ts.POSE)
    assert back.header.frame_id == "map"
    assert ts.stamp_ns(back.header.stamp) == t_ns
    assert (back.pose.position.x, back.pose.position.y) == (3.25, 1.5)
    d = ts.yaw_of(back.pose.orientation) - theta
    assert abs(math.atan2(math.sin(d), math.cos(d))) < 1e-12


def test_sensor_and_command_messages_round_trip() -> None:
    gas = ts.decode(ts.encode(ts.gas_sensor(57.0, 5, "robot1/base_link"), ts.GAS), ts.GAS)
    assert gas.raw == 57.0
    assert gas.technology == gas.TECH_MOX
    assert gas.header.frame_id == "robot1/base_link"
    wind = ts.decode(
        ts.encode(ts.anemometer(0.5, -1.25, 5, "robot1/base_link", "a"), ts.ANEMOMETER),
        ts.ANEMOMETER,
    )
    assert wind.sensor_label == "a"
    assert wind.wind_speed == pytest.approx(0.5)
    assert wind.wind_direction == pytest.approx(-1.25)
    tw = ts.decode(ts.encode(ts.twist(0.12, -0.4), ts.TWIST), ts.TWIST)
    assert (tw.linear.x, tw.angular.z) == (0.12, -0.4)


def test_markers_and_tf_round_trip() -> None:
    arr = ts.marker_array(
        [ts.marker("to", 3, "LINE_STRIP", 7, points=[(0, 0), (1, 2)], rgb="#ff0000")]
    )
    back = ts.decode(ts.encode(arr, ts.MARKERS), ts.MARKERS)
    m = back.markers[0]
    assert (m.ns, m.id, m.type) == ("to", 3, m.LINE_STRIP)
    assert [(p.x, p.y) for p in m.points] == [(0.0, 0.0), (1.0, 2.0)]
    assert (m.color.r, m.color.g, m.color.b) == (1.0, 0.0, 0.0)
    tf = ts.tf_message([ts.transform("map", "robot0/base_link", 1.0, 2.0, 0.5, 9)])
    t = ts.decode(ts.encode(tf, ts.TF), ts.TF).transforms[0]
    assert t.child_frame_id == "robot0/base_link"
    assert t.header.frame_id == "map"
    assert ts.yaw_of(t.transform.rotation) == pytest.approx(0.5)
