"""``BusStore``: the ``AsyncStoreClient`` over Zenoh, for cVTF's shared database.

    async with Bus(settings) as bus, BusStore(bus) as store:      # waits for a live replica
        vts = await store.near(db, x, y, d_th, k=k)                # from one caught-up replica
        await store.write(db, WriteBatch(k=k, actor="r2", ...))   # acknowledged by every live one

Writes go to every replica as one query on ``vt/<db>/write/*`` (``writes="query"``, the default),
or are published on ``vt/<db>/ops/<actor>`` with blocking congestion control and acknowledged on
``vt/<db>/ack/<actor>`` (``writes="pubsub"``: far cheaper per write; a write not acknowledged
within ``resend_s`` continues on the query path, which also reports refusals), or coalesced with
the other writes this client has waiting into one publication on ``vt/<db>/batch/<writer>``
(``writes="batch"``: an agent process's robots share one client; each replica commits a batch in
one transaction and acknowledges all of it in one ``VtAcks`` on ``vt/<db>/acks/<writer>``; each
write keeps its own quorum, resend and fall-back, services/vt_store/batching.py). The write returns
once the replicas the deployment asks for have acknowledged it (``acks=None``: every live
replica, as seen through their liveliness tokens; ``acks=n``: any n). A write is idempotent (the actor's cumulative partial
with its sequence number), so it is resent until acknowledged or ``wait_s`` runs out; then it
raises ``StoreUnavailable`` (the write may have reached some replicas; anti-entropy spreads it).

Reads go to one live replica (live = caught up: a replica holds its token only once it is), the
same one while it stays alive, another one when it disappears. Reads carry the cycle ``k``, so the
lock-step snapshot rule holds whichever replica answers.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import zlib
from collections.abc import Callable
from types import TracebackType
from typing import Literal, assert_never

from protocol import ErrorCode, ErrorReply, ProtocolError, check_id, decode, encode
from protocol.vt import VtAck, VtDump, VtNear, VtNearReply, VtStats
from services.runtime import Bus, Membership, Subscription
from services.vt_store.batch_path import BatchPath
from services.vt_store.core import DEFAULT_CAPACITY
from services.vt_store.ledger import Ledger
from services.vt_store.quorum import (
    RETRYABLE,
    Action,
    Done,
    Publish,
    Query,
    Refused,
    Unavailable,
    Verdict,
    WaitReplicas,
    WriteQuorum,
)
from services.vt_store.types import VT, WriteBatch
from services.vt_store.wire import from_item, write_message

WriteMode = Literal["query", "pubsub", "batch"]

START_HINT = (
    "start one with: python -m services.vt_store --replica-id r0 --connect <router endpoint>"
)


class StoreUnavailable(ConnectionError):
    """No (or not enough) VT store replicas answered."""


class StoreRefused(ValueError):
    """A replica refused the request (bad input); nothing changed."""


class BusStore:
    """Implements ``AsyncStoreClient``; use as an async context manager."""

    def __init__(
        self,
        bus: Bus,
        *,
        acks: int | None = None,
        prefer: str | None = None,
        capacity: int = DEFAULT_CAPACITY,
        timeout_s: float = 2.0,
        wait_s: float = 10.0,
        epoch: str | None = None,
        writes: WriteMode = "query",
        resend_s: float = 0.5,
        open_wait_s: float | None = None,
    ) -> None:
        if acks is not None and acks < 1:
            raise ValueError(f"acks must be >= 1 or None (every live replica), got {acks}")
        self.bus = bus
        self.keys = bus.keys
        self.acks = acks
        self.prefer = prefer
        self.capacity = capacity
        self.timeout_s = timeout_s
        self.wait_s = wait_s
        self.open_wait_s = wait_s if open_wait_s is None else open_wait_s  # entry: a replica
        self._capacities: dict[str, int] = {}
        # The actor's slots are named <actor>-<epoch>: a restarted client (a fresh ledger, seq
        # from 1 again) must not write under its old name, or replicas would keep the old, larger
        # seq and ignore it. The session's zid is unique per process start.
        epoch = bus.zid[:12] if epoch is None else epoch
        self._ledger = Ledger(epoch)
        self._stack = contextlib.AsyncExitStack()
        self._view: Membership | None = None
        self._reader: str | None = None
        self._spread = zlib.crc32(bus.zid.encode())
        self.writes = writes
        self.resend_s = resend_s
        self._pending: dict[tuple[str, str, int], _Pending] = {}
        self._live_of: frozenset[str] = frozenset()
        self._live_ids: set[str] = set()
        # The batch path (services/vt_store/batch_path.py): its writer id names this client's
        # batches and the key of their acknowledgements.
        self._batch = BatchPath(self, check_id(f"w{epoch or bus.zid[:12]}", "writer"))

    async def __aenter__(self) -> BusStore:
        self._view = await self._stack.enter_async_context(
            self.bus.membership(self.keys.alive_all("vt_store"))
        )
        if self.writes == "pubsub":
            acks = await self._stack.enter_async_context(
                self.bus.subscribe(self.keys.vt_ack(), policy="block", maxsize=65_536)
            )
            pump = asyncio.create_task(self._take_acks(acks), name="vt-acks")
            self._stack.push_async_callback(_cancel, pump)
        elif self.writes == "batch":
            await self._batch.open(self._stack)
        await self.wait_replicas(1, timeout_s=self.open_wait_s)
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self._stack.aclose()

    # -- membership ---------------------------------------------------------------------------
    def live(self) -> set[str]:
        """The live replica ids as a set, parsed from the tokens once per change of membership
        (the batch path asks once per batch of acknowledgements)."""
        if self._view is None:
            raise RuntimeError("use BusStore as 'async with BusStore(bus) as store'")
        alive = frozenset(self._view.alive)
        if alive != self._live_of:
            self._live_of, self._live_ids = alive, set(self.keys.alive_ids(alive))
        return self._live_ids

    def replicas(self) -> list[str]:
        """Ids of the live (caught-up) replicas."""
        if self._view is None:
            raise RuntimeError("use BusStore as 'async with BusStore(bus) as store'")
        return sorted(self.keys.alive_ids(self._view.alive))

    async def wait_replicas(self, n: int = 1, timeout_s: float | None = None) -> list[str]:
        assert self._view is not None
        try:
            await self._view.wait_for(
                lambda alive: len(alive) >= n,
                timeout_s=self.wait_s if timeout_s is None else timeout_s,
                what=f"{n} VT store replica(s)",
            )
        except TimeoutError as exc:
            raise StoreUnavailable(f"{exc}; {START_HINT}") from None
        return self.replicas()

    async def wait_until(
        self, predicate: Callable[[list[str]], bool], *, timeout_s: float, what: str
    ) -> list[str]:
        """Wait until ``predicate(live replica ids)`` holds (TimeoutError naming ``what``)."""
        assert self._view is not None
        await self._view.wait_for(
            lambda alive: predicate(sorted(self.keys.alive_ids(alive))),
            timeout_s=timeout_s,
            what=what,
        )
        return self.replicas()

    def create(self, db: str, capacity: int) -> None:
        """Give ``db`` its own N (carried by every write; a replica refuses a mismatch)."""
        self._capacities[db] = capacity

    # -- AsyncStoreClient ---------------------------------------------------------------------
    async def write(self, db: str, batch: WriteBatch) -> None:
        """Send until the quorum (services/vt_store/quorum.py) says done, refused or unavailable."""
        rec = self._ledger.records(db, batch)  # ValueError before anything is sent
        if self.writes == "batch":
            return await self._batch.write(db, batch, rec)
        payload = encode(write_message(rec, self._capacities.get(db, self.capacity)))
        quorum = WriteQuorum(self.acks, self.writes, self.resend_s, self.wait_s)
        loop = asyncio.get_running_loop()
        key = (db, rec.actor, rec.seq)
        pending = self._pending[key] = _Pending(quorum, rec.actor)
        try:
            await self.settle(db, batch, payload, quorum, quorum.start(loop.time()), pending)
        finally:
            del self._pending[key]

    async def settle(
        self,
        db: str,
        batch: WriteBatch,
        payload: bytes,
        quorum: WriteQuorum,
        actions: list[Action],
        pending: _Pending | None = None,
    ) -> None:
        """Execute the quorum's actions in order, adding what it says after each, until its
        verdict: return on ``Done``, raise on ``Refused`` or ``Unavailable``.

        An event may return any number of actions (none: nothing to do yet), so every one is
        executed; the first verdict ends the write. ``pending`` is the write's slot for the
        pub/sub acknowledgements; a write without one (the batch path's fall-back: its batch
        was its publication) is never asked to publish.
        """
        todo = collections.deque(actions)
        while todo:
            action = todo.popleft()
            match action:
                case Publish():
                    if pending is None:
                        raise RuntimeError(
                            f"a write of {batch.actor} on the query path was asked to publish"
                        )
                    await self.bus.publish(self.keys.vt_ops(db, pending.actor), payload)
                    todo += await self._await_acks(pending)
                case Query():
                    todo += await self.query_write(db, payload, quorum)
                case WaitReplicas(timeout_s=timeout_s):
                    await self.wait_replicas(1, timeout_s=timeout_s)
                    todo.append(Query())
                case Done() | Refused() | Unavailable():
                    return self.final(db, batch, action)
                case _:
                    assert_never(action)
        # Each step's outcome is an action (query_done and the ack wait always say one): a
        # quorum that says nothing more before its verdict is a bug, not a slow replica.
        raise RuntimeError(f"the quorum of a write of {batch.actor} stopped without a verdict")

    @property
    def writer(self) -> str:
        """This client's writer id on the batch path (``vt/<db>/batch/<writer>``)."""
        return self._batch.writer

    @property
    def batch_counters(self) -> dict[str, int]:
        """Publications, writes they carried, writes gone on by query, failed publications."""
        return self._batch.counters

    def capacity_of(self, db: str) -> int:
        return self._capacities.get(db, self.capacity)

    def final(self, db: str, batch: WriteBatch, verdict: Verdict) -> None:
        """Return (done) or raise (refused, unavailable) on a quorum's last word."""
        match verdict:
            case Done():
                return
            case Refused(code=code, message=message):
                raise StoreRefused(f"{self.keys.vt_write(db)}: {code}: {message}")
            case Unavailable(acked=acked, live=live):
                want = "every live replica" if self.acks is None else f"{self.acks} replica(s)"
                raise StoreUnavailable(
                    f"write of {batch.actor} (cycle {batch.k}) on "
                    f"{self.keys.vt_write(db)} was acknowledged by "
                    f"{sorted(acked) or 'no replica'}, not {want} "
                    f"(live: {sorted(live)}) within {self.wait_s} s; {START_HINT}"
                )
            case _:
                assert_never(verdict)

    async def _await_acks(self, pending: _Pending) -> list[Action]:
        """Wait for published acknowledgements (fed by ``_take_acks``) or the resend timer."""
        loop = asyncio.get_running_loop()
        while True:
            if pending.actions:
                actions, pending.actions = pending.actions, []
                return actions
            deadline = pending.quorum.deadline_s()
            assert deadline is not None
            pending.event.clear()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(max(deadline - loop.time(), 0.0)):
                    await pending.event.wait()
            if not pending.actions:
                pending.actions = pending.quorum.timer(set(self.replicas()), loop.time())

    async def _take_acks(self, sub: Subscription) -> None:
        loop = asyncio.get_running_loop()
        async for batch in sub.batches():
            for sample in batch:
                try:
                    ack = decode(sample.payload, [VtAck])
                except ProtocolError:
                    continue
                pending = self._pending.get((ack.db, ack.actor, ack.seq))
                if pending is not None:
                    got = pending.quorum.ack(ack.replica, set(self.replicas()), loop.time())
                    pending.actions += got
                    pending.event.set()

    async def query_write(self, db: str, payload: bytes, quorum: WriteQuorum) -> list[Action]:
        """One query of the write to every replica; what the quorum says then."""
        key = self.keys.vt_write(db)
        loop = asyncio.get_running_loop()
        for r in await self.bus.query(key, payload=payload, timeout_s=self.timeout_s):
            if r.ok:
                quorum.ack(decode(r.payload, [VtAck]).replica, set(self.replicas()), loop.time())
            elif not r.is_timeout:
                err = _error(r.payload)
                if refusal := quorum.refused(err.code, err.message):
                    return refusal
        return quorum.query_done(set(self.replicas()), loop.time())

    async def near(self, db: str, x: float, y: float, r: float, *, k: int) -> list[VT]:
        payload = encode(VtNear(x=x, y=y, r=r, k=k))
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.wait_s
        tried: list[str] = []
        while True:
            for rid in self._read_order():
                key = self.keys.vt_near(db, rid)
                replies = await self.bus.query(key, payload=payload, timeout_s=self.timeout_s)
                for reply in replies:
                    if reply.ok:
                        self._reader = rid
                        msg = decode(reply.payload, [VtNearReply])
                        return [from_item(i) for i in msg.vts]
                    if not reply.is_timeout:
                        err = _error(reply.payload)
                        if err.code == ErrorCode.UNKNOWN_DB:
                            self._reader = rid
                            return []  # a caught-up replica has no write for it yet: empty
                        if err.code not in RETRYABLE:
                            raise StoreRefused(f"{key}: {err.code}: {err.message}")
                tried.append(rid)
                if self._reader == rid:
                    self._reader = None
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise StoreUnavailable(
                    f"no VT store replica answered a read on {self.keys.vt_near(db)} "
                    f"within {self.wait_s} s (tried {tried or 'none: no replica is alive'}); "
                    f"{START_HINT}"
                )
            await self.wait_replicas(1, timeout_s=remaining)

    def _read_order(self) -> list[str]:
        live = self.replicas()
        if not live:
            return []
        first = self._reader if self._reader in live else None
        if first is None and self.prefer in live:
            first = self.prefer
        if first is None:
            first = live[self._spread % len(live)]  # spread clients over replicas
        return [first, *(r for r in live if r != first)]

    # -- inspection (people and tools) --------------------------------------------------------
    async def stats(self, db: str = "*", replica: str = "*") -> list[VtStats]:
        replies = await self.bus.query(self.keys.vt_stats(db, replica), timeout_s=self.timeout_s)
        return sorted(
            (decode(r.payload, [VtStats]) for r in replies if r.ok),
            key=lambda s: (s.db, s.replica),
        )

    async def dump(self, db: str, replica: str | None = None) -> list[VT]:
        rid = replica or self._read_order()[0] if self.replicas() else replica or "*"
        replies = await self.bus.query(self.keys.vt_dump(db, rid), timeout_s=self.timeout_s)
        parts = [decode(r.payload, [VtDump]) for r in replies if r.ok]
        first = parts[0].replica if parts else None
        return [
            from_item(i)
            for p in sorted(parts, key=lambda p: p.part)
            if p.replica == first
            for i in p.vts
        ]


class _Pending:
    """A write in flight: its quorum, and what the quorum said about acks from the pump."""

    __slots__ = ("actions", "actor", "event", "quorum")

    def __init__(self, quorum: WriteQuorum, actor: str) -> None:
        self.quorum = quorum
        self.actor = actor  # the slot it is published under (vt/<db>/ops/<actor>)
        self.actions: list[Action] = []
        self.event = asyncio.Event()


async def _cancel(task: asyncio.Task[None]) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


def _error(payload: bytes) -> ErrorReply:
    try:
        return decode(payload, [ErrorReply])
    except ProtocolError:
        return ErrorReply(
            code=ErrorCode.UNREADABLE, message=payload[:200].decode("utf-8", "replace")
        )
