"""Write batches, as pure state: many writes in flight from one client, one publication for the
writes waiting together, one acknowledgement per replica and committed group (no asyncio, no
Zenoh, no clock; shells: services/vt_store/bus_client.py and replica.py).

Client side, ``Batcher``: every write keeps its own id ``(db, actor, seq)`` and its own
``WriteQuorum`` (services/vt_store/quorum.py) on the pub/sub path; the batcher only decides which
writes share a publication and routes what comes back::

    b = Batcher(acks=2, resend_s=0.5, wait_s=10.0)
    b.submit(db, (actor, seq), records, now_s)    # queued for the next publication
    b.flush()                                     # -> [PublishBatch(db, ids)]: one per publication
    b.acks(db, replica, ids, live, now_s)         # one VtAcks -> [(key, Done)] for writes now done
    b.timer(live, now_s)                          # -> [(key, Done | Query)] for writes whose wait ran out
    b.next_deadline_s()                           # when ``timer`` is due next (None: nothing waits)
    b.forget(key)                                 # the write is over (done, refused, given up)

A write handed ``Query`` continues on the query path on its own (its quorum is ``b.quorum(key)``;
acknowledgements still arriving by batch keep counting). So a lost batch or a lost ack of a batch
costs each of its writes one ``resend_s`` wait, never the write.

Replica side, ``acks_for``: the acknowledgements of a committed group, one per (database, writer),
listing only the writes the commit accepted; the shell builds them after the commit returned.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Sequence, Set
from dataclasses import dataclass

from services.misuse import Misuse
from services.vt_store.quorum import Action, Done, Query, WriteQuorum

WriteId = tuple[str, int]  # (actor slot, seq): a write's id within its database
Key = tuple[str, str, int]  # (db, actor slot, seq)

MAX_BATCH_WRITES = 1024  # protocol.vt.MAX_BATCH_WRITES
MAX_BATCH_RECORDS = 16_384  # inserts + partials per publication: far under the 4 MiB payload cap


@dataclass(frozen=True, slots=True)
class PublishBatch:
    """Publish these writes of ``db`` as one ``VtWriteBatch``."""

    db: str
    ids: tuple[WriteId, ...]


class Batcher:
    """The batch path's writes in flight; see the module docstring."""

    def __init__(
        self,
        acks: int | None,
        resend_s: float,
        wait_s: float,
        *,
        max_writes: int = MAX_BATCH_WRITES,
        max_records: int = MAX_BATCH_RECORDS,
    ) -> None:
        if max_writes < 1 or max_records < 1:
            raise ValueError("a batch holds at least one write and one record")
        self.acks_wanted = acks
        self.resend_s = resend_s
        self.wait_s = wait_s
        self.max_writes = max_writes
        self.max_records = max_records
        self._quorums: dict[Key, WriteQuorum] = {}
        self._outbox: dict[str, list[tuple[WriteId, int]]] = {}
        self._timers: list[tuple[float, Key]] = []  # one entry per published write, lazily moved

    def __len__(self) -> int:
        return len(self._quorums)

    def quorum(self, key: Key) -> WriteQuorum:
        return self._quorums[key]

    def submit(self, db: str, wid: WriteId, records: int, now_s: float) -> None:
        """A new write of ``records`` inserts + partials; it goes out with the next flush."""
        key = (db, *wid)
        if key in self._quorums:
            raise Misuse(f"write {key} is already in flight")
        q = WriteQuorum(self.acks_wanted, "pubsub", self.resend_s, self.wait_s)
        q.start(now_s)  # -> [Publish]: the flush is its publication
        self._quorums[key] = q
        self._outbox.setdefault(db, []).append((wid, records))
        deadline = q.deadline_s()
        assert deadline is not None
        heapq.heappush(self._timers, (deadline, key))

    def flush(self) -> list[PublishBatch]:
        """Everything submitted since the last flush, cut into publications."""
        out: list[PublishBatch] = []
        for db, queued in self._outbox.items():
            ids: list[WriteId] = []
            n_records = 0
            for wid, records in queued:
                if (db, *wid) not in self._quorums:
                    continue  # forgotten before it went out (its writer was cancelled)
                if ids and (len(ids) >= self.max_writes or n_records + records > self.max_records):
                    out.append(PublishBatch(db, tuple(ids)))
                    ids, n_records = [], 0
                ids.append(wid)
                n_records += records
            if ids:
                out.append(PublishBatch(db, tuple(ids)))
        self._outbox.clear()
        return out

    def acks(
        self, db: str, replica: str, ids: Iterable[WriteId], live: Set[str], now_s: float
    ) -> list[tuple[Key, Action]]:
        """One replica acknowledged (committed) these writes; the ones now done."""
        out: list[tuple[Key, Action]] = []
        for actor, seq in ids:
            key = (db, actor, seq)
            q = self._quorums.get(key)
            if q is None:
                continue  # not ours, or over already
            out.extend((key, a) for a in q.ack(replica, live, now_s))
        return out

    def timer(self, live: Set[str], now_s: float) -> list[tuple[Key, Action]]:
        """Writes whose wait for acknowledgements ran out: each is done or goes on by query."""
        out: list[tuple[Key, Action]] = []
        timers = self._timers
        while timers and timers[0][0] <= now_s:
            _, key = heapq.heappop(timers)
            q = self._quorums.get(key)
            if q is None:
                continue
            deadline = q.deadline_s()
            if deadline is None:
                continue  # on the query path already, or over
            if deadline > now_s:  # an acknowledgement restarted its wait: look again then
                heapq.heappush(timers, (deadline, key))
                continue
            actions = q.timer(live, now_s)
            out.extend((key, a) for a in actions)
        return out

    def next_deadline_s(self) -> float | None:
        """The earliest deadline of a write still waiting on the pub/sub path (entries of writes
        over or gone on by query are dropped here, so a flood of quickly acknowledged writes
        does not wake the timer once per write)."""
        timers = self._timers
        while timers:
            q = self._quorums.get(timers[0][1])
            if q is not None and q.deadline_s() is not None:
                return timers[0][0]
            heapq.heappop(timers)
        return None

    def forget(self, key: Key) -> None:
        self._quorums.pop(key, None)


def acks_for(
    writes: Sequence[tuple[str, str, WriteId]], accepted: Sequence[bool], max_ids: int
) -> list[tuple[str, str, tuple[WriteId, ...]]]:
    """The acknowledgements of a committed group: per (db, writer), in arrival order, the ids of
    the writes the commit accepted, at most ``max_ids`` per message. ``writes`` holds each write's
    (db, writer, id); ``accepted`` the commit's verdict on each. A refused write gets no ack (its
    writer falls back to the query path, whose reply says why)."""
    if len(writes) != len(accepted):
        raise ValueError(f"{len(writes)} writes but {len(accepted)} verdicts")
    groups: dict[tuple[str, str], list[WriteId]] = {}
    for (db, writer, wid), ok in zip(writes, accepted, strict=True):
        if ok:
            groups.setdefault((db, writer), []).append(wid)
    return [
        (db, writer, tuple(ids[i : i + max_ids]))
        for (db, writer), ids in groups.items()
        for i in range(0, len(ids), max_ids)
    ]


__all__ = [
    "MAX_BATCH_RECORDS",
    "MAX_BATCH_WRITES",
    "Batcher",
    "Done",
    "Key",
    "PublishBatch",
    "Query",
    "WriteId",
    "acks_for",
]
