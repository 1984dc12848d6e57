"""Conversions between the core's records and the VT store's wire messages (protocol.vt).

The batch path's payloads (``VtWriteBatch``, ``VtAcks``) are built as plain maps and packed
directly: the same bytes ``protocol.encode`` gives for the model (tests/unit/vt_store/
test_batching.py checks it), without constructing a pydantic model per write and record.
"""

from __future__ import annotations

from typing import Any

import msgpack

from protocol import PROTOCOL_VERSION, ErrorCode, ProtocolError
from protocol.codec import MAX_PAYLOAD_BYTES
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
    VtWriteBatch,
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


def op_wire(rec: Records) -> dict[str, Any]:
    """One write as the map of a ``VtOp`` inside a ``VtWriteBatch`` (fields in declaration order;
    ``ctx`` only when not empty, as the model's serializer does)."""
    inserts = []
    for i in rec.inserts:
        m: dict[str, Any] = {
            "order": i.id.order,
            "origin": i.id.origin,
            "sx": i.sx,
            "sy": i.sy,
            "ex": i.ex,
            "ey": i.ey,
            "q0": i.q0,
        }
        if i.ctx:
            m["ctx"] = list(i.ctx)
        inserts.append(m)
    return {
        "k": rec.k,
        "actor": rec.actor,
        "seq": rec.seq,
        "inserts": inserts,
        "partials": [
            {"order": s.id.order, "origin": s.id.origin, "partial": s.partial} for s in rec.slots
        ],
    }


def batch_payload(db: str, writer: str, capacity: int, ops: list[dict[str, Any]]) -> bytes:
    """The bytes of ``VtWriteBatch(db, writer, capacity, writes=ops)``."""
    return _pack(
        {
            "kind": "vt_write_batch",
            "v": PROTOCOL_VERSION,
            "db": db,
            "writer": writer,
            "capacity": capacity,
            "writes": ops,
        }
    )


def acks_payload(db: str, replica: str, ids: tuple[tuple[str, int], ...]) -> bytes:
    """The bytes of ``VtAcks(db, replica, writes=[VtWriteId(actor, seq) ...])``."""
    return _pack(
        {
            "kind": "vt_acks",
            "v": PROTOCOL_VERSION,
            "db": db,
            "replica": replica,
            "writes": [{"actor": a, "seq": s} for a, s in ids],
        }
    )


def _pack(wire: dict[str, Any]) -> bytes:
    payload: bytes = msgpack.packb(wire, use_bin_type=True)
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(
            ErrorCode.OVERSIZE,
            f"{wire['kind']} encodes to {len(payload)} bytes > {MAX_PAYLOAD_BYTES}",
        )
    return payload


def batch_writes(
    msg: VtWriteBatch,
) -> list[tuple[str, int, int, list[InsertRec], list[SlotRec]]]:
    """Each write of a batch as (actor, seq, k, inserts, slots) records."""
    out = []
    for op in msg.writes:
        k = op.k
        inserts = [
            InsertRec(VTId(i.order, i.origin), k, i.sx, i.sy, i.ex, i.ey, i.q0, tuple(i.ctx))
            for i in op.inserts
        ]
        slots = [
            SlotRec(VTId(p.order, p.origin), op.actor, op.seq, k, p.partial) for p in op.partials
        ]
        out.append((op.actor, op.seq, k, inserts, slots))
    return out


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
