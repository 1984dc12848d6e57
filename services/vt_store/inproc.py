"""The in-process VT store: the ``StoreClient`` for VTF's private databases and fast batch runs.

    store = InprocStore()                     # every database: N = 200 (design §3.6)
    store = InprocStore(capacity=N)           # another default N
    store.create("run7-r0", capacity=N)       # or per database, before its first use
    vts = store.near("run7-r0", x, y, d_th, k=k)
    store.write("run7-r0", WriteBatch(k=k, actor="r0", inserts=[...], deltas=[...]))

Databases are created on first use. The lock-step snapshot rule holds as on the bus: a read of
cycle k sees exactly the writes of cycles before k.
"""

from __future__ import annotations

from services.vt_store.admission import Limits, check_kept, check_window
from services.vt_store.core import DEFAULT_CAPACITY, Database, InsertRec, SlotRec
from services.vt_store.ledger import Ledger, check_batch
from services.vt_store.spatial import DEFAULT_CELL_M
from services.vt_store.types import VT, WriteBatch


class InprocStore:
    """Named databases in this process; implements ``StoreClient``."""

    def __init__(
        self,
        capacity: int = DEFAULT_CAPACITY,
        *,
        cell_m: float = DEFAULT_CELL_M,
        limits: Limits | None = None,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._cell_m = cell_m
        self._dbs: dict[str, Database] = {}
        self._ledger = Ledger()
        self.limits = limits or Limits()

    def create(self, db: str, capacity: int | None = None) -> Database:
        """Create ``db`` with its own N (or return it if it exists with the same N)."""
        n = self.capacity if capacity is None else capacity
        have = self._dbs.get(db)
        if have is not None:
            if have.capacity != n:
                raise ValueError(f"database {db!r} exists with capacity {have.capacity}, not {n}")
            return have
        new = Database(db, n, cell_m=self._cell_m)
        self._dbs[db] = new
        return new

    def database(self, db: str) -> Database:
        return self._dbs.get(db) or self.create(db)

    def near(self, db: str, x: float, y: float, r: float, *, k: int) -> list[VT]:
        return self.database(db).near(x, y, r, k=k)

    def write(self, db: str, batch: WriteBatch) -> None:
        # The replicas' admission rules (services/vt_store/admission.py), so that a write is
        # refused alike in either wiring, before the ledger counts it or anything changes.
        check_batch(batch)
        inserts = [InsertRec(i.id, batch.k, i.sx, i.sy, i.ex, i.ey, i.q0) for i in batch.inserts]
        named = [SlotRec(d.id, batch.actor, 0, batch.k, 0.0) for d in batch.deltas]
        check_window(self._dbs.get(db), db, batch.k, inserts, named, self.limits)
        target = self.database(db)
        target.fold(batch.k)  # every read of the cycles before k is done (as in a replica)
        check_kept(target, inserts, named, self.limits)
        rec = self._ledger.records(db, batch)  # raises before anything changes
        target.apply(rec.inserts, rec.slots)

    def databases(self) -> list[str]:
        return sorted(self._dbs)

    def digest(self, db: str) -> str:
        return self.database(db).digest()

    def stats(self, db: str) -> dict[str, object]:
        return self.database(db).stats()

    def dump(self, db: str) -> list[VT]:
        return self.database(db).entries()
