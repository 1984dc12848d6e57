"""How rmw_zenoh (the ROS 2 middleware over Zenoh, Jazzy and Kilted) lays ROS 2 out on Zenoh.

Pure functions of names and numbers; docs/ros2.md has the layout and what was checked against
rmw_zenoh's sources and tests. In short:

- a topic's data is on ``<domain>/<topic without its leading slash>/<DDS type name>/<RIHS01
  hash>``, each sample a CDR payload with an attachment (sequence number, source timestamp,
  source GID; serialised with Zenoh's own serializer in ``services/runtime/zext.py``);
- every node and every publisher or subscription holds a liveliness token, ``@ros2_lv/<domain>/
  <session zid>/<node id>/<entity id>/<NN|MP|MS|SS|SC>/<enclave>/<namespace>/<node name>`` and,
  for a topic entity, ``/<topic>/<DDS type>/<hash>/<QoS>``, with ``/`` in names mangled to
  ``%``; this graph is what ``ros2 node list`` and ``ros2 topic list`` read;
- the QoS part lists only what differs from rmw_zenoh's default profile (reliable, volatile,
  keep last 42, infinite deadline, lifespan and lease, automatic liveliness), as
  ``reliability:durability:history,depth:deadline_s,deadline_ns:lifespan_s,lifespan_ns:
  liveliness,lease_s,lease_ns`` with rmw's enum values;
- an entity's GID is the XXH3 128-bit hash of its token key, low 64 bits first (each little
  endian, as rmw_zenoh copies the two halves on the little-endian machines ROS 2 runs on).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import xxhash

from services.ros2.typestore import dds_type_name, ros_type_of_dds, type_hash

ADMIN_SPACE = "@ros2_lv"
SLASH = "%"
GID_SIZE = 16

EntityKind = Literal["NN", "MP", "MS", "SS", "SC"]

# rmw's enum values (rmw/types.h), as rmw_zenoh writes them in tokens.
SYSTEM_DEFAULT = 0
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
AUTOMATIC, MANUAL_BY_TOPIC = 1, 3
# RMW_DURATION_INFINITE: {9223372036 s, 854775807 ns}
INFINITE = (9_223_372_036, 854_775_807)


@dataclass(frozen=True)
class QoS:
    """A QoS profile as rmw holds it (after rmw_zenoh filled in its defaults)."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 42
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: int = AUTOMATIC
    lease: tuple[int, int] = INFINITE

    @property
    def reliable(self) -> bool:
        return self.reliability != BEST_EFFORT


# rmw_zenoh's default profile: what the QoS part of a token leaves out.
RMW_ZENOH_DEFAULT = QoS()
# rclcpp's default (keep last 10, reliable) and sensor-data (keep last 5, best effort) profiles.
DEFAULT = replace(RMW_ZENOH_DEFAULT, depth=10)
SENSOR_DATA = replace(RMW_ZENOH_DEFAULT, reliability=BEST_EFFORT, depth=5)


def _part(value: int, default: int) -> str:
    return "" if value == default else str(value)


def qos_keyexpr(qos: QoS) -> str:
    """The QoS part of a topic entity's token."""
    d = RMW_ZENOH_DEFAULT
    return ":".join(
        [
            _part(qos.reliability, d.reliability),
            _part(qos.durability, d.durability),
            f"{_part(qos.history, d.history)},{_part(qos.depth, d.depth)}",
            f"{_part(qos.deadline[0], d.deadline[0])},{_part(qos.deadline[1], d.deadline[1])}",
            f"{_part(qos.lifespan[0], d.lifespan[0])},{_part(qos.lifespan[1], d.lifespan[1])}",
            f"{_part(qos.liveliness, d.liveliness)},{_part(qos.lease[0], d.lease[0])},"
            f"{_part(qos.lease[1], d.lease[1])}",
        ]
    )


def parse_qos_keyexpr(text: str) -> QoS:
    """The inverse of ``qos_keyexpr``; ``ValueError`` for a malformed part."""
    parts = text.split(":")
    if len(parts) != 6:
        raise ValueError(f"QoS part {text!r} has {len(parts)} fields, not 6")
    hist, dead, life, live = (p.split(",") for p in parts[2:])
    if (len(hist), len(dead), len(life), len(live)) != (2, 2, 2, 3):
        raise ValueError(f"QoS part {text!r} is malformed")
    d = RMW_ZENOH_DEFAULT

    def num(s: str, default: int) -> int:
        return default if s == "" else int(s)

    return QoS(
        reliability=num(parts[0], d.reliability),
        durability=num(parts[1], d.durability),
        history=num(hist[0], d.history),
        depth=num(hist[1], d.depth),
        deadline=(num(dead[0], d.deadline[0]), num(dead[1], d.deadline[1])),
        lifespan=(num(life[0], d.lifespan[0]), num(life[1], d.lifespan[1])),
        liveliness=num(live[0], d.liveliness),
        lease=(num(live[1], d.lease[0]), num(live[2], d.lease[1])),
    )


def mangle(name: str) -> str:
    return name.replace("/", SLASH)


def demangle(name: str) -> str:
    return name.replace(SLASH, "/")


def topic_key(domain: int, topic: str, ros_type: str) -> str:
    """The key expression a topic's samples travel on."""
    return f"{domain}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash(ros_type)}"


@dataclass(frozen=True)
class Node:
    """A ROS 2 node as the graph sees it."""

    domain: int
    namespace: str  # "/" or "/cpt"
    name: str
    enclave: str = "/"

    def resolve(self, topic: str) -> str:
        """A topic name relative to this node's namespace, or absolute (``/tf``)."""
        if topic.startswith("/"):
            return topic
        return f"{self.namespace.rstrip('/')}/{topic}"


@dataclass(frozen=True)
class Entity:
    """One liveliness token, taken apart."""

    domain: int
    zid: str
    node_id: int
    entity_id: int
    kind: EntityKind
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    ros_type: str | None = None
    type_hash: str | None = None
    qos: QoS | None = None


def node_token(zid: str, node_id: int, node: Node) -> str:
    """A node's token (rmw_zenoh gives a node its own id twice: node id and entity id)."""
    return "/".join(
        [
            ADMIN_SPACE,
            str(node.domain),
            zid,
            str(node_id),
            str(node_id),
            "NN",
            mangle(node.enclave),
            mangle(node.namespace),
            mangle(node.name),
        ]
    )


def topic_token(
    zid: str,
    node_id: int,
    entity_id: int,
    kind: Literal["MP", "MS"],
    node: Node,
    topic: str,
    ros_type: str,
    qos: QoS,
) -> str:
    """A publisher's (``MP``) or subscription's (``MS``) token; ``topic`` is resolved against
    the node's namespace."""
    base = "/".join(
        [
            ADMIN_SPACE,
            str(node.domain),
            zid,
            str(node_id),
            str(entity_id),
            kind,
            mangle(node.enclave),
            mangle(node.namespace),
            mangle(node.name),
        ]
    )
    return "/".join(
        [
            base,
            mangle(node.resolve(topic)),
            dds_type_name(ros_type),
            type_hash(ros_type),
            qos_keyexpr(qos),
        ]
    )


def parse_token(key: str) -> Entity:
    """A liveliness token's parts; ``ValueError`` if it is not rmw_zenoh's."""
    parts = key.split("/")
    if len(parts) < 9 or parts[0] != ADMIN_SPACE or any(p == "" for p in parts):
        raise ValueError(f"{key!r} is not an rmw_zenoh liveliness token")
    kind = parts[5]
    if kind not in ("NN", "MP", "MS", "SS", "SC"):
        raise ValueError(f"{key!r} names no entity kind")
    common: dict[str, Any] = {
        "domain": int(parts[1]),
        "zid": parts[2],
        "node_id": int(parts[3]),
        "entity_id": int(parts[4]),
        "kind": kind,
        "enclave": demangle(parts[6]),
        "namespace": demangle(parts[7]),
        "node_name": demangle(parts[8]),
    }
    if kind == "NN":
        if len(parts) != 9:
            raise ValueError(f"node token {key!r} has {len(parts)} parts, not 9")
        return Entity(**common)
    if len(parts) != 13:
        raise ValueError(f"entity token {key!r} has {len(parts)} parts, not 13")
    return Entity(
        **common,
        topic=demangle(parts[9]),
        ros_type=ros_type_of_dds(parts[10]),
        type_hash=demangle(parts[11]),
        qos=parse_qos_keyexpr(parts[12]),
    )


def gid_of(token_key: str) -> bytes:
    """An entity's GID: XXH3-128 of its token key, the low 64 bits first, each little endian."""
    h = xxhash.xxh3_128_intdigest(token_key.encode())
    low, high = h & 0xFFFF_FFFF_FFFF_FFFF, h >> 64
    return low.to_bytes(8, "little") + high.to_bytes(8, "little")
