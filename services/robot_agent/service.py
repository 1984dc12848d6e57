"""The robot-agent service: the Zenoh shell around ``Agent`` for one or several robots.

``python -m services.robot_agent --robots 0-3`` hosts robots 0..3 in one process. For each hosted
robot it holds the liveliness token ``alive/robot/<i>`` (a simulator drops a robot whose token
vanishes) beside the service's own ``alive/robot_agent/<id>``.

Joining runs: the service subscribes to ``run/*/brief`` and, once subscribed, asks every
simulator's ``sim/*/briefs`` queryable for the runs already going (each reply a ``RunStarted``
without the source: robots are not told where it is), so
it joins a run whether it started before or after this process. For every hosted robot in a
run it creates an ``Agent`` and a task that answers each ``Observation`` with a ``Command``:

    reads = {q: await store.near(db, q, k=obs.k) for q in agent.reads_for(obs)}
    step = agent.step(obs, reads)
    await store.write(db, step.writes)          # acknowledged before the command goes out
    publish cmd(run, i) <- step.command; publish event(run, i) <- each of step.events

The method's family (``protocol.methods``) picks the database. A private one (VTF) is an
``InprocStore`` per robot and run (``<run>-r<i>``); a shared one (cVTF) is the run's
``RunStarted.vt_db`` through the VT store's bus client (``BusStore``), opened on the first such run. A run ends on its ``RunEnded`` (all home, timeout, aborted), when its simulator's
liveliness token goes away (simulator restarted or crashed), or when the same run name is
announced anew; then each agent's Track-Out under way is published as a "cut" record. A repeated
observation (the simulator re-sent cycle k) gets the same command again, not a second step.

Messages per cycle (``--messages``, docs/contracts.md "Batched cycle"): ``robot`` subscribes to
each hosted robot's ``Observation`` and answers each with its ``Command``, as above; ``batch``
subscribes to the run's ``ObservationBatch`` (the fleet's cycle in one message, the camera frame
once), steps every hosted robot that has a reading in it, and answers with one ``CommandBatch``
on ``host/<id>/cmd``. The batch's frame updates one set of camera tracks that the process's
robots share (services/robot_agent/tracks.py): the same tracks each robot would keep from its
own observations, computed once. ``auto`` (the default) is ``batch`` for two robots or more.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Generator
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

from protocol import ErrorCode, ProtocolError, decode, fast
from protocol.batch import CommandBatch, ObservationBatch
from protocol.codec import check_fast, encode, encode_wire
from protocol.keys import Keys
from protocol.messages import (
    MAX_FLEET,
    Command,
    ErrorReply,
    Observation,
    RobotFinished,
    RunEnded,
    RunStarted,
)
from services.robot_agent.agent import Agent
from services.robot_agent.events import Event
from services.robot_agent.params import AgentParams, ParamError
from services.robot_agent.tracks import Tracks
from services.runtime import Bus, Publisher, Sample, ServiceContext, Subscription
from services.runtime.inbox import Inbox
from services.runtime.threads import run_in_thread
from services.seeding import robot_rng
from services.vt_store import InprocStore
from services.vt_store.fleet_memory import AsyncSequenceView, memory_db
from services.vt_store.types import VT, AsyncStoreClient, NearQuery, WriteBatch

ACTIVE_QUERY_TIMEOUT_S = 2.0
SHARED_STORE_ATTEMPTS = 4
SHARED_STORE_WAIT_S = 3.0  # per attempt at opening the store: a live replica
# A read's or a write's deadline. A replica cut from the network stays in the live set until the
# router's link lease expires (Zenoh's default 10 s; 6 s in the lab), and meanwhile a read sent to
# it, or a write awaiting its acknowledgement, only times out; a deadline shorter than that made
# a store operation during the window fail, and the robot stand still that cycle, so the run no
# longer matched the same run in process. Well under the world's 30 s lock-step cycle timeout.
SHARED_STORE_OP_S = 20.0
# How long a run's end waits for its cycle thread to finish the batch under way: longer than a
# store operation's deadline, so that a cycle's command and events never follow its robots'
# RobotFinished.
CYCLE_STOP_S = SHARED_STORE_OP_S + 5.0
_M = TypeVar("_M", RunStarted, RunEnded, Observation, ObservationBatch)


def parse_robots(text: str) -> list[int]:
    """``"0-3"``, ``"0,2,5-7"`` -> sorted robot ids; ValueError with the reason otherwise."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"bad robot range {part!r}: use e.g. 0-3 or 0,2,5-7") from None
        if a < 0 or b < a or b > 4095:
            raise ValueError(f"bad robot range {part!r}: ids are 0..4095, low to high")
        out.update(range(a, b + 1))
    if not out:
        raise ValueError("no robots given: use e.g. --robots 0-3")
    return sorted(out)


class _LocalStore:
    """VTF's private database as an ``AsyncStoreClient`` (in this process, nothing to await)."""

    def __init__(self, capacity: int) -> None:
        self.store = InprocStore(capacity=capacity)

    async def near(self, db: str, x: float, y: float, r: float, *, k: int) -> list[VT]:
        return self.store.near(db, x, y, r, k=k)

    async def write(self, db: str, batch: WriteBatch) -> None:
        self.store.write(db, batch)


@dataclass(frozen=True, slots=True)
class _Near:
    """A cycle's read of its VT database (``AsyncStoreClient.near``)."""

    store: AsyncStoreClient
    db: str
    q: NearQuery
    k: int

    def call(self) -> Awaitable[list[VT]]:
        return self.store.near(self.db, self.q.x, self.q.y, self.q.r, k=self.k)

    def local(self) -> list[VT]:
        """The read done here, where ``store`` is a ``_LocalStore`` (the caller checks)."""
        return cast(_LocalStore, self.store).store.near(
            self.db, self.q.x, self.q.y, self.q.r, k=self.k
        )


@dataclass(frozen=True, slots=True)
class _Write:
    """A cycle's write, acknowledged before its command goes out (``AsyncStoreClient.write``)."""

    store: AsyncStoreClient
    db: str
    batch: WriteBatch

    def call(self) -> Awaitable[None]:
        return self.store.write(self.db, self.batch)

    def local(self) -> None:
        """The write done here, where ``store`` is a ``_LocalStore`` (the caller checks)."""
        cast(_LocalStore, self.store).store.write(self.db, self.batch)


_StoreOp = _Near | _Write
# A robot's cycle as a generator (``AgentHost._plan``): it yields the store operations it needs,
# is sent their results (or thrown their errors), and returns the command (None: a stale
# observation), the events to publish after it and the error to publish before it.
_Plan = Generator[_StoreOp, Any, tuple[Command | None, list[Event], ErrorReply | None]]


_WIRE_BATCH = fast.wire(CommandBatch)
_WIRE_COMMAND = fast.wire(Command, nested=True)


def command_batch_bytes(run: str, k: int, commands: list[Command]) -> bytes:
    """``encode(CommandBatch(run=run, k=k, commands=commands))``, the same bytes, without
    validating again what the agents validated as they built each ``Command`` (a quarter of the
    time: docs/performance.md, section 8.9); pydantic's path with ``CPT_FAST_CODEC=0``."""
    if not fast.ENABLED:
        return encode(CommandBatch(run=run, k=k, commands=commands))
    if len(commands) > MAX_FLEET:  # what CommandBatch's bound would refuse
        raise ValueError(f"{len(commands)} commands in one batch, over {MAX_FLEET}")
    return encode_wire(
        _WIRE_BATCH(
            run=run,
            k=k,
            commands=[
                _WIRE_COMMAND(
                    run=c.run,
                    robot=c.robot,
                    k=c.k,
                    v_m_s=c.v_m_s,
                    omega_rad_s=c.omega_rad_s,
                    done=c.done,
                )
                for c in commands
            ],
        )
    )


@dataclass
class RobotRun:
    """One hosted robot in one run: its agent, its store and the last command it sent."""

    agent: Agent
    store: AsyncStoreClient | None
    db: str | None
    last_k: int = -1
    last_cmd: Command | None = None
    # Held while a ``--messages robot`` cycle is answered, so that the run's end waits for the
    # cycle's events to go out before the robot's task is cancelled. A batched run's cycle
    # thread does not take it: ``leave`` waits for that thread through ``run_in_thread``.
    busy: asyncio.Lock = field(default_factory=asyncio.Lock)
    errors: int = 0

    def need_store(self) -> tuple[AsyncStoreClient, str]:
        if self.store is None or self.db is None:
            raise RuntimeError(f"robot {self.agent.robot} has no VT store but its method reads one")
        return self.store, self.db


@dataclass
class _Run:
    started: RunStarted
    robots: dict[int, RobotRun]
    task: asyncio.Task[None] | None = None
    ended: bool = False
    tracks: Tracks | None = None  # batched cycle: the camera tracks the hosted robots share
    frame_k: int = -1  # the newest frame ``tracks`` has taken


@dataclass
class AgentHost:
    """The service's state: hosted robots, runs joined, and the stores they use."""

    bus: Bus
    keys: Keys
    robots: list[int]
    log: logging.Logger
    tg: asyncio.TaskGroup
    runs: dict[str, _Run] = field(default_factory=dict)
    bad_messages: int = 0
    # Leave a simulator's runs only if its token is not back within this (0: at once). A
    # client failing over to a second router loses every token for a moment.
    sim_grace_s: float = 0.0
    # One ObservationBatch in, one CommandBatch out per cycle (on host/<host>/cmd), instead of
    # one message each way per robot.
    batch: bool = False
    host: str = "agent"
    _shared: AsyncStoreClient | None = None
    _stack: contextlib.AsyncExitStack = field(default_factory=contextlib.AsyncExitStack)
    # The simulators whose token this host has seen (``_watch_sims``), and an event set at the
    # first: ``_active_runs`` waits on it instead of a timeout when none is up yet.
    _sims: set[str] = field(default_factory=set)
    _sim_seen: asyncio.Event = field(default_factory=asyncio.Event)

    async def serve(self) -> None:
        tokens = [self.bus.token(self.keys.alive("robot", str(i))) for i in self.robots]
        self.log.info("hosting robots", extra={"robots": self.robots})
        try:
            async with (
                self._stack,
                self.bus.subscribe(self.keys.run_brief("*"), maxsize=256) as announces,
                self.bus.subscribe(self.keys.run_end("*"), maxsize=256) as ends,
                self.bus.liveliness_events(self.keys.alive_all("world_sim")) as sims,
            ):
                self.tg.create_task(self._watch_ends(ends))
                self.tg.create_task(self._watch_sims(sims))
                for started in await self._active_runs():
                    await self.join(started)
                async for sample in announces:
                    announced = self._decode(sample.payload, RunStarted, sample.key)
                    if announced is not None:
                        await self.join(announced)
        finally:
            for t in tokens:
                t.close()

    def _decode(self, payload: bytes, kind: type[_M], key: str) -> _M | None:
        try:
            return decode(payload, [kind])
        except ProtocolError as exc:
            self.bad_messages += 1
            self.log.warning(
                "bad message", extra={"key": key, "reason": str(exc), "count": self.bad_messages}
            )
            return None

    async def _active_runs(self) -> list[RunStarted]:
        """The runs the simulators already up say they run (an agent started, or restarted, while
        they run); the runs announced later arrive on ``run_brief`` meanwhile."""
        # A query sent right after the session opens can miss queryables whose declarations
        # have not reached it yet, so wait (bounded; none may be running) for each simulator's
        # own key. Not for the wildcard runs_brief/*: zenoh 1.10.2's matching status counts
        # only queryables whose key includes the querier's, so sim/sim0/briefs never matches
        # sim/*/briefs and the wait always ran to its timeout, which held the first run of every
        # deployment by up to 2 s (docs/performance.md, section 8.4). A simulator declares its
        # token after its queryables, so a token seen means a route to them is on its way.
        loop = asyncio.get_running_loop()
        deadline = loop.time() + ACTIVE_QUERY_TIMEOUT_S

        async def reachable(sim: str) -> None:
            with contextlib.suppress(TimeoutError):
                await self.bus.wait_queryables(
                    self.keys.runs_brief(sim), timeout_s=max(0.0, deadline - loop.time())
                )

        with contextlib.suppress(TimeoutError):
            snapshot = await self.bus.alive(
                self.keys.alive_all("world_sim"), timeout_s=ACTIVE_QUERY_TIMEOUT_S
            )
            if sims := self.keys.alive_ids(snapshot, "world_sim"):
                self._sims.update(sims)
                self._sim_seen.set()
            async with asyncio.timeout_at(deadline):
                await self._sim_seen.wait()
                async with asyncio.TaskGroup() as tg:
                    for sim in sorted(self._sims):
                        tg.create_task(reachable(sim))
        replies = await self.bus.query(self.keys.runs_brief("*"), timeout_s=ACTIVE_QUERY_TIMEOUT_S)
        out = []
        for r in replies:
            if r.ok:
                started = self._decode(r.payload, RunStarted, r.key or "runs_brief")
                if started is not None:
                    out.append(started)
        return out

    # -- joining and leaving runs -----------------------------------------------------------
    async def join(self, started: RunStarted) -> None:
        started = started.briefing()  # held by no agent, whoever sent it (docs/deploy.md)
        old = self.runs.get(started.run)
        if old is not None:
            if old.started == started:
                return  # announced again or also listed by runs_active
            await self.leave(started.run, k=None, why="announced anew")
        mine = [r.robot for r in started.robots if r.robot in self.robots]
        if not mine:
            return
        try:
            params = AgentParams.from_params(started.request.params, started.request.method)
        except ParamError as exc:
            self.log.error("run refused", extra={"run": started.run, "reason": str(exc)})
            for i in mine:
                await self.bus.publish(
                    self.keys.event(started.run, i),
                    ErrorReply(code=ErrorCode.BAD_PARAMS, message=str(exc)[:4096]),
                )
            return
        robots: dict[int, RobotRun] = {}
        tracks = None
        if self.batch:
            run_params = params.with_run(started.cycle_s, started.request.time_limit_s)
            tracks = Tracks(run_params.cycle_s, run_params.robot_radius_m)
        try:
            for i in mine:
                store, db = await self._store_for(started, i, params)
                rng = robot_rng(started.request.seed, i)
                robots[i] = RobotRun(Agent(started, i, params, rng, db, tracks), store, db)
        except (ConnectionError, ValueError) as exc:
            self.log.error("cannot join run", extra={"run": started.run, "reason": str(exc)})
            for i in mine:
                await self.bus.publish(
                    self.keys.event(started.run, i),
                    ErrorReply(code=ErrorCode.STORE_UNAVAILABLE, message=str(exc)[:4096]),
                )
            return
        run = _Run(started, robots, tracks=tracks)
        self.runs[started.run] = run
        run.task = self.tg.create_task(self._run_robots(run))
        self.log.info(
            "joined run",
            extra={"run": started.run, "sim": started.sim, "method": params.method, "robots": mine},
        )

    async def _store_for(
        self, started: RunStarted, robot: int, params: AgentParams
    ) -> tuple[AsyncStoreClient | None, str | None]:
        if not params.learns:
            return None, None
        memory = started.request.memory
        if not params.shared_db and memory is None:
            return _LocalStore(params.fifo_n), f"{started.run}-r{robot}"
        # A fleet-memory sequence (design §6.2) keeps every database it names, the robots'
        # own ones too, in the replicated store, so that they outlive this process and the run.
        if params.shared_db:
            db = started.vt_db or started.run
        else:
            assert memory is not None
            db = memory_db(memory, robot)
        if self._shared is None:
            self._shared = await self._open_shared_store()
        create = getattr(self._shared, "create", None)
        if create is not None:
            create(db, params.fifo_n)
        if memory is None:
            return self._shared, db
        return AsyncSequenceView(self._shared, started.request.memory_index), db

    async def _open_shared_store(self) -> AsyncStoreClient:
        """The VT store's bus client, opened once (it waits for a live replica).

        [ours] Its wait for a replica rests on a liveliness snapshot, which zenoh 1.10 sometimes
        answers incompletely; a fresh attempt takes a fresh snapshot, so try a few times.
        """
        from services.vt_store.bus_client import BusStore, StoreUnavailable

        for attempt in range(1, SHARED_STORE_ATTEMPTS + 1):
            try:
                # One client for every robot hosted here: their writes waiting together go out
                # as one batch publication (docs/vt_store.md, Batches).
                return await self._stack.enter_async_context(
                    BusStore(
                        self.bus,
                        wait_s=SHARED_STORE_OP_S,
                        open_wait_s=SHARED_STORE_WAIT_S,
                        writes="batch",
                    )
                )
            except StoreUnavailable as exc:
                if attempt == SHARED_STORE_ATTEMPTS:
                    raise
                self.log.warning(
                    "no VT store replica yet", extra={"attempt": attempt, "why": str(exc)}
                )
        raise AssertionError("unreachable")

    async def leave(self, run_name: str, k: int | None, why: str) -> None:
        run = self.runs.pop(run_name, None)
        if run is None or run.ended:
            return
        run.ended = True
        for rr in run.robots.values():
            await rr.busy.acquire()  # never released: the run is over
        if run.task is not None:
            run.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await run.task
        for i, rr in run.robots.items():
            end_k = k if k is not None else max(rr.last_k, 0)
            for e in rr.agent.finish(end_k):
                await self.bus.publish(self.keys.event(run_name, i), e)
            # Last on the same key: the tracker may close the run without its grace wait.
            done = RobotFinished(run=run_name, robot=i, k=end_k)
            await self.bus.publish(self.keys.event(run_name, i), done)
        self.log.info("left run", extra={"run": run_name, "why": why})

    async def _watch_ends(self, ends: Subscription) -> None:
        async for sample in ends:
            ended = self._decode(sample.payload, RunEnded, sample.key)
            if ended is not None and ended.run in self.runs:
                await self.leave(ended.run, ended.k, ended.reason)

    async def _watch_sims(self, sims: Subscription) -> None:
        """End the runs of a simulator whose liveliness token went away (restart or crash).

        A liveliness subscription with history, not a snapshot: zenoh 1.10 sometimes answers a
        liveliness snapshot incompletely, and a missed member's leave would go unseen.
        """
        back: dict[str, asyncio.Event] = {}
        async for sample in sims:
            for sim in self.keys.alive_ids([sample.key]):  # a foreign token names no simulator
                if sample.kind != "delete":
                    self._sims.add(sim)
                    self._sim_seen.set()
                    if sim in back:
                        back.pop(sim).set()
                    continue
                self._sims.discard(sim)
                if self.sim_grace_s > 0:
                    back[sim] = asyncio.Event()
                    self.tg.create_task(self._leave_unless_back(sim, back[sim]))
                else:
                    await self._leave_runs_of(sim)

    async def _leave_unless_back(self, sim: str, back: asyncio.Event) -> None:
        try:
            async with asyncio.timeout(self.sim_grace_s):
                await back.wait()
        except TimeoutError:
            await self._leave_runs_of(sim)

    async def _leave_runs_of(self, sim: str) -> None:
        for name, run in list(self.runs.items()):
            if run.started.sim == sim:
                await self.leave(name, k=None, why=f"simulator {sim} went away")

    # -- the control cycle ------------------------------------------------------------------
    async def _run_robots(self, run: _Run) -> None:
        if run.tracks is not None:
            await self._batch_loop(run)
            return
        async with asyncio.TaskGroup() as tg:
            for i, rr in run.robots.items():
                tg.create_task(self._robot_loop(run.started, i, rr))

    async def _batch_loop(self, run: _Run) -> None:
        """The batched cycle, answered in a thread of its own (docs/performance.md, section
        8.7): Zenoh's thread puts each ObservationBatch into the run's inbox and the cycle
        thread, blocked in it without the GIL, answers at once, with no drain thread and no
        event loop between. Store operations of shared databases still run on the loop (the
        thread waits for them). Cancelled (the run's end), the thread finishes the batch under
        way, so that its command and events go out before the robots' RobotFinished."""
        started = run.started
        loop = asyncio.get_running_loop()
        inbox: Inbox[Sample | None] = Inbox(256)  # None: stop
        # Declared once per run (express, as the world's observations): a put on it skips the
        # session's per-put key parsing.
        with (
            self.bus.publisher(self.keys.host_cmd(started.run, self.host), express=True) as cmds,
            self.bus.feed(self.keys.fleet_obs(started.run), inbox.put),
        ):
            try:
                await run_in_thread(
                    lambda: self._batch_cycles(run, inbox, cmds, loop),
                    name=f"cycles {started.run}",
                    stop=lambda: inbox.put(None, force=True),
                    stop_wait_s=CYCLE_STOP_S,
                )
            finally:
                inbox.close()  # before the feed goes: a waiting put lets go

    def _batch_cycles(
        self,
        run: _Run,
        inbox: Inbox[Sample | None],
        cmds: Publisher,
        loop: asyncio.AbstractEventLoop,
    ) -> None:
        """The cycle thread: each ObservationBatch of the run answered, until told to stop or
        the run is left (``leave``: no cycle is answered after its start)."""
        started = run.started
        while (sample := inbox.get(None)) is not None and not run.ended:
            # The compiled check's Struct (the batch's fields, validated as ``decode`` would, no
            # model built: protocol/fast.py), else ``decode``'s answer. The host reads only
            # fields of the batch, so either does.
            batch = check_fast(sample.payload, ObservationBatch) or self._decode(
                sample.payload, ObservationBatch, sample.key
            )
            if batch is not None and batch.run == started.run:
                self.answer_batch(run, batch, cmds, loop)

    def answer_batch(
        self,
        run: _Run,
        batch: ObservationBatch,
        cmds_pub: Publisher,
        loop: asyncio.AbstractEventLoop,
    ) -> None:
        """(The cycle thread.) One ObservationBatch -> each hosted robot's cycle -> one
        CommandBatch -> events. ``batch`` may be the compiled check's Struct of one: the same
        fields, its poses the Structs of ``RobotPose`` (what the robots read of a fix: robot,
        x, y, theta). A shared database's reads and writes run on ``loop``."""
        tracks, started = run.tracks, run.started
        assert tracks is not None
        if batch.k < run.frame_k:
            return  # stale
        if batch.k > run.frame_k:  # a re-sent batch (same k) leaves the tracks as they are
            tracks.update(batch.k, batch.poses)
            run.frame_k = batch.k
        own = {p.robot: p for p in batch.poses}
        mine = [
            (
                r.robot,
                fast.construct(
                    Observation,
                    run=started.run,
                    robot=r.robot,
                    k=batch.k,
                    t_s=batch.t_s,
                    gas=r.gas,
                    wind_rel_u=r.wind_rel_u,
                    wind_rel_v=r.wind_rel_v,
                    own=own.get(r.robot),
                    others=[],  # the others come from the shared tracks
                    at_source=r.at_source,
                ),
            )
            for r in batch.readings
            if r.robot in run.robots
        ]
        if not mine:
            return
        # One robot after the other: a cycle of robots that need no store (all but a handful a
        # run) then never waits. Order does not matter to the results: a read of cycle k sees
        # the writes before k only (docs/vt_store.md).
        results = [
            self._drive(started, robot, self._plan(started, robot, run.robots[robot], obs), loop)
            for robot, obs in mine
        ]
        cmds = [c for c, _ in results if c is not None]
        if cmds:
            cmds_pub.put(command_batch_bytes(started.run, batch.k, cmds))
        for (robot, _), (_, events) in zip(mine, results, strict=True):
            for e in events:
                self.bus.put(self.keys.event(started.run, robot), e)

    def _drive(
        self,
        started: RunStarted,
        robot: int,
        plan: _Plan,
        loop: asyncio.AbstractEventLoop,
    ) -> tuple[Command | None, list[Event]]:
        """(The cycle thread.) Run ``plan``: a private database's operations here, a shared
        one's on ``loop``, waited for; its error published before its command."""
        step = _resume(plan, None, None)
        while isinstance(step, _Near | _Write):
            result: Any = None
            error: Exception | None = None
            try:
                if isinstance(step.store, _LocalStore):
                    result = step.local()
                else:
                    result = asyncio.run_coroutine_threadsafe(_awaited(step.call()), loop).result()
            except Exception as exc:  # thrown into the plan, which stands the robot still
                error = exc
            step = _resume(plan, result, error)
        cmd, events, failed = step
        if failed is not None:
            self.bus.put(self.keys.event(started.run, robot), failed)
        return cmd, events

    async def _robot_loop(self, started: RunStarted, robot: int, rr: RobotRun) -> None:
        key = self.keys.obs(started.run, robot)
        async with self.bus.subscribe(key, policy="block", maxsize=256) as sub:
            async for sample in sub:
                obs = self._decode(sample.payload, Observation, sample.key)
                if obs is None or obs.robot != robot:
                    continue
                async with rr.busy:
                    await self.answer(started, robot, rr, obs)

    async def answer(self, started: RunStarted, robot: int, rr: RobotRun, obs: Observation) -> None:
        """One observation -> reads -> step -> write (acknowledged) -> command -> events."""
        cmd, events = await self._cycle(started, robot, rr, obs)
        if cmd is None:
            return
        await self.bus.publish(self.keys.cmd(started.run, robot), cmd, express=True)
        for e in events:
            await self.bus.publish(self.keys.event(started.run, robot), e)

    async def _cycle(
        self, started: RunStarted, robot: int, rr: RobotRun, obs: Observation
    ) -> tuple[Command | None, list[Event]]:
        """(The loop.) ``_plan`` run with its store operations awaited: the command to send
        (None: a stale observation) and the events to publish after it."""
        plan = self._plan(started, robot, rr, obs)
        step = _resume(plan, None, None)
        while isinstance(step, _Near | _Write):
            result: Any = None
            error: Exception | None = None
            try:
                result = await step.call()
            except asyncio.CancelledError:
                plan.close()
                raise
            except Exception as exc:  # thrown into the plan, which stands the robot still
                error = exc
            step = _resume(plan, result, error)
        cmd, events, failed = step
        if failed is not None:
            await self.bus.publish(self.keys.event(started.run, robot), failed)
        return cmd, events

    def _plan(self, started: RunStarted, robot: int, rr: RobotRun, obs: Observation) -> _Plan:
        """reads -> step -> write (acknowledged), yielding each store operation to its driver
        (``_cycle`` on the loop, ``_drive`` in the cycle thread). A repeated cycle gets its
        command again and no events; a failing one stands the robot still this cycle."""
        if obs.k < rr.last_k:
            return None, [], None
        if obs.k == rr.last_k and rr.last_cmd is not None:
            return rr.last_cmd, [], None  # the sim asked again
        events: list[Event] = []
        failed: ErrorReply | None = None
        try:
            queries = rr.agent.reads_for(obs)
            reads: dict[NearQuery, list[VT]] = {}
            for q in queries:
                store, db = rr.need_store()
                reads[q] = yield _Near(store, db, q, obs.k)
            step = rr.agent.step(obs, reads)
            if step.writes is not None:
                store, db = rr.need_store()
                yield _Write(store, db, step.writes)
            cmd = step.command
            events = step.events
        except Exception as exc:
            # Keep the run going (the simulator waits for every robot): stand still this cycle.
            rr.errors += 1
            self.log.exception(
                "cycle failed", extra={"run": started.run, "robot": robot, "k": obs.k}
            )
            cmd = Command(run=started.run, robot=robot, k=obs.k, v_m_s=0.0, omega_rad_s=0.0)
            failed = ErrorReply(code=ErrorCode.AGENT_ERROR, message=f"cycle {obs.k}: {exc}"[:4096])
        rr.last_k, rr.last_cmd = obs.k, cmd
        return cmd, events, failed


def _resume(
    plan: _Plan, result: Any, error: Exception | None
) -> _StoreOp | tuple[Command | None, list[Event], ErrorReply | None]:
    """The plan's next store operation, sent the last one's result (or thrown its error), or,
    once it returns, what it returned."""
    try:
        return plan.send(result) if error is None else plan.throw(error)
    except StopIteration as stop:
        returned: tuple[Command | None, list[Event], ErrorReply | None] = stop.value
        return returned


async def _awaited(aw: Awaitable[Any]) -> Any:
    """A store operation's awaitable as a coroutine (what ``run_coroutine_threadsafe`` takes)."""
    return await aw


def batched(messages: str, robots: list[int]) -> bool:
    """``--messages``: ``batch``, ``robot``, or ``auto`` (batch for two robots or more)."""
    if messages not in ("auto", "batch", "robot"):
        raise ValueError(f"--messages {messages!r}: use auto, batch or robot")
    return messages == "batch" or (messages == "auto" and len(robots) > 1)


async def main(
    ctx: ServiceContext, robots: list[int], sim_grace_s: float = 0.0, messages: str = "auto"
) -> None:
    host = AgentHost(
        ctx.bus,
        ctx.keys,
        robots,
        ctx.log,
        ctx.tg,
        sim_grace_s=sim_grace_s,
        batch=batched(messages, robots),
        host=ctx.instance,
    )
    await host.serve()
