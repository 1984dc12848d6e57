"""The lab bridge: stands in for the world simulator when the robots are real (docs/ros2.md).

    python -m services.ros2.lab_bridge --lab lab.toml [--connect EP] [--dds]

It answers run starts as simulator ``[lab] sim`` (real-time runs only), announces the run with
the lab's source and the robots' start and end points, and then, every ``cycle_s`` (2 Hz), builds
each robot's observation from the newest readings of its ``pose``, ``gas`` and ``anemometer``
topics (``lab.observation``: a stale pose is a missed camera frame, late readings count as the
newest), publishes it to the agents, and feeds their commands to the world simulator's
real-time barrier (``services/world_sim/lockstep.py``): the barrier ticks without drift and
applies each robot's newest command. Each command goes out at once as a Twist on the robot's
``cmd_vel``. A robot with no pose for ``lease_s`` is dropped. The tracker records the run as
usual: truth frames are the tracked poses and readings. The run ends when every robot is parked
(its command says done), at the time limit, or when no robot is left.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import time
from pathlib import Path
from typing import Any

from protocol.base import Point
from protocol.batch import CommandBatch
from protocol.codec import decode
from protocol.errors import ErrorCode, ProtocolError
from protocol.keys import Keys
from protocol.messages import (
    Command,
    RobotDropped,
    RobotSetup,
    RunAccepted,
    RunEnded,
    RunRequest,
    RunStarted,
    TruthFrame,
)
from services.ros2 import typestore as ts
from services.ros2.lab import (
    Lab,
    Readings,
    fix_of,
    load_lab,
    observation,
    observation_batch,
    tracked,
)
from services.ros2.rmw_zenoh import Node
from services.ros2.zenoh_node import ZenohNode
from services.runtime import (
    Bus,
    IncomingQuery,
    ServiceContext,
    add_session_args,
    exit_process,
    run_service,
    settings_from_args,
)
from services.world_sim.lockstep import Advance, Barrier, BarrierSettings, Drop, make_barrier
from services.world_sim.referee import SourceReferee

log = logging.getLogger("cpt.ros2.lab_bridge")
SUBSCRIBER_WAIT_S = 10.0


class LabBridge:
    def __init__(
        self, bus: Bus, keys: Keys, lab: Lab, zn: ZenohNode | None, dds: Any | None = None
    ) -> None:
        """``zn``: the robots' topics over rmw_zenoh; ``dds`` (a ``DdsNode``): over DDS. One
        of them, or both (the newest reading from either counts)."""
        self.bus, self.keys, self.lab, self.zn, self.dds = bus, keys, lab, zn, dds
        self.readings: dict[int, Readings] = {r.id: Readings() for r in lab.robots}
        nodes = [n for n in (zn, dds) if n is not None]
        self.cmd_pubs = {r.id: _Fanout([n.publisher(r.cmd_vel) for n in nodes]) for r in lab.robots}
        self.active: dict[str, RunStarted] = {}
        self.busy = False
        self.runs: set[asyncio.Task[None]] = set()

    # -- the robots' topics ------------------------------------------------------------------
    async def listen(self) -> None:
        async with asyncio.TaskGroup() as tg:
            polled = []
            for r in self.lab.robots:
                rd = self.readings[r.id]
                for topic, handle in (
                    (r.pose, rd.on_pose),
                    (r.gas, rd.on_gas),
                    (r.anemometer, rd.on_anemometer),
                ):
                    if self.zn is not None:
                        tg.create_task(self._topic(topic, handle))
                    if self.dds is not None:
                        polled.append((topic, self.dds.reader(topic), handle))
            if polled:
                tg.create_task(self._poll_dds(polled))

    async def _poll_dds(self, readers: list[tuple[Any, Any, Any]]) -> None:
        """Cyclone's readers are polled (every 20 ms: well inside a 0.5 s cycle)."""
        from services.ros2.dds import from_idl

        while True:
            now = time.monotonic()
            for topic, reader, handle in readers:
                for sample in reader.take(N=32):
                    try:
                        handle(from_idl(sample, topic.ros_type), now)
                    except Exception:
                        log.warning("bad DDS sample", extra={"topic": topic.name})
            await asyncio.sleep(0.02)

    async def _topic(self, topic: Any, handle: Any) -> None:
        zn = self.zn
        assert zn is not None
        async with zn.subscribe(topic) as sub:
            async for sample in sub:
                try:
                    handle(zn.decode(topic, sample).message, time.monotonic())
                except Exception:  # a foreign payload is skipped, never fatal
                    log.warning("bad ROS 2 sample", extra={"key": sample.key})

    # -- run control -------------------------------------------------------------------------
    async def on_start(self, q: IncomingQuery) -> None:
        if q.payload is None:
            raise ProtocolError(ErrorCode.BAD_REQUEST, "a run start carries a RunRequest")
        req = decode(q.payload, [RunRequest])
        if req.clock != "realtime":
            raise ProtocolError(
                ErrorCode.BAD_REQUEST, "a lab runs in real time only (clock=realtime)"
            )
        if req.n_robots != len(self.lab.robots):
            raise ProtocolError(
                ErrorCode.BAD_REQUEST,
                f"this lab has {len(self.lab.robots)} robots, not {req.n_robots}",
            )
        if self.busy:
            raise ProtocolError(ErrorCode.BUSY, f"lab {self.lab.sim} is running a run already")
        self.busy = True
        q.reply(q.key, RunAccepted(run=req.run, sim=self.lab.sim))
        task = asyncio.get_running_loop().create_task(self._run(req))
        self.runs.add(task)
        task.add_done_callback(self.runs.discard)

    async def on_active(self, q: IncomingQuery) -> None:
        for started in self.active.values():
            q.reply(self.keys.runs_active(self.lab.sim), started)

    async def on_brief(self, q: IncomingQuery) -> None:
        for started in self.active.values():
            q.reply(self.keys.runs_brief(self.lab.sim), started.briefing())

    def started_of(self, req: RunRequest) -> RunStarted:
        lab = self.lab
        return RunStarted(
            run=req.run,
            sim=lab.sim,
            request=req,
            source=Point(x=lab.source[0], y=lab.source[1]),
            robots=[
                RobotSetup(
                    robot=r.id,
                    start=Point(x=r.start[0], y=r.start[1]),
                    end=Point(x=r.end[0], y=r.end[1]),
                )
                for r in lab.robots
            ],
            cycle_s=lab.cycle_s,
        )

    async def _run(self, req: RunRequest) -> None:
        try:
            await self._cycle_loop(req)
        except Exception:
            log.exception("run failed", extra={"run": req.run})
            ended = RunEnded(run=req.run, k=0, t_s=0.0, reason="error", detail="the bridge failed")
            await self.bus.publish(self.keys.run_end(req.run), ended)
        finally:
            self.active.pop(req.run, None)
            self.busy = False
            for pub in self.cmd_pubs.values():  # stop every robot
                pub.publish(ts.twist(0.0, 0.0))

    async def _cycle_loop(self, req: RunRequest) -> None:
        k_, lab, run = self.keys, self.lab, req.run
        started = self.started_of(req)
        self.active[run] = started
        await self.bus.publish(k_.run_announce(run), started)
        await self.bus.publish(k_.run_brief(run), started.briefing())
        live = {r.id for r in lab.robots}
        barrier: Barrier[Command] = make_barrier(
            run, set(live), clock="realtime", settings=BarrierSettings(cycle_s=lab.cycle_s)
        )
        home: set[int] = set()
        dropped: list[int] = []
        commands: asyncio.Queue[Command] = asyncio.Queue()
        async with (
            self.bus.subscribe(k_.cmd(run, "*"), maxsize=4096) as cmds,
            self.bus.subscribe(k_.host_cmd(run, "*"), maxsize=1024) as batches,
            contextlib.AsyncExitStack() as pubs,
        ):
            obs_pubs = {
                r: pubs.enter_context(self.bus.publisher(k_.obs(run, r), express=True))
                for r in live
            }
            batch_pub = pubs.enter_context(self.bus.publisher(k_.fleet_obs(run), express=True))
            # The agents' subscriptions: the fleet's batch, or every robot's own (as the world).
            joined = asyncio.Event()

            def check(_matching: bool) -> None:
                if batch_pub.matching or all(p.matching for p in obs_pubs.values()):
                    joined.set()

            for pub in (batch_pub, *obs_pubs.values()):
                pub.on_matching(check)
            check(True)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(SUBSCRIBER_WAIT_S):
                    await joined.wait()

            async def take() -> None:
                async def one(sub: Any) -> None:
                    async for s in sub:
                        with contextlib.suppress(ProtocolError):
                            msg: Any = decode(s.payload)
                            if isinstance(msg, CommandBatch):
                                for c in msg.commands:
                                    commands.put_nowait(c)
                            elif isinstance(msg, Command):
                                commands.put_nowait(msg)

                async with asyncio.TaskGroup() as tg:
                    tg.create_task(one(cmds))
                    tg.create_task(one(batches))

            taker = asyncio.get_running_loop().create_task(take())
            try:
                reason, k = await self._cycles(
                    req, barrier, obs_pubs, batch_pub, commands, home, dropped
                )
            finally:
                taker.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await taker
        ended = RunEnded(run=run, k=k, t_s=k * lab.cycle_s, reason=reason, dropped=sorted(dropped))
        await self.bus.publish(k_.run_end(run), ended)
        log.info("run ended", extra={"run": run, "reason": reason, "k": k})

    async def _cycles(
        self,
        req: RunRequest,
        barrier: Barrier[Command],
        obs_pubs: dict[int, Any],
        batch_pub: Any,
        commands: asyncio.Queue[Command],
        home: set[int],
        dropped: list[int],
    ) -> tuple[Any, int]:
        lab, run, k_ = self.lab, req.run, self.keys
        referee = SourceReferee(
            lab.source, lab.source_radius_m, ((r.id, r.start) for r in lab.robots), lab.cycle_s
        )
        k = 0
        while True:
            now = time.monotonic()
            # A robot silent for its lease is dropped (its token cannot say: it is not ours).
            for r in sorted(barrier.live):
                if now - self.readings[r].heard_at_s > lab.lease_s and k > 0:
                    for a in barrier.robot_lost(r, f"no reading for {lab.lease_s} s", now):
                        if isinstance(a, Drop):
                            dropped.append(a.robot)
                            msg = RobotDropped(run=run, robot=a.robot, k=k, reason=a.reason)
                            await self.bus.publish(k_.truth(run), msg)
            live = set(barrier.live)
            if not live:
                return "no_robots", k
            if live <= home:
                return "all_home", k
            if k * lab.cycle_s >= req.time_limit_s:
                return "timeout", k
            robots = [
                t
                for r in sorted(live)
                if (t := tracked(lab, r, self.readings[r], r in home)) is not None
            ]
            await self.bus.publish(
                k_.truth(run), TruthFrame(run=run, k=k, t_s=k * lab.cycle_s, robots=robots)
            )
            awaiting = sorted(live - home)
            calls = frozenset(
                r for r in awaiting if referee.judge(r, fix_of(lab, r, self.readings, now))
            )
            # Each way some agent listens, as the world sends them (services/world_sim/run.py).
            if batch_pub.matching:
                await batch_pub.publish(
                    observation_batch(lab, run, k, awaiting, self.readings, now, calls)
                )
            for r in awaiting:
                if obs_pubs[r].matching:
                    obs = observation(lab, run, r, k, self.readings, now, r in calls)
                    await obs_pubs[r].publish(obs)
            actions = barrier.cycle_started(k, awaiting, now)
            while not any(isinstance(a, Advance) for a in actions):
                deadline = barrier.deadline_s()
                timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
                try:
                    cmd = await asyncio.wait_for(commands.get(), timeout)
                except TimeoutError:
                    actions = barrier.timer(time.monotonic())
                    continue
                if cmd.robot in live:
                    referee.commanded(cmd.robot, cmd.v_m_s, cmd.omega_rad_s)
                    # The robot acts on a command at once; the barrier decides the cycle.
                    self.cmd_pubs[cmd.robot].publish(
                        ts.twist(0.0, 0.0) if cmd.done else ts.twist(cmd.v_m_s, cmd.omega_rad_s)
                    )
                    if cmd.done:
                        home.add(cmd.robot)
                actions = barrier.command(cmd, str(cmd.robot), time.monotonic())
            k += 1


class _Fanout:
    """One robot's ``cmd_vel`` on every transport the bridge uses."""

    def __init__(self, sinks: list[Any]) -> None:
        self.sinks = sinks

    def publish(self, message: Any) -> None:
        for s in self.sinks:
            s.publish(message)


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.ros2.lab_bridge", description=__doc__)
    add_session_args(p)
    p.add_argument("--lab", type=Path, required=True, help="the lab TOML (docs/ros2.md)")
    p.add_argument(
        "--ros",
        choices=("zenoh", "dds", "both"),
        default="zenoh",
        help="how the robots' topics travel: rmw_zenoh's layout, DDS (Cyclone), or both",
    )
    p.add_argument(
        "--dds-peers",
        default="127.0.0.1",
        help="DDS: the addresses to discover peers at, comma separated (default loopback only)",
    )
    args = p.parse_args(argv)
    lab = load_lab(args.lab)

    async def entry(ctx: ServiceContext) -> None:
        node = Node(lab.domain, lab.namespace, "cpt_lab_bridge")
        zn = ZenohNode(ctx.bus, node) if args.ros in ("zenoh", "both") else None
        dds = None
        if args.ros in ("dds", "both"):
            from services.ros2.dds import DdsNode

            dds = DdsNode(node, peers=args.dds_peers.split(","))
        bridge = LabBridge(ctx.bus, ctx.keys, lab, zn, dds)
        k = ctx.keys
        try:
            async with (
                ctx.bus.queryable(k.run_start("*"), bridge.on_start),
                ctx.bus.queryable(k.sim_run_start(lab.sim, "*"), bridge.on_start),
                ctx.bus.queryable(k.runs_active(lab.sim), bridge.on_active),
                ctx.bus.queryable(k.runs_brief(lab.sim), bridge.on_brief),
            ):
                ctx.ready()
                ctx.log.info("lab bridge up", extra={"sim": lab.sim, "robots": len(lab.robots)})
                await bridge.listen()
        finally:
            if zn is not None:
                zn.close()
            if dds is not None:
                dds.close()

    # It declares itself as the world simulator ``[lab] sim`` (token alive/world_sim/<sim>), so
    # run control places runs on it and the tracker watches it as it watches any simulator.
    return run_service(
        "world_sim",
        lab.sim,
        entry,
        settings_from_args(args),
        shutdown_s=3.0,
        ready="manual",
        log_level=args.log_level,
    )


if __name__ == "__main__":
    exit_process(cli())
