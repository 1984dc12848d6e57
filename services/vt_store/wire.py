"""Conversions between the core's records and the VT store's wire messages (protocol.vt)."""

from __future__ import annotations

from protocol.vt import (
    MAX_PART_RECORDS,
    VtDump,
    VtInsert,
    VtInsertRec,
    VtItem,
    VtPartial,
    VtSlotRec,
    VtState,
    VtStats,
    VtWrite,
)
from services.vt_store.core import Database, InsertRec, SlotRec
from services.vt_store.ledger import Records
from services.vt_store.types import VT, VTId


def write_message(rec: Records, capacity: int) -> VtWrite:
    return VtWrite(
        db=rec.db,
        k=rec.k,
        actor=rec.actor,
        seq=rec.seq,
        capacity=capacity,
        inserts=[
            VtInsert(
                order=i.id.order,
                origin=i.id.origin,
                sx=i.sx,
                sy=i.sy,
                ex=i.ex,
                ey=i.ey,
                q0=i.q0,
                ctx=list(i.ctx),
            )
            for i in rec.inserts
        ],
        partials=[
            VtPartial(order=s.id.order, origin=s.id.origin, partial=s.partial) for s in rec.slots
        ],
    )


def write_records(msg: VtWrite) -> tuple[list[InsertRec], list[SlotRec]]:
    inserts = [
        InsertRec(VTId(i.order, i.origin), msg.k, i.sx, i.sy, i.ex, i.ey, i.q0, tuple(i.ctx))
        for i in msg.inserts
    ]
    slots = [
        SlotRec(VTId(p.order, p.origin), msg.actor, msg.seq, msg.k, p.partial) for p in msg.partials
    ]
    return inserts, slots


def item(vt: VT) -> VtItem:
    return VtItem(
        order=vt.id.order,
        origin=vt.id.origin,
        sx=vt.sx,
        sy=vt.sy,
        ex=vt.ex,
        ey=vt.ey,
        q=vt.q,
        ctx=list(vt.ctx),
    )


def from_item(it: VtItem) -> VT:
    return VT(VTId(it.order, it.origin), it.sx, it.sy, it.ex, it.ey, it.q, tuple(it.ctx))


def stats_message(db: Database, replica: str, caught_up: bool) -> VtStats:
    s = db.stats()
    return VtStats.model_validate({**s, "replica": replica, "caught_up": caught_up})


def dump_parts(db: Database, replica: str) -> list[VtDump]:
    vts = [item(v) for v in db.entries()]
    chunks = [vts[i : i + MAX_PART_RECORDS] for i in range(0, len(vts), MAX_PART_RECORDS)] or [[]]
    return [
        VtDump(db=db.name, replica=replica, part=n, parts=len(chunks), vts=c)
        for n, c in enumerate(chunks)
    ]


def state_parts(db: Database, replica: str) -> list[VtState]:
    """The database's every record, cut into parts of at most MAX_PART_RECORDS each."""
    inserts, slots = db.records()
    ins = [
        VtInsertRec(
            order=r.id.order,
            origin=r.id.origin,
            k=r.k,
            sx=r.sx,
            sy=r.sy,
            ex=r.ex,
            ey=r.ey,
            q0=r.q0,
            ctx=list(r.ctx),
        )
        for r in inserts
    ]
    sl = [
        VtSlotRec(
            order=s.id.order, origin=s.id.origin, actor=s.actor, seq=s.seq, k=s.k, partial=s.partial
        )
        for s in slots
    ]
    step = MAX_PART_RECORDS // 2  # inserts and slots share one part's payload
    n_parts = max(1, -(-len(ins) // step), -(-len(sl) // step))
    floor = db.floor
    return [
        VtState(
            db=db.name,
            replica=replica,
            capacity=db.capacity,
            floor_order=floor.order if floor else None,
            floor_origin=floor.origin if floor else None,
            part=n,
            parts=n_parts,
            inserts=ins[n * step : (n + 1) * step],
            slots=sl[n * step : (n + 1) * step],
        )
        for n in range(n_parts)
    ]


def state_records(msg: VtState) -> tuple[list[InsertRec], list[SlotRec], VTId | None]:
    inserts = [
        InsertRec(VTId(r.order, r.origin), r.k, r.sx, r.sy, r.ex, r.ey, r.q0, tuple(r.ctx))
        for r in msg.inserts
    ]
    slots = [SlotRec(VTId(s.order, s.origin), s.actor, s.seq, s.k, s.partial) for s in msg.slots]
    floor = (
        VTId(msg.floor_order, msg.floor_origin)
        if msg.floor_order is not None and msg.floor_origin is not None
        else None
    )
    return inserts, slots, floor
