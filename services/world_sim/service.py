"""The world-simulator service: the Zenoh shell around ``World``, one task per run.

Queries it answers (keys from ``protocol.keys``):
- ``run/<run>/start`` (payload ``RunRequest``) -> ``RunAccepted``, or ``ErrorReply`` with a code:
  ``bad_request`` (undecodable, or the payload's run is not the key's), ``run_exists``,
  ``bad_params`` (the world refuses a parameter), ``busy`` (``--max-runs`` reached).
  Declared ``complete`` so that a ``target="best"`` start query reaches one simulator only.
- ``run/<run>/abort`` (``AbortRun``) -> the ``RunEnded`` it caused, or ``ErrorReply unknown_run``.
- ``sim/<id>/runs`` -> one ``RunStarted`` reply per run announced and not ended (late joiners).

A run, once accepted: the plume spins up (``World.reset``, off the event loop); the simulator
waits, at most ``--join-timeout-s``, for the liveliness tokens ``alive/robot/<i>`` of its robots
and drops the missing ones; publishes ``RunStarted`` on ``run/<run>/announce``; waits (bounded)
for each robot's observation subscriber; then every cycle publishes each robot's ``Observation``
on ``robot/<i>/obs`` and the ``TruthFrame`` (and any ``RobotDropped``) on ``truth``, applies the
``Command``s from ``robot/<i>/cmd``, and ends with ``RunEnded`` on ``end``.

Clocks: **lockstep** advances as soon as every live robot's command for cycle k is in (results
depend only on the seed and the commands); an observation is re-sent every ``--resend-s`` while
its command is missing, and a robot silent for ``--cycle-timeout-s`` is dropped. **realtime**
steps every ``cycle_s`` of wall time with the newest command of each robot (a late one keeps the
previous). A robot whose token vanishes is dropped at once (``RobotDropped``), in both clocks.

Bad payloads (undecodable, wrong run or channel, robot not in the run, a cycle ahead of the next)
are refused with a logged, counted reason and never change a run.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from protocol import ProtocolError, decode
from protocol.keys import Keys
from protocol.messages import (
    AbortRun,
    Command,
    ErrorReply,
    Observation,
    RunAccepted,
    RunEnded,
    RunRequest,
    TruthFrame,
)
from services.runtime import Bus, IncomingQuery, Membership, ServiceContext, Subscription
from services.world_sim.world import World


def fresh_db_name(run: str) -> str:
    """``<run>-<16 hex>``: unique per run instance, still one key chunk of at most 64 characters."""
    return f"{run[:47]}-{uuid.uuid4().hex[:16]}"


@dataclass(frozen=True)
class SimSettings:
    join_timeout_s: float = 10.0  # wait for robots' tokens before announcing
    subscriber_timeout_s: float = 5.0  # wait for each robot's obs subscriber after announcing
    resend_s: float = 2.0  # lock-step: re-send an observation whose command is missing
    cycle_timeout_s: float = 30.0  # lock-step: drop a live robot silent this long
    max_runs: int = 64


@dataclass
class RunState:
    world: World
    announced: bool = False
    commands: dict[int, dict[int, Command]] = field(default_factory=dict)  # k -> robot -> cmd
    latest: dict[int, Command] = field(default_factory=dict)  # realtime: newest per robot
    arrived: asyncio.Event = field(default_factory=asyncio.Event)
    task: asyncio.Task[None] | None = None
    last_obs: dict[int, Observation] = field(default_factory=dict)
    t0: float | None = None  # realtime: loop time of cycle 0


class Simulator:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        sim_id: str,
        log: logging.Logger,
        tg: asyncio.TaskGroup,
        settings: SimSettings,
        ready: Callable[[], None] = lambda: None,
    ) -> None:
        self.bus, self.keys, self.sim_id, self.log, self.tg = bus, keys, sim_id, log, tg
        self.settings = settings
        self.ready = ready
        self.runs: dict[str, RunState] = {}
        self.rejected: Counter[str] = Counter()
        self.robots: Membership | None = None

    # -- serving ---------------------------------------------------------------------------
    async def serve(self) -> None:
        k = self.keys
        async with (
            self.bus.membership(k.alive_all("robot")) as robots,
            self.bus.queryable(k.run_start("*"), self._on_start, complete=True),
            self.bus.queryable(k.run_abort("*"), self._on_abort),
            self.bus.queryable(k.runs_active(self.sim_id), self._on_active),
        ):
            self.robots = robots
            self.ready()  # the liveliness token says "serving": queryables are declared
            self.log.info("serving", extra={"sim": self.sim_id})
            try:
                await asyncio.Event().wait()
            finally:
                for name, st in list(self.runs.items()):
                    await self._finish(name, st.world.abort("the simulator is stopping"))

    def reject(self, reason: str, detail: str, key: str) -> None:
        self.rejected[reason] += 1
        self.log.warning(
            "rejected",
            extra={
                "reason": reason,
                "detail": detail[:300],
                "key": key,
                "count": self.rejected[reason],
            },
        )

    async def _on_start(self, q: IncomingQuery) -> None:
        try:
            run = self.keys.parse_run_start(q.key).run
            req = decode(q.payload or b"", [RunRequest])
        except ProtocolError as exc:
            self.reject("bad_request", exc.reason, q.key)
            q.reply_err(ErrorReply(code="bad_request", message=exc.reason[:4096]))
            return
        if req.run != run:
            msg = f"the request names run {req.run!r} but was sent to {q.key}"
            self.reject("bad_request", msg, q.key)
            q.reply_err(ErrorReply(code="bad_request", message=msg))
            return
        if run in self.runs:
            self.reject("run_exists", run, q.key)
            q.reply_err(ErrorReply(code="run_exists", message=f"run {run} is already running"))
            return
        if len(self.runs) >= self.settings.max_runs:
            self.reject("busy", run, q.key)
            msg = f"simulator {self.sim_id} runs {len(self.runs)} runs, its limit"
            q.reply_err(ErrorReply(code="busy", message=msg))
            return
        try:
            # A fresh shared database per run instance: replicas persist their databases, so a
            # run repeated under the same name must not start from the last one's trails
            # (SPEC 5: every run starts with empty VT databases).
            world = World(req, sim_id=self.sim_id, vt_db=fresh_db_name(run))
        except ValueError as exc:
            self.reject("bad_params", str(exc), q.key)
            q.reply_err(ErrorReply(code="bad_params", message=str(exc)[:4096]))
            return
        st = RunState(world)
        self.runs[run] = st
        st.task = self.tg.create_task(self._run(run, st))
        self.log.info(
            "run accepted",
            extra={
                "run": run,
                "field": req.field,
                "method": req.method,
                "robots": req.n_robots,
                "seed": req.seed,
                "clock": req.clock,
            },
        )
        q.reply(q.key, RunAccepted(run=run, sim=self.sim_id))

    async def _on_abort(self, q: IncomingQuery) -> None:
        try:
            run = self.keys.parse_run_abort(q.key).run
            reason = decode(q.payload, [AbortRun]).reason if q.payload else "aborted by request"
        except ProtocolError as exc:
            self.reject("bad_request", exc.reason, q.key)
            q.reply_err(ErrorReply(code="bad_request", message=exc.reason[:4096]))
            return
        st = self.runs.get(run)
        if st is None:
            q.reply_err(ErrorReply(code="unknown_run", message=f"no run {run} on {self.sim_id}"))
            return
        ended = st.world.abort(reason)
        if st.task is not None and st.task is not asyncio.current_task():
            st.task.cancel()
        await self._finish(run, ended)
        q.reply(q.key, ended)

    async def _on_active(self, q: IncomingQuery) -> None:
        for st in list(self.runs.values()):
            if st.announced and st.world.ended is None:
                q.reply(self.keys.runs_active(self.sim_id), st.world.started)

    async def _finish(self, run: str, ended: RunEnded) -> None:
        """Publish the run's end once and forget it."""
        if self.runs.pop(run, None) is None:
            return
        with contextlib.suppress(Exception):
            async with asyncio.timeout(2.0):
                await self.bus.publish(self.keys.run_end(run), ended)
        self.log.info(
            "run ended",
            extra={"run": run, "reason": ended.reason, "k": ended.k, "dropped": ended.dropped},
        )

    # -- one run ---------------------------------------------------------------------------
    async def _run(self, run: str, st: RunState) -> None:
        w = st.world
        try:
            obs = await asyncio.to_thread(w.reset)
            async with (
                self.bus.subscribe(self.keys.cmd(run, "*"), policy="block", maxsize=4096) as cmds,
                asyncio.TaskGroup() as tg,
            ):
                tg.create_task(self._take_commands(run, st, cmds))
                tg.create_task(self._watch_robots(run, st))
                await self._await_robots(run, st)
                await self.bus.publish(self.keys.run_announce(run), w.started)
                st.announced = True
                await self._await_subscribers(run, w.awaiting)
                truth = w.truth
                while True:
                    await self._emit(run, st, obs, truth)
                    if w.ended is not None:
                        break
                    if w.request.clock == "lockstep":
                        commands = await self._lockstep_commands(run, st)
                    else:
                        commands = await self._realtime_commands(st)
                    if w.ended is not None:  # every robot dropped while waiting
                        break
                    obs, truth = w.step(commands)
                raise _RunOver  # stops the helper tasks
        except* _RunOver:
            pass
        except* Exception as group:
            self.log.error("run failed", extra={"run": run, "error": repr(group.exceptions[0])})
            w.abort(f"simulator error: {group.exceptions[0]!r}", reason="error")
        ended = w.ended
        if ended is not None:
            await self._finish(run, ended)

    async def _emit(
        self, run: str, st: RunState, obs: list[Observation], truth: TruthFrame | None
    ) -> None:
        """Publish a cycle's observations for the robots still live (none once the run has
        ended: nobody must answer them, as in the in-process wiring) and its truth frame."""
        live = set(st.world.awaiting) if st.world.ended is None else set()
        for o in obs:
            if o.robot not in live:
                continue  # dropped since (the observations of cycle 0 predate the join wait)
            st.last_obs[o.robot] = o
            await self.bus.publish(self.keys.obs(run, o.robot), o, express=True)
        if truth is not None:
            await self.bus.publish(self.keys.truth(run), truth)

    async def _await_robots(self, run: str, st: RunState) -> None:
        """Wait (bounded) until every robot's token is alive; drop the missing ones.

        The membership view's first snapshot can come back without tokens that already exist
        (zenoh 1.10.2, a session's early liveliness get; measured in this project), so while
        waiting fresh snapshots are taken too, and what they find is adopted into the view so
        that a later loss still arrives as a leave event.
        """
        w, view = st.world, self.robots
        assert view is not None
        want = {self.keys.alive("robot", str(r)) for r in w.ids}
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.settings.join_timeout_s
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
                await self._drop(run, st, r, f"no liveliness token alive/robot/{r} at the start")

    async def _await_subscribers(self, run: str, robots: list[int]) -> None:
        """Wait, all at once and bounded, for each robot's observation subscriber (Zenoh keeps
        nothing for a subscriber declared later; a missed observation is re-sent anyway)."""

        async def one(robot: int) -> None:
            with contextlib.suppress(TimeoutError):
                await self.bus.wait_subscribers(
                    self.keys.obs(run, robot), timeout_s=self.settings.subscriber_timeout_s
                )

        async with asyncio.TaskGroup() as tg:
            for robot in robots:
                tg.create_task(one(robot))

    async def _drop(self, run: str, st: RunState, robot: int, reason: str) -> None:
        if robot not in st.world.ids:
            return
        dropped = st.world.drop(robot, reason)
        st.arrived.set()
        self.log.warning("robot dropped", extra={"run": run, "robot": robot, "reason": reason})
        await self.bus.publish(self.keys.truth(run), dropped)

    async def _watch_robots(self, run: str, st: RunState) -> None:
        assert self.robots is not None
        async for ev in self.robots.events():
            if ev.kind == "leave":
                for chunk in self.keys.alive_ids([ev.key]):  # a foreign token names no robot
                    await self._drop(run, st, int(chunk), "liveliness token vanished")

    async def _take_commands(self, run: str, st: RunState, sub: Subscription) -> None:
        async for sample in sub:
            try:
                cmd = decode(sample.payload, [Command])
                key_robot = self.keys.parse_cmd(sample.key).robot
            except ProtocolError as exc:
                self.reject(exc.code, exc.reason, sample.key)
                continue
            if cmd.run != run or str(cmd.robot) != key_robot:
                self.reject("wrong_channel", f"{cmd.run}/{cmd.robot} on {sample.key}", sample.key)
                continue
            if cmd.robot not in st.world.ids:
                self.reject("not_in_run", f"robot {cmd.robot} is not live in {run}", sample.key)
                continue
            if cmd.k < st.world.k:
                continue  # a late answer to a re-sent observation
            if cmd.k > st.world.k + 1:
                self.reject("wrong_cycle", f"k {cmd.k} while at {st.world.k}", sample.key)
                continue
            st.commands.setdefault(cmd.k, {})[cmd.robot] = cmd
            prev = st.latest.get(cmd.robot)
            if prev is None or cmd.k >= prev.k:
                st.latest[cmd.robot] = cmd
            st.arrived.set()

    async def _lockstep_commands(self, run: str, st: RunState) -> dict[int, Command]:
        w, s = st.world, self.settings
        k = w.k
        loop = asyncio.get_running_loop()
        started = loop.time()
        last_send = started
        while True:
            have = st.commands.get(k, {})
            missing = [r for r in w.awaiting if r not in have]
            if not missing:
                break
            st.arrived.clear()
            now = loop.time()
            if now - started >= s.cycle_timeout_s:
                for r in missing:
                    await self._drop(
                        run, st, r, f"no command for cycle {k} in {s.cycle_timeout_s} s"
                    )
                if w.ended is not None:
                    break
                continue
            if now - last_send >= s.resend_s:
                last_send = now
                for r in missing:
                    o = st.last_obs.get(r)
                    if o is not None:
                        await self.bus.publish(self.keys.obs(run, r), o, express=True)
            wait = min(s.resend_s - (now - last_send), s.cycle_timeout_s - (now - started))
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(max(wait, 0.001)):
                    await st.arrived.wait()
        got = st.commands.pop(k, {})
        for old in [kk for kk in st.commands if kk < k]:
            del st.commands[old]
        return {r: c for r, c in got.items() if r in w.ids}

    async def _realtime_commands(self, st: RunState) -> dict[int, Command]:
        """Wait for the next tick of the wall clock (no drift: ticks are k * cycle_s from the
        first); the newest command of each robot is applied, a missing one keeps the last."""
        w = st.world
        loop = asyncio.get_running_loop()
        if st.t0 is None:
            st.t0 = loop.time()
        await asyncio.sleep(max(0.0, st.t0 + (w.k + 1) * w.params.cycle_s - loop.time()))
        st.commands.clear()
        return {r: c for r, c in st.latest.items() if r in w.ids}


class _RunOver(Exception):
    """Raised inside a run's task group to stop its helper tasks once the run has ended."""


async def main(ctx: ServiceContext, settings: SimSettings) -> None:
    sim = Simulator(ctx.bus, ctx.keys, ctx.instance, ctx.log, ctx.tg, settings, ready=ctx.ready)
    await sim.serve()
