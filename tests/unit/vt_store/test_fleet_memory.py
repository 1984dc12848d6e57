"""Fleet memory over the in-process store (services/vt_store/fleet_memory.py, design §6.2)."""

from __future__ import annotations

import pytest

from services.vt_store import InprocStore
from services.vt_store.fleet_memory import (
    EPOCH_CYCLES,
    RUN_CYCLES_MAX,
    SequenceView,
    check_run_length,
    memory_db,
    shift,
)
from services.vt_store.types import Delta, Insert, WriteBatch, vt_id


def _insert(k: int, robot: int = 0, q: float = 1.0) -> WriteBatch:
    return WriteBatch(
        k=k,
        actor=f"r{robot}",
        inserts=[Insert(vt_id(k, robot, f"r{robot}"), 1.0, 1.0, 1.2, 1.0, q, ctx=(0.1, 0.2, 3.0))],
    )


def test_a_later_run_of_the_sequence_sees_the_earlier_runs_and_its_vts_are_newer() -> None:
    store = InprocStore(capacity=3)
    db = memory_db("seq7", None)
    first = SequenceView(store, 0)
    for k in (100, 200, 900):  # run 0 ends late in its cycles
        first.write(db, _insert(k))
    second = SequenceView(store, 1)
    # Cycle 1 of run 1 sees every write of run 0, including those of its last cycles.
    seen = second.near(db, 1.0, 1.0, 0.5, k=1)
    assert [v.id.order for v in seen] == [vt_id(k, 0, "r0").order for k in (100, 200, 900)]
    assert seen[0].ctx == (0.1, 0.2, 3.0)
    # Run 1's first VT (cycle 5) is newer than run 0's last one (cycle 900): the FIFO of N = 3
    # evicts run 0's oldest, not the new one.
    second.write(db, _insert(5))
    after = second.near(db, 1.0, 1.0, 0.5, k=6)
    assert len(after) == 3
    assert after[-1].id.order == vt_id(EPOCH_CYCLES + 5, 0, "r0").order
    assert vt_id(100, 0, "r0").order not in {v.id.order for v in after}


def test_deltas_of_a_later_run_reach_the_vts_of_an_earlier_one() -> None:
    store = InprocStore()
    SequenceView(store, 0).write("m", _insert(10, q=2.0))
    view = SequenceView(store, 1)
    (vt,) = view.near("m", 1.0, 1.0, 0.5, k=0)
    view.write("m", WriteBatch(k=3, actor="r1", deltas=[Delta(vt.id, 0.5)]))
    (again,) = view.near("m", 1.0, 1.0, 0.5, k=4)
    assert again.q == 2.5


def test_writers_are_named_per_run_and_private_databases_per_robot() -> None:
    b = shift(_insert(4, robot=2), 3)
    assert b.actor == "r2s3"
    assert b.k == 3 * EPOCH_CYCLES + 4
    assert memory_db("seq", 2) == "seq-r2"
    assert memory_db("seq", None) == "seq"


def test_a_run_too_long_for_its_epoch_is_refused() -> None:
    check_run_length(600.0, 0.5)
    with pytest.raises(ValueError, match="at most"):
        check_run_length(RUN_CYCLES_MAX * 0.5, 0.5)
