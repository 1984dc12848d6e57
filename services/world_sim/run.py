"""One run of the world service on the bus: the shell that moves bytes and time for the barrier.

``RunTask.run`` spins the plume up, waits (bounded) for the robots' liveliness tokens and their
observation subscribers, announces the run, then loops: emit the cycle's observations and truth,
move the next cycle's air while the robots think, wait for the barrier
(services/world_sim/lockstep.py) to say ``Advance``, step the world. Every
decision (accept a command, re-send, drop, advance) is the barrier's; this module feeds it the
commands, token losses and timer expiries with the loop's time, and executes what it returns.

Observations go out the ways the agents listen (protocol/batch.py): the fleet's
``ObservationBatch`` while some subscriber takes it, and a robot's own ``Observation`` while some
subscriber takes that robot's key (checked per cycle on declared publishers: about a
microsecond each). Commands come in one by one or in a host's ``CommandBatch``; the barrier
takes each command of a batch as if it had come alone, so drops, re-sends and late commands are
still counted per robot.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import assert_never

from protocol import ErrorCode, ProtocolError, decode, encode, fast
from protocol.batch import CommandBatch, TruthBatch
from protocol.keys import Keys
from protocol.messages import Command, RunEnded
from services.runtime import Bus, Membership, Publisher, Subscription
from services.world_sim.lockstep import Action, Advance, Barrier, Drop, Reject, Resend
from services.world_sim.plume_frame import DEFAULT_EVERY, FrameGrid, frame_of
from services.world_sim.sensed import Sensed
from services.world_sim.truth_batch import TruthBatcher
from services.world_sim.world import World

_FRAME_GRID = FrameGrid()
# The air moved while the robots think (default); ``CPT_WORLD_AIR=in_step`` moves it in the
# step, as before, for bench/bus_cuts.py's side by side (docs/performance.md section 8).
AIR_AHEAD = os.environ.get("CPT_WORLD_AIR", "ahead") != "in_step"
# Truth frames in batches while they come fast (services/world_sim/truth_batch.py);
# ``CPT_WORLD_TRUTH=each`` sends every frame alone, as before, for the side by side.
TRUTH_BATCHED = os.environ.get("CPT_WORLD_TRUTH", "batched") != "each"


def _truth_batcher() -> TruthBatcher:
    return TruthBatcher() if TRUTH_BATCHED else TruthBatcher(max_frames=1)


@dataclass
class RunState:
    world: World
    barrier: Barrier[Command]
    announced: bool = False
    arrived: asyncio.Event = field(default_factory=asyncio.Event)
    advance: Advance[Command] | None = None  # the barrier's verdict, taken by the cycle loop
    task: asyncio.Task[None] | None = None
    last: Sensed | None = None  # the cycle's sensing, for re-sends
    pubs: dict[int, Publisher] = field(default_factory=dict)  # per-robot observations
    batch_pub: Publisher | None = None  # the fleet's ObservationBatch
    plume_pub: Publisher | None = None  # PlumeFrames, built only while someone watches
    truth_pub: Publisher | None = None  # TruthFrames and TruthBatches
    truth: TruthBatcher = field(default_factory=_truth_batcher)
    truth_timer: asyncio.TimerHandle | None = None  # sends held frames nothing else sends
    graces: set[asyncio.Task[None]] = field(default_factory=set)  # robots whose token vanished


class _RunOver(Exception):
    """Raised inside a run's task group to stop its helper tasks once the run has ended."""


@dataclass
class RunTask:
    bus: Bus
    keys: Keys
    log: logging.Logger
    robots: Membership
    join_timeout_s: float
    subscriber_timeout_s: float
    reject: Callable[[ErrorCode, str, str], None]  # (reason, detail, key)
    finish: Callable[[str, RunEnded], Awaitable[None]]
    drop_grace_s: float = 0.0  # a vanished token may come back this long (router fail-over)
    plume_every: int = DEFAULT_EVERY  # cycles between PlumeFrames for watchers (0: none)
    fleet: dict[str, frozenset[int]] | None = None  # host -> its robots (secured deployments)

    async def run(self, run: str, st: RunState) -> None:
        w = st.world
        loop = asyncio.get_running_loop()
        try:
            obs = await asyncio.to_thread(w.reset_sensed)
            async with (
                self.bus.subscribe(self.keys.cmd(run, "*"), policy="block", maxsize=4096) as cmds,
                self.bus.subscribe(
                    self.keys.host_cmd(run, "*"), policy="block", maxsize=1024
                ) as batches,
                contextlib.AsyncExitStack() as pubs,
                asyncio.TaskGroup() as tg,
            ):
                st.pubs = {
                    r: pubs.enter_context(self.bus.publisher(self.keys.obs(run, r), express=True))
                    for r in w.ids
                }
                st.batch_pub = pubs.enter_context(
                    self.bus.publisher(self.keys.fleet_obs(run), express=True)
                )
                st.plume_pub = pubs.enter_context(self.bus.publisher(self.keys.plume(run)))
                st.truth_pub = pubs.enter_context(self.bus.publisher(self.keys.truth(run)))
                tg.create_task(self._take_commands(run, st, cmds))
                tg.create_task(self._take_batches(run, st, batches))
                tg.create_task(self._watch_robots(run, st))
                await self._await_robots(run, st)
                # The announcement (the source included) for the tracker and the watchers,
                # then what the robots are told, on which they join (protocol/messages.py).
                await self.bus.publish(self.keys.run_announce(run), w.started)
                await self.bus.publish(self.keys.run_brief(run), w.started.briefing())
                st.announced = True
                self.log.info("run announced", extra={"run": run, "robots": list(w.ids)})
                await self._await_subscribers(run, w.awaiting)
                try:
                    while True:
                        await self._emit(run, st, obs)
                        if w.ended is not None:
                            break
                        await self._execute(
                            run, st, st.barrier.cycle_started(w.k, w.awaiting, loop.time())
                        )
                        if st.advance is None and AIR_AHEAD:
                            # While the robots think: the next cycle's air, which does not wait
                            # for their commands (World.prepare); the step then has less to do.
                            w.prepare()
                        advance = await self._await_advance(run, st)
                        if advance is None or w.ended is not None:  # every robot dropped
                            break
                        # A robot dropped after the barrier's Advance (its token vanished while
                        # the cycle loop was waking) is gone from the world: its command too.
                        live = set(w.ids)
                        commands = {r: c for r, c in advance.commands.items() if r in live}
                        obs = w.step_observed(commands)
                finally:
                    self._truth_out(run, st)  # the held frames go before the run's end
                raise _RunOver  # stops the helper tasks
        except* _RunOver:
            pass
        except* Exception as group:
            self.log.error("run failed", extra={"run": run, "error": repr(group.exceptions[0])})
            w.abort(f"simulator error: {group.exceptions[0]!r}", reason="error")
        ended = w.ended
        if ended is not None:
            await self.finish(run, ended)

    async def _await_advance(self, run: str, st: RunState) -> Advance[Command] | None:
        """Sleep until an event or the barrier's next deadline; feed it timer expiries."""
        loop = asyncio.get_running_loop()
        while st.advance is None and st.world.ended is None:
            st.arrived.clear()
            deadline = st.barrier.deadline_s()
            wait = None if deadline is None else max(deadline - loop.time(), 0.001)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(wait):
                    await st.arrived.wait()
            if st.advance is None:
                await self._execute(run, st, st.barrier.timer(loop.time()))
        advance, st.advance = st.advance, None
        return advance

    async def _execute(
        self, run: str, st: RunState, actions: list[Action[Command]], key: str | None = None
    ) -> None:
        """Execute the barrier's actions in order; ``key``: where the command it judged came
        from (a ``Reject`` is counted against it)."""
        for a in actions:
            match a:
                case Reject(reason=reason, detail=detail):
                    self.reject(reason, detail, key or self.keys.cmd(run, "*"))
                case Resend(robots=robots):
                    await self._send(st, set(robots))
                case Drop(robot=robot, reason=why):
                    if robot not in st.world.ids:
                        continue
                    dropped = st.world.drop(robot, why)
                    st.arrived.set()
                    self.log.warning(
                        "robot dropped", extra={"run": run, "robot": robot, "reason": why}
                    )
                    self._truth_out(run, st)  # the frames before the drop go first
                    await self.bus.publish(self.keys.truth(run), dropped)
                case Advance():
                    st.advance = a
                    st.arrived.set()
                case _:
                    assert_never(a)

    async def _emit(self, run: str, st: RunState, obs: Sensed) -> None:
        """Publish a cycle's observations for the robots still live (none once the run has
        ended: nobody must answer them, as in the in-process wiring), then build and publish
        its truth frame (the robots need not wait for it)."""
        st.last = obs
        if st.world.ended is None:
            await self._send(st, set(st.world.awaiting))
        w = st.world
        truth = w.truth_bytes() if fast.ENABLED else (None if w.truth is None else encode(w.truth))
        if truth is not None:
            self._truth_out(run, st, truth)
            pub = st.plume_pub
            if self.plume_every and obs.k % self.plume_every == 0 and pub and pub.matching:
                # For watchers only (docs/viewer.md), so not built when none listens: a third
                # of a millisecond, in the time the world has while the robots think.
                pub.put(frame_of(run, obs.k, obs.t_s, w.plume, w.wind, _FRAME_GRID))

    def _truth_out(self, run: str, st: RunState, frame: bytes | None = None) -> None:
        """Hand ``frame`` (an encoded TruthFrame) to the run's batcher, or with None send what
        it holds; publish what is due, alone or as one TruthBatch, and keep the timer that
        sends held frames when no later frame comes."""
        loop = asyncio.get_running_loop()
        now = loop.time()
        frames = st.truth.take(now) if frame is None else st.truth.add(frame, now)
        if frames and st.truth_pub is not None:
            st.truth_pub.put(
                frames[0]
                if len(frames) == 1
                else encode(TruthBatch.model_construct(run=run, frames=frames))
            )
        due = st.truth.due_s()
        if due is None:
            if st.truth_timer is not None:
                st.truth_timer.cancel()
                st.truth_timer = None
        elif st.truth_timer is None:
            st.truth_timer = loop.call_later(max(due - now, 0.0), self._truth_due, run, st)

    def _truth_due(self, run: str, st: RunState) -> None:
        st.truth_timer = None
        self._truth_out(run, st)

    async def _send(self, st: RunState, robots: set[int]) -> None:
        """The last cycle's observations of ``robots`` (those still live: the observations of
        cycle 0 predate the join wait), each way that some subscriber listens."""
        sensed = st.last
        if sensed is None:
            return
        robots &= set(st.world.awaiting)
        mine = [r for r in sensed.robots if r in robots]
        if not mine:
            return
        if st.batch_pub is not None and st.batch_pub.matching:
            # The compiled encoder's bytes (protocol/fast.py), unless CPT_FAST_CODEC=0.
            batch = sensed.batch_bytes(set(mine)) if fast.ENABLED else sensed.batch(set(mine))
            await st.batch_pub.publish(batch)
        for r in mine:
            pub = st.pubs.get(r)
            if pub is not None and pub.matching:
                await pub.publish(sensed.observation(r))

    async def _await_robots(self, run: str, st: RunState) -> None:
        """Wait (bounded) until every robot's token is alive; drop the missing ones.

        The membership view's first snapshot can come back without tokens that already exist
        (zenoh 1.10.2, a session's early liveliness get; measured in this project), so while
        waiting fresh snapshots are taken too, and what they find is adopted into the view so
        that a later loss still arrives as a leave event.
        """
        w, view = st.world, self.robots
        want = {self.keys.alive("robot", str(r)) for r in w.ids}
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.join_timeout_s
        while not want <= view.alive:
            remaining = deadline - loop.time()
            if remaining <= 0:
                break
            with contextlib.suppress(TimeoutError):
                await view.wait_for(
                    lambda alive: want <= alive,
                    timeout_s=min(0.5, remaining),
                    what=f"robots of run {run}",
                )
            if not want <= view.alive:
                snap = await self.bus.alive(self.keys.alive_all("robot"), timeout_s=1.0)
                view.alive.update(snap - view.alive)
        for r in list(w.ids):
            if self.keys.alive("robot", str(r)) not in view.alive:
                reason = f"no liveliness token alive/robot/{r} at the start"
                await self._execute(run, st, st.barrier.robot_lost(r, reason, loop.time()))

    async def _await_subscribers(self, run: str, robots: list[int]) -> None:
        """Wait, all at once and bounded, for each robot's observation subscriber or the
        fleet's batch subscriber, whichever comes first (Zenoh keeps nothing for a subscriber
        declared later; a missed observation is re-sent anyway)."""

        async def one(robot: int) -> None:
            with contextlib.suppress(TimeoutError):
                await self.bus.wait_subscribers(
                    self.keys.obs(run, robot), timeout_s=self.subscriber_timeout_s
                )

        async def each() -> None:
            async with asyncio.TaskGroup() as tg:
                for robot in robots:
                    tg.create_task(one(robot))

        async def batch() -> None:
            with contextlib.suppress(TimeoutError):
                await self.bus.wait_subscribers(
                    self.keys.fleet_obs(run), timeout_s=self.subscriber_timeout_s
                )
                return
            await asyncio.Event().wait()  # no batch subscriber: the robots' own decide

        async with asyncio.TaskGroup() as tg:
            waits = [tg.create_task(each()), tg.create_task(batch())]
            await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            for t in waits:
                t.cancel()

    async def _watch_robots(self, run: str, st: RunState) -> None:
        loop = asyncio.get_running_loop()
        async for ev in self.robots.events():
            if ev.kind == "leave":
                for chunk in self.keys.alive_ids([ev.key]):  # a foreign token names no robot
                    if self.drop_grace_s > 0:
                        t = loop.create_task(self._drop_unless_back(run, st, int(chunk), ev.key))
                        st.graces.add(t)
                        t.add_done_callback(st.graces.discard)
                        continue
                    actions = st.barrier.robot_lost(
                        int(chunk), "liveliness token vanished", loop.time()
                    )
                    await self._execute(run, st, actions)

    async def _drop_unless_back(self, run: str, st: RunState, robot: int, key: str) -> None:
        """Drop ``robot`` unless its token is back within the grace (a router fail-over)."""
        try:
            await self.robots.wait_alive(key, timeout_s=self.drop_grace_s)
        except TimeoutError:
            if st.world.ended is None:
                now = asyncio.get_running_loop().time()
                actions = st.barrier.robot_lost(robot, "liveliness token vanished", now)
                await self._execute(run, st, actions)
        else:
            self.log.info("robot back", extra={"run": run, "robot": robot})

    async def _take_commands(self, run: str, st: RunState, sub: Subscription) -> None:
        loop = asyncio.get_running_loop()
        async for sample in sub:
            try:
                cmd = decode(sample.payload, [Command])
                key_robot = self.keys.parse_cmd(sample.key).robot
            except ProtocolError as exc:
                self.reject(exc.code, exc.reason, sample.key)
                continue
            await self._execute(
                run, st, st.barrier.command(cmd, key_robot, loop.time()), sample.key
            )
            # Wake the cycle loop even without an Advance: the barrier's next deadline may have
            # moved (the last command is in, a paced cycle now waits for its pace, not a resend).
            st.arrived.set()

    async def _take_batches(self, run: str, st: RunState, sub: Subscription) -> None:
        """A host's CommandBatch: each command goes to the barrier as if it had come alone."""
        loop = asyncio.get_running_loop()
        async for sample in sub:
            try:
                batch = decode(sample.payload, [CommandBatch])
                where = self.keys.parse_host_cmd(sample.key)
                if where.run != batch.run:
                    raise ProtocolError(
                        ErrorCode.WRONG_CHANNEL, f"batch of {batch.run} on {sample.key}"
                    )
            except ProtocolError as exc:
                self.reject(exc.code, exc.reason, sample.key)
                continue
            # The key names its sender (the router's ACL lets only agent <host> publish on
            # host/<host>/cmd): in a secured deployment it may speak for its own robots only.
            own = None if self.fleet is None else self.fleet.get(where.host, frozenset())
            for cmd in batch.commands:
                if own is not None and cmd.robot not in own:
                    self.reject(
                        ErrorCode.FOREIGN_ROBOT,
                        f"host {where.host} sent a command of robot {cmd.robot}, not its own",
                        sample.key,
                    )
                    continue
                actions = st.barrier.command(cmd, str(cmd.robot), loop.time())
                await self._execute(run, st, actions, sample.key)
            st.arrived.set()
