"""A recorded run as a rosbag2 (``cpt export RUN --rosbag DIR``; docs/ros2.md).

Built, like the MCAP export (``services/viewer/mcap_export.py``), from the tracker's record of
the run through the replay bundle (``replay_of`` in ``services/viewer/replay.py``), and written
by rosbags' rosbag2 writer with MCAP storage, CDR by rosbags' serializer, each connection with its type's
RIHS01 hash and the QoS the gateway offers. The topics are the gateway's (``topics.py``) as far
as the record holds them: ``/cpt/robot<i>/pose`` and ``/tf`` at every recorded cycle (headings
as the replay derives them), ``/cpt/robot<i>/behaviour`` at each change, ``/cpt/markers`` with
the arena at 0, each Track-Out at its end, the stored VTs, and the plume every ``plume_every``
cycles (recomputed from the run's seed). Times are the run's simulated time from 0 (``k *
cycle_s``). The record has no gas readings, anemometer readings or commands, so a bag made from
it has none of those topics either.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer

from services.ros2 import topics as tp
from services.ros2 import typestore as ts
from services.ros2.rmw_zenoh import BEST_EFFORT, Node
from services.ros2.topics import Topic
from services.viewer.replay import replay_of, replay_plume

NS_PER_S = 1_000_000_000
_INFINITE = QosTime(sec=9_223_372_036, nsec=854_775_807)


def offered_qos(topic: Topic) -> Qos:
    """The QoS the gateway offers on ``topic``, as rosbag2 records it."""
    q = topic.qos
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=q.depth,
        reliability=QosReliability.BEST_EFFORT
        if q.reliability == BEST_EFFORT
        else QosReliability.RELIABLE,
        durability=QosDurability.VOLATILE,
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def export_rosbag(
    result: dict[str, Any], path: Path, *, namespace: str = "/cpt", plume_every: int = 4
) -> dict[str, int]:
    """Write the run ``result`` (a tracker record) as a rosbag2 directory ``path`` (which must
    not exist yet); the messages written per topic."""
    bundle = replay_of(result)
    cycle_s = float(bundle["cycle_s"])
    node = Node(0, namespace, "cpt_export")
    pending: list[tuple[int, Topic, Any]] = []

    def put(t_s: float, topic: Topic, message: Any) -> None:
        pending.append((round(t_s * NS_PER_S), topic, message))

    put(0.0, tp.MARKERS_TOPIC, ts.marker_array(tp.arena_markers(bundle["arena"], 0)))
    for i, k in enumerate(bundle["ks"]):
        t = k * cycle_s
        t_ns = round(t * NS_PER_S)
        tfs = []
        for rid, pts in bundle["robots"].items():
            x, y, theta = pts[min(i, len(pts) - 1)]
            put(t, tp.pose_topic(rid), ts.pose_stamped(x, y, theta, t_ns))
            tfs.append(tp.robot_tf(rid, x, y, theta, t_ns))
        put(t, tp.TF_TOPIC, ts.tf_message(tfs))
    for rid, changes in bundle["behaviours"].items():
        for k, name in changes:
            put(k * cycle_s, tp.behaviour_topic(rid), ts.string(name))
    n = len(bundle["robots"])
    for to in bundle["trackouts"]:
        t = to["k_end"] * cycle_s
        put(t, tp.MARKERS_TOPIC, ts.marker_array([tp.trackout_marker(to, n, round(t * NS_PER_S))]))
    last_k = int(bundle["ended"]["k"])
    for j, vt in enumerate(bundle["vts"]):
        t = int(vt.get("k", last_k)) * cycle_s
        put(t, tp.MARKERS_TOPIC, ts.marker_array([tp.vt_marker(vt, j, round(t * NS_PER_S))]))
    for frame in replay_plume(result, plume_every):
        t = frame.k * cycle_s
        put(t, tp.MARKERS_TOPIC, ts.marker_array([tp.plume_marker(frame, round(t * NS_PER_S))]))

    counts: Counter[str] = Counter()
    store = ts.typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections: dict[str, Any] = {}
        for t_ns, topic, message in sorted(pending, key=lambda m: m[0]):
            name = node.resolve(topic.name)
            if name not in connections:
                connections[name] = writer.add_connection(
                    name,
                    topic.ros_type,
                    typestore=store,
                    rihs01=ts.type_hash(topic.ros_type),
                    offered_qos_profiles=[offered_qos(topic)],
                )
            writer.write(connections[name], t_ns, ts.encode(message, topic.ros_type))
            counts[name] += 1
    return dict(counts)
