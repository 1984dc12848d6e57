"""A ROS 2 node over rmw_zenoh's layout, on one of our bus sessions (docs/ros2.md).

``ZenohNode`` declares the node's liveliness token and, per topic, a Zenoh publisher on the
topic's key with the publisher's token (``MP``), or a subscriber with its token (``MS``): what a
ROS 2 process under rmw_zenoh declares, so ``ros2 topic list`` / ``echo`` on the same Zenoh
network see our topics and we see theirs. Entity ids count from 0 per node, the node first, as a
fresh rmw_zenoh context numbers them. Payloads are CDR through rosbags
(``services/ros2/typestore.py``); every sample carries rmw_zenoh's attachment.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

from services.ros2 import typestore as ts
from services.ros2.rmw_zenoh import Node, gid_of, node_token, topic_key, topic_token
from services.ros2.topics import Topic
from services.runtime import Bus, Policy, Publisher, Subscription, Token
from services.runtime.zext import RmwAttachment, parse_rmw_attachment, rmw_attachment


class RosPublisher:
    """One topic's publisher: ``publish(message)`` encodes, attaches and puts it.

    ``matched`` follows Zenoh's matching status (some subscriber on the key, wherever it is):
    the gateway builds no message while it is False.
    """

    def __init__(self, pub: Publisher, token: Token, topic: Topic, token_key: str) -> None:
        self._pub = pub
        self._token = token
        self.topic = topic
        self.key = pub.key
        self.token_key = token_key
        self.gid = gid_of(token_key)
        self.sequence_number = 0
        self.matched = pub.matching
        self._watchers: list[Callable[[RosPublisher], None]] = []
        pub.on_matching(self._on_matching)

    def _on_matching(self, matching: bool) -> None:
        self.matched = matching
        for watch in self._watchers:
            watch(self)

    def watch(self, callback: Callable[[RosPublisher], None]) -> None:
        """Call ``callback(self)`` on the loop whenever ``matched`` may have changed."""
        self._watchers.append(callback)

    def publish(self, message: Any) -> None:
        self.publish_cdr(ts.encode(message, self.topic.ros_type))

    def publish_cdr(self, payload: bytes) -> None:
        self.sequence_number += 1  # rmw_zenoh's first sample is number 1
        self._pub.put(
            payload, attachment=rmw_attachment(self.sequence_number, time.time_ns(), self.gid)
        )

    def close(self) -> None:
        self._token.close()
        self._pub.close()


@dataclass(frozen=True)
class RosSample:
    message: Any
    attachment: RmwAttachment | None
    key: str


class ZenohNode:
    """A ROS 2 node (``node``: domain, namespace, name) on ``bus``'s Zenoh session."""

    def __init__(self, bus: Bus, node: Node) -> None:
        self.bus = bus
        self.node = node
        self.node_id = 0
        self._next_id = 1
        self.token_key = node_token(bus.zid, self.node_id, node)
        self._token = bus.token(self.token_key)
        self.publishers: dict[str, RosPublisher] = {}

    def _entity_id(self) -> int:
        n, self._next_id = self._next_id, self._next_id + 1
        return n

    def key_of(self, topic: Topic) -> str:
        return topic_key(self.node.domain, self.node.resolve(topic.name), topic.ros_type)

    def publisher(self, topic: Topic) -> RosPublisher:
        """The publisher of ``topic`` (declared once; later calls return it)."""
        name = self.node.resolve(topic.name)
        if name in self.publishers:
            return self.publishers[name]
        token_key = topic_token(
            self.bus.zid,
            self.node_id,
            self._entity_id(),
            "MP",
            self.node,
            topic.name,
            topic.ros_type,
            topic.qos,
        )
        reliable = topic.qos.reliable
        # rmw_zenoh: congestion control DROP (BLOCK only for reliable keep-all), and Zenoh's
        # best-effort reliability for a best-effort profile.
        pub = self.bus.publisher(self.key_of(topic), reliable=False, best_effort=not reliable)
        rp = RosPublisher(pub, self.bus.token(token_key), topic, token_key)
        self.publishers[name] = rp
        return rp

    @contextlib.asynccontextmanager
    async def subscribe(self, topic: Topic, *, maxsize: int = 256) -> AsyncIterator[Subscription]:
        """A subscription to ``topic`` with its ``MS`` token; decode with ``decode``."""
        token_key = topic_token(
            self.bus.zid,
            self.node_id,
            self._entity_id(),
            "MS",
            self.node,
            topic.name,
            topic.ros_type,
            topic.qos,
        )
        policy: Policy = "block" if topic.qos.reliable else "drop_oldest"
        with self.bus.token(token_key):
            async with self.bus.subscribe(
                self.key_of(topic), policy=policy, maxsize=maxsize, attachments=True
            ) as sub:
                yield sub

    @staticmethod
    def decode(topic: Topic, sample: Any) -> RosSample:
        att = None
        if sample.attachment is not None:
            with contextlib.suppress(ValueError):
                att = parse_rmw_attachment(sample.attachment)
        return RosSample(ts.decode(sample.payload, topic.ros_type), att, sample.key)

    def close(self) -> None:
        for rp in self.publishers.values():
            rp.close()
        self.publishers.clear()
        self._token.close()
