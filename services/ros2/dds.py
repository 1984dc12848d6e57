"""The gateway's topics over DDS (Cyclone DDS), as ROS 2's DDS middlewares lay them out.

Opt-in (``python -m services.ros2 --dds``, docs/ros2.md). A ROS 2 topic ``/cpt/robot0/pose`` is
the DDS topic ``rt/cpt/robot0/pose`` of type ``geometry_msgs::msg::dds_::PoseStamped_``. The
DDS types are not written by hand: ``idl_type`` generates each one as a Cyclone ``IdlStruct``
from rosbags' field definitions of the ROS type (the same typestore the CDR and the hashes come
from), so the two serialisers agree byte for byte (tests/unit/ros2/test_dds.py checks it).
Discovery is limited to what the deployment configures: unicast to the listed peers (loopback
by default), multicast off, on the loopback interface unless told otherwise.
"""

# mypy: disallow-untyped-calls=False
# (cyclonedds' Listener is unannotated; its idl types are indexed at run time, not generics)
from __future__ import annotations

import asyncio
import contextlib
import types
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

from cyclonedds.core import Listener
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as idl
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic as DdsTopic
from cyclonedds.util import duration

from services.ros2 import typestore as ts
from services.ros2.rmw_zenoh import Node
from services.ros2.topics import Topic

_BASE: dict[str, Any] = {
    "bool": bool,
    "byte": idl.uint8,
    "octet": idl.uint8,
    "char": idl.uint8,
    "int8": idl.int8,
    "uint8": idl.uint8,
    "int16": idl.int16,
    "uint16": idl.uint16,
    "int32": idl.int32,
    "uint32": idl.uint32,
    "int64": idl.int64,
    "uint64": idl.uint64,
    "float32": idl.float32,
    "float64": idl.float64,
    "string": str,
}
# rosbags' node kinds in its field definitions
_BASE_NODE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4


def dds_topic_name(node: Node, topic: Topic) -> str:
    """ROS 2's DDS topic name: ``rt`` + the resolved topic name."""
    return "rt" + node.resolve(topic.name)


def _field_type(node: tuple[Any, Any]) -> Any:
    kind, spec = node
    if kind == _BASE_NODE:
        name, bound = spec
        if name == "string" and bound:
            return idl.bounded_str[bound]  # type: ignore[misc]
        return _BASE[name]
    if kind == _NAME:
        return idl_type(spec)
    if kind == _ARRAY:
        inner, n = spec
        return idl.array[_field_type(inner), n]  # type: ignore[misc]
    if kind == _SEQUENCE:
        inner, bound = spec
        item = _field_type(inner)
        if bound:
            return idl.sequence[item, bound]  # type: ignore[misc]
        return idl.sequence[item]  # type: ignore[misc]
    raise ValueError(f"unknown field kind {kind}")


@cache
def idl_type(ros_type: str) -> type[IdlStruct]:
    """The Cyclone DDS struct of ``ros_type``, named as ROS 2 names it on DDS."""
    _consts, fields = ts.typestore().fielddefs[ros_type]
    annotations = {name: _field_type(node) for name, node in fields}
    short = ros_type.replace("/", "_")

    def body(ns: dict[str, Any]) -> None:
        ns["__annotations__"] = annotations
        ns["__module__"] = __name__

    cls = types.new_class(short, (IdlStruct,), {"typename": ts.dds_type_name(ros_type)}, body)
    return dataclass(cls)


def to_idl(message: Any, ros_type: str) -> IdlStruct:
    """A rosbags message as its Cyclone struct."""
    _consts, fields = ts.typestore().fielddefs[ros_type]
    values = {name: _to_idl_value(getattr(message, name), node) for name, node in fields}
    return idl_type(ros_type)(**values)


def _to_idl_value(value: Any, node: tuple[Any, Any]) -> Any:
    kind, spec = node
    if kind == _NAME:
        return to_idl(value, spec)
    if kind in (_ARRAY, _SEQUENCE):
        inner = spec[0]
        return [_to_idl_value(v, inner) for v in value]
    if kind == _BASE_NODE and spec[0] in ("float32", "float64"):
        return float(value)
    if kind == _BASE_NODE and spec[0] not in ("string", "bool"):
        return int(value)
    return value


def from_idl(sample: Any, ros_type: str) -> Any:
    """A Cyclone struct as the rosbags message (via CDR: both sides serialise it alike)."""
    return ts.decode(sample.serialize(), ros_type)


def loopback_config(peers: Sequence[str] = ("127.0.0.1",), interface: str = "127.0.0.1") -> str:
    """Cyclone's configuration: one interface, no multicast, unicast discovery of ``peers``."""
    peer_xml = "".join(f'<Peer address="{p}"/>' for p in peers)
    return (
        '<CycloneDDS><Domain id="any"><General><Interfaces>'
        f'<NetworkInterface address="{interface}"/></Interfaces>'
        "<AllowMulticast>false</AllowMulticast></General>"
        f"<Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>64"
        f"</MaxAutoParticipantIndex><Peers>{peer_xml}</Peers></Discovery></Domain></CycloneDDS>"
    )


def qos_of(topic: Topic) -> Qos:
    reliability = (
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100))
        if topic.qos.reliable
        else Policy.Reliability.BestEffort
    )
    return Qos(reliability, Policy.History.KeepLast(topic.qos.depth), Policy.Durability.Volatile)


class DdsPublisher:
    """One topic's DDS writer; ``matched`` follows its publication-matched status."""

    def __init__(self, participant: DomainParticipant, node: Node, topic: Topic) -> None:
        self.topic = topic
        self.matched = False
        self._watchers: list[Callable[[DdsPublisher], None]] = []
        self._loop = asyncio.get_running_loop()
        dds_topic = DdsTopic(participant, dds_topic_name(node, topic), idl_type(topic.ros_type))
        listener = Listener(on_publication_matched=self._on_matched)
        self.writer = DataWriter(participant, dds_topic, qos=qos_of(topic), listener=listener)

    def _on_matched(self, _writer: Any, status: Any) -> None:  # a Cyclone thread
        matched = status.current_count > 0
        with contextlib.suppress(RuntimeError):  # the loop closed at shutdown
            self._loop.call_soon_threadsafe(self._set, matched)

    def _set(self, matched: bool) -> None:
        self.matched = matched
        for watch in self._watchers:
            watch(self)

    def watch(self, callback: Callable[[DdsPublisher], None]) -> None:
        self._watchers.append(callback)

    def publish(self, message: Any) -> None:
        self.writer.write(to_idl(message, self.topic.ros_type))


class DdsNode:
    """The gateway's DDS side: one participant in ``node.domain``."""

    def __init__(
        self, node: Node, *, peers: Sequence[str] = ("127.0.0.1",), interface: str = "127.0.0.1"
    ) -> None:
        self.node = node
        self.domain = Domain(node.domain, loopback_config(peers, interface))
        self.participant = DomainParticipant(node.domain)
        self.publishers: dict[str, DdsPublisher] = {}

    def publisher(self, topic: Topic) -> DdsPublisher:
        name = self.node.resolve(topic.name)
        if name not in self.publishers:
            self.publishers[name] = DdsPublisher(self.participant, self.node, topic)
        return self.publishers[name]

    def reader(self, topic: Topic) -> DataReader[Any]:
        """A DDS reader of ``topic`` (tests, the lab bridge): take samples, ``from_idl`` them."""
        dds_topic = DdsTopic(
            self.participant, dds_topic_name(self.node, topic), idl_type(topic.ros_type)
        )
        return DataReader(self.participant, dds_topic, qos=qos_of(topic))

    def close(self) -> None:
        self.publishers.clear()
        # Cyclone frees the participant's entities with it.
        with contextlib.suppress(Exception):
            self.participant.__del__()
