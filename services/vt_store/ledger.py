"""The writer's side of the CRDT: an actor's deltas become cumulative partials with a sequence.

The agent emits ``Delta(id, dq)`` (Eq. 7's step, computed from the Q it read). The client keeps, per
database, per actor and per VT, the running sum of that actor's deltas, and sends the sum (the
*partial*) with the actor's write number ``seq``. A replica keeps the partial of the largest seq, so
a duplicate or a reordered write changes nothing and a lost write is repaired by any later one from
the same actor for the same VT (design §7.2; docs/vt_store.md, Semantics).

An actor's ledger lives in its client. A client that restarts must write under a new actor name
(``epoch``), or it would start again from seq 1 and be ignored until it passed its old seq.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from services.vt_store.core import InsertRec, SlotRec
from services.vt_store.types import VTId, WriteBatch

MAX_INSERTS = 64  # per batch: a Track-Out writes one
MAX_DELTAS = 1024  # per batch: a Track-Out updates the VTs near its start (tens)


@dataclass(slots=True)
class _Actor:
    seq: int = 0
    partials: dict[VTId, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Records:
    """One batch as CRDT records."""

    db: str
    k: int
    actor: str
    seq: int
    inserts: tuple[InsertRec, ...]
    slots: tuple[SlotRec, ...]


def check_batch(batch: WriteBatch) -> None:
    """Refuse a batch that no replica would accept (before anything changes)."""
    if batch.k < 0:
        raise ValueError(f"write batch of {batch.actor!r}: cycle k={batch.k} is negative")
    if len(batch.inserts) > MAX_INSERTS or len(batch.deltas) > MAX_DELTAS:
        raise ValueError(
            f"write batch of {batch.actor!r} has {len(batch.inserts)} inserts and "
            f"{len(batch.deltas)} deltas; at most {MAX_INSERTS} and {MAX_DELTAS}"
        )
    for ins in batch.inserts:
        values = (ins.sx, ins.sy, ins.ex, ins.ey, ins.q0, *ins.ctx)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"insert {ins.id} has a value that is not finite: {values}")
    for d in batch.deltas:
        if not math.isfinite(d.dq):
            raise ValueError(f"delta to {d.id} is not finite: dq={d.dq}")


class Ledger:
    """Turns write batches into records, per (database, actor)."""

    def __init__(self, epoch: str = "") -> None:
        self._epoch = epoch
        self._actors: dict[tuple[str, str], _Actor] = {}

    def actor_name(self, actor: str) -> str:
        return f"{actor}-{self._epoch}" if self._epoch else actor

    def records(self, db: str, batch: WriteBatch) -> Records:
        check_batch(batch)
        name = self.actor_name(batch.actor)
        state = self._actors.setdefault((db, name), _Actor())
        seq = state.seq + 1
        # Add the deltas one by one, in batch order, to a copy of the running partials; adopt it
        # only once the whole batch is known good.
        new: dict[VTId, float] = {}
        for d in batch.deltas:
            new[d.id] = new.get(d.id, state.partials.get(d.id, 0.0)) + float(d.dq)
        if not all(math.isfinite(p) for p in new.values()):
            raise ValueError(f"write batch of {batch.actor!r}: a cumulative partial overflowed")
        state.seq = seq
        state.partials.update(new)
        inserts = tuple(
            InsertRec(
                i.id,
                batch.k,
                float(i.sx),
                float(i.sy),
                float(i.ex),
                float(i.ey),
                float(i.q0),
                tuple(float(c) for c in i.ctx),
            )
            for i in batch.inserts
        )
        slots = tuple(SlotRec(i, name, seq, batch.k, p) for i, p in new.items())
        return Records(db, batch.k, name, seq, inserts, slots)
