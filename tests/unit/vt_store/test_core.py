"""Plain behaviours of the VT database core and the in-process client."""

from __future__ import annotations

import math

import pytest

from services.vt_store import Delta, InprocStore, Insert, VTId, WriteBatch, vt_id
from services.vt_store.core import Database, InsertRec, SlotRec
from services.vt_store.spatial import GridIndex


def _ins(k: int, robot: int = 0, x: float = 1.0, y: float = 1.0, q0: float = 0.5) -> Insert:
    return Insert(vt_id(k, robot, f"r{robot}"), x, y, x + 0.2, y, q0)


def test_write_of_cycle_k_is_invisible_to_reads_of_cycle_k() -> None:
    store = InprocStore()
    store.write("db", WriteBatch(k=3, actor="r0", inserts=[_ins(3)]))
    assert store.near("db", 1.0, 1.0, 0.5, k=3) == []
    (vt,) = store.near("db", 1.0, 1.0, 0.5, k=4)
    assert vt.id == vt_id(3, 0, "r0")
    assert vt.q == 0.5


def test_delta_of_cycle_k_held_back_while_another_robot_still_reads_k() -> None:
    store = InprocStore()
    store.write("db", WriteBatch(k=0, actor="r0", inserts=[_ins(0)]))
    vid = vt_id(0, 0, "r0")
    assert store.near("db", 1, 1, 0.5, k=1)[0].q == 0.5
    store.write("db", WriteBatch(k=1, actor="r0", deltas=[Delta(vid, 0.25)]))
    assert store.near("db", 1, 1, 0.5, k=1)[0].q == 0.5  # robot 1 reads cycle 1 after r0 wrote
    assert store.near("db", 1, 1, 0.5, k=2)[0].q == 0.75


def test_concurrent_deltas_from_two_robots_both_count() -> None:
    store = InprocStore()
    store.write("db", WriteBatch(k=0, actor="r0", inserts=[_ins(0)]))
    vid = vt_id(0, 0, "r0")
    store.write("db", WriteBatch(k=1, actor="r0", deltas=[Delta(vid, 0.25)]))
    store.write("db", WriteBatch(k=1, actor="r1", deltas=[Delta(vid, -0.125)]))
    store.write("db", WriteBatch(k=2, actor="r1", deltas=[Delta(vid, 0.5)]))
    assert store.near("db", 1, 1, 0.5, k=2)[0].q == 0.5 + 0.25 - 0.125
    assert store.near("db", 1, 1, 0.5, k=3)[0].q == 0.5 + 0.25 + (-0.125 + 0.5)


def test_fifo_evicts_smallest_ids_and_ignores_late_deltas_to_them() -> None:
    store = InprocStore(capacity=2)
    for k in range(3):
        store.write("db", WriteBatch(k=k, actor="r0", inserts=[_ins(k)]))
    assert [v.id.order for v in store.near("db", 1, 1, 1, k=3)] == [
        vt_id(1, 0, "").order,
        vt_id(2, 0, "").order,
    ]
    store.write("db", WriteBatch(k=3, actor="r0", deltas=[Delta(vt_id(0, 0, "r0"), 1.0)]))
    assert len(store.near("db", 1, 1, 1, k=4)) == 2
    assert store.stats("db")["orphans"] == 0


def test_delta_before_its_insert_counts_once_the_insert_arrives() -> None:
    db = Database("d", 10)
    vid = VTId(5, "r0")
    db.apply(slots=[SlotRec(vid, "r1", 1, 0, 0.25)])
    assert db.near(0, 0, 9, k=1) == []
    assert db.stats()["orphans"] == 1
    db.apply(inserts=[InsertRec(vid, 0, 0.0, 0.0, 1.0, 0.0, 1.0)])
    assert db.near(0, 0, 9, k=1)[0].q == 1.25


def test_duplicate_and_stale_slot_records_change_nothing() -> None:
    db = Database("d", 10)
    vid = VTId(1, "r0")
    db.apply(inserts=[InsertRec(vid, 0, 0.0, 0.0, 1.0, 0.0, 0.0)])
    db.apply(slots=[SlotRec(vid, "a", 2, 0, 0.75)])
    before = db.digest()
    db.apply(slots=[SlotRec(vid, "a", 1, 0, 0.5), SlotRec(vid, "a", 2, 0, 0.75)])
    assert db.digest() == before
    assert db.near(0, 0, 1, k=1)[0].q == 0.75


def test_near_returns_exactly_the_disc_sorted_by_id() -> None:
    db = Database("d", 1000)
    pts = [(0.1 * i, 0.07 * j) for i in range(30) for j in range(30)]
    db.apply(
        inserts=[InsertRec(VTId(n, "o"), 0, x, y, x, y, 0.0) for n, (x, y) in enumerate(pts[:1000])]
    )
    got = db.near(1.3, 0.9, 0.45, k=1)
    want = [n for n, (x, y) in enumerate(pts) if math.hypot(x - 1.3, y - 0.9) <= 0.45]
    assert [v.id.order for v in got] == want


def test_grid_index_remove_and_huge_radius() -> None:
    g: GridIndex[int, int] = GridIndex(0.5)
    g.add(1, 0.0, 0.0, 1)
    g.add(2, 100.0, 100.0, 2)
    assert sorted(g.within(50, 50, 1000)) == [1, 2]
    g.remove(2)
    assert list(g.within(50, 50, 1000)) == [1]
    with pytest.raises(ValueError, match="cell size"):
        GridIndex(0.0)


@pytest.mark.parametrize(
    "batch",
    [
        WriteBatch(k=1, actor="r0", deltas=[Delta(VTId(1, "r0"), math.nan)]),
        WriteBatch(k=1, actor="r0", inserts=[Insert(VTId(1, "r0"), math.inf, 0, 0, 0, 0)]),
        WriteBatch(k=-1, actor="r0"),
        WriteBatch(k=1, actor="r0", deltas=[Delta(VTId(1, "r0"), 0.1)] * 2000),
    ],
)
def test_bad_batches_are_refused_and_change_nothing(batch: WriteBatch) -> None:
    store = InprocStore()
    store.write("db", WriteBatch(k=0, actor="r0", inserts=[_ins(0)]))
    before = store.digest("db")
    with pytest.raises(ValueError, match=r"finite|negative|at most"):
        store.write("db", batch)
    assert store.digest("db") == before
    # The refused batch did not advance r0's ledger either: its next delta starts from scratch.
    store.write("db", WriteBatch(k=1, actor="r0", deltas=[Delta(vt_id(0, 0, "r0"), 0.5)]))
    assert store.near("db", 1, 1, 0.5, k=2)[0].q == 1.0


def test_capacity_per_database() -> None:
    store = InprocStore(capacity=5)
    store.create("small", capacity=1)
    for k in range(3):
        store.write("small", WriteBatch(k=k, actor="r0", inserts=[_ins(k)]))
        store.write("big", WriteBatch(k=k, actor="r0", inserts=[_ins(k)]))
    assert store.stats("small")["size"] == 1
    assert store.stats("big")["size"] == 3
    with pytest.raises(ValueError, match="capacity"):
        store.create("small", capacity=2)
    assert store.databases() == ["big", "small"]


def test_held_records_are_joined_so_repeated_syncs_do_not_grow_the_state() -> None:
    db = Database("d", 10)
    vid = VTId(1, "r0")
    recs = ([InsertRec(vid, 5, 0.0, 0.0, 1.0, 0.0, 0.0)], [SlotRec(vid, "a", 1, 5, 0.5)])
    db.apply(*recs)
    once = db.held_count
    for _ in range(5):
        ins, slots = db.records()
        db.apply(ins, slots)
    assert db.held_count == once == 2
    assert [v.q for v in db.near(0, 0, 1, k=6)] == [0.5]
