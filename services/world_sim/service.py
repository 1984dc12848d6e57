"""The world-simulator service: the Zenoh shell around ``World``, one task per run.

Queries it answers (keys from ``protocol.keys``):
- ``run/<run>/start`` (payload ``RunRequest``) -> ``RunAccepted``, or ``ErrorReply`` with a code:
  ``bad_request`` (undecodable, or the payload's run is not the key's), ``run_exists``,
  ``bad_params`` (the world refuses a parameter), ``busy`` (``--max-runs`` reached).
  Declared ``complete`` so that a ``target="best"`` start query reaches one simulator only.
- ``run/<run>/abort`` (``AbortRun``) -> the ``RunEnded`` it caused, or ``ErrorReply unknown_run``.
- ``sim/<id>/runs`` -> one ``RunStarted`` reply per run announced and not ended (the tracker at
  restart, late viewers); ``sim/<id>/briefs`` -> the same runs as the robots are told of them,
  without the source (late-joining agents).

A run, once accepted: the plume spins up (``World.reset``, off the event loop); the simulator
waits, at most ``--join-timeout-s``, for the liveliness tokens ``alive/robot/<i>`` of its robots
and drops the missing ones; publishes ``RunStarted`` on ``run/<run>/announce`` and its briefing
(the source left out, for the robots) on ``run/<run>/brief``; waits (bounded)
for each robot's observation subscriber; then every cycle publishes each robot's ``Observation``
on ``robot/<i>/obs`` and the ``TruthFrame`` (and any ``RobotDropped``) on ``truth``, applies the
``Command``s from ``robot/<i>/cmd``, and ends with ``RunEnded`` on ``end``. Every
``--plume-every`` cycles (default 4) it also publishes a ``PlumeFrame`` on ``run/<run>/plume``
for watchers (docs/viewer.md). A run's ``RunRequest.pace`` holds each lock-step cycle to at least
``cycle_s / pace`` of wall time, so a person can watch it.

Clocks (decided by the pure barrier in services/world_sim/lockstep.py; services/world_sim/run.py
is the shell of one run): **lockstep** advances as soon as every live robot's command for cycle k is in (results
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
import time
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from protocol import ErrorCode, ProtocolError, decode
from protocol.keys import Keys
from protocol.messages import (
    AbortRun,
    Command,
    ErrorReply,
    RunAccepted,
    RunEnded,
    RunRequest,
)
from services.runtime import Bus, IncomingQuery, Membership, ServiceContext
from services.runtime.threads import run_in_thread
from services.runtime.throttle import Throttle
from services.world_sim import physics_kernels
from services.world_sim.lockstep import Barrier, BarrierSettings, make_barrier
from services.world_sim.plume_frame import DEFAULT_EVERY
from services.world_sim.run import RunState, RunTask
from services.world_sim.world import World


def warm_kernels() -> None:
    """Load the world's compiled kernels from numba's cache: about 0.4 s of a service's first
    run otherwise, in its spin-up (docs/performance.md, section 8.6). A throwaway world of one
    robot in field S is reset and stepped once, which uses every kernel with the types a run
    uses. It draws only from its own generators, seeded from its own request, so no run's
    results depend on it."""
    world = World(RunRequest(run="warm-up", field="S", method="bus", n_robots=1))
    world.reset_sensed()
    world.prepare()
    world.step_observed({})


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
    # lock-step: at most this many simulated seconds per wall second (None: as fast as the
    # robots answer); the same commands are applied, so results do not depend on it
    pace: float | None = None  # a run's own RunRequest.pace wins
    # A robot whose token vanishes is dropped after this grace unless its token comes back (0:
    # at once). A client failing over to a second router loses its tokens for a moment.
    drop_grace_s: float = 0.0
    plume_every: int = DEFAULT_EVERY  # cycles between PlumeFrames for watchers (0: none)
    # The fleet layout of a secured deployment (robot-agent process id -> the robots it hosts):
    # a host's command batch may carry only its own robots' commands. None: not checked.
    fleet: dict[str, frozenset[int]] | None = None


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
        self.throttle = Throttle()
        self.robots: Membership | None = None

    # -- serving ---------------------------------------------------------------------------
    async def serve(self) -> None:
        k = self.keys
        async with (
            self.bus.membership(k.alive_all("robot")) as robots,
            self.bus.queryable(k.run_start("*"), self._on_start, complete=True),
            self.bus.queryable(k.sim_run_start(self.sim_id, "*"), self._on_start, complete=True),
            self.bus.queryable(k.run_abort("*"), self._on_abort),
            self.bus.queryable(k.runs_active(self.sim_id), self._on_active),
            self.bus.queryable(k.runs_brief(self.sim_id), self._on_brief),
        ):
            self.robots = robots
            self.ready()  # the liveliness token says "serving": queryables are declared
            self.log.info("serving", extra={"sim": self.sim_id})
            if physics_kernels.COMPILED:
                self.tg.create_task(self._warm())
            try:
                await asyncio.Event().wait()
            finally:
                for name, st in list(self.runs.items()):
                    await self._finish(name, st.abort("the simulator is stopping"))

    async def _warm(self) -> None:
        """The compiled kernels loaded while nothing runs yet (``warm_kernels``), in a thread:
        a run that starts meanwhile waits for numba's compiler lock where it would have loaded
        them itself. A daemon thread, not the loop's executor, so that a simulator stopped
        during its warm-up does not wait for it (the executor is joined at the loop's end)."""
        t0 = time.perf_counter()
        try:
            await run_in_thread(warm_kernels, name="warm-up")
        except Exception as exc:  # a run still loads them when it needs them
            self.log.warning("warm-up failed", extra={"error": repr(exc)})
            return
        self.log.info("kernels loaded", extra={"s": round(time.perf_counter() - t0, 3)})

    def reject(self, reason: ErrorCode, detail: str, key: str) -> None:
        self.rejected[reason] += 1
        events = self.throttle.admit(reason, time.monotonic())
        if events is None:
            return  # one line per reason per interval (services/runtime/throttle.py)
        self.log.warning(
            "rejected",
            extra={
                "reason": reason,
                "detail": detail[:300],
                "key": key,
                "count": self.rejected[reason],
                "events": events,
            },
        )

    async def _on_start(self, q: IncomingQuery) -> None:
        try:
            run = self.keys.parse_run_start(q.key).run
            req = decode(q.payload or b"", [RunRequest])
        except ProtocolError as exc:
            self.reject(ErrorCode.BAD_REQUEST, exc.reason, q.key)
            q.reply_err(ErrorReply(code=ErrorCode.BAD_REQUEST, message=exc.reason[:4096]))
            return
        if req.run != run:
            msg = f"the request names run {req.run!r} but was sent to {q.key}"
            self.reject(ErrorCode.BAD_REQUEST, msg, q.key)
            q.reply_err(ErrorReply(code=ErrorCode.BAD_REQUEST, message=msg))
            return
        if run in self.runs:
            self.reject(ErrorCode.RUN_EXISTS, run, q.key)
            q.reply_err(
                ErrorReply(code=ErrorCode.RUN_EXISTS, message=f"run {run} is already running")
            )
            return
        if len(self.runs) >= self.settings.max_runs:
            self.reject(ErrorCode.BUSY, run, q.key)
            msg = f"simulator {self.sim_id} runs {len(self.runs)} runs, its limit"
            q.reply_err(ErrorReply(code=ErrorCode.BUSY, message=msg))
            return
        try:
            # A fresh shared database per run instance: replicas persist their databases, so a
            # run repeated under the same name must not start from the last one's trails
            # (design §5: every run starts with empty VT databases).
            # A run of a fleet-memory sequence opens the sequence's database (design §6.2).
            db = req.memory if req.memory is not None else fresh_db_name(run)
            world = World(req, sim_id=self.sim_id, vt_db=db)
        except ValueError as exc:
            self.reject(ErrorCode.BAD_PARAMS, str(exc), q.key)
            q.reply_err(ErrorReply(code=ErrorCode.BAD_PARAMS, message=str(exc)[:4096]))
            return
        s = self.settings
        barrier: Barrier[Command] = make_barrier(
            run,
            set(world.ids),
            clock=req.clock,
            settings=BarrierSettings(
                resend_s=s.resend_s,
                cycle_timeout_s=s.cycle_timeout_s,
                cycle_s=world.params.cycle_s,
                pace=req.pace if req.pace is not None else s.pace,
            ),
        )
        st = RunState(world, barrier)
        self.runs[run] = st
        assert self.robots is not None
        task = RunTask(
            self.bus,
            self.keys,
            self.log,
            self.robots,
            join_timeout_s=s.join_timeout_s,
            subscriber_timeout_s=s.subscriber_timeout_s,
            reject=self.reject,
            finish=self._finish,
            drop_grace_s=s.drop_grace_s,
            plume_every=s.plume_every,
            fleet=s.fleet,
        )
        st.task = self.tg.create_task(task.run(run, st))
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
            self.reject(ErrorCode.BAD_REQUEST, exc.reason, q.key)
            q.reply_err(ErrorReply(code=ErrorCode.BAD_REQUEST, message=exc.reason[:4096]))
            return
        st = self.runs.get(run)
        if st is None:
            q.reply_err(
                ErrorReply(code=ErrorCode.UNKNOWN_RUN, message=f"no run {run} on {self.sim_id}")
            )
            return
        ended = st.abort(reason)
        if st.task is not None and st.task is not asyncio.current_task():
            st.task.cancel()
        await self._finish(run, ended)
        q.reply(q.key, ended)

    async def _on_active(self, q: IncomingQuery) -> None:
        for st in list(self.runs.values()):
            if st.announced and st.world.ended is None:
                q.reply(self.keys.runs_active(self.sim_id), st.world.started)

    async def _on_brief(self, q: IncomingQuery) -> None:
        for st in list(self.runs.values()):
            if st.announced and st.world.ended is None:
                q.reply(self.keys.runs_brief(self.sim_id), st.world.started.briefing())

    async def _finish(self, run: str, ended: RunEnded) -> None:
        """Publish the run's end once and forget it."""
        st = self.runs.pop(run, None)
        if st is None:
            return
        with contextlib.suppress(Exception):
            async with asyncio.timeout(2.0):
                await self.bus.publish(self.keys.run_end(run), ended)
        self.log.info(
            "run ended",
            extra={
                "run": run,
                "reason": ended.reason,
                "k": ended.k,
                "dropped": ended.dropped,
                "clock": st.barrier.clock,
                "late_commands": st.barrier.late,
            },
        )


async def main(ctx: ServiceContext, settings: SimSettings) -> None:
    sim = Simulator(ctx.bus, ctx.keys, ctx.instance, ctx.log, ctx.tg, settings, ready=ctx.ready)
    await sim.serve()
