"""The ROS 2 gateway: a run's robots, commands and markers as ROS 2 topics (docs/ros2.md).

It declares the node and its publishers at start (robots 0..robots-1, more when a run announces
a larger fleet), so a ROS 2 graph lists them. While no publisher has a subscriber anywhere
(Zenoh's matching status, and the DDS side's matched readers when DDS is on) the gateway
subscribes to nothing but run announcements: an unwatched deployment pays for no sample. Once
something subscribes, it takes the run's ground truth (poses, gas readings), observations
(anemometer), commands, behaviour events, Track-Outs and plume frames from the bus and
publishes them, stamped with wall-clock time.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from functools import partial
from typing import Any, Protocol

from protocol.batch import CommandBatch, ObservationBatch, TruthBatch, truth_frames
from protocol.codec import decode
from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import (
    BehaviourEvent,
    Command,
    Observation,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from protocol.scene import PlumeFrame
from services.ros2 import topics as tp
from services.ros2 import typestore as ts
from services.ros2.topics import Topic
from services.runtime import Bus
from services.viewer.arena import arena_of
from services.viewer.scene import trackout_json

log = logging.getLogger("cpt.ros2.gateway")


class Sink(Protocol):
    """One transport's publisher of one topic (rmw_zenoh's or DDS')."""

    matched: bool

    def publish(self, message: Any) -> None: ...

    def watch(self, callback: Callable[[Any], None]) -> None: ...


class Transport(Protocol):
    def publisher(self, topic: Topic) -> Sink: ...


class Gateway:
    """Publishes what ``bus`` carries on ``transports`` while something subscribes."""

    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        transports: list[Transport],
        robots: int = 4,
        *,
        robots_own: bool = True,
    ) -> None:
        """``robots_own=False`` (a lab, docs/ros2.md): no pose, gas, anemometer or cmd_vel."""
        self.robots_own = robots_own
        self.bus = bus
        self.keys = keys
        self.transports = transports
        self.sinks: dict[str, list[Sink]] = {}
        self.poses: dict[int, tuple[float, float, float]] = {}
        self.n_robots = 0
        self.published = 0
        self._watched = asyncio.Event()
        self._unwatched = asyncio.Event()
        self._unwatched.set()
        self._ensure_fleet(robots)

    # -- publishers -------------------------------------------------------------------------
    def _ensure_fleet(self, n: int) -> None:
        for topic in tp.fleet_topics(n, robots_own=self.robots_own):
            if topic.name in self.sinks:
                continue
            sinks = [t.publisher(topic) for t in self.transports]
            for s in sinks:
                s.watch(self._on_matching)
            self.sinks[topic.name] = sinks
        self.n_robots = max(self.n_robots, n)
        self._on_matching(None)

    @property
    def watched(self) -> bool:
        return any(s.matched for sinks in self.sinks.values() for s in sinks)

    def _on_matching(self, _sink: Any) -> None:
        if self.watched:
            self._unwatched.clear()
            self._watched.set()
        else:
            self._watched.clear()
            self._unwatched.set()

    def _put(self, topic: Topic, build: Callable[[], Any]) -> None:
        """Build the message only if some transport's publisher of ``topic`` is matched."""
        sinks = [s for s in self.sinks.get(topic.name, ()) if s.matched]
        if not sinks:
            return
        message = build()
        for s in sinks:
            s.publish(message)
        self.published += 1

    # -- the service ------------------------------------------------------------------------
    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._announcements())
            while True:
                await self._watched.wait()
                log.info("watched: taking the run's feeds")
                feeds = tg.create_task(self._feeds())
                await self._unwatched.wait()
                log.info("unwatched: dropping the feeds")
                feeds.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await feeds

    async def _announcements(self) -> None:
        async with self.bus.subscribe(self.keys.run_announce("*"), maxsize=64) as sub:
            async for sample in sub:
                msg = self._decode(sample.payload)
                if isinstance(msg, RunStarted):
                    self.on_started(msg)

    async def _feeds(self) -> None:
        k = self.keys
        keys = [
            (k.truth("*"), "drop_oldest"),
            # The fleet's batch only: the world publishes a robot's own observation, and the
            # batch, only while someone subscribes to it, so subscribing to both would make
            # the world send each cycle twice (services/world_sim/run.py).
            (k.fleet_obs("*"), "drop_oldest"),
            (k.cmd("*", "*"), "drop_oldest"),
            (k.host_cmd("*", "*"), "drop_oldest"),
            (k.event("*", "*"), "block"),
            (k.plume("*"), "drop_oldest"),
        ]
        async with asyncio.TaskGroup() as tg:
            for key, policy in keys:
                tg.create_task(self._feed(key, policy))

    async def _feed(self, key: str, policy: Any) -> None:
        async with self.bus.subscribe(key, policy=policy, maxsize=1024) as sub:
            async for sample in sub:
                msg = self._decode(sample.payload)
                if msg is not None:
                    try:
                        self.on_message(msg)
                    except Exception:  # a bad message never stops the gateway
                        log.exception("could not publish", extra={"key": sample.key})

    @staticmethod
    def _decode(payload: bytes) -> Any:
        try:
            return decode(payload)
        except ProtocolError:
            return None

    # -- our messages -> ROS 2 ----------------------------------------------------------------
    def on_message(self, msg: Any) -> None:
        if isinstance(msg, TruthFrame):
            self.on_truth(msg)
        elif isinstance(msg, TruthBatch):  # a lock-step run's frames, each in turn
            try:
                frames = truth_frames(msg)
            except ProtocolError:  # a bad frame inside: ignored, as a bad message is
                return
            for frame in frames:
                if isinstance(frame, TruthFrame):
                    self.on_truth(frame)
        elif isinstance(msg, ObservationBatch):
            for r in msg.readings:
                self.on_reading(r.robot, r.wind_rel_u, r.wind_rel_v)
        elif isinstance(msg, Observation):
            self.on_reading(msg.robot, msg.wind_rel_u, msg.wind_rel_v)
        elif isinstance(msg, CommandBatch):
            for c in msg.commands:
                self.on_command(c)
        elif isinstance(msg, Command):
            self.on_command(msg)
        elif isinstance(msg, BehaviourEvent):
            self._put(tp.behaviour_topic(msg.robot), lambda: ts.string(msg.new))
        elif isinstance(msg, TrackOutRecord):
            self.on_trackout(msg)
        elif isinstance(msg, PlumeFrame):
            self._put(
                tp.MARKERS_TOPIC,
                lambda: ts.marker_array([tp.plume_marker(msg, time.time_ns())]),
            )

    def on_started(self, started: RunStarted) -> None:
        self._ensure_fleet(len(started.robots))
        self.poses.clear()
        self._put(
            tp.MARKERS_TOPIC,
            lambda: ts.marker_array(tp.arena_markers(arena_of(started), time.time_ns())),
        )

    def on_truth(self, frame: TruthFrame) -> None:
        now = time.time_ns()
        for r in frame.robots:
            self.poses[r.robot] = (r.x, r.y, r.theta)
            self._put(tp.pose_topic(r.robot), partial(ts.pose_stamped, r.x, r.y, r.theta, now))
            self._put(
                tp.gas_topic(r.robot), partial(ts.gas_sensor, r.gas, now, tp.base_link(r.robot))
            )
        robots = frame.robots
        self._put(
            tp.TF_TOPIC,
            lambda: ts.tf_message([tp.robot_tf(r.robot, r.x, r.y, r.theta, now) for r in robots]),
        )

    def on_reading(self, robot: int, u: float, v: float) -> None:
        theta = self.poses.get(robot, (0.0, 0.0, 0.0))[2]
        self._put(
            tp.anemometer_topic(robot),
            lambda: tp.anemometer_reading(robot, u, v, theta, time.time_ns()),
        )

    def on_command(self, cmd: Command) -> None:
        self._put(tp.cmd_vel_topic(cmd.robot), lambda: ts.twist(cmd.v_m_s, cmd.omega_rad_s))

    def on_trackout(self, rec: TrackOutRecord) -> None:
        n = self.n_robots
        self._put(
            tp.MARKERS_TOPIC,
            lambda: ts.marker_array([tp.trackout_marker(trackout_json(rec), n, time.time_ns())]),
        )
