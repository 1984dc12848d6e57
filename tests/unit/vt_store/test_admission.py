"""The store's admission bounds (services/vt_store/admission.py): the freeze attack of issue 24 (64
inserts at order 2**62, four times), a buggy client with huge orders, orphan floods and database
floods are refused with a clear error before anything changes, and later valid writes are kept.
Run against a replica's group commit on a real SQLite file (both write paths) and the in-process
store, which must refuse the same writes."""

from __future__ import annotations

import types
from pathlib import Path

import pytest

from protocol import ProtocolError, decode
from protocol.keys import Keys
from protocol.vt import VtAcks
from services.vt_store import InprocStore
from services.vt_store.admission import MAX_LEAD_CYCLES, Limits
from services.vt_store.fleet_memory import EPOCH_CYCLES, SequenceView
from services.vt_store.ledger import Ledger
from services.vt_store.persist import Persistence
from services.vt_store.replica import Replica, Write
from services.vt_store.types import ORDER_STRIDE, Delta, Insert, VTId, WriteBatch, vt_id
from services.vt_store.wire import batch_payload, op_wire

KEYS = Keys("cpt")
HUGE = 2**62


def _replica(path: Path, limits: Limits | None = None) -> Replica:
    return Replica("r0", types.SimpleNamespace(keys=KEYS), Persistence(path), limits=limits)  # type: ignore[arg-type]


def _valid(k: int, robot: int) -> WriteBatch:
    actor = f"r{robot}"
    return WriteBatch(
        k=k, actor=actor, inserts=[Insert(vt_id(k, robot, actor), 1.0, 1.0, 1.5, 1.0, 0.5)]
    )


def _freeze(k: int, order0: int, n: int = 64) -> WriteBatch:
    """The attack: n inserts whose orders sort above everything a robot will ever write."""
    return WriteBatch(
        k=k,
        actor="evil",
        inserts=[Insert(VTId(order0 + i, "evil"), 2.0, 2.0, 2.5, 2.0, 9.0) for i in range(n)],
    )


def _commit(rep: Replica, ledger: Ledger, db: str, batch: WriteBatch, capacity: int = 200) -> None:
    """One write by the query path's group commit: raise its refusal, if any."""
    rec = ledger.records(db, batch)
    (err,) = rep.group.commit([Write(db, capacity, rec.k, list(rec.inserts), list(rec.slots))])
    if err is not None:
        raise err


def _ids(rep: Replica, db: str) -> set[VTId]:
    return {v.id for v in rep.dbs[db].entries()}


@pytest.mark.parametrize("k", [0, 5, HUGE // ORDER_STRIDE])
def test_freeze_attack_is_refused_and_later_valid_writes_are_kept(tmp_path: Path, k: int) -> None:
    rep = _replica(tmp_path / "r0.sqlite")
    ledger = Ledger()
    _commit(rep, ledger, "d", _valid(0, 0))
    for _ in range(4):  # the attack as reported: four writes of 64 inserts at order 2**62
        with pytest.raises(ProtocolError) as err:
            _commit(rep, ledger, "d", _freeze(k, HUGE - 64))
        assert err.value.code == "out_of_window"
    kept = {vt_id(0, 0, "r0")}
    for kk in range(1, 300):  # more than N = 200 later valid writes: the window moves on them
        _commit(rep, ledger, "d", _valid(kk, kk % 4))
        kept.add(vt_id(kk, kk % 4, f"r{kk % 4}"))
    window = _ids(rep, "d")
    assert len(window) == 200
    assert window == set(sorted(kept)[-200:])
    assert all(i.origin != "evil" for i in window)
    # The replica restarted from its file holds the same window: nothing refused was persisted.
    rep.persistence.close()
    again = _replica(tmp_path / "r0.sqlite")
    assert _ids(again, "d") == window
    again.persistence.close()


def test_a_write_may_lead_the_clock_by_the_window_and_no_more(tmp_path: Path) -> None:
    rep = _replica(tmp_path / "r0.sqlite")
    ledger = Ledger()
    _commit(rep, ledger, "d", _valid(10, 0))
    with pytest.raises(ProtocolError, match="leads the database's clock"):
        _commit(rep, ledger, "d", _valid(10 + MAX_LEAD_CYCLES + 1, 1))
    _commit(rep, ledger, "d", _valid(10 + MAX_LEAD_CYCLES, 1))  # at the bound: kept
    assert rep.dbs["d"].clock == 10 + MAX_LEAD_CYCLES
    # A new database's clock is 0: a buggy client's first write far ahead is refused too.
    with pytest.raises(ProtocolError) as err:
        _commit(rep, ledger, "fresh", _valid(MAX_LEAD_CYCLES + 1, 0))
    assert err.value.code == "out_of_window"
    assert "fresh" not in rep.dbs  # refused before the database was created
    rep.persistence.close()


def test_an_insert_or_delta_newer_than_its_write_is_refused(tmp_path: Path) -> None:
    rep = _replica(tmp_path / "r0.sqlite")
    ledger = Ledger()
    _commit(rep, ledger, "d", _valid(3, 0))
    future = WriteBatch(k=3, actor="r1", inserts=[Insert(vt_id(4, 1, "r1"), 1, 1, 1, 1, 0.1)])
    with pytest.raises(ProtocolError, match="newer than its write's cycle"):
        _commit(rep, ledger, "d", future)
    delta = WriteBatch(k=3, actor="r1", deltas=[Delta(vt_id(4, 0, "r0"), 0.5)])
    with pytest.raises(ProtocolError, match="newer than its write's cycle"):
        _commit(rep, ledger, "d", delta)
    assert _ids(rep, "d") == {vt_id(3, 0, "r0")}
    rep.persistence.close()


def test_an_insert_the_window_would_drop_at_once_is_refused_not_acknowledged(
    tmp_path: Path,
) -> None:
    rep = _replica(tmp_path / "r0.sqlite")
    ledger = Ledger()
    for k in range(1, 7):
        _commit(rep, ledger, "d", _valid(k, 0), capacity=4)  # k = 1 is evicted: the floor
    assert rep.dbs["d"].floor == vt_id(1, 0, "r0")
    assert min(_ids(rep, "d")) == vt_id(3, 0, "r0")  # 6 is held; folded, it evicts 2
    for old in (_valid(1, 0), _valid(0, 1), _valid(2, 3)):  # at the floor, below, evicted at once
        with pytest.raises(ProtocolError) as err:
            _commit(rep, ledger, "d", old, capacity=4)
        assert err.value.code == "stale"
    _commit(rep, ledger, "d", _valid(5, 0), capacity=4)  # a resend of a kept one: acknowledged
    assert len(_ids(rep, "d")) == 4
    rep.persistence.close()


def test_orphans_are_capped_per_database(tmp_path: Path) -> None:
    rep = _replica(tmp_path / "r0.sqlite", Limits(max_orphans=2048))
    ledger = Ledger()
    _commit(rep, ledger, "d", _valid(0, 0))

    def orphans(k: int, first: int) -> WriteBatch:
        ids = [VTId(o, "ghost") for o in range(first, first + 1024)]
        return WriteBatch(k=k, actor="evil", deltas=[Delta(i, 1.0) for i in ids])

    _commit(rep, ledger, "d", orphans(1, 0))  # 1024 VT ids the database has never seen
    _commit(rep, ledger, "d", orphans(2, 1024))  # 2048: at the cap
    with pytest.raises(ProtocolError) as err:
        _commit(rep, ledger, "d", orphans(3, 2048))
    assert err.value.code == "too_many_orphans"
    rep.dbs["d"].fold(10)
    assert rep.dbs["d"].stats()["orphans"] == 2048
    # Deltas to VTs it holds are still taken.
    _commit(rep, ledger, "d", WriteBatch(k=4, actor="r1", deltas=[Delta(vt_id(0, 0, "r0"), 0.25)]))
    rep.persistence.close()


def test_databases_are_capped_per_replica(tmp_path: Path) -> None:
    rep = _replica(tmp_path / "r0.sqlite", Limits(max_databases=3))
    ledger = Ledger()
    for name in ("a", "b", "c"):
        _commit(rep, ledger, name, _valid(0, 0))
    with pytest.raises(ProtocolError) as err:
        _commit(rep, ledger, "d", _valid(0, 0))
    assert err.value.code == "too_many_databases"
    _commit(rep, ledger, "a", _valid(1, 0))  # the databases it holds go on
    assert sorted(rep.dbs) == ["a", "b", "c"]
    rep.persistence.close()


def test_the_batch_path_acknowledges_only_what_it_keeps(tmp_path: Path) -> None:
    rep = _replica(tmp_path / "r0.sqlite")
    ledger = Ledger()
    good = [ledger.records("d", _valid(0, i)) for i in range(2)]
    evil = [ledger.records("d", _freeze(0, HUGE - 64)) for _ in range(4)]
    payload = batch_payload("d", "wX", 200, [op_wire(r) for r in (*evil, *good)])
    acks = rep.group.commit_batches([(KEYS.vt_batch("d", "wX"), payload)])
    (msg,) = (decode(p, [VtAcks]) for _, p in acks)
    assert {(w.actor, w.seq) for w in msg.writes} == {(r.actor, r.seq) for r in good}
    assert _ids(rep, "d") == {vt_id(0, 0, "r0"), vt_id(0, 1, "r1")}
    rep.persistence.close()


def test_the_in_process_store_refuses_the_same_writes() -> None:
    store = InprocStore()
    store.write("d", _valid(0, 0))
    with pytest.raises(ProtocolError, match="out_of_window"):
        store.write("d", _freeze(0, HUGE - 64))
    with pytest.raises(ProtocolError, match="out_of_window"):
        store.write("d", _valid(MAX_LEAD_CYCLES + 1, 1))
    store.write("d", _valid(1, 1))  # the refused ones did not count in the ledger either
    assert [v.id for v in store.dump("d")] == [vt_id(0, 0, "r0"), vt_id(1, 1, "r1")]


def test_fleet_memory_sequences_fit_the_window() -> None:
    """Run i of a sequence writes at i * EPOCH_CYCLES + k: a database may see its first write in
    any run (a robot's own, in the run of its first Track-Out) or none for many runs, and still
    takes the writes; a write far into an epoch is refused."""
    store = InprocStore()
    for index in (0, 1, 7, 9):
        view = SequenceView(store, index)
        for k in (0, 1199):
            view.write("mem", _valid(k, 0))
    assert store.database("mem").clock == 9 * EPOCH_CYCLES + 1199
    SequenceView(store, 9).write("late", _valid(5, 0))  # a fresh database in a sequence's last run
    with pytest.raises(ProtocolError, match="out_of_window"):
        SequenceView(store, 3).write("far", _valid(MAX_LEAD_CYCLES + 1, 0))
