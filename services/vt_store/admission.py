"""Which writes a VT database admits: bounds that keep one client from freezing or bloating it.

The FIFO window keeps the N largest ids (design §7.2), and the ids' order keys are chosen by the
writers. Unbounded, one writer could insert VTs at order 2**62: every later VT would sort below them
and be evicted at once, acknowledged and then silently dropped, and the database would stay frozen
for good. A replica therefore checks every write, before it applies anything of it, against the
database's own clock (``Database.clock``: the largest cycle of any record it accepted) and refuses
it with a ``ProtocolError`` (an ``ErrorReply`` to the writer) when:

- its cycle ``k`` leads ``max(clock, epoch start)`` by more than ``max_lead_cycles``
  (``out_of_window``), the epoch start being ``k``'s own fleet-memory epoch,
  ``k - k % EPOCH_CYCLES`` for the ``MAX_SEQUENCE_RUNS`` epochs a sequence may use
  (services/vt_store/fleet_memory.py), else 0: run i of a ``--sequence`` writes
  at cycles ``i * EPOCH_CYCLES + k``, and a database may see its first write in any run of it
  (a robot's own database in the run of its first Track-Out), so a write may open a later
  epoch, but not reach far into one. The default lead is half an epoch (2**19 cycles, three
  days at 0.5 s), the longest run a sequence may hold (``check_run_length``). Robots on wall clocks
  skew by a few cycles, far inside it. A new database's clock is 0;
- an insert's order is newer than its write's cycle, ``order // ORDER_STRIDE > k``, or a partial
  names such a VT (``out_of_window``): the agents write ``order = k * ORDER_STRIDE + robot`` in
  the cycle k of the write (services/vt_store/types.py), and a delta names a VT read before;
- an insert would not be kept: at or below the floor, or below the smallest id of a full window
  (``stale``): *acknowledged* means kept in the window, never acknowledged and then dropped;
- it would raise the database's orphans (slots naming a VT whose insert was not seen) above
  ``max_orphans`` (``too_many_orphans``);
- it would create a database beyond ``max_databases`` (``too_many_databases``), checked where
  databases are created (services/vt_store/group_commit.py).

What the bounds cannot stop: a writer allowed on a database can still write inserts whose cycle
leads by up to ``max_lead_cycles`` and so push the others' VTs out of the window early (they are
then refused as ``stale``, never acknowledged and lost); docs/deploy.md's threat model says so.
Records pulled from peer replicas (anti-entropy) are not re-checked: replicas trust each other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from protocol import ErrorCode, ProtocolError
from services.vt_store.core import Database, InsertRec, SlotRec
from services.vt_store.fleet_memory import EPOCH_CYCLES, MAX_SEQUENCE_RUNS, RUN_CYCLES_MAX
from services.vt_store.types import ORDER_STRIDE

# A write's cycle may lead its database's clock, or its own epoch's start, by this much.
MAX_LEAD_CYCLES = RUN_CYCLES_MAX
MAX_ORPHANS = 4096  # orphan VT ids per database; a run's orphans are a handful (a reordered write)
# Databases per replica: every one costs its digest publication every 2 s (docs/vt_store.md);
# a campaign opens one per cVTF run (or per fleet-memory sequence).
MAX_DATABASES = 4096


@dataclass(frozen=True, slots=True)
class Limits:
    max_lead_cycles: int = MAX_LEAD_CYCLES
    max_orphans: int = MAX_ORPHANS
    max_databases: int = MAX_DATABASES


def check_window(
    db: Database | None,
    name: str,
    k: int,
    inserts: Sequence[InsertRec],
    slots: Sequence[SlotRec],
    limits: Limits,
) -> None:
    """Refuse a write whose cycle or ids lie outside the database's window (before any fold)."""
    clock = 0 if db is None else db.clock
    epoch = k - k % EPOCH_CYCLES if k < MAX_SEQUENCE_RUNS * EPOCH_CYCLES else 0
    if k > max(clock, epoch) + limits.max_lead_cycles:
        raise ProtocolError(
            ErrorCode.OUT_OF_WINDOW,
            f"database {name!r}: a write of cycle {k} leads the database's clock ({clock}) and "
            f"its epoch's start ({epoch}) by more than {limits.max_lead_cycles} cycles",
        )
    for rec in inserts:
        if rec.id.order // ORDER_STRIDE > k:
            raise ProtocolError(
                ErrorCode.OUT_OF_WINDOW,
                f"database {name!r}: insert {rec.id.order}:{rec.id.origin} is newer than its "
                f"write's cycle {k} (order // {ORDER_STRIDE} must be <= k)",
            )
    for srec in slots:
        if srec.id.order // ORDER_STRIDE > k:
            raise ProtocolError(
                ErrorCode.OUT_OF_WINDOW,
                f"database {name!r}: a partial names VT {srec.id.order}:{srec.id.origin}, newer "
                f"than its write's cycle {k}",
            )


def check_kept(
    db: Database, inserts: Sequence[InsertRec], slots: Sequence[SlotRec], limits: Limits
) -> None:
    """Refuse a write whose inserts would be dropped at once or that would flood the orphans.

    Called after the write's fold (the state its records join), before it is applied."""
    floor = db.floor
    lowest = db.lowest_kept()
    for rec in inserts:
        if floor is not None and rec.id <= floor:
            raise ProtocolError(
                ErrorCode.STALE,
                f"database {db.name!r}: insert {rec.id.order}:{rec.id.origin} is at or below the "
                f"window's floor {floor.order}:{floor.origin} (already evicted VTs are older)",
            )
        if lowest is not None and rec.id < lowest and not db.knows(rec.id):
            raise ProtocolError(
                ErrorCode.STALE,
                f"database {db.name!r}: insert {rec.id.order}:{rec.id.origin} is older than every "
                f"VT of its full window (the oldest is {lowest.order}:{lowest.origin}); it would "
                "be evicted at once",
            )
    if not slots:
        return
    new = {s.id for s in slots} - {r.id for r in inserts}
    new = {i for i in new if (floor is None or i > floor) and not db.knows(i)}
    if new and db.orphan_count + len(new) > limits.max_orphans:
        raise ProtocolError(
            ErrorCode.TOO_MANY_ORPHANS,
            f"database {db.name!r}: this write names {len(new)} VTs the database has no insert "
            f"of; with its {db.orphan_count} such VTs that passes the cap of {limits.max_orphans}",
        )
