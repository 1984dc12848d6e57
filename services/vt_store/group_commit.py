"""A replica's group commit: writes from any path applied to the cores and committed to SQLite in
one transaction, and the acknowledgements of published write batches built only after it.

``Replica`` (services/vt_store/replica.py) holds one (``replica.group``), built over the replica
as ``Agreement`` is (``agreement.Held``): this module sees only ``Holder``, what it needs of the
replica. Kept apart because it is the one place that decides when a write counts as durable:
``commit`` returns only once the transaction is committed, and ``commit_batches`` builds its
``VtAcks`` from what ``commit`` accepted.
"""

from __future__ import annotations

import logging
import time
from typing import NamedTuple, Protocol

from protocol import ErrorCode, ProtocolError
from protocol.codec import decode_strict
from protocol.keys import Keys
from protocol.vt import MAX_BATCH_WRITES, VtWrite, VtWriteBatch
from services.runtime.throttle import Throttle
from services.vt_store.admission import Limits, check_kept, check_window
from services.vt_store.batching import WriteId, acks_for
from services.vt_store.core import Changes, Database, InsertRec, SlotRec
from services.vt_store.persist import Persistence
from services.vt_store.types import VTId
from services.vt_store.wire import acks_payload, batch_writes, write_records

MAX_BATCHES = 64  # write batches (publications) committed in one transaction at most


class Write(NamedTuple):
    """One write as records, whichever path it came by."""

    db: str
    capacity: int
    k: int
    inserts: list[InsertRec]
    slots: list[SlotRec]

    @classmethod
    def of(cls, msg: VtWrite) -> Write:
        inserts, slots = write_records(msg)
        return cls(msg.db, msg.capacity, msg.k, inserts, slots)


class _Touched:
    """What one group did to one database, persisted in bulk before the commit."""

    __slots__ = ("evicted", "inserts", "slots", "superseded")

    def __init__(self) -> None:
        self.inserts: list[InsertRec] = []
        self.slots: list[SlotRec] = []
        self.superseded: list[tuple[VTId, str, int]] = []
        self.evicted = False

    def absorb(self, changes: Changes) -> None:
        if changes.evicted:
            self.evicted = True
        if changes.superseded:
            self.superseded.extend(changes.superseded)


class Holder(Protocol):
    """What the group commit needs of the replica that holds the databases."""

    id: str
    dbs: dict[str, Database]
    persistence: Persistence
    versions: dict[str, int]
    counters: dict[str, int]
    log: logging.Logger
    limits: Limits  # the admission bounds (services/vt_store/admission.py)
    throttle: Throttle  # log lines of refused input (services/runtime/throttle.py)

    @property
    def keys(self) -> Keys: ...


class GroupCommit:
    """The commit half of a replica, over the replica's state (``dbs``, ``persistence``,
    ``versions``)."""

    def __init__(self, replica: Holder) -> None:
        self.replica = replica

    def refused(self, what: str, exc: ProtocolError) -> None:
        """Log a dropped publication: one line per kind and code per interval, counted."""
        rep = self.replica
        events = rep.throttle.admit((what, exc.code), time.monotonic())
        if events is not None:
            rep.log.warning(
                what,
                extra={"reason": str(exc), "bad_ops": rep.counters["bad_ops"], "events": events},
            )

    def bump(self, name: str) -> None:
        """A database changed: its version moves (digests and stats are cached by version)."""
        versions = self.replica.versions
        versions[name] = versions.get(name, 0) + 1

    def database(self, name: str, capacity: int) -> Database:
        """The database ``name``, created (and persisted) at ``capacity`` if new; refused if it
        exists with another capacity."""
        dbs = self.replica.dbs
        db = dbs.get(name)
        if db is None:
            limit = self.replica.limits.max_databases
            if len(dbs) >= limit:
                raise ProtocolError(
                    ErrorCode.TOO_MANY_DATABASES,
                    f"replica {self.replica.id} holds {len(dbs)} databases, its cap "
                    f"(--max-databases {limit}); {name!r} is not created",
                )
            db = Database(name, capacity)
            dbs[name] = db
            self.replica.persistence.ensure_db(name, capacity)
        elif db.capacity != capacity:
            raise ProtocolError(
                ErrorCode.CAPACITY_MISMATCH,
                f"database {name!r} has capacity {db.capacity}; this write asks for {capacity}",
            )
        return db

    def commit(self, writes: list[Write]) -> list[ProtocolError | None]:
        """Apply writes and commit them in one transaction; per write None or why it was refused.

        The records go to SQLite in bulk per database after every write of the group was merged
        (rows first, then the deletions the merges made obsolete: the same rows as writing each
        write on its own), and the transaction commits before this returns: only then may any
        write of the group be acknowledged."""
        rep = self.replica
        outcomes: list[ProtocolError | None] = []
        touched: dict[str, _Touched] = {}
        rep.persistence.begin()
        try:
            for w in writes:
                try:
                    # The window is checked before the database exists or folds: a refused
                    # write changes nothing (services/vt_store/admission.py).
                    check_window(rep.dbs.get(w.db), w.db, w.k, w.inserts, w.slots, rep.limits)
                    db = self.database(w.db, w.capacity)
                except ProtocolError as exc:
                    outcomes.append(exc)
                    continue
                t = touched.get(w.db)
                if t is None:
                    t = touched[w.db] = _Touched()
                # A write of cycle k means every read of the cycles before k is done
                # (lock-step): fold them, so that a replica nobody reads from does not hold a
                # whole run's records.
                t.absorb(db.fold(w.k))
                try:
                    check_kept(db, w.inserts, w.slots, rep.limits)
                except ProtocolError as exc:
                    outcomes.append(exc)
                    continue
                t.absorb(db.apply(w.inserts, w.slots))
                t.inserts.extend(w.inserts)
                t.slots.extend(w.slots)
                outcomes.append(None)
            for name, t in touched.items():
                db = rep.dbs[name]
                rep.persistence.add(name, t.inserts, t.slots)
                rep.persistence.record_changes(
                    name,
                    Changes(
                        evicted=(db.floor,) if t.evicted and db.floor is not None else (),
                        floor=db.floor,
                        superseded=tuple(t.superseded),
                    ),
                )
                self.bump(name)
            rep.persistence.commit()
        except BaseException:
            rep.persistence.rollback()
            raise
        rep.counters["writes"] += len(writes)
        return outcomes

    def commit_batches(self, samples: list[tuple[str, bytes]]) -> list[tuple[str, bytes]]:
        """Published write batches ``(key, payload)`` -> the acknowledgements to publish
        ``(key, payload)``, one ``VtAcks`` per (database, writer), listing every write of the
        group this replica has committed. The group is one transaction, committed before this
        returns (tests/unit/vt_store/test_replica_batches.py reads the file from another
        connection to check it). A bad batch is dropped and counted, a refused write gets no
        ack: its writer falls back to the query path, whose reply says why."""
        writes: list[Write] = []
        ids: list[tuple[str, str, WriteId]] = []
        for key, payload in samples:
            try:
                batch = decode_strict(payload, [VtWriteBatch])
                where = self.replica.keys.parse_vt_batch(key)
                if where.db != batch.db or where.actor != batch.writer:
                    raise ProtocolError(
                        ErrorCode.BAD_DB, f"batch of {batch.writer} for {batch.db!r} on {key}"
                    )
            except ProtocolError as exc:
                self.replica.counters["bad_ops"] += 1
                self.refused("bad write batch published", exc)
                continue
            for actor, seq, k, inserts, slots in batch_writes(batch):
                writes.append(Write(batch.db, batch.capacity, k, inserts, slots))
                ids.append((batch.db, batch.writer, (actor, seq)))
        if not writes:
            return []
        outcomes = self.commit(writes)
        keys, replica_id = self.replica.keys, self.replica.id
        return [
            (keys.vt_acks(db, writer), acks_payload(db, replica_id, group))
            for db, writer, group in acks_for(ids, [o is None for o in outcomes], MAX_BATCH_WRITES)
        ]
