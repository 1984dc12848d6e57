"""SQLite (WAL) persistence of a replica's databases: every record it acknowledged, durably.

Tables hold the CRDT's records, so replaying them is the merge itself and idempotent:

- ``dbs(name, capacity, floor_order, floor_origin)``
- ``inserts(db, ord, origin, k, sx, sy, ex, ey, q0)``, one row per VT id
- ``slots(db, ord, origin, actor, seq, k, partial)``, one row per (VT, actor, seq) still needed: the
  held history a snapshot read may need; a row is deleted once a newer record of the same (VT,
  actor) is visible, and with its VT when that is evicted.

``synchronous=NORMAL`` in WAL mode survives a crash of the process (``kill -9``) after commit; an OS
crash may lose the last commits, which anti-entropy refills from the other replicas. Each group of
writes is one transaction, committed before any of its acknowledgements leaves the replica.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable
from pathlib import Path

from services.runtime.files import follow_umask
from services.vt_store.core import Changes, Database, InsertRec, SlotRec
from services.vt_store.spatial import DEFAULT_CELL_M
from services.vt_store.types import VTId

_SCHEMA = """
CREATE TABLE IF NOT EXISTS dbs (
    name TEXT PRIMARY KEY, capacity INTEGER NOT NULL, floor_order INTEGER, floor_origin TEXT
);
CREATE TABLE IF NOT EXISTS inserts (
    db TEXT NOT NULL, ord INTEGER NOT NULL, origin TEXT NOT NULL, k INTEGER NOT NULL,
    sx REAL NOT NULL, sy REAL NOT NULL, ex REAL NOT NULL, ey REAL NOT NULL, q0 REAL NOT NULL,
    ctx TEXT NOT NULL DEFAULT '',
    PRIMARY KEY (db, ord, origin)
);
CREATE TABLE IF NOT EXISTS slots (
    db TEXT NOT NULL, ord INTEGER NOT NULL, origin TEXT NOT NULL, actor TEXT NOT NULL,
    seq INTEGER NOT NULL, k INTEGER NOT NULL, partial REAL NOT NULL,
    PRIMARY KEY (db, ord, origin, actor, seq)
);
"""


class Persistence:
    """One replica's SQLite file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self._conn.execute("PRAGMA journal_mode=WAL")
        follow_umask(self.path)  # a secured deployment's file stays private
        self._conn.execute("PRAGMA synchronous=NORMAL")
        self._conn.executescript(_SCHEMA)
        columns = {row[1] for row in self._conn.execute("PRAGMA table_info(inserts)")}
        if "ctx" not in columns:  # a file written before VTs had a context (design §6.3)
            self._conn.execute("ALTER TABLE inserts ADD COLUMN ctx TEXT NOT NULL DEFAULT ''")

    def close(self) -> None:
        self._conn.close()

    def load(self, cell_m: float = DEFAULT_CELL_M) -> dict[str, Database]:
        """Every database as a core, its records held until the first read folds them."""
        out: dict[str, Database] = {}
        c = self._conn
        for name, capacity, f_order, f_origin in c.execute("SELECT * FROM dbs ORDER BY name"):
            db = Database(name, capacity, cell_m=cell_m)
            if f_order is not None:
                db.apply_floor(VTId(f_order, f_origin))
            inserts = [
                InsertRec(VTId(o, org), k, sx, sy, ex, ey, q0, _ctx_from_text(ctx))
                for o, org, k, sx, sy, ex, ey, q0, ctx in c.execute(
                    "SELECT ord, origin, k, sx, sy, ex, ey, q0, ctx FROM inserts WHERE db=?",
                    (name,),
                )
            ]
            slots = [
                SlotRec(VTId(o, org), actor, seq, k, p)
                for o, org, actor, seq, k, p in c.execute(
                    "SELECT ord, origin, actor, seq, k, partial FROM slots WHERE db=?", (name,)
                )
            ]
            db.apply(inserts, slots)
            out[name] = db
        return out

    def begin(self) -> None:
        self._conn.execute("BEGIN")

    def commit(self) -> None:
        self._conn.execute("COMMIT")

    def rollback(self) -> None:
        if self._conn.in_transaction:
            self._conn.execute("ROLLBACK")

    def ensure_db(self, name: str, capacity: int) -> None:
        self._conn.execute(
            "INSERT OR IGNORE INTO dbs (name, capacity) VALUES (?, ?)", (name, capacity)
        )

    def add(self, db: str, inserts: Iterable[InsertRec], slots: Iterable[SlotRec]) -> None:
        c = self._conn
        c.executemany(
            "INSERT OR IGNORE INTO inserts (db, ord, origin, k, sx, sy, ex, ey, q0, ctx) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [
                (db, r.id.order, r.id.origin, r.k, r.sx, r.sy, r.ex, r.ey, r.q0, _ctx_text(r.ctx))
                for r in inserts
            ],
        )
        c.executemany(
            "INSERT OR IGNORE INTO slots VALUES (?, ?, ?, ?, ?, ?, ?)",
            [(db, s.id.order, s.id.origin, s.actor, s.seq, s.k, s.partial) for s in slots],
        )

    def record_changes(self, db: str, changes: Changes) -> None:
        """Delete what a merge made obsolete: evicted VTs, slot records a newer one replaced."""
        if changes.evicted:
            self.evict(db, changes.floor)
        if changes.superseded:
            self._conn.executemany(
                "DELETE FROM slots WHERE db=? AND ord=? AND origin=? AND actor=? AND seq=?",
                [(db, i.order, i.origin, actor, seq) for i, actor, seq in changes.superseded],
            )

    def evict(self, db: str, floor: VTId | None) -> None:
        """Forget every record at or below the floor (ids compare as (order, origin))."""
        if floor is None:
            return
        c = self._conn
        c.execute(
            "UPDATE dbs SET floor_order=?, floor_origin=? WHERE name=?",
            (floor.order, floor.origin, db),
        )
        below = "db=? AND (ord < ? OR (ord = ? AND origin <= ?))"
        args = (db, floor.order, floor.order, floor.origin)
        c.execute(f"DELETE FROM inserts WHERE {below}", args)
        c.execute(f"DELETE FROM slots WHERE {below}", args)


def _ctx_text(ctx: tuple[float, ...]) -> str:
    return " ".join(float(c).hex() for c in ctx)  # exact, like the REAL columns


def _ctx_from_text(text: str) -> tuple[float, ...]:
    return tuple(float.fromhex(t) for t in text.split())
