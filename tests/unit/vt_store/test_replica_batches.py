"""A replica's group commit of write batches (``Replica.group.commit_batches``), on a real SQLite file:
every write an acknowledgement lists is committed (another connection sees it) when the
acknowledgement is handed out; refused writes get none; the batch path stores exactly what
the single-write path stores."""

from __future__ import annotations

import sqlite3
import types
from pathlib import Path

from protocol import decode
from protocol.keys import Keys
from protocol.vt import VtAcks
from services.vt_store.ledger import Ledger, Records
from services.vt_store.persist import Persistence
from services.vt_store.replica import Replica, Write
from services.vt_store.types import Delta, Insert, WriteBatch, vt_id
from services.vt_store.wire import batch_payload, op_wire, write_message

KEYS = Keys("cpt")


def _replica(path: Path) -> Replica:
    # The batch commit needs no session: only the keys, to parse and address.
    return Replica("r0", types.SimpleNamespace(keys=KEYS), Persistence(path))  # type: ignore[arg-type]


def _writes(ledger: Ledger, db: str, cycles: int, robots: int) -> list[list[Records]]:
    out = []
    for k in range(cycles):
        cycle = []
        for i in range(robots):
            actor = f"r{i}"
            vid = vt_id(k, i, actor)
            deltas = [Delta(vt_id(k - 1, i, actor), 0.25), Delta(vid, -0.5)] if k else []
            batch = WriteBatch(
                k=k, actor=actor, inserts=[Insert(vid, 1.0 + i, 2.0, 1.5, 2.0, 0.1)], deltas=deltas
            )
            cycle.append(ledger.records(db, batch))
        out.append(cycle)
    return out


def _sample(db: str, writer: str, recs: list[Records], capacity: int = 200) -> tuple[str, bytes]:
    ops = [op_wire(r) for r in recs]
    return KEYS.vt_batch(db, writer), batch_payload(db, writer, capacity, ops)


def _committed(path: Path, db: str) -> set[tuple[str, int]]:
    """(actor, seq) of every slot row another connection sees: committed, not merely written."""
    with sqlite3.connect(path) as other:
        rows = other.execute("SELECT DISTINCT actor, seq FROM slots WHERE db=?", (db,)).fetchall()
    return {(a, s) for a, s in rows}


def test_every_acknowledged_write_is_committed_when_the_ack_is_handed_out(tmp_path: Path) -> None:
    path = tmp_path / "r0.sqlite"
    rep = _replica(path)
    ledger = Ledger("e1")
    cycles = _writes(ledger, "d", cycles=6, robots=4)
    acked: set[tuple[str, int]] = set()
    for k, cycle in enumerate(cycles):
        if k == 0:
            continue  # cycle 0 writes no deltas: no slot rows to look for
        samples = [_sample("d", "wA", cycle[:2]), _sample("d", "wB", cycle[2:])]
        acks = rep.group.commit_batches(samples)
        assert {key for key, _ in acks} == {KEYS.vt_acks("d", "wA"), KEYS.vt_acks("d", "wB")}
        visible = _committed(path, "d")
        for _, payload in acks:
            msg = decode(payload, [VtAcks])
            assert (msg.db, msg.replica) == ("d", "r0")
            ids = {(w.actor, w.seq) for w in msg.writes}
            assert ids <= visible, f"acknowledged but not committed: {ids - visible}"
            acked |= ids
        assert not rep.persistence._conn.in_transaction
    assert len(acked) == 5 * 4
    rep.persistence.close()


def test_refused_and_bad_batches_get_no_ack_and_change_nothing(tmp_path: Path) -> None:
    rep = _replica(tmp_path / "r0.sqlite")
    ledger = Ledger("e1")
    (cycle,) = _writes(ledger, "d", cycles=1, robots=3)
    assert rep.group.commit_batches([_sample("d", "wA", cycle[:1])])  # creates d with N = 200
    bad_capacity = _sample("d", "wA", cycle[1:2], capacity=7)  # d has N = 200
    wrong_key = (KEYS.vt_batch("other", "wA"), _sample("d", "wA", cycle[2:])[1])
    garbage = (KEYS.vt_batch("d", "wA"), b"\x93\x01")
    wrong_writer = (KEYS.vt_batch("d", "wZ"), _sample("d", "wA", cycle[2:])[1])
    before = rep.digest("d")
    assert rep.group.commit_batches([bad_capacity, wrong_key, garbage, wrong_writer]) == []
    assert rep.digest("d") == before
    assert rep.counters["bad_ops"] == 3
    # A good write beside a refused one in the same batch: only the good one is acknowledged.
    mixed = rep.group.commit_batches([_sample("d", "wA", cycle[2:]), bad_capacity])
    (ack,) = [decode(p, [VtAcks]) for _, p in mixed]
    assert [(w.actor, w.seq) for w in ack.writes] == [(cycle[2].actor, cycle[2].seq)]
    rep.persistence.close()


def test_batch_path_stores_what_single_writes_store(tmp_path: Path) -> None:
    ledger = Ledger("e1")
    cycles = _writes(ledger, "d", cycles=30, robots=5)  # N = 20 below: evictions happen
    single = _replica(tmp_path / "single.sqlite")
    batched = _replica(tmp_path / "batch.sqlite")
    for cycle in cycles:
        single.group.commit([Write.of(write_message(r, 20)) for r in cycle])
        batched.group.commit_batches(
            [_sample("d", "wA", cycle[:3], 20), _sample("d", "wB", cycle[3:], 20)]
        )
    assert single.digest("d") == batched.digest("d")
    assert single.dbs["d"].floor is not None  # the window did slide
    tables = ("dbs", "inserts", "slots")
    for t in tables:
        a = sorted(single.persistence._conn.execute(f"SELECT * FROM {t}").fetchall())
        b = sorted(batched.persistence._conn.execute(f"SELECT * FROM {t}").fetchall())
        assert a == b, t
    reloaded = Persistence(tmp_path / "batch.sqlite").load()
    assert reloaded["d"].digest() == single.digest("d")
    single.persistence.close()
    batched.persistence.close()
