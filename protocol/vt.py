"""Wire messages of the VT store (keys in ``protocol.keys.Keys.vt``; docs/vt_store.md).

Every key is ``<root>/v1/vt/<db>/<verb>/<replica>``; each replica answers queries on
``vt/*/<verb>/<its id>``, so a ``*`` in the query selects databases or replicas:

- ``write`` (query, every replica): ``VtWrite`` -> ``VtAck`` | ``ErrorReply``
- ``near`` (query, one replica): ``VtNear`` (or selector parameters x, y, r[, k]) -> ``VtNearReply``
- ``stats`` (query): -> ``VtStats``, one per database the replica holds
- ``dump`` (query): -> ``VtDump`` (in parts)
- ``sync`` (query, anti-entropy between replicas): -> ``VtState`` (in parts)
- ``digest`` (pub, every replica, periodically): ``VtDigest``
- ``batch/<writer>`` (pub, one client process): ``VtWriteBatch``, several writes of one database
  in one publication; every replica answers each batch group it committed with one ``VtAcks`` on
  ``acks/<writer>`` listing every write id (actor, seq) it covers (docs/vt_store.md, Batches)

A write carries the writer's *cumulative* partial per VT with the writer's sequence number (the
delta-state CRDT of ``services.vt_store.core``), so a duplicate or a retry is harmless.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

from protocol.base import Cycle, Finite, Message, Name
from protocol.codec import register

Order = Annotated[int, Field(ge=0, le=2**62)]
Seq = Annotated[int, Field(ge=1, le=2**62)]
Count = Annotated[int, Field(ge=0, le=2**62)]
Capacity = Annotated[int, Field(ge=1, le=1_000_000)]
Radius = Annotated[float, Field(ge=0.0, le=1e6)]
Digest = Annotated[str, Field(pattern=r"^[0-9a-f]{1,64}$")]
MAX_BATCH_INSERTS = 64
MAX_BATCH_PARTIALS = 1024
MAX_CTX = 8  # numbers of a VT's context (design §6.3)
# A context-aware method's numbers kept with a VT (design §6.3); empty for the paper's VTs.
Ctx = Annotated[list[Finite], Field(max_length=MAX_CTX)]
MAX_PART_RECORDS = 20_000  # records per reply part; a part stays well under the 4 MiB payload cap


class Record(BaseModel):
    """A nested record (a plain map on the wire, no kind)."""

    model_config = ConfigDict(frozen=True, extra="ignore", allow_inf_nan=False)


class _Contextual(Record):
    """A record with a ``ctx`` list that goes on the wire only when it is not empty, so the
    paper's VTs encode as they did before contexts existed (additive evolution within v1)."""

    @model_serializer(mode="wrap")
    def _omit_empty_ctx(self, handler: SerializerFunctionWrapHandler) -> dict[str, object]:
        data: dict[str, object] = handler(self)
        if not data.get("ctx"):
            data.pop("ctx", None)
        return data


class VtInsert(_Contextual):
    """A new VT of the write's cycle: id (order, origin), start s, end s' (m), initial Q."""

    order: Order
    origin: Name
    sx: Finite
    sy: Finite
    ex: Finite
    ey: Finite
    q0: Finite
    ctx: Ctx = Field(default_factory=list)


class VtPartial(Record):
    """The writer's cumulative contribution to the Q of VT (order, origin) after this write."""

    order: Order
    origin: Name
    partial: Finite


class VtWrite(Message):
    """One write batch (one Track-Out's worth) of ``actor``, its ``seq``-th, made in cycle ``k``."""

    kind: Literal["vt_write"] = "vt_write"
    db: Name
    k: Cycle
    actor: Name
    seq: Seq
    capacity: Capacity = 200  # the database's N; a database keeps the N it was created with
    inserts: Annotated[list[VtInsert], Field(max_length=MAX_BATCH_INSERTS)] = Field(
        default_factory=list
    )
    partials: Annotated[list[VtPartial], Field(max_length=MAX_BATCH_PARTIALS)] = Field(
        default_factory=list
    )


class VtAck(Message):
    """A replica has applied and persisted the write."""

    kind: Literal["vt_ack"] = "vt_ack"
    db: Name
    replica: Name
    actor: Name
    seq: Seq


class VtNear(Message):
    """VTs whose start lies within r (m) of (x, y) as of the start of cycle k (None: everything)."""

    kind: Literal["vt_near"] = "vt_near"
    x: Finite
    y: Finite
    r: Radius
    k: Cycle | None = None


class VtItem(_Contextual):
    """A VT as read: id (order, origin), start, end, current Q."""

    order: Order
    origin: Name
    sx: Finite
    sy: Finite
    ex: Finite
    ey: Finite
    q: Finite
    ctx: Ctx = Field(default_factory=list)


class VtNearReply(Message):
    kind: Literal["vt_near_reply"] = "vt_near_reply"
    db: Name
    replica: Name
    k: Cycle | None
    vts: Annotated[list[VtItem], Field(max_length=MAX_PART_RECORDS)]


class VtStats(Message):
    """One replica's view of one database (the canonical state: every write it holds)."""

    kind: Literal["vt_stats"] = "vt_stats"
    db: Name
    replica: Name
    size: Count
    capacity: Capacity
    digest: Digest
    q_mean: Finite
    q_min: Finite
    q_max: Finite
    floor: Annotated[str, Field(max_length=200)]  # "<order>:<origin>" of the newest evicted VT
    orphans: Count  # deltas waiting for their insert
    visible_k: Cycle  # reads of cycles >= this are served
    held: Count  # records of cycles >= visible_k, not visible yet
    caught_up: bool


class VtDump(Message):
    kind: Literal["vt_dump"] = "vt_dump"
    db: Name
    replica: Name
    part: Count
    parts: Count
    vts: Annotated[list[VtItem], Field(max_length=MAX_PART_RECORDS)]


class VtDigest(Message):
    kind: Literal["vt_digest"] = "vt_digest"
    db: Name
    replica: Name
    digest: Digest
    size: Count
    capacity: Capacity


class VtInsertRec(_Contextual):
    order: Order
    origin: Name
    k: Cycle
    sx: Finite
    sy: Finite
    ex: Finite
    ey: Finite
    q0: Finite
    ctx: Ctx = Field(default_factory=list)


class VtSlotRec(Record):
    order: Order
    origin: Name
    actor: Name
    seq: Seq
    k: Cycle
    partial: Finite


class VtState(Message):
    """A replica's full state of one database, in parts, for anti-entropy (a join: any subset of
    the parts, in any order, is harmless to merge)."""

    kind: Literal["vt_state"] = "vt_state"
    db: Name
    replica: Name
    capacity: Capacity
    floor_order: Order | None = None
    floor_origin: Name | None = None
    part: Count
    parts: Count
    inserts: Annotated[list[VtInsertRec], Field(max_length=MAX_PART_RECORDS)] = Field(
        default_factory=list
    )
    slots: Annotated[list[VtSlotRec], Field(max_length=MAX_PART_RECORDS)] = Field(
        default_factory=list
    )


# -- batches (additive within v1): many writes per publication, one acknowledgement per batch ---
MAX_BATCH_WRITES = 1024  # writes in one VtWriteBatch / ids in one VtAcks


class VtOp(Record):
    """One write inside a ``VtWriteBatch``: a ``VtWrite`` without the batch's db and capacity.
    It keeps its own id (actor, seq): replicas merge and acknowledge it on its own."""

    k: Cycle
    actor: Name
    seq: Seq
    inserts: Annotated[list[VtInsert], Field(max_length=MAX_BATCH_INSERTS)] = Field(
        default_factory=list
    )
    partials: Annotated[list[VtPartial], Field(max_length=MAX_BATCH_PARTIALS)] = Field(
        default_factory=list
    )


class VtWriteBatch(Message):
    """Writes of one database from one client process (``writer``), published together; a
    replica commits them in one transaction and answers with one ``VtAcks`` on ``acks/<writer>``."""

    kind: Literal["vt_write_batch"] = "vt_write_batch"
    db: Name
    writer: Name
    capacity: Capacity = 200  # the database's N, as in VtWrite
    writes: Annotated[list[VtOp], Field(min_length=1, max_length=MAX_BATCH_WRITES)]


class VtWriteId(Record):
    """A write's id within its database: the writer's actor slot and its write number."""

    actor: Name
    seq: Seq


class VtAcks(Message):
    """A replica has applied and persisted (committed to its WAL) every write listed."""

    kind: Literal["vt_acks"] = "vt_acks"
    db: Name
    replica: Name
    writes: Annotated[list[VtWriteId], Field(min_length=1, max_length=MAX_BATCH_WRITES)]


VT_MESSAGES: tuple[type[Message], ...] = (
    VtWrite,
    VtAck,
    VtNear,
    VtNearReply,
    VtStats,
    VtDump,
    VtDigest,
    VtState,
    VtWriteBatch,
    VtAcks,
)
register(*VT_MESSAGES)
