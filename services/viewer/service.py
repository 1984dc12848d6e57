"""The viewer service's bus side: subscribe, query, fold into scenes, fan out to watchers.

Off the critical path by construction: every subscription is ``drop_oldest`` (the viewer's own
queue overflows, never the publisher's), it publishes nothing, it answers no query, and a
watcher's socket is written by that watcher's own task from its own bounded queue
(``clients.py``). A run is watched from its announcement on ``run/<run>/announce``; a run
already under way when the viewer starts is picked up from the simulators' ``sim/*/runs``
queryable on its first truth frame.

What it asks others, and how often:
- the tracker (``tracker/runs``, ``tracker/metrics/<run>``, ``tracker/run/<run>``) when a page
  asks (metrics of an ended run are cached: they never change);
- the VT store (``vt/<db>/dump/*``), every ``vt_poll_s`` while someone watches a run with a
  shared database, and once at its end.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
from collections.abc import Awaitable, Callable
from typing import Any

from protocol import ProtocolError, decode, unpack
from protocol.batch import TRUTH_KINDS, truth_frames
from protocol.messages import (
    BehaviourEvent,
    RobotDropped,
    RobotFinished,
    RunEnded,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from protocol.scene import PlumeFrame
from protocol.vt import VtDump
from services.runtime import Reply, ServiceContext, Subscription
from services.viewer.clients import ClientQueue
from services.viewer.replay import replay_of, replay_plume
from services.viewer.scene import RunScene

MAX_SCENES = 16  # live pictures kept (the newest runs); older runs replay from the tracker
MAX_REPLAYS = 4  # replay bundles cached (each up to ~1 MB)
QUERY_TIMEOUT_S = 3.0


class TrackerUnavailable(Exception):
    """No tracker answered: the page says so instead of an empty list."""


class Viewer:
    def __init__(self, ctx: ServiceContext, vt_poll_s: float = 2.0) -> None:
        self.ctx = ctx
        self.keys = ctx.keys
        self.vt_poll_s = vt_poll_s
        self.scenes: collections.OrderedDict[str, RunScene] = collections.OrderedDict()
        self.watchers: dict[str, set[ClientQueue]] = {}
        self._metrics: dict[str, dict[str, Any]] = {}
        self._replays: collections.OrderedDict[str, dict[str, Any]] = collections.OrderedDict()
        self._asking: set[str] = set()  # runs whose announcement is being fetched

    # -- bus ----------------------------------------------------------------------------------
    async def run(self, ready: Callable[[], None] = lambda: None) -> None:
        """Subscribe, call ``ready`` (the subscriptions are declared), fold until cancelled."""
        k, bus = self.keys, self.ctx.bus
        async with (
            bus.subscribe(k.run_announce("*"), policy="drop_oldest", maxsize=64) as ann,
            bus.subscribe(k.truth("*"), policy="drop_oldest", maxsize=256) as truth,
            bus.subscribe(k.event("*", "*"), policy="drop_oldest", maxsize=2048) as events,
            bus.subscribe(k.plume("*"), policy="drop_oldest", maxsize=16) as plume,
            bus.subscribe(k.run_end("*"), policy="drop_oldest", maxsize=64) as ends,
            asyncio.TaskGroup() as tg,
        ):
            ready()
            tg.create_task(self._consume(ann, (RunStarted,), self._announce))
            tg.create_task(self._consume_truth(truth))
            tg.create_task(
                self._consume(events, (BehaviourEvent, TrackOutRecord, RobotFinished), self._event)
            )
            tg.create_task(self._consume(plume, (PlumeFrame,), self._plume))
            tg.create_task(self._consume(ends, (RunEnded,), self._end))
            tg.create_task(self._poll_vts())

    async def _consume(
        self, sub: Subscription, kinds: tuple[type, ...], handle: Callable[[Any], Awaitable[None]]
    ) -> None:
        async for batch in sub.batches(limit=256):
            for sample in batch:
                msg = self.ctx.decoded(sample, kinds)
                if msg is None:
                    continue
                await handle(msg)

    async def _announce(self, msg: RunStarted) -> None:
        self.scenes[msg.run] = RunScene(msg)  # a rerun of a name starts a fresh picture
        self.scenes.move_to_end(msg.run)
        while len(self.scenes) > MAX_SCENES:
            self.scenes.popitem(last=False)
        self._replays.pop(msg.run, None)
        self._metrics.pop(msg.run, None)
        self._resync(msg.run)  # a new run under a watched name: resend the whole picture

    async def _consume_truth(self, sub: Subscription) -> None:
        """Frames alone or in a lock-step run's batches (protocol/batch.py), each in turn."""
        async for batch in sub.batches(limit=256):
            for sample in batch:
                msg = self.ctx.decoded(sample, TRUTH_KINDS)
                if msg is None:
                    continue
                try:
                    frames = truth_frames(msg)
                except ProtocolError as exc:
                    self.ctx.bad(sample.key, exc)
                    continue
                for frame in frames:
                    await self._truth(frame)

    async def _truth(self, msg: TruthFrame | RobotDropped) -> None:
        scene = self.scenes.get(msg.run)
        if scene is None:
            self._adopt_later(msg.run)
            return
        self._send(msg.run, scene.on_truth(msg))

    async def _event(self, msg: BehaviourEvent | TrackOutRecord | RobotFinished) -> None:
        if isinstance(msg, RobotFinished):
            return  # the agent's last message of a run: for the tracker, nothing to draw
        scene = self.scenes.get(msg.run)
        if scene is not None:
            self._send(msg.run, scene.on_event(msg))

    async def _plume(self, msg: PlumeFrame) -> None:
        scene = self.scenes.get(msg.run)
        if scene is not None:
            self._send(msg.run, scene.on_plume(msg))

    async def _end(self, msg: RunEnded) -> None:
        scene = self.scenes.get(msg.run)
        if scene is not None:
            self._send(msg.run, scene.on_end(msg))
            if scene.arena["vt_db"]:
                self.ctx.tg.create_task(self._read_vts(msg.run, scene))

    def _adopt_later(self, run: str) -> None:
        """A run announced before the viewer joined: ask the simulators for its announcement."""
        if run in self._asking:
            return
        self._asking.add(run)
        self.ctx.tg.create_task(self._adopt(run))

    async def _adopt(self, run: str) -> None:
        try:
            for r in await self._ask_simulators():
                if not r.ok:
                    continue
                with contextlib.suppress(ProtocolError):
                    started = decode(r.payload, expect=(RunStarted,))
                    if started.run not in self.scenes:
                        await self._announce(started)
        finally:
            await asyncio.sleep(QUERY_TIMEOUT_S)  # ask again for this run at most this often
            self._asking.discard(run)

    async def _ask_simulators(self) -> list[Reply]:
        try:
            return await self.ctx.bus.query(self.keys.runs_active("*"), timeout_s=QUERY_TIMEOUT_S)
        except Exception as exc:  # a side task: never let it end the service
            self.ctx.log.warning("asking the simulators failed", extra={"error": repr(exc)})
            return []

    # -- VTs ----------------------------------------------------------------------------------
    async def _poll_vts(self) -> None:
        while True:
            await asyncio.sleep(self.vt_poll_s)
            for run, scene in list(self.scenes.items()):
                if self.watchers.get(run) and scene.arena["vt_db"] and scene.ended is None:
                    await self._read_vts(run, scene)

    async def _read_vts(self, run: str, scene: RunScene) -> None:
        db = str(scene.arena["vt_db"])
        try:
            vts = await self.dump_vts(db)
        except Exception as exc:  # a side task: never let it end the service
            self.ctx.log.warning("VT dump failed", extra={"run": run, "db": db, "error": repr(exc)})
            return
        if vts is not None:
            self._send(run, scene.on_vts(vts))

    async def dump_vts(self, db: str) -> list[dict[str, Any]] | None:
        """The VTs of a database from one replica (None: no replica answered)."""
        replies = await self.ctx.bus.query(self.keys.vt_dump(db), timeout_s=QUERY_TIMEOUT_S)
        parts = []
        for r in replies:
            if r.ok:
                with contextlib.suppress(ProtocolError):
                    parts.append(decode(r.payload, expect=(VtDump,)))
        if not parts:
            return None
        first = parts[0].replica
        return [
            {"sx": v.sx, "sy": v.sy, "ex": v.ex, "ey": v.ey, "q": v.q, "origin": v.origin}
            for p in sorted(parts, key=lambda p: p.part)
            if p.replica == first
            for v in p.vts
        ]

    # -- watchers -----------------------------------------------------------------------------
    def _send(self, run: str, update: dict[str, Any] | None) -> None:
        if update is None:
            return
        queues = self.watchers.get(run)
        if not queues:
            return
        text = json.dumps(update, separators=(",", ":"))
        for q in queues:
            q.offer(text)

    def _resync(self, run: str) -> None:
        for q in self.watchers.get(run, ()):
            q.resync()

    def watch(self, run: str) -> ClientQueue:
        def snapshot() -> str:
            scene = self.scenes.get(run)
            data = scene.snapshot() if scene is not None else {"type": "waiting", "run": run}
            return json.dumps(data, separators=(",", ":"))

        q = ClientQueue(snapshot)
        self.watchers.setdefault(run, set()).add(q)
        scene = self.scenes.get(run)
        if scene is not None and scene.arena["vt_db"] and not scene.vts:
            self.ctx.tg.create_task(self._read_vts(run, scene))
        return q

    def unwatch(self, run: str, q: ClientQueue) -> None:
        q.close()
        queues = self.watchers.get(run)
        if queues is not None:
            queues.discard(q)
            if not queues:
                del self.watchers[run]

    # -- the tracker --------------------------------------------------------------------------
    async def ask_tracker(self, key: str) -> dict[str, Any]:
        """The tracker's answer to the query ``key`` (a ``Keys.tracker_*`` key)."""
        replies = await self.ctx.bus.query(key, timeout_s=QUERY_TIMEOUT_S)
        for r in replies:
            if r.ok:
                data = unpack(r.payload)
                if isinstance(data, dict):
                    return data
        raise TrackerUnavailable(
            f"no tracker answered {key} within {QUERY_TIMEOUT_S} s; is one running? "
            "(cpt up starts one; cpt status lists what runs)"
        )

    async def runs(self) -> list[dict[str, Any]]:
        """Every run the tracker knows, with sr and counts for the ended ones."""
        listed = (await self.ask_tracker(self.keys.tracker_runs()))["runs"]
        ended = [
            r["run"] for r in listed if r["status"] == "ended" and r["run"] not in self._metrics
        ]
        sem = asyncio.Semaphore(8)

        async def one(run: str) -> None:
            async with sem:
                with contextlib.suppress(TrackerUnavailable, ProtocolError, KeyError):
                    cell = (await self.ask_tracker(self.keys.tracker_metrics(run)))["cell"]
                    self._metrics[run] = {
                        k: cell.get(k)
                        for k in (
                            "trackouts",
                            "successes",
                            "sr",
                            "cys_mean",
                            "rdo_mean",
                            "collisions",
                        )
                    }

        async with asyncio.TaskGroup() as tg:
            for run in ended[-256:]:  # at most 256 asked per refresh; the rest on later ones
                tg.create_task(one(run))
        out = []
        for r in listed:
            row = dict(r)
            row.update(self._metrics.get(r["run"], {}))
            scene = self.scenes.get(r["run"])
            row["live"] = scene is not None and scene.ended is None
            if row["live"] and scene is not None:
                row.update(scene.counts())
                row["k"] = scene.k
            out.append(row)
        return out

    async def record(self, run: str) -> dict[str, Any]:
        return await self.ask_tracker(self.keys.tracker_run(run))

    async def replay(self, run: str) -> dict[str, Any] | None:
        """The replay bundle of an ended run (None: the tracker has no ended record of it)."""
        if run in self._replays:
            self._replays.move_to_end(run)
            return self._replays[run]
        rec = await self.record(run)
        result = rec.get("result")
        if result is None:
            return None
        # Recomputing the plume takes seconds: off the loop, so live updates keep flowing.
        bundle = await asyncio.to_thread(self._bundle, run, result)
        db = result["started"].get("vt_db")
        if db:
            vts = await self.dump_vts(str(db))
            if vts is not None:
                bundle["vts"] = vts
        self._replays[run] = bundle
        while len(self._replays) > MAX_REPLAYS:
            self._replays.popitem(last=False)
        return bundle

    def _bundle(self, run: str, result: dict[str, Any]) -> dict[str, Any]:
        try:
            plume = replay_plume(result)
        except ValueError as exc:  # a record from another version of the world's parameters
            self.ctx.log.warning("no plume for the replay", extra={"run": run, "error": str(exc)})
            plume = []
        return replay_of(result, plume)

    def live(self) -> list[dict[str, Any]]:
        return [
            {
                "run": run,
                "k": s.k,
                "t_s": s.t_s,
                "ended": s.ended is not None,
                "field": s.arena["field"],
                "method": s.arena["method"],
                **s.counts(),
            }
            for run, s in reversed(self.scenes.items())
        ]
