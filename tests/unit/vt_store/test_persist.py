"""SQLite persistence: a reloaded replica holds the same state; obsolete rows are deleted."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from services.vt_store import Delta, Insert, WriteBatch, vt_id
from services.vt_store.core import Database
from services.vt_store.ledger import Ledger
from services.vt_store.persist import Persistence


def _write(p: Persistence, db: Database, ledger: Ledger, batch: WriteBatch) -> None:
    rec = ledger.records(db.name, batch)
    p.begin()
    p.ensure_db(db.name, db.capacity)
    changes = db.apply(rec.inserts, rec.slots)
    p.add(db.name, rec.inserts, rec.slots)
    p.record_changes(db.name, changes)
    p.commit()


def _rows(path: Path, table: str) -> int:
    with sqlite3.connect(path) as c:
        return int(c.execute(f"SELECT count(*) FROM {table}").fetchone()[0])


def test_reload_gives_the_same_state_and_snapshot_reads(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    p = Persistence(path)
    db = Database("d", 3)
    ledger = Ledger()
    for k in range(6):
        ins = Insert(vt_id(k, 0, "r0"), k * 0.1, 0.0, 1.0, 0.0, 1.0)
        deltas = [Delta(vt_id(k - 1, 0, "r0"), 0.5)] if k else []
        _write(p, db, ledger, WriteBatch(k=k, actor="r0", inserts=[ins], deltas=deltas))
        changes = db.fold(k)
        p.begin()
        p.record_changes("d", changes)
        p.commit()
    p.close()

    again = Persistence(path).load()["d"]
    assert again.digest() == db.digest()
    assert again.near(0, 0, 9, k=5) == db.near(0, 0, 9, k=5)
    assert again.near(0, 0, 9, k=6) == db.near(0, 0, 9, k=6)


def test_evicted_and_superseded_rows_are_deleted(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    p = Persistence(path)
    db = Database("d", 2)
    ledger = Ledger()
    vid = vt_id(0, 0, "r0")
    _write(p, db, ledger, WriteBatch(k=0, actor="r0", inserts=[Insert(vid, 0, 0, 1, 0, 1.0)]))
    for k in range(1, 5):
        _write(p, db, ledger, WriteBatch(k=k, actor="r1", deltas=[Delta(vid, 0.25)]))
    assert _rows(path, "slots") == 4  # held: a read of cycle 2 still needs the record of cycle 1
    changes = db.fold(5)
    p.begin()
    p.record_changes("d", changes)
    p.commit()
    assert _rows(path, "slots") == 1
    for k in range(5, 8):
        ins = Insert(vt_id(k, 0, "r0"), 0, 0, 1, 0, 1.0)
        _write(p, db, ledger, WriteBatch(k=k, actor="r0", inserts=[ins]))
    changes = db.fold(9)
    p.begin()
    p.record_changes("d", changes)
    p.commit()
    assert _rows(path, "inserts") == 2
    assert _rows(path, "slots") == 0
    assert Persistence(path).load()["d"].digest() == db.digest()
