"""The replica service's shell: the core databases, persisted, on the bus, kept in agreement.

One replica holds every database it is asked about (a write creates it). Per replica id ``<rid>``
it answers, on ``<root>/v1/vt/*/<verb>/<rid>`` (protocol.vt):

- ``write`` (query) and ``ops/<actor>`` (pub/sub, acknowledged on ``ack/<actor>``): decode, apply
  to the core, persist (SQLite WAL, one transaction per group of writes waiting), then acknowledge.
  Writes are idempotent (the CRDT), so a client may resend freely, on any path.
- ``batch/<writer>`` (pub/sub, many writes of one client process per publication): every batch
  received together is committed in one transaction, then each (database, writer) gets one
  ``VtAcks`` on ``acks/<writer>`` listing every write id the commit covers (``group.commit_batches``).
- ``near`` (only once caught up), ``stats``, ``dump``, ``sync``.

Agreement (the schedule is the pure services/vt_store/anti_entropy.py): every ``digest_interval_s`` a replica publishes the digest of each quiet database (a
busy one every BUSY_DIGEST_S); a replica that sees a peer's digest differ from its own while
neither changed since the previous tick (or for UNSETTLED_BEFORE_SYNC ticks) pulls that peer's
state by a ``sync`` query and merges it (a join, so pulling too much is harmless), at most once
per SYNC_GAP_S per peer. On start it loads its
SQLite file, declares ``write`` (so it misses nothing from now on), pulls the state of every live
peer, and only then answers reads and declares its liveliness token ``alive/vt_store/<rid>``.
"""

from __future__ import annotations

import asyncio
import contextlib
import fnmatch
import logging
import math
from typing import Any

from protocol import ErrorCode, ProtocolError, decode
from protocol.vt import (
    VtAck,
    VtNear,
    VtNearReply,
    VtState,
    VtStats,
    VtWrite,
)
from services.runtime import Bus, IncomingQuery, ServiceContext, Subscription
from services.runtime.throttle import Throttle
from services.vt_store.admission import Limits
from services.vt_store.agreement import Agreement
from services.vt_store.anti_entropy import ScheduleSettings
from services.vt_store.core import Database
from services.vt_store.group_commit import MAX_BATCHES, GroupCommit, Write
from services.vt_store.persist import Persistence
from services.vt_store.wire import (
    dump_parts,
    item,
    state_parts,
    state_records,
    stats_message,
)

MAX_GROUP = 1024  # writes committed in one transaction at most
# Differing digests from one peer before pulling its state even though the two keep changing.
UNSETTLED_BEFORE_SYNC = 12
BUSY_DIGEST_S = 2.0  # a database being written to publishes its digest this often, s
# At most one pull per (database, peer) in this many seconds: under a steady stream of writes the
# digests differ all the time only because they are taken at different instants.
SYNC_GAP_S = 1.0


class Replica:
    def __init__(
        self,
        replica_id: str,
        bus: Bus,
        persistence: Persistence,
        *,
        digest_interval_s: float = 0.25,
        sync_timeout_s: float = 10.0,
        limits: Limits | None = None,
        log: logging.Logger | None = None,
    ) -> None:
        self.id = replica_id
        self.bus = bus
        self.keys = bus.keys
        self.persistence = persistence
        self.dbs: dict[str, Database] = persistence.load()
        self.caught_up = False
        self.digest_interval_s = digest_interval_s
        self.sync_timeout_s = sync_timeout_s
        self.limits = limits or Limits()
        self.throttle = Throttle()
        self.log = log or logging.getLogger("cpt.vt_store.replica")
        self.versions: dict[str, int] = dict.fromkeys(self.dbs, 0)
        self._digests: dict[str, tuple[int, str]] = {}
        self._stats_cache: dict[str, tuple[int, VtStats]] = {}
        self._queue: asyncio.Queue[tuple[VtWrite, asyncio.Future[None]]] = asyncio.Queue(
            maxsize=65_536
        )
        self.group = GroupCommit(self)
        self.agreement = Agreement(
            self,
            ScheduleSettings(
                busy_digest_s=BUSY_DIGEST_S,
                unsettled_before_sync=UNSETTLED_BEFORE_SYNC,
                sync_gap_s=SYNC_GAP_S,
            ),
            digest_interval_s=digest_interval_s,
            sync_timeout_s=sync_timeout_s,
        )
        self.counters = {
            "writes": 0,
            "syncs": 0,
            "sync_failures": 0,
            "bad_digests": 0,
            "bad_ops": 0,
        }

    # -- service lifecycle --------------------------------------------------------------------
    async def serve(self, ctx: ServiceContext) -> None:
        k = self.keys
        self.log.info(
            "loaded",
            extra={
                "file": str(self.persistence.path),
                "records": {
                    n: len(d.records()[0]) + len(d.records()[1]) for n, d in self.dbs.items()
                },
            },
        )
        async with contextlib.AsyncExitStack() as stack:
            await stack.enter_async_context(
                self.bus.queryable(k.vt_write("*", self.id), self._on_write)
            )
            ctx.tg.create_task(self._writer(), name="vt-writer")
            ops = await stack.enter_async_context(
                self.bus.subscribe(k.vt_ops(), policy="block", maxsize=65_536)
            )
            ctx.tg.create_task(self._ops(ops), name="vt-ops")
            batches = await stack.enter_async_context(
                self.bus.subscribe(k.vt_batch(), policy="block", maxsize=8192)
            )
            ctx.tg.create_task(self._batches(batches), name="vt-batches")
            await stack.enter_async_context(
                self.bus.queryable(k.vt_stats("*", self.id), self._on_stats)
            )
            await stack.enter_async_context(
                self.bus.queryable(k.vt_sync("*", self.id), self._on_sync)
            )
            digests = await stack.enter_async_context(
                self.bus.subscribe(k.vt_digest(), policy="drop_oldest", maxsize=4096)
            )
            await self.agreement.catch_up()
            await stack.enter_async_context(
                self.bus.queryable(k.vt_near("*", self.id), self._on_near)
            )
            await stack.enter_async_context(
                self.bus.queryable(k.vt_dump("*", self.id), self._on_dump)
            )
            self.caught_up = True
            ctx.ready()
            ctx.tg.create_task(self.agreement.digest_loop(), name="vt-digests")
            ctx.tg.create_task(self.agreement.listen(digests), name="vt-antientropy")
            await ctx.stopping.wait()

    # -- state --------------------------------------------------------------------------------
    def digest(self, name: str) -> str:
        version = self.versions.get(name, 0)
        cached = self._digests.get(name)
        if cached is None or cached[0] != version:
            cached = (version, self.dbs[name].digest())
            self._digests[name] = cached
        return cached[1]

    def _stats(self, name: str) -> VtStats:
        """The database's stats, computed once per change (a canonical copy costs O(N))."""
        version = self.versions.get(name, 0)
        cached = self._stats_cache.get(name)
        if cached is None or cached[0] != version or cached[1].caught_up != self.caught_up:
            msg = stats_message(self.dbs[name], self.id, self.caught_up)
            self._digests[name] = (version, msg.digest)
            cached = self._stats_cache[name] = (version, msg)
        return cached[1]

    def merge_state(self, msg: VtState) -> None:
        inserts, slots, floor = state_records(msg)
        self.persistence.begin()
        try:
            db = self.group.database(msg.db, msg.capacity)
            changes = db.apply(inserts, slots)
            db.apply_floor(floor)
            self.persistence.add(msg.db, inserts, slots)
            self.persistence.record_changes(msg.db, changes)
            self.persistence.evict(msg.db, db.floor)
            self.persistence.commit()
        except BaseException:
            self.persistence.rollback()
            raise
        self.group.bump(msg.db)

    # -- writes -------------------------------------------------------------------------------
    async def _on_write(self, q: IncomingQuery) -> None:
        name = self._concrete(q)
        msg = decode(q.payload or b"", [VtWrite])
        if msg.db != name:
            raise ProtocolError(
                ErrorCode.BAD_DB, f"write for {msg.db!r} sent on the key of {name!r}"
            )
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        await self._queue.put((msg, fut))
        await fut
        q.reply(
            self.keys.vt_write(name, self.id),
            VtAck(db=name, replica=self.id, actor=msg.actor, seq=msg.seq),
        )

    async def _writer(self) -> None:
        """Apply and commit the queried writes in groups: one transaction for all waiting."""
        while True:
            group = [await self._queue.get()]
            while len(group) < MAX_GROUP and not self._queue.empty():
                group.append(self._queue.get_nowait())
            try:
                outcomes = self.group.commit([Write.of(msg) for msg, _ in group])
            except Exception as exc:
                self.log.exception("write group failed")
                for _, fut in group:
                    if not fut.done():
                        fut.set_exception(exc)
                continue
            for (_, fut), err in zip(group, outcomes, strict=True):
                if fut.done():
                    continue
                if err is None:
                    fut.set_result(None)
                else:
                    fut.set_exception(err)

    async def _ops(self, sub: Subscription) -> None:
        """Published writes (``vt/<db>/ops/<actor>``): commit each batch received together, then
        acknowledge each write on ``vt/<db>/ack/<actor>``. A refused one gets no ack: the writer
        falls back to the query, whose reply says why."""
        async for batch in sub.batches(limit=MAX_GROUP):
            msgs = []
            for sample in batch:
                try:
                    msg = decode(sample.payload, [VtWrite])
                    if self.keys.parse_vt_ops(sample.key).db != msg.db:
                        raise ProtocolError(
                            ErrorCode.BAD_DB, f"write for {msg.db!r} on {sample.key}"
                        )
                except ProtocolError as exc:
                    self.counters["bad_ops"] += 1
                    self.group.refused("bad write published", exc)
                    continue
                msgs.append(msg)
            try:
                outcomes = self.group.commit([Write.of(m) for m in msgs])
            except Exception:
                self.log.exception("write group failed")
                continue
            for msg, err in zip(msgs, outcomes, strict=True):
                if err is None:
                    await self.bus.publish(
                        self.keys.vt_ack(msg.db, msg.actor),
                        VtAck(db=msg.db, replica=self.id, actor=msg.actor, seq=msg.seq),
                    )

    async def _batches(self, sub: Subscription) -> None:
        """Published write batches (``vt/<db>/batch/<writer>``): every batch received together is
        one group commit, then one acknowledgement per (database, writer)."""
        async for samples in sub.batches(limit=MAX_BATCHES):
            try:
                acks = self.group.commit_batches([(s.key, s.payload) for s in samples])
            except Exception:
                self.log.exception("write batch group failed")
                continue
            for key, payload in acks:
                await self.bus.publish(key, payload)

    # -- reads --------------------------------------------------------------------------------
    async def _on_near(self, q: IncomingQuery) -> None:
        req = _near_request(q)
        for name in self._matching(q):
            db = self.dbs[name]
            if req.k is not None:
                changes = db.fold(req.k)
                if changes.evicted or changes.superseded:
                    self.persistence.begin()
                    self.persistence.record_changes(name, changes)
                    self.persistence.commit()
                vts = db.near(req.x, req.y, req.r, k=req.k)
            else:  # a person's look: everything held, without advancing the snapshot
                vts = [v for v in db.entries() if math.hypot(v.sx - req.x, v.sy - req.y) <= req.r]
            q.reply(
                self.keys.vt_near(name, self.id),
                VtNearReply(db=name, replica=self.id, k=req.k, vts=[item(v) for v in vts]),
            )

    async def _on_stats(self, q: IncomingQuery) -> None:
        for name in self._matching(q):
            q.reply(self.keys.vt_stats(name, self.id), self._stats(name))

    async def _on_dump(self, q: IncomingQuery) -> None:
        for name in self._matching(q):
            for part in dump_parts(self.dbs[name], self.id):
                q.reply(self.keys.vt_dump(name, self.id), part)

    async def _on_sync(self, q: IncomingQuery) -> None:
        for name in self._matching(q):
            for part in state_parts(self.dbs[name], self.id):
                q.reply(self.keys.vt_sync(name, self.id), part)

    # -- keys ---------------------------------------------------------------------------------
    def _db_pattern(self, q: IncomingQuery) -> str:
        return self.keys.vt_db_pattern(q.key)

    def _concrete(self, q: IncomingQuery) -> str:
        pattern = self._db_pattern(q)
        if "*" in pattern:
            raise ProtocolError(ErrorCode.BAD_DB, f"a write names one database, not {pattern!r}")
        return pattern

    def _matching(self, q: IncomingQuery) -> list[str]:
        pattern = self._db_pattern(q)
        if "*" not in pattern:
            if pattern not in self.dbs:
                raise ProtocolError(
                    ErrorCode.UNKNOWN_DB,
                    f"replica {self.id} holds no database {pattern!r} "
                    f"(it holds {len(self.dbs)}: {', '.join(sorted(self.dbs)[:20])})",
                )
            return [pattern]
        return sorted(n for n in self.dbs if fnmatch.fnmatchcase(n, pattern))


def _near_request(q: IncomingQuery) -> VtNear:
    if q.payload:
        return decode(q.payload, [VtNear])
    p = q.parameters
    try:
        fields: dict[str, Any] = {"x": float(p["x"]), "y": float(p["y"]), "r": float(p["r"])}
        if "k" in p:
            fields["k"] = int(p["k"])
    except (KeyError, ValueError) as exc:
        raise ProtocolError(
            ErrorCode.BAD_PARAMETERS, f"near needs x, y, r (metres) and optionally k: {exc}"
        ) from None
    try:
        return VtNear(**fields)
    except ValueError as exc:
        raise ProtocolError(ErrorCode.INVALID, f"near: {exc}") from None
