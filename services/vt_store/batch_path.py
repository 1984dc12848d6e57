"""The store client's batch path (``BusStore(writes="batch")``): the shell around the pure
``Batcher`` (services/vt_store/batching.py).

Each ``write`` queues its write and awaits a future; a flusher task publishes everything queued
(the writes the process's robots submitted while the loop ran their steps) as one
``VtWriteBatch`` per database on ``vt/<db>/batch/<writer>``; an ack pump feeds each replica's
``VtAcks`` on ``vt/<db>/acks/<writer>`` to the batcher; a timer task hands each write whose wait
ran out back to its writer, which goes on alone on the store's query path with the same quorum.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING

from protocol import ProtocolError, encode
from protocol.codec import decode_strict
from protocol.vt import VtAcks
from services.runtime import Publisher, Subscription
from services.vt_store.batching import Batcher, Key
from services.vt_store.ledger import Records
from services.vt_store.quorum import Action, Done
from services.vt_store.types import WriteBatch
from services.vt_store.wire import batch_payload, op_wire, write_message

if TYPE_CHECKING:
    from services.vt_store.bus_client import BusStore

MAX_PUBLISHERS = 64  # declared batch publishers kept per client (one per database written)


class BatchPath:
    def __init__(self, store: BusStore, writer: str) -> None:
        self.store = store
        self.writer = writer
        self._batcher = Batcher(store.acks, store.resend_s, store.wait_s)
        self._waiting: dict[Key, asyncio.Future[Action]] = {}
        self._ops: dict[Key, dict[str, object]] = {}
        # Publications, writes they carried, writes that went on by query (not acknowledged in
        # time, or refused), failed publications: how well the batch path works.
        self.counters = {"batches": 0, "batched": 0, "fallbacks": 0, "publish_errors": 0}
        self._publishers: dict[str, Publisher] = {}
        self._flush_due = asyncio.Event()
        self._timer_due = asyncio.Event()

    async def open(self, stack: contextlib.AsyncExitStack) -> None:
        """Subscribe to this writer's acknowledgements and start the pump, flusher and timer
        (all stopped by ``stack``)."""
        store = self.store
        acks = await stack.enter_async_context(
            store.bus.subscribe(store.keys.vt_acks("*", self.writer), policy="block", maxsize=8192)
        )
        stack.callback(self._close_publishers)
        for coro, name in (
            (self._take_batch_acks(acks), "vt-batch-acks"),
            (self._flusher(), "vt-batch-flush"),
            (self._resend_timer(), "vt-batch-timer"),
        ):
            task = asyncio.create_task(coro, name=name)
            stack.push_async_callback(_cancel, task)

    async def write(self, db: str, batch: WriteBatch, rec: Records) -> None:
        """Queue the write for the next batch publication and wait for its quorum; a write not
        acknowledged within ``resend_s`` goes on alone by query (services/vt_store/batching.py)."""
        loop = asyncio.get_running_loop()
        key: Key = (db, rec.actor, rec.seq)
        fut: asyncio.Future[Action] = loop.create_future()
        self._waiting[key] = fut
        self._ops[key] = op_wire(rec)
        self._batcher.submit(
            db, (rec.actor, rec.seq), len(rec.inserts) + len(rec.slots), loop.time()
        )
        self._flush_due.set()
        self._timer_due.set()
        try:
            action = await fut
            if isinstance(action, Done):
                return  # acknowledged by batch: the common case
            self.counters["fallbacks"] += 1
            # Alone on the query path from here, with the same quorum (acks of batches still
            # arriving keep counting); the store's driver dispatches every action.
            quorum = self._batcher.quorum(key)
            payload = encode(write_message(rec, self.store.capacity_of(db)))
            await self.store.settle(db, batch, payload, quorum, [action])
        finally:
            self._waiting.pop(key, None)
            self._ops.pop(key, None)
            self._batcher.forget(key)

    async def _flusher(self) -> None:
        """Publish what the robots have queued: every write submitted while the loop ran the
        other robots' steps goes out in one ``VtWriteBatch`` per database."""
        while True:
            await self._flush_due.wait()
            self._flush_due.clear()
            for pb in self._batcher.flush():
                ops = [self._ops[(pb.db, *wid)] for wid in pb.ids]
                payload = batch_payload(pb.db, self.writer, self.store.capacity_of(pb.db), ops)
                try:
                    await (await self._publisher(pb.db)).publish(payload)
                except Exception:  # e.g. the session closing: each write goes on by query
                    self.counters["publish_errors"] += 1
                    continue
                self.counters["batches"] += 1
                self.counters["batched"] += len(ops)

    def _close_publishers(self) -> None:
        for pub in self._publishers.values():
            pub.close()
        self._publishers.clear()

    async def _publisher(self, db: str) -> Publisher:
        """A declared publisher per database (a put on a declared one skips the key's parsing
        and routing per message); few databases per client (one per run), closed on exit.

        Before the first publication on a database, wait (at most ``resend_s``) until a
        replica's subscription is known to this session: a session that has just opened may
        learn the replicas' tokens before their subscriptions, and Zenoh sends a put to no one
        it does not know of; each write of such a batch would wait ``resend_s`` and go on by
        query (measured: the first batch of each writer process under load)."""
        pub = self._publishers.get(db)
        if pub is None:
            if len(self._publishers) >= MAX_PUBLISHERS:
                self._publishers.pop(next(iter(self._publishers))).close()
            key = self.store.keys.vt_batch(db, self.writer)
            with contextlib.suppress(TimeoutError):
                await self.store.bus.wait_subscribers(key, timeout_s=self.store.resend_s)
            pub = self._publishers[db] = self.store.bus.publisher(key)
        return pub

    async def _take_batch_acks(self, sub: Subscription) -> None:
        loop = asyncio.get_running_loop()
        async for samples in sub.batches():
            live = self.store.live()
            now = loop.time()
            for sample in samples:
                try:
                    acks = decode_strict(sample.payload, [VtAcks])
                except ProtocolError:
                    continue
                ids = [(w.actor, w.seq) for w in acks.writes]
                self._resolve(self._batcher.acks(acks.db, acks.replica, ids, live, now))

    async def _resend_timer(self) -> None:
        """Hand each write whose wait for acknowledgements ran out back to its writer."""
        loop = asyncio.get_running_loop()
        while True:
            deadline = self._batcher.next_deadline_s()
            self._timer_due.clear()
            if deadline is None:
                await self._timer_due.wait()
                continue
            delay = deadline - loop.time()
            if delay > 0:
                # Deadlines only grow (each is submit time + resend_s), so a write submitted
                # meanwhile never needs an earlier wake-up.
                await asyncio.sleep(delay)
            self._resolve(self._batcher.timer(self.store.live(), loop.time()))

    def _resolve(self, results: list[tuple[Key, Action]]) -> None:
        for key, action in results:
            fut = self._waiting.get(key)
            if fut is not None and not fut.done():
                fut.set_result(action)


async def _cancel(task: asyncio.Task[None]) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
