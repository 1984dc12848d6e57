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

from services.vt_store.core import DEFAULT_CAPACITY, Database
from services.vt_store.ledger import Ledger
from services.vt_store.spatial import DEFAULT_CELL_M
from services.vt_store.types import VT, WriteBatch


class InprocStore:
    """Named databases in this process; implements ``StoreClient``."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY, *, cell_m: float = DEFAULT_CELL_M) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._cell_m = cell_m
        self._dbs: dict[str, Database] = {}
        self._ledger = Ledger()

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
        rec = self._ledger.records(db, batch)  # raises before anything changes
        target = self.database(db)
        target.fold(batch.k)  # every read of the cycles before k is done (as in a replica)
        target.apply(rec.inserts, rec.slots)

    def databases(self) -> list[str]:
        return sorted(self._dbs)

    def digest(self, db: str) -> str:
        return self.database(db).digest()

    def stats(self, db: str) -> dict[str, object]:
        return self.database(db).stats()

    def dump(self, db: str) -> list[VT]:
        return self.database(db).entries()
