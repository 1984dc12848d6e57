"""The tracker service's shell: bus in, ``Collector`` (SQLite) in the middle, queries out.

Subscribes, for every run, to its announcement, ground truth, robot events and end; stores all of
it as it arrives (committed every ``commit_s``) so a restart loses nothing received; finalises a
run ``grace_s`` after its end (the robots' cut Track-Outs come after the simulator's end message),
or as soon as every robot not dropped has sent ``RobotFinished`` (its agent's last message of the
run, after its cut record), and then publishes ``<root>/v1/tracker/ended/<run>`` (a map ``{"run", "status"}``) for whoever
waits on it. Answers ``<root>/v1/tracker/**`` queries as documented in ``collector.py``; replies
are msgpack maps readable by any Zenoh client.
"""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path
from typing import Any

import msgpack

from protocol.codec import decode
from protocol.errors import ProtocolError
from protocol.messages import (
    BehaviourEvent,
    RobotDropped,
    RobotFinished,
    RunEnded,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from services.runtime import IncomingQuery, ServiceContext
from services.tracker.collector import Collector
from services.tracker.storage import RunStore

DEFAULT_GRACE_S = 1.0  # wall time after a run's end before its records are closed
DEFAULT_COMMIT_S = 0.5


def pack(data: dict[str, Any]) -> bytes:
    out: bytes = msgpack.packb(data, use_bin_type=True)
    return out


class TrackerService:
    def __init__(self, ctx: ServiceContext, db_path: Path, grace_s: float, commit_s: float) -> None:
        self.ctx = ctx
        self.collector = Collector(RunStore(db_path))
        self.grace_s = grace_s
        self.commit_s = commit_s
        self._dirty = asyncio.Event()
        self._grace: dict[str, asyncio.Task[None]] = {}  # run -> its grace-period finaliser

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
            tg.create_task(self._consume(truth, (TruthFrame, RobotDropped), self._truth))
            tg.create_task(
                self._consume(events, (BehaviourEvent, TrackOutRecord, RobotFinished), self._event)
            )
            tg.create_task(self._consume(ends, (RunEnded,), self._end))
            tg.create_task(self._committer())

    async def _consume(self, sub: Any, kinds: tuple[type, ...], handle: Any) -> None:
        async for batch in sub.batches(limit=512):
            for sample in batch:
                msg = self.ctx.decoded(sample, kinds)
                if msg is None:
                    continue
                handle(msg)
            self._dirty.set()

    def _announce(self, msg: RunStarted) -> None:
        self.collector.on_announce(msg)

    def _truth(self, msg: TruthFrame | RobotDropped) -> None:
        self.collector.on_truth(msg)

    def _event(self, msg: BehaviourEvent | TrackOutRecord | RobotFinished) -> None:
        if isinstance(msg, RobotFinished):
            self.collector.on_finished(msg)
            self._close_if_complete(msg.run)
        else:
            self.collector.on_event(msg)

    def _end(self, msg: RunEnded) -> None:
        if self.collector.on_end(msg):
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

    async def _committer(self) -> None:
        while True:
            await self._dirty.wait()
            await asyncio.sleep(self.commit_s)  # batch commits: at most one per commit_s
            self._dirty.clear()
            self.collector.store.commit()

    async def _answer(self, q: IncomingQuery) -> None:
        q.reply(q.key, pack(self.collector.answer(self.ctx.keys.parse_tracker_query(q.key))))


async def main(ctx: ServiceContext, db_path: Path, grace_s: float, commit_s: float) -> None:
    await TrackerService(ctx, db_path, grace_s, commit_s).run()
