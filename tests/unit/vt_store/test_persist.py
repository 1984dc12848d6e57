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


def test_a_vt_context_survives_a_reload_exactly(tmp_path: Path) -> None:
    path = tmp_path / "ctx.sqlite"
    p = Persistence(path)
    db = Database("d", 10)
    ctx = (0.1, -1.0 / 3.0, 5.0)
    ins = Insert(vt_id(1, 0, "r0"), 0.5, 0.5, 0.7, 0.5, 1.0, ctx=ctx)
    _write(p, db, Ledger(), WriteBatch(k=1, actor="r0", inserts=[ins]))
    digest = db.digest()
    p.close()
    back = Persistence(path).load()["d"]
    assert back.digest() == digest
    assert [v.ctx for v in back.near(0.5, 0.5, 1.0, k=2)] == [ctx]


def test_a_file_written_before_contexts_existed_is_migrated(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    with sqlite3.connect(path) as c:
        c.executescript(
            "CREATE TABLE dbs (name TEXT PRIMARY KEY, capacity INTEGER NOT NULL, "
            "floor_order INTEGER, floor_origin TEXT);"
            "CREATE TABLE inserts (db TEXT NOT NULL, ord INTEGER NOT NULL, origin TEXT NOT NULL,"
            " k INTEGER NOT NULL, sx REAL NOT NULL, sy REAL NOT NULL, ex REAL NOT NULL,"
            " ey REAL NOT NULL, q0 REAL NOT NULL, PRIMARY KEY (db, ord, origin));"
            "INSERT INTO dbs VALUES ('d', 5, NULL, NULL);"
            "INSERT INTO inserts VALUES ('d', 4096, 'r0', 1, 1.0, 1.0, 1.2, 1.0, 2.0);"
        )
    (vt,) = Persistence(path).load()["d"].near(1.0, 1.0, 0.5, k=5)
    assert (vt.q, vt.ctx) == (2.0, ())
