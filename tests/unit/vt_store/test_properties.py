"""Hypothesis properties of the CRDT core: order, duplication and loss never change the state."""

from __future__ import annotations

import math
import random

from hypothesis import given, settings
from hypothesis import strategies as st

from services.vt_store import Delta, Insert, VTId, WriteBatch, vt_id
from services.vt_store.core import Database, InsertRec, SlotRec
from services.vt_store.ledger import Ledger

ACTORS = ("r0", "r1", "r2", "r3")
coord = st.floats(0.0, 7.0, allow_nan=False, width=64)
dq = st.floats(-2.0, 2.0, allow_nan=False, allow_subnormal=False)


@st.composite
def histories(draw: st.DrawFn) -> tuple[int, list[tuple[list[InsertRec], list[SlotRec]]]]:
    """A run's writes: per cycle, some robots insert a VT and send deltas to known or unknown VTs."""
    capacity = draw(st.integers(1, 8))
    ledger = Ledger()
    known: list[VTId] = []
    batches = []
    for k in range(draw(st.integers(1, 12))):
        for robot, actor in enumerate(ACTORS):
            if not draw(st.booleans()):
                continue
            inserts = []
            if draw(st.booleans()):
                x, y = draw(coord), draw(coord)
                inserts.append(Insert(vt_id(k, robot, actor), x, y, x + 0.1, y, draw(dq)))
            targets = draw(st.lists(st.sampled_from([*known, VTId(10**9, "ghost")]), max_size=4))
            deltas = [Delta(t, draw(dq)) for t in targets]
            rec = ledger.records("db", WriteBatch(k=k, actor=actor, inserts=inserts, deltas=deltas))
            batches.append((list(rec.inserts), list(rec.slots)))
            known += [i.id for i in inserts]
    return capacity, batches


def _replay(capacity: int, items: list[InsertRec | SlotRec], reads: list[int]) -> Database:
    db = Database("db", capacity)
    reads = sorted(reads)
    for n, item in enumerate(items):
        while reads and reads[0] <= n:
            db.fold(reads.pop(0) % 13)
        if isinstance(item, InsertRec):
            db.apply(inserts=[item])
        else:
            db.apply(slots=[item])
    return db


def _flat(batches: list[tuple[list[InsertRec], list[SlotRec]]]) -> list[InsertRec | SlotRec]:
    out: list[InsertRec | SlotRec] = []
    for ins, slots in batches:
        out += ins
        out += slots
    return out


def _qs(db: Database) -> dict[VTId, float]:
    return {v.id: v.q for v in db.entries()}


@settings(max_examples=150, deadline=None)
@given(histories(), st.randoms(use_true_random=False), st.lists(st.integers(0, 200), max_size=5))
def test_any_order_duplication_and_loss_then_repair_give_identical_state(
    h: tuple[int, list[tuple[list[InsertRec], list[SlotRec]]]],
    rnd: random.Random,
    reads: list[int],
) -> None:
    capacity, batches = h
    items = _flat(batches)
    ref = _replay(capacity, items, [])

    shuffled = items + rnd.sample(items, k=len(items) // 2)  # duplicates
    rnd.shuffle(shuffled)
    other = _replay(capacity, shuffled, reads)  # interleaved with snapshot reads

    # Loss then repair: a replica that missed a random third, then merged a peer's full state.
    kept = [r for r in items if rnd.random() > 0.33]
    lossy = _replay(capacity, kept, reads)
    ins, slots = ref.records()
    lossy.apply(ins, slots)
    lossy.apply_floor(ref.canonical().floor)

    assert other.digest() == ref.digest()
    assert lossy.digest() == ref.digest()
    q_ref = _qs(ref)
    assert _qs(other) == q_ref
    assert _qs(lossy) == q_ref


@settings(max_examples=150, deadline=None)
@given(histories(), st.randoms(use_true_random=False))
def test_fifo_keeps_the_n_largest_ids_on_every_replica(
    h: tuple[int, list[tuple[list[InsertRec], list[SlotRec]]]], rnd: random.Random
) -> None:
    capacity, batches = h
    items = _flat(batches)
    all_ids = sorted({r.id for r in items if isinstance(r, InsertRec)})
    for _ in range(3):
        rnd.shuffle(items)
        db = _replay(capacity, items, [])
        assert [v.id for v in db.entries()] == all_ids[-capacity:]


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from(ACTORS), st.integers(0, 5), dq), min_size=1, max_size=40),
    st.randoms(use_true_random=False),
)
def test_concurrent_deltas_from_several_writers_all_count(
    writes: list[tuple[str, int, float]], rnd: random.Random
) -> None:
    vid = VTId(0, "r0")
    ledger = Ledger()
    records: list[SlotRec] = []
    per_actor: dict[str, float] = {}
    for actor, k, d in sorted(writes, key=lambda w: w[1]):  # each actor's cycles non-decreasing
        rec = ledger.records("db", WriteBatch(k=k + 1, actor=actor, deltas=[Delta(vid, d)]))
        records += rec.slots
        per_actor[actor] = per_actor.get(actor, 0.0) + d
    rnd.shuffle(records)
    db = Database("db", 4)
    db.apply(inserts=[InsertRec(vid, 0, 1.0, 1.0, 1.0, 1.0, 0.25)])
    db.apply(slots=records)
    (vt,) = db.near(1.0, 1.0, 0.1, k=100)
    assert vt.q == 0.25 + math.fsum(per_actor.values())
    assert math.isclose(vt.q, 0.25 + math.fsum(w[2] for w in writes), abs_tol=1e-9)
