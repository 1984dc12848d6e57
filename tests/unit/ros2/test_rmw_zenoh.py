"""rmw_zenoh's layout (Jazzy/Kilted): golden keys from rmw_zenoh's sources and tests.

The goldens: ``@ros2_lv/0/session99/0/0/NN/%/%/cascade_node`` (a node token in rmw_zenoh's
test_graph_cache.cpp), a talker's publisher token on ``/chatter`` with keep-last 7
(``.../0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/<hash>/::,7:,:,:,,``, quoted in
issue 20 from rmw_zenoh's tests), the data key ``<domain>/chatter/<DDS type>/<hash>``, and the
QoS strings that rmw_zenoh's ``qos_to_keyexpr`` gives for rmw's standard profiles.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import xxhash

from services.ros2 import rmw_zenoh as rz
from services.ros2.rmw_zenoh import QoS

STRING = "std_msgs/msg/String"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ZID = "3f1c0a9be2d84b7c8e6a5d4c3b2a1908"


def test_node_token_golden() -> None:
    node = rz.Node(domain=0, namespace="/", name="cascade_node")
    assert rz.node_token("session99", 0, node) == "@ros2_lv/0/session99/0/0/NN/%/%/cascade_node"


def test_talker_publisher_token_golden() -> None:
    node = rz.Node(domain=0, namespace="/", name="talker")
    key = rz.topic_token(ZID, 0, 11, "MP", node, "chatter", STRING, replace(rz.DEFAULT, depth=7))
    assert key == (
        f"@ros2_lv/0/{ZID}/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        f"{STRING_HASH}/::,7:,:,:,,"
    )


def test_talker_data_key_golden() -> None:
    assert (
        rz.topic_key(0, "/chatter", STRING)
        == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    assert rz.topic_key(5, "/cpt/robot0/pose", "geometry_msgs/msg/PoseStamped").startswith(
        "5/cpt/robot0/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_"
    )


def test_namespaced_publisher_token() -> None:
    node = rz.Node(domain=0, namespace="/cpt", name="cpt_gateway")
    key = rz.topic_token(ZID, 0, 1, "MP", node, "robot0/pose", STRING, rz.SENSOR_DATA)
    assert key.startswith(f"@ros2_lv/0/{ZID}/0/1/MP/%/%cpt/cpt_gateway/%cpt%robot0%pose/")
    assert key.endswith("/2::,5:,:,:,,")
    # An absolute topic stays absolute.
    tf = rz.topic_token(ZID, 0, 2, "MP", node, "/tf", STRING, replace(rz.DEFAULT, depth=100))
    assert "/cpt_gateway/%tf/" in tf


@pytest.mark.parametrize(
    ("qos", "text"),
    [
        (rz.RMW_ZENOH_DEFAULT, "::,:,:,:,,"),
        (rz.DEFAULT, "::,10:,:,:,,"),  # rclcpp's default: keep last 10
        (rz.SENSOR_DATA, "2::,5:,:,:,,"),  # rmw_qos_profile_sensor_data
        (QoS(reliability=rz.BEST_EFFORT, durability=rz.TRANSIENT_LOCAL), "2:1:,:,:,:,,"),
        (QoS(history=rz.KEEP_ALL, depth=0, deadline=(1, 500)), "::2,0:1,500:,:,,"),
        (QoS(liveliness=rz.MANUAL_BY_TOPIC, lease=(3, 0)), "::,:,:,:3,3,0"),
    ],
)
def test_qos_keyexpr(qos: QoS, text: str) -> None:
    assert rz.qos_keyexpr(qos) == text
    assert rz.parse_qos_keyexpr(text) == qos


@pytest.mark.parametrize("bad", ["", "::,:,:,:,", "1:2:3:4:5:6", "::,:,:,:,,:"])
def test_malformed_qos_is_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="QoS part"):
        rz.parse_qos_keyexpr(bad)


def test_tokens_parse_back() -> None:
    node = rz.Node(domain=3, namespace="/cpt", name="cpt_gateway")
    key = rz.topic_token(
        ZID, 0, 4, "MS", node, "robot2/cmd_vel", "geometry_msgs/msg/Twist", rz.DEFAULT
    )
    e = rz.parse_token(key)
    assert (e.domain, e.zid, e.node_id, e.entity_id, e.kind) == (3, ZID, 0, 4, "MS")
    assert (e.enclave, e.namespace, e.node_name) == ("/", "/cpt", "cpt_gateway")
    assert e.topic == "/cpt/robot2/cmd_vel"
    assert e.ros_type == "geometry_msgs/msg/Twist"
    assert e.qos == rz.DEFAULT
    assert e.type_hash is not None
    n = rz.parse_token("@ros2_lv/0/session99/0/0/NN/%/%/cascade_node")
    assert (n.kind, n.node_name, n.namespace, n.topic) == ("NN", "cascade_node", "/", None)


@pytest.mark.parametrize(
    "bad",
    [
        "@ros2_lv/0/z/0/0/NN/%/%",  # too short
        "@ros2_lv/0/z/0/0/XX/%/%/n",  # no such entity
        "other/0/z/0/0/NN/%/%/n",  # not the admin space
        "@ros2_lv/0/z/0/1/MP/%/%/n/%t/std_msgs::msg::dds_::String_/RIHS01_x",  # no QoS
    ],
)
def test_foreign_tokens_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match=r"token|entity"):
        rz.parse_token(bad)


def test_gid_is_xxh3_128_of_the_token_low_half_first() -> None:
    key = "@ros2_lv/0/session99/0/0/NN/%/%/cascade_node"
    gid = rz.gid_of(key)
    assert len(gid) == rz.GID_SIZE
    digest = xxhash.xxh3_128_digest(key.encode())  # canonical: big endian, high half first
    assert gid == digest[8:][::-1] + digest[:8][::-1]
    assert rz.gid_of(key + "x") != gid
