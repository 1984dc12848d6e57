"""The batch path against a model: a client's Batcher, replicas that group-commit and acknowledge
(services/vt_store/batching.py), over a network that loses, duplicates and reorders messages,
with replicas crashing (losing what they had not committed) and coming back.

Checked: a write is done only once the replicas counted have it in their WAL (committed), with
as many as asked for; a write no replica accepts ends refused, never done; after the network
heals every write ends (a lost batch or a lost ack of a batch never loses a write)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from protocol import decode, encode
from protocol.codec import decode_strict
from protocol.vt import VtAcks, VtOp, VtWriteBatch, VtWriteId
from services.misuse import Misuse
from services.vt_store.batching import Batcher, Key, PublishBatch, WriteId, acks_for
from services.vt_store.ledger import Ledger, Records
from services.vt_store.quorum import Done, Query, Refused, Unavailable, WaitReplicas, enough
from services.vt_store.types import Delta, Insert, WriteBatch, vt_id
from services.vt_store.wire import (
    acks_payload,
    batch_payload,
    batch_writes,
    op_wire,
    write_message,
    write_records,
)

REPLICAS = ("r0", "r1", "r2")
RESEND_S = 0.5
WAIT_S = 3.0
DB = "d"
WRITER = "w1"


class BatchPathVsModel(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.now = 0.0
        self.up: set[str] = set(REPLICAS)  # running and caught up (holding a live token)
        self.wal: dict[str, set[WriteId]] = {r: set() for r in REPLICAS}  # committed
        self.inbox: dict[str, list[tuple[str, tuple[WriteId, ...]]]] = {r: [] for r in REPLICAS}
        self.net: list[tuple[str, str, tuple[WriteId, ...]]] = []  # (to, from, ids) in flight
        self.poisoned: set[WriteId] = set()  # writes every replica refuses
        self.state: dict[WriteId, str] = {}  # published | querying | done | refused | unavailable
        self.next_seq = 0

    @initialize(acks=st.sampled_from([None, 1, 2, 3]), max_writes=st.sampled_from([1, 2, 64]))
    def start(self, acks: int | None, max_writes: int) -> None:
        self.acks = acks
        self.b = Batcher(acks, RESEND_S, WAIT_S, max_writes=max_writes, max_records=8)

    # -- the client ---------------------------------------------------------------------------
    @rule(n=st.integers(1, 4), records=st.integers(1, 5), poisoned=st.booleans())
    def robots_write(self, n: int, records: int, poisoned: bool) -> None:
        for i in range(n):
            self.next_seq += 1
            wid = (f"a{i}", self.next_seq)
            self.b.submit(DB, wid, records, self.now)
            self.state[wid] = "published"
            if poisoned and i == 0:
                self.poisoned.add(wid)

    @rule()
    def flush(self) -> None:
        batches = self.b.flush()
        sent = [wid for pb in batches for wid in pb.ids]
        assert len(sent) == len(set(sent)), "a write went out twice in one flush"
        for pb in batches:
            assert isinstance(pb, PublishBatch)
            assert pb.db == DB
            assert 1 <= len(pb.ids) <= self.b.max_writes
            for r in self.up:  # pub/sub reaches the replicas running now
                self.net.append((r, WRITER, pb.ids))

    def _judge(self, results: list[tuple[Key, object]]) -> None:
        for (db, actor, seq), action in results:
            wid = (actor, seq)
            assert db == DB
            assert self.state[wid] in ("published", "querying"), f"{wid}: {action} when over"
            if isinstance(action, Done):
                for r in action.acked:
                    assert wid in self.wal[r], f"{wid} acknowledged by {r} before its commit"
                assert wid not in self.poisoned, f"a refused write {wid} counted as done"
                assert enough(self.acks, action.acked, self.up) or (
                    self.acks is None and self.up <= action.acked
                )
                self._over(wid, "done")
            elif isinstance(action, Query):
                self.state[wid] = "querying"
            elif isinstance(action, Refused):
                assert wid in self.poisoned
                self._over(wid, "refused")
            elif isinstance(action, Unavailable):
                self._over(wid, "unavailable")
            else:
                assert isinstance(action, WaitReplicas)

    def _over(self, wid: WriteId, how: str) -> None:
        self.state[wid] = how
        self.b.forget((DB, *wid))

    @rule(dt=st.sampled_from([0.1, 0.3, 0.6]))
    def time_passes(self, dt: float) -> None:
        self.now += dt
        self._judge(self.b.timer(self.up, self.now))
        deadline = self.b.next_deadline_s()
        assert deadline is None or deadline > self.now

    @rule(data=st.data())
    @precondition(lambda self: any(s == "querying" for s in self.state.values()))
    def query_round(self, data: st.DataObject) -> None:
        """One write's query on its own: each running replica commits it (or refuses it) and
        its reply may be lost."""
        wid = data.draw(
            st.sampled_from(sorted(w for w, s in self.state.items() if s == "querying"))
        )
        q = self.b.quorum((DB, *wid))
        for r in sorted(self.up):
            if wid in self.poisoned:
                if data.draw(st.booleans()):
                    self._judge([((DB, *wid), a) for a in q.refused("capacity_mismatch", "x")])
                continue
            self.wal[r].add(wid)
            if data.draw(st.booleans()):  # the reply arrives
                self._judge([((DB, *wid), a) for a in q.ack(r, self.up, self.now)])
        if self.state[wid] == "querying":
            self._judge([((DB, *wid), a) for a in q.query_done(self.up, self.now)])

    # -- the network --------------------------------------------------------------------------
    @rule(data=st.data())
    @precondition(lambda self: self.net)
    def deliver(self, data: st.DataObject) -> None:
        i = data.draw(st.integers(0, len(self.net) - 1))  # any message: reordering
        to, sender, ids = self.net.pop(i)
        if to == WRITER:  # an ack from replica ``sender``
            self._judge(self.b.acks(DB, sender, ids, self.up, self.now))
        elif to in self.up:
            self.inbox[to].append((sender, ids))

    @rule(data=st.data())
    @precondition(lambda self: self.net)
    def lose(self, data: st.DataObject) -> None:
        self.net.pop(data.draw(st.integers(0, len(self.net) - 1)))

    @rule(data=st.data())
    @precondition(lambda self: self.net)
    def duplicate(self, data: st.DataObject) -> None:
        self.net.append(self.net[data.draw(st.integers(0, len(self.net) - 1))])

    # -- the replicas -------------------------------------------------------------------------
    @rule(r=st.sampled_from(REPLICAS))
    def replica_commits(self, r: str) -> None:
        """A group commit of everything received: WAL first, then one ack per (db, writer)."""
        if r not in self.up or not self.inbox[r]:
            return
        writes = [(DB, sender, wid) for sender, ids in self.inbox[r] for wid in ids]
        self.inbox[r] = []
        verdicts = [wid not in self.poisoned for _, _, wid in writes]
        for (_, _, wid), ok in zip(writes, verdicts, strict=True):
            if ok:
                self.wal[r].add(wid)  # committed
        for db, writer, ids in acks_for(writes, verdicts, max_ids=3):
            assert (db, writer) == (DB, WRITER)
            assert 1 <= len(ids) <= 3
            self.net.append((writer, r, ids))

    @rule(r=st.sampled_from(REPLICAS))
    def replica_crashes(self, r: str) -> None:
        self.up.discard(r)
        self.inbox[r] = []  # received, never committed: lost with the process

    @rule(r=st.sampled_from(REPLICAS))
    def replica_restarts(self, r: str) -> None:
        self.up.add(r)  # its WAL survived

    # -- checks -------------------------------------------------------------------------------
    @invariant()
    def done_writes_are_committed_where_counted(self) -> None:
        # The batcher holds exactly the writes still going on.
        going = {w for w, s in self.state.items() if s in ("published", "querying")}
        assert len(self.b) == len(going)

    @rule()
    def network_heals(self) -> None:
        """Everything from here on is delivered and every replica runs: every write ends, and
        none that some replica accepted ends unavailable."""
        self.up = set(REPLICAS)
        for _ in range(200):
            if all(s not in ("published", "querying") for s in self.state.values()):
                break
            self.flush()
            for r in REPLICAS:
                self.replica_commits(r)
            while self.net:
                to, sender, ids = self.net.pop(0)
                if to == WRITER:
                    self._judge(self.b.acks(DB, sender, ids, self.up, self.now))
                else:
                    self.inbox[to].append((sender, ids))
            for r in REPLICAS:
                self.replica_commits(r)
            while self.net:
                _, sender, ids = self.net.pop(0)
                self._judge(self.b.acks(DB, sender, ids, self.up, self.now))
            self.now += RESEND_S
            self._judge(self.b.timer(self.up, self.now))
            for wid in sorted(w for w, s in self.state.items() if s == "querying"):
                q = self.b.quorum((DB, *wid))
                for r in REPLICAS:
                    if wid in self.poisoned:
                        self._judge([((DB, *wid), a) for a in q.refused("capacity_mismatch", "x")])
                        break
                    self.wal[r].add(wid)
                    self._judge([((DB, *wid), a) for a in q.ack(r, self.up, self.now)])
                if self.state[wid] == "querying":
                    self._judge([((DB, *wid), a) for a in q.query_done(self.up, self.now)])
        stuck = {w: s for w, s in self.state.items() if s in ("published", "querying")}
        assert not stuck, f"writes never ended: {stuck}"
        for wid, s in self.state.items():
            if wid in self.poisoned:
                assert s in ("refused", "unavailable"), (wid, s)


BatchPathVsModel.TestCase.settings = settings(
    max_examples=150, stateful_step_count=40, deadline=None
)
TestBatchPath = BatchPathVsModel.TestCase


# -- the cases named in the design, one by one ------------------------------------------------
def test_one_lost_ack_of_a_batch_loses_no_write() -> None:
    b = Batcher(acks=1, resend_s=RESEND_S, wait_s=WAIT_S)
    ids = [("a0", 1), ("a1", 1), ("a2", 1)]
    for wid in ids:
        b.submit(DB, wid, 3, 0.0)
    (pb,) = b.flush()
    assert pb.ids == tuple(ids)
    # r0 committed all three; its one VtAcks is lost. Nothing is done until the timer.
    assert b.timer({"r0"}, 0.4) == []
    out = b.timer({"r0"}, RESEND_S)
    assert sorted(k for k, _ in out) == [(DB, *w) for w in ids]
    assert all(a == Query() for _, a in out)  # each goes on alone by query
    for wid in ids:
        q = b.quorum((DB, *wid))
        q.ack("r0", {"r0"}, RESEND_S)
        assert q.query_done({"r0"}, RESEND_S) == [Done(frozenset({"r0"}))]


def test_an_ack_counts_only_for_the_writes_it_lists() -> None:
    b = Batcher(acks=2, resend_s=RESEND_S, wait_s=WAIT_S)
    for wid in [("a0", 1), ("a1", 1)]:
        b.submit(DB, wid, 1, 0.0)
    b.flush()
    live = {"r0", "r1", "r2"}
    assert b.acks(DB, "r0", [("a0", 1), ("a1", 1)], live, 0.1) == []
    assert b.acks(DB, "r1", [("a1", 1)], live, 0.1) == [
        ((DB, "a1", 1), Done(frozenset({"r0", "r1"})))
    ]
    b.forget((DB, "a1", 1))
    assert b.acks(DB, "r1", [("a1", 1), ("zz", 9)], live, 0.2) == []  # over, or not ours
    assert b.acks(DB, "r2", [("a0", 1)], live, 0.2) == [
        ((DB, "a0", 1), Done(frozenset({"r0", "r2"})))
    ]


def test_flush_cuts_by_writes_and_records_and_skips_forgotten() -> None:
    b = Batcher(acks=None, resend_s=RESEND_S, wait_s=WAIT_S, max_writes=3, max_records=10)
    for i in range(7):
        b.submit(DB, (f"a{i}", 1), 4, 0.0)
    b.forget((DB, "a3", 1))  # its writer was cancelled before the flush
    got = [pb.ids for pb in b.flush()]
    assert got == [
        (("a0", 1), ("a1", 1)),
        (("a2", 1), ("a4", 1)),
        (("a5", 1), ("a6", 1)),
    ]
    assert b.flush() == []
    with pytest.raises(Misuse, match="already in flight"):
        b.submit(DB, ("a0", 1), 1, 0.0)


def test_acks_for_lists_only_accepted_writes_per_writer() -> None:
    writes = [
        ("d", "w1", ("a", 1)),
        ("d", "w2", ("b", 1)),
        ("d", "w1", ("c", 1)),
        ("e", "w1", ("a", 2)),
    ]
    assert acks_for(writes, [True, True, False, True], max_ids=8) == [
        ("d", "w1", (("a", 1),)),
        ("d", "w2", (("b", 1),)),
        ("e", "w1", (("a", 2),)),
    ]
    many = [("d", "w1", (f"a{i}", 1)) for i in range(5)]
    assert [len(ids) for *_, ids in acks_for(many, [True] * 5, max_ids=2)] == [2, 2, 1]
    with pytest.raises(ValueError, match="verdicts"):
        acks_for(many, [True], max_ids=2)


# -- the batch path's hand-built payloads are the models' encodings ---------------------------
FLOATS = st.floats(-1e6, 1e6, allow_nan=False)


@st.composite
def _records(draw: st.DrawFn) -> list[Records]:
    ledger = Ledger("e0")
    out = []
    for i in range(draw(st.integers(1, 5))):
        k = draw(st.integers(0, 1000))
        actor = f"r{i}"
        inserts = [
            Insert(
                vt_id(k, i, actor),
                *(draw(FLOATS) for _ in range(5)),
                ctx=tuple(draw(st.lists(FLOATS, max_size=3))),
            )
            for _ in range(draw(st.integers(0, 2)))
        ]
        deltas = [
            Delta(vt_id(draw(st.integers(0, k)), i, actor), draw(FLOATS))
            for _ in range(draw(st.integers(0, 3)))
        ]
        batch = WriteBatch(k=k, actor=actor, inserts=inserts, deltas=deltas)
        out.append(ledger.records("d", batch))
    return out


@given(_records(), st.integers(1, 1_000_000))
@settings(max_examples=80, deadline=None)
def test_batch_payload_is_the_models_encoding(recs: list[Records], capacity: int) -> None:
    singles = [write_message(r, capacity) for r in recs]
    model = VtWriteBatch(
        db="d",
        writer=WRITER,
        capacity=capacity,
        writes=[
            VtOp(k=m.k, actor=m.actor, seq=m.seq, inserts=m.inserts, partials=m.partials)
            for m in singles
        ],
    )
    payload = batch_payload("d", WRITER, capacity, [op_wire(r) for r in recs])
    assert payload == encode(model)
    assert decode(payload) == model
    # What a replica makes of it: the records each single write would have given.
    got = batch_writes(decode_strict(payload, [VtWriteBatch]))
    assert [(a, s, k) for a, s, k, _, _ in got] == [(m.actor, m.seq, m.k) for m in singles]
    assert [(i, sl) for *_, i, sl in got] == [write_records(m) for m in singles]


@given(
    st.lists(st.tuples(st.sampled_from(["a", "b-1", "r0-0f"]), st.integers(1, 2**62)), min_size=1)
)
@settings(max_examples=60, deadline=None)
def test_acks_payload_is_the_models_encoding(ids: list[tuple[str, int]]) -> None:
    model = VtAcks(db="d", replica="r0", writes=[VtWriteId(actor=a, seq=s) for a, s in ids])
    assert acks_payload("d", "r0", tuple(ids)) == encode(model)
