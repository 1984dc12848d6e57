"""One run of the world service on the bus: the shell that moves bytes and time for the barrier.

``RunTask.run`` spins the plume up, waits (bounded) for the robots' liveliness tokens and their
observation subscribers, announces the run, then hands the run to its cycle thread, which loops:
emit the cycle's observations and truth, move the next cycle's air while the robots think, wait
for the barrier (services/world_sim/lockstep.py) to say ``Advance``, step the world. Every
decision (accept a command, re-send, drop, advance) is the barrier's; this module feeds it the
commands, token losses and timer expiries with a monotonic clock, and executes what it returns.

The cycle is a plain thread, not a task (docs/performance.md, section 8.7): Zenoh's own thread
puts each command into the run's ``Inbox`` (services/runtime/inbox.py) and the cycle thread,
blocked in it without the GIL, takes it at once, with no drain thread and no event loop between.
From the announcement on, the thread alone touches the barrier, and the world but for
``RunState.abort`` (the loop's, under the run's lock). The loop's watchers hand it what they see
(a robot's token lost) through the same inbox; rejects are counted and logged on the loop.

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
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, assert_never

from protocol import ErrorCode, ProtocolError, decode, encode, fast
from protocol.batch import CommandBatch, TruthBatch
from protocol.codec import check_fast
from protocol.keys import HostKey, Keys
from protocol.messages import Command, RunEnded
from services.runtime import Bus, Membership, Publisher, Sample
from services.runtime.inbox import Inbox
from services.runtime.threads import run_in_thread
from services.world_sim.lockstep import Action, Advance, Barrier, Drop, Reject, Resend
from services.world_sim.plume_frame import DEFAULT_EVERY, FrameGrid, frame_of
from services.world_sim.sensed import Sensed
from services.world_sim.truth_batch import TruthBatcher
from services.world_sim.world import World

_FRAME_GRID = FrameGrid()
_HOST_KEYS = 64  # host keys a run remembers parsed (RunState.hosts)
# The air moved while the robots think (default); ``CPT_WORLD_AIR=in_step`` moves it in the
# step, as before, for bench/bus_cuts.py's side by side (docs/performance.md section 8).
AIR_AHEAD = os.environ.get("CPT_WORLD_AIR", "ahead") != "in_step"
# Truth frames in batches while they come fast (services/world_sim/truth_batch.py);
# ``CPT_WORLD_TRUTH=each`` sends every frame alone, as before, for the side by side.
TRUTH_BATCHED = os.environ.get("CPT_WORLD_TRUTH", "batched") != "each"


# Commands queued for the cycle thread before their producers wait (as the subscriptions'
# queues held them before: 4096 single commands and 1024 batches).
INBOX_MAX = 5120
# How long a cancelled run's task waits for its cycle thread to stop (it stops after at most
# the step under way), s.
STOP_WAIT_S = 2.0


def _truth_batcher() -> TruthBatcher:
    return TruthBatcher() if TRUTH_BATCHED else TruthBatcher(max_frames=1)


class Arrived(NamedTuple):
    """A publication for the cycle thread: one ``Command`` or a host's ``CommandBatch``."""

    kind: Literal["cmd", "batch"]
    sample: Sample


class Lost(NamedTuple):
    """The loop saw a robot's liveliness token go (after its grace, if any)."""

    robot: int
    reason: str


class Stop(NamedTuple):
    """The run's task was cancelled: the cycle thread ends after the step under way."""


Item = Arrived | Lost | Stop


@dataclass
class RunState:
    world: World
    barrier: Barrier[Command]
    announced: bool = False
    advance: Advance[Command] | None = None  # the barrier's verdict, taken by the cycle loop
    task: asyncio.Task[None] | None = None
    last: Sensed | None = None  # the cycle's sensing, for re-sends
    pubs: dict[int, Publisher] = field(default_factory=dict)  # per-robot observations
    batch_pub: Publisher | None = None  # the fleet's ObservationBatch
    plume_pub: Publisher | None = None  # PlumeFrames, built only while someone watches
    truth_pub: Publisher | None = None  # TruthFrames and TruthBatches
    truth: TruthBatcher = field(default_factory=_truth_batcher)
    graces: set[asyncio.Task[None]] = field(default_factory=set)  # robots whose token vanished
    # Set once the cycle thread owns the run: what the loop sees goes to it through here.
    inbox: Inbox[Item] | None = None
    # Held by the cycle thread while it changes the world (a step, the air, a drop), and by
    # ``abort``: the loop's abort never lands inside a step.
    lock: threading.Lock = field(default_factory=threading.Lock)
    # The host keys its command batches came on, parsed once (the cycle thread's): the same
    # key every cycle. At most _HOST_KEYS of them, so foreign keys cannot grow it.
    hosts: dict[str, HostKey] = field(default_factory=dict)

    def abort(self, detail: str, reason: str = "aborted") -> RunEnded:
        """``World.abort`` from the loop, between two of the cycle thread's changes."""
        with self.lock:
            return self.world.abort(detail, reason)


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
    reject: Callable[[ErrorCode, str, str], None]  # (reason, detail, key); called on the loop
    finish: Callable[[str, RunEnded], Awaitable[None]]
    drop_grace_s: float = 0.0  # a vanished token may come back this long (router fail-over)
    plume_every: int = DEFAULT_EVERY  # cycles between PlumeFrames for watchers (0: none)
    fleet: dict[str, frozenset[int]] | None = None  # host -> its robots (secured deployments)
    _loop: asyncio.AbstractEventLoop | None = field(default=None, init=False, repr=False)

    async def run(self, run: str, st: RunState) -> None:
        w = st.world
        self._loop = asyncio.get_running_loop()
        inbox: Inbox[Item] = Inbox(INBOX_MAX)
        try:
            obs = await asyncio.to_thread(w.reset_sensed)
            async with contextlib.AsyncExitStack() as pubs, asyncio.TaskGroup() as tg:
                # Declared before the robots are told of the run, so that no command is missed;
                # what comes early waits in the inbox for the cycle thread.
                pubs.enter_context(
                    self.bus.feed(self.keys.cmd(run, "*"), lambda s: inbox.put(Arrived("cmd", s)))
                )
                pubs.enter_context(
                    self.bus.feed(
                        self.keys.host_cmd(run, "*"), lambda s: inbox.put(Arrived("batch", s))
                    )
                )
                pubs.callback(inbox.close)  # first on the way out: a waiting feed lets go
                st.pubs = {
                    r: pubs.enter_context(self.bus.publisher(self.keys.obs(run, r), express=True))
                    for r in w.ids
                }
                st.batch_pub = pubs.enter_context(
                    self.bus.publisher(self.keys.fleet_obs(run), express=True)
                )
                st.plume_pub = pubs.enter_context(self.bus.publisher(self.keys.plume(run)))
                st.truth_pub = pubs.enter_context(self.bus.publisher(self.keys.truth(run)))
                tg.create_task(self._watch_robots(run, st))
                await self._await_robots(run, st)
                # The announcement (the source included) for the tracker and the watchers,
                # then what the robots are told, on which they join (protocol/messages.py).
                await self.bus.publish(self.keys.run_announce(run), w.started)
                await self.bus.publish(self.keys.run_brief(run), w.started.briefing())
                st.announced = True
                self.log.info("run announced", extra={"run": run, "robots": list(w.ids)})
                await self._await_subscribers(run, w.awaiting)
                st.inbox = inbox  # from here on the cycle thread owns the barrier
                # Cancelled (an abort, the service's stop), the thread is told to stop and
                # awaited for a moment: it ends after the step under way.
                await run_in_thread(
                    lambda: self._cycles(run, st, obs, inbox),
                    name=f"cycles {run}",
                    stop=lambda: inbox.put(Stop(), force=True),
                    stop_wait_s=STOP_WAIT_S,
                )
                raise _RunOver  # stops the helper tasks
        except* _RunOver:
            pass
        except* Exception as group:
            self.log.error("run failed", extra={"run": run, "error": repr(group.exceptions[0])})
            st.abort(f"simulator error: {group.exceptions[0]!r}", reason="error")
        ended = w.ended
        if ended is not None:
            await self.finish(run, ended)

    # -- the cycle thread ----------------------------------------------------------------------
    def _cycles(self, run: str, st: RunState, obs: Sensed, inbox: Inbox[Item]) -> None:
        """The cycle thread's loop: emit, start the cycle, move the next air while the robots
        think, wait for the barrier's Advance, step; until the run ends or the task stops it."""
        w = st.world
        try:
            while True:
                self._emit(run, st, obs)
                if w.ended is not None:
                    return
                self._execute(run, st, st.barrier.cycle_started(w.k, w.awaiting, time.monotonic()))
                if st.advance is None and AIR_AHEAD:
                    # While the robots think: the next cycle's air, which does not wait for
                    # their commands (World.prepare); the step then has less to do.
                    with st.lock:
                        w.prepare()
                advance = self._await_advance(run, st, inbox)
                if advance is None or w.ended is not None:  # every robot dropped, or stopped
                    return
                with st.lock:
                    if w.ended is not None:  # aborted by the loop meanwhile
                        return
                    # Robots dropped since the barrier's Advance are gone from the world: their
                    # commands too.
                    live = set(w.ids)
                    commands = {r: c for r, c in advance.commands.items() if r in live}
                    obs = w.step_observed(commands)
        finally:
            self._truth_out(run, st)  # the held frames go before the run's end

    def _await_advance(self, run: str, st: RunState, inbox: Inbox[Item]) -> Advance[Command] | None:
        """Take what arrives until the barrier says Advance (None: the run ended, or the task
        stopped the thread); the wait ends at the barrier's next deadline or when held truth
        frames fall due, whichever is first."""
        w = st.world
        while st.advance is None and w.ended is None:
            deadline = st.barrier.deadline_s()
            due = st.truth.due_s()
            if due is not None and (deadline is None or due < deadline):
                deadline = due
            item = inbox.get(None if deadline is None else max(deadline - time.monotonic(), 0.0))
            if item is not None and not self._take(run, st, item):
                return None
            if due is not None and time.monotonic() >= due:
                self._truth_out(run, st)
            if st.advance is None:
                self._execute(run, st, st.barrier.timer(time.monotonic()))
        advance, st.advance = st.advance, None
        return advance

    def _take(self, run: str, st: RunState, item: Item) -> bool:
        """Feed one item to the barrier and execute its verdicts; False on ``Stop``."""
        match item:
            case Arrived(kind="batch", sample=sample):
                self._take_batch(run, st, sample)
            case Arrived(sample=sample):
                try:
                    cmd = decode(sample.payload, [Command])
                    key_robot = self.keys.parse_cmd(sample.key).robot
                except ProtocolError as exc:
                    self._reject(exc.code, exc.reason, sample.key)
                    return True
                actions = st.barrier.command(cmd, key_robot, time.monotonic())
                self._execute(run, st, actions, sample.key)
            case Lost(robot=robot, reason=reason):
                self._execute(run, st, st.barrier.robot_lost(robot, reason, time.monotonic()))
            case Stop():
                return False
            case _:
                assert_never(item)
        return True

    def _take_batch(self, run: str, st: RunState, sample: Sample) -> None:
        """A host's CommandBatch: each command goes to the barrier as if it had come alone."""
        try:
            # The compiled check's Struct (validated as ``decode`` would, no model built:
            # protocol/fast.py), else ``decode``'s answer: the barrier and the step read only
            # the commands' fields, so either does (22 us a batch of 4 less on the cycle's path).
            batch = check_fast(sample.payload, CommandBatch) or decode(
                sample.payload, [CommandBatch]
            )
            where = st.hosts.get(sample.key)
            if where is None:
                where = self.keys.parse_host_cmd(sample.key)
                if len(st.hosts) < _HOST_KEYS:
                    st.hosts[sample.key] = where
            if where.run != batch.run:
                raise ProtocolError(
                    ErrorCode.WRONG_CHANNEL, f"batch of {batch.run} on {sample.key}"
                )
        except ProtocolError as exc:
            self._reject(exc.code, exc.reason, sample.key)
            return
        # The key names its sender (the router's ACL lets only agent <host> publish on
        # host/<host>/cmd): in a secured deployment it may speak for its own robots only.
        own = None if self.fleet is None else self.fleet.get(where.host, frozenset())
        for cmd in batch.commands:
            if own is not None and cmd.robot not in own:
                self._reject(
                    ErrorCode.FOREIGN_ROBOT,
                    f"host {where.host} sent a command of robot {cmd.robot}, not its own",
                    sample.key,
                )
                continue
            actions = st.barrier.command(cmd, str(cmd.robot), time.monotonic())
            self._execute(run, st, actions, sample.key)

    # -- either thread: the loop's before the cycle thread starts, the cycle thread's after ----
    def _reject(self, reason: ErrorCode, detail: str, key: str) -> None:
        """Count and log a refused command on the loop (the simulator's counters are its)."""
        loop = self._loop
        assert loop is not None
        with contextlib.suppress(RuntimeError):  # the loop has closed: stopping
            loop.call_soon_threadsafe(self.reject, reason, detail, key)

    def _execute(
        self, run: str, st: RunState, actions: list[Action[Command]], key: str | None = None
    ) -> None:
        """Execute the barrier's actions in order; ``key``: where the command it judged came
        from (a ``Reject`` is counted against it)."""
        for a in actions:
            match a:
                case Reject(reason=reason, detail=detail):
                    self._reject(reason, detail, key or self.keys.cmd(run, "*"))
                case Resend(robots=robots):
                    self._send(st, set(robots))
                case Drop(robot=robot, reason=why):
                    with st.lock:
                        if robot not in st.world.ids:
                            continue
                        dropped = st.world.drop(robot, why)
                    self.log.warning(
                        "robot dropped", extra={"run": run, "robot": robot, "reason": why}
                    )
                    self._truth_out(run, st)  # the frames before the drop go first
                    if st.truth_pub is not None:
                        st.truth_pub.put(dropped)
                case Advance():
                    st.advance = a
                case _:
                    assert_never(a)

    def _emit(self, run: str, st: RunState, obs: Sensed) -> None:
        """Publish a cycle's observations for the robots still live (none once the run has
        ended: nobody must answer them, as in the in-process wiring), then build and publish
        its truth frame (the robots need not wait for it)."""
        st.last = obs
        if st.world.ended is None:
            self._send(st, set(st.world.awaiting))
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
        it holds; publish what is due, alone or as one TruthBatch. Held frames that no later
        frame sends fall due in ``_await_advance``'s wait."""
        now = time.monotonic()
        frames = st.truth.take(now) if frame is None else st.truth.add(frame, now)
        if frames and st.truth_pub is not None:
            st.truth_pub.put(
                frames[0]
                if len(frames) == 1
                else encode(TruthBatch.model_construct(run=run, frames=frames))
            )

    def _send(self, st: RunState, robots: set[int]) -> None:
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
            st.batch_pub.put(batch)
        for r in mine:
            pub = st.pubs.get(r)
            if pub is not None and pub.matching:
                pub.put(sensed.observation(r))

    # -- the loop's part ------------------------------------------------------------------------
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
                self._lost(run, st, r, f"no liveliness token alive/robot/{r} at the start")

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
        async for ev in self.robots.events():
            if ev.kind == "leave":
                for chunk in self.keys.alive_ids([ev.key]):  # a foreign token names no robot
                    if self.drop_grace_s > 0:
                        loop = asyncio.get_running_loop()
                        t = loop.create_task(self._drop_unless_back(run, st, int(chunk), ev.key))
                        st.graces.add(t)
                        t.add_done_callback(st.graces.discard)
                        continue
                    self._lost(run, st, int(chunk), "liveliness token vanished")

    async def _drop_unless_back(self, run: str, st: RunState, robot: int, key: str) -> None:
        """Drop ``robot`` unless its token is back within the grace (a router fail-over)."""
        try:
            await self.robots.wait_alive(key, timeout_s=self.drop_grace_s)
        except TimeoutError:
            if st.world.ended is None:
                self._lost(run, st, robot, "liveliness token vanished")
        else:
            self.log.info("robot back", extra={"run": run, "robot": robot})

    def _lost(self, run: str, st: RunState, robot: int, reason: str) -> None:
        """(The loop.) A robot's token is gone: to the barrier now if the loop still owns the
        run, else through the cycle thread's inbox."""
        if st.inbox is not None:
            st.inbox.put(Lost(robot, reason), force=True)
        else:
            self._execute(run, st, st.barrier.robot_lost(robot, reason, time.monotonic()))
