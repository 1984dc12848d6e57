"""The tracker service's shell: bus in, ``Collector`` (SQLite) in the middle, queries out.

Subscribes, for every run, to its announcement, ground truth, robot events and end; stores all of
it as it arrives (committed every ``commit_s``) so a restart loses nothing received; finalises a
run ``grace_s`` after its end (the robots' cut Track-Outs come after the simulator's end message),
or as soon as every robot not dropped has sent ``RobotFinished`` (its agent's last message of the
run, after its cut record), and then publishes ``<root>/v1/tracker/ended/<run>`` (a map ``{"run", "status"}``) for whoever
waits on it. Answers ``<root>/v1/tracker/**`` queries as documented in ``collector.py``; replies
are msgpack maps readable by any Zenoh client.

A simulator that dies mid-run sends no end: the tracker watches the simulators' liveliness
tokens, and a run whose simulator's token vanished (not back within ``world_grace_s``, or back
from a restarted process that no longer lists it in ``sim/<id>/runs``) is closed ``aborted``
with that reason and its notice published, so run control returns within seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from pathlib import Path
from typing import Any

import msgpack

from protocol.batch import TRUTH_KINDS, TruthBatch
from protocol.codec import check_fast, decode
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import (
    BehaviourEvent,
    RobotFinished,
    RunEnded,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from services.runtime import IncomingQuery, Membership, Sample, ServiceContext
from services.tracker.collector import Collector
from services.tracker.storage import RunStore

# Wall time after a run's end before its records are closed without every robot's RobotFinished.
# Runs normally close sooner, on the last RobotFinished; the grace only bounds the wait for an agent
# whose last message is lost. So it is long: at 1 s (0.3 s in the lab) a loaded machine or a lossy
# link delayed the agents' cut records past it, and the run closed without them (2 of 5 cut
# Track-Outs missing in the lab's delay-and-loss scenario, 4 of 33 records in a viewer test).
DEFAULT_GRACE_S = 10.0
DEFAULT_COMMIT_S = 0.5
# A simulator whose token vanished and is not back within this long is dead, and its runs under
# way are closed "aborted". Long enough for a client failing over between two routers (its
# tokens vanish for a moment; the lab's world waits 5 s for its robots' tokens likewise).
DEFAULT_WORLD_GRACE_S = 5.0
ASK_ATTEMPTS = 3  # asks of a simulator back after a leave, while its answer is unclear
END_IN_FLIGHT_S = 0.5  # after a simulator's answer, for a run's end published just before it
# How truth frames are stored: "wire", the bytes that arrived (the default), or "json", each
# frame re-encoded as its JSON (the form before; bench/bus_cuts.py --cuts tracker measures both).
TRUTH_STORAGE_ENV = "CPT_TRACKER_TRUTH"


def truth_as_wire() -> bool:
    choice = os.environ.get(TRUTH_STORAGE_ENV, "wire")
    if choice not in ("wire", "json"):
        raise ValueError(f"{TRUTH_STORAGE_ENV}={choice!r}: expected wire or json")
    return choice == "wire"


def pack(data: dict[str, Any]) -> bytes:
    out: bytes = msgpack.packb(data, use_bin_type=True)
    return out


class TrackerService:
    def __init__(
        self,
        ctx: ServiceContext,
        db_path: Path,
        grace_s: float,
        commit_s: float,
        world_grace_s: float = DEFAULT_WORLD_GRACE_S,
    ) -> None:
        self.ctx = ctx
        self.world_grace_s = world_grace_s
        self.foreign = 0  # records refused for arriving on another robot's key
        self._checking: dict[str, asyncio.Task[None]] = {}  # sim -> its check after a leave
        self.collector = Collector(RunStore(db_path))
        self.grace_s = grace_s
        self.commit_s = commit_s
        self._dirty = asyncio.Event()
        self._grace: dict[str, asyncio.Task[None]] = {}  # run -> its grace-period finaliser
        self._keep_wire = truth_as_wire()
        # Truth frames and ends come on separate subscriptions, each consumed by its own task,
        # so under load the truth queue can lag behind: a run must not close (on its robots'
        # last records, before the grace) while frames received before its end wait in that
        # queue, or its trajectory loses its last cycles. ``_truth_taken`` counts the frames
        # consumed; a run's end notes how many had been received then (``_truth_mark``).
        self._truth_sub: Any = None
        self._truth_taken = 0
        self._truth_mark: dict[str, int] = {}
        self._truth_progress = asyncio.Condition()

    async def run(self) -> None:
        ctx, keys = self.ctx, self.ctx.keys
        try:
            async with (
                ctx.bus.subscribe(keys.run_announce("*"), policy="block", maxsize=256) as ann,
                ctx.bus.subscribe(keys.truth("*"), policy="block", maxsize=8192) as truth,
                ctx.bus.subscribe(keys.event("*", "*"), policy="block", maxsize=8192) as events,
                ctx.bus.subscribe(keys.run_end("*"), policy="block", maxsize=256) as ends,
                ctx.bus.queryable(keys.tracker_queries(), self._answer),
            ):
                ctx.ready()  # the liveliness token says: subscribed and answering
                await self._recover()
                await self._serve(ann, truth, events, ends)
        finally:
            self.collector.store.close()

    async def _recover(self) -> None:
        """Runs under way when the tracker stopped: keep those a simulator still runs (their end
        will come), close the others with what was received."""
        waiting = self.collector.recover()
        if not waiting:
            return
        if not await self.ctx.bus.alive(self.ctx.keys.alive_all("world_sim")):
            for run in waiting:  # nobody to ask: their ends may still come
                self.ctx.log.info("run under way at restart", extra={"run": run})
            return
        active: set[str] = set()
        replies = await self.ctx.bus.query(self.ctx.keys.runs_active("*"), timeout_s=2.0)
        for r in replies:
            if r.ok:
                with contextlib.suppress(ProtocolError):
                    active.add(decode(r.payload, expect=(RunStarted,)).run)
        for run in waiting:
            if run in active:
                self.ctx.log.info("run under way at restart", extra={"run": run})
            else:
                self.collector.close_lost(run, "the run ended while the tracker was down")
                self.ctx.log.warning(
                    "run closed at restart: its end was missed", extra={"run": run}
                )

    async def _serve(self, ann: Any, truth: Any, events: Any, ends: Any) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._consume(ann, (RunStarted,), self._announce))
            self._truth_sub = truth
            tg.create_task(self._consume_truth(truth))
            tg.create_task(
                self._consume(
                    events,
                    (BehaviourEvent, TrackOutRecord, RobotFinished),
                    self._event,
                    self._on_its_own_key,
                )
            )
            tg.create_task(self._consume(ends, (RunEnded,), self._end))
            tg.create_task(self._committer())
            tg.create_task(self._watch_worlds())

    async def _consume(
        self, sub: Any, kinds: tuple[type, ...], handle: Any, check: Any = None
    ) -> None:
        async for batch in sub.batches(limit=512):
            for sample in batch:
                msg = self.ctx.decoded(sample, kinds)
                if msg is None or (check is not None and not check(sample.key, msg)):
                    continue
                handle(msg)
            self._dirty.set()

    async def _consume_truth(self, sub: Any) -> None:
        """Truth frames, kept as the bytes that came (storage.py): validated by the compiled
        path without the message built, of which the store needs the run and the cycle. What
        that path does not take (a robot dropped, a batch of frames, bytes from another
        encoder, a bad payload) goes through ``decoded`` as any message does; a batch's frames
        are then taken one by one, each as if it had come alone."""
        async for batch in sub.batches(limit=512):
            for sample in batch:
                if self._keep_wire and self._wire_truth(sample.payload):
                    continue
                msg = self.ctx.decoded(sample, TRUTH_KINDS)
                if isinstance(msg, TruthBatch):
                    for frame in msg.frames:
                        self._batched_truth(msg.run, frame, sample.key)
                elif msg is not None:
                    self.collector.on_truth(msg, sample.payload if self._keep_wire else None)
            self._truth_taken += len(batch)
            async with self._truth_progress:
                self._truth_progress.notify_all()
            self._dirty.set()

    def _wire_truth(self, payload: bytes, run: str | None = None) -> bool:
        """A TruthFrame the compiled path takes (of ``run``, if given) is stored: True."""
        fields = check_fast(payload, TruthFrame)
        if fields is None or (run is not None and fields.run != run):
            return False
        self.collector.on_wire_truth(fields.run, fields.k, payload)
        return True

    def _batched_truth(self, run: str, frame: bytes, key: str) -> None:
        """One frame of a ``TruthBatch`` of ``run``: a TruthFrame of that run, or refused."""
        if self._keep_wire and self._wire_truth(frame, run):
            return
        msg = self.ctx.decoded(Sample(key, frame), (TruthFrame,))
        if msg is None:
            return
        if msg.run != run:
            self._refuse(ErrorCode.WRONG_CHANNEL, f"a frame of {msg.run} in a batch of {run}")
            return
        self.collector.on_truth(msg, frame if self._keep_wire else None)

    def _on_its_own_key(
        self, key: str, msg: BehaviourEvent | TrackOutRecord | RobotFinished
    ) -> bool:
        """A robot's record counts only on that robot's own key: the key names the sender (in a
        secured deployment the router lets only the agent hosting robot i publish on
        ``run/<run>/robot/<i>/event``), the payload is whatever the sender wrote."""
        if key == self.ctx.keys.event(msg.run, msg.robot):
            return True
        self._refuse(ErrorCode.WRONG_CHANNEL, f"a record of {msg.run}/robot {msg.robot} on {key}")
        return False

    def _refuse(self, reason: ErrorCode, detail: str) -> None:
        """A message that names another run or robot than where it came: counted, logged
        once per interval (services/runtime/throttle.py), otherwise ignored."""
        self.foreign += 1
        events = self.ctx.throttle.admit(("rejected", reason), time.monotonic())
        if events is not None:
            self.ctx.log.warning(
                "rejected",
                extra={"reason": reason, "detail": detail, "count": self.foreign, "events": events},
            )

    def _announce(self, msg: RunStarted) -> None:
        self.collector.on_announce(msg)

    def _event(self, msg: BehaviourEvent | TrackOutRecord | RobotFinished) -> None:
        if isinstance(msg, RobotFinished):
            self.collector.on_finished(msg)
            self._close_if_complete(msg.run)
        else:
            self.collector.on_event(msg)

    def _end(self, msg: RunEnded) -> None:
        if not self.collector.on_end(msg):
            return  # a repeated or unknown end: nothing to finalise, so no mark to take back
        if self._truth_sub is not None:
            self._truth_mark[msg.run] = self._truth_sub.received
        self._grace[msg.run] = self.ctx.tg.create_task(self._finalise_later(msg.run))
        self._close_if_complete(msg.run)

    def _close_if_complete(self, run: str) -> None:
        """Every robot's last record is in: close the run now rather than after the grace."""
        if self.collector.complete(run):
            task = self._grace.pop(run, None)
            if task is not None:
                task.cancel()
            self.ctx.tg.create_task(self._finalise_later(run, wait_s=0.0))

    async def _finalise_later(self, run: str, wait_s: float | None = None) -> None:
        await asyncio.sleep(self.grace_s if wait_s is None else wait_s)
        # The frames received before the end first (bounded: a grace at most).
        mark = self._truth_mark.pop(run, 0)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(self.grace_s), self._truth_progress:
                await self._truth_progress.wait_for(lambda: self._truth_taken >= mark)
        self._grace.pop(run, None)
        if run not in self.collector.pending_end:
            return  # closed already (every robot finished first)
        result = self.collector.finalise(run)
        status = "ended" if result is not None else "unknown"
        self.ctx.log.info(
            "run finalised",
            extra={
                "run": run,
                "status": status,
                "trackouts": len(result.trackouts) if result else 0,
            },
        )
        with contextlib.suppress(Exception):
            await self.ctx.bus.publish(
                self.ctx.keys.tracker_ended(run), pack({"run": run, "status": status})
            )

    async def _watch_worlds(self) -> None:
        """A simulator that dies mid-run sends no end: notice its token vanish and close its runs
        "aborted" (the run control waiting on ``tracker/ended/<run>`` then returns at once)."""
        keys = self.ctx.keys
        async with self.ctx.bus.membership(keys.alive_all("world_sim")) as view:
            events = view.events()
            try:
                async for ev in events:
                    if ev.kind != "leave":
                        continue
                    sim = keys.alive_id(ev.key, "world_sim")
                    self.ctx.log.info("simulator left", extra={"sim": sim})
                    task = self._checking.get(sim)
                    if task is None or task.done():
                        self._checking[sim] = self.ctx.tg.create_task(
                            self._check_world(view, sim, ev.key)
                        )
            finally:
                await events.aclose()

    async def _check_world(self, view: Membership, sim: str, token: str) -> None:
        """After ``sim``'s token left: gone for good (not back within the grace), or back (a
        client that failed over keeps its runs; a restarted process has none of them)."""
        try:
            await view.wait_alive(token, timeout_s=self.world_grace_s)
        except TimeoutError:
            detail = (
                f"world simulator {sim} died mid-run: its liveliness token vanished and was "
                f"not back within {self.world_grace_s:g} s"
            )
            active: set[str] = set()
        else:
            detail = f"world simulator {sim} no longer runs it (it restarted mid-run)"
            for _ in range(ASK_ATTEMPTS):
                answer = await self._active(sim)
                if answer is not None:
                    active = answer
                    break
            else:
                return  # back but not answering: cannot tell; its end (or a later leave) decides
            await asyncio.sleep(END_IN_FLIGHT_S)  # an end published before the answer
        for run in self.collector.orphaned(sim, active):
            self.ctx.log.warning("run lost with its simulator", extra={"run": run, "sim": sim})
            self.collector.close_lost(run, detail, reason="aborted")
            with contextlib.suppress(Exception):
                await self.ctx.bus.publish(
                    self.ctx.keys.tracker_ended(run), pack({"run": run, "status": "ended"})
                )

    async def _active(self, sim: str) -> set[str] | None:
        """The runs ``sim`` says it runs (no reply: none), or None if it could not be asked."""
        key = self.ctx.keys.runs_active(sim)
        try:
            # Its token can arrive before the route to its queryable: an ask then finds nobody.
            await self.ctx.bus.wait_queryables(key, timeout_s=2.0)
        except TimeoutError:
            return None
        replies = await self.ctx.bus.query(key, timeout_s=2.0)
        active: set[str] = set()
        for r in replies:
            if r.ok:
                with contextlib.suppress(ProtocolError):
                    active.add(decode(r.payload, expect=(RunStarted,)).run)
        if not active and any(r.is_timeout for r in replies):
            return None  # someone did not finish answering (a stale route?): cannot tell
        return active

    async def _committer(self) -> None:
        while True:
            await self._dirty.wait()
            await asyncio.sleep(self.commit_s)  # batch commits: at most one per commit_s
            self._dirty.clear()
            self.collector.store.commit()

    async def _answer(self, q: IncomingQuery) -> None:
        q.reply(q.key, pack(self.collector.answer(self.ctx.keys.parse_tracker_query(q.key))))


async def main(
    ctx: ServiceContext,
    db_path: Path,
    grace_s: float,
    commit_s: float,
    world_grace_s: float = DEFAULT_WORLD_GRACE_S,
) -> None:
    await TrackerService(ctx, db_path, grace_s, commit_s, world_grace_s).run()
