"""One write's quorum against a plain model: acks lost, duplicated, late, replicas coming and going."""

from __future__ import annotations

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from services.misuse import Misuse
from services.vt_store.quorum import (
    Done,
    Publish,
    Query,
    Refused,
    Unavailable,
    WaitReplicas,
    WriteQuorum,
)

REPLICAS = ("r0", "r1", "r2")
RESEND_S = 0.5
WAIT_S = 3.0


class QuorumVsModel(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.now = 0.0
        self.live: set[str] = set(REPLICAS)
        self.acked: set[str] = set()  # the model: distinct replicas that acknowledged
        self.over: object | None = None
        self.phase = "new"
        self.last_event = 0.0
        self.first_query: float | None = None

    @initialize(acks=st.sampled_from([None, 1, 2, 3]), writes=st.sampled_from(["query", "pubsub"]))
    def start(self, acks: int | None, writes: str) -> None:
        self.acks = acks
        self.q = WriteQuorum(acks, "pubsub" if writes == "pubsub" else "query", RESEND_S, WAIT_S)
        out = self.q.start(self.now)
        if writes == "pubsub":
            assert out == [Publish()]
            self.phase = "published"
        else:
            assert out == [Query()]
            self.phase, self.first_query = "querying", self.now

    def model_enough(self) -> bool:
        if self.acks is None:
            return bool(self.live) and self.live <= self.acked
        return len(self.acked) >= self.acks

    def judge(self, out: list[object]) -> None:
        assert len(out) <= 1
        if self.over is not None:
            assert out == [], f"{out} after {self.over}"
            return
        for a in out:
            if isinstance(a, Done):
                assert self.model_enough(), "done without enough acknowledgements"
                assert a.acked == self.acked
                self.over = a
            elif isinstance(a, Refused):
                self.over = a
            elif isinstance(a, Unavailable):
                assert self.first_query is not None
                assert self.first_query + WAIT_S - self.now <= 0  # the machine's own arithmetic
                assert not self.model_enough()
                self.over = a
            elif isinstance(a, Query):
                if self.phase == "published":
                    assert self.now >= self.last_event + RESEND_S, "fell back too early"
                    self.phase, self.first_query = "querying", self.now
            elif isinstance(a, WaitReplicas):
                assert not self.live
                assert self.first_query is not None
                assert abs(a.timeout_s - (self.first_query + WAIT_S - self.now)) < 1e-9

    @rule(replica=st.sampled_from(REPLICAS))
    def ack_arrives(self, replica: str) -> None:
        """An ack, maybe a duplicate or from a replica that has left since (a late one)."""
        out = self.q.ack(replica, self.live, self.now)
        if self.over is None:
            self.acked.add(replica)
            if self.phase == "published":
                if self.model_enough():
                    assert out != [], "enough acknowledgements, not done"
                else:
                    self.last_event = self.now
        self.judge(out)

    @rule(code=st.sampled_from(["shutdown", "internal", "capacity_mismatch", "bad_db"]))
    def error_reply(self, code: str) -> None:
        out = self.q.refused(code, "x")
        if self.over is None:
            assert (out != []) == (code not in ("shutdown", "internal"))
        self.judge(out)

    @rule(replica=st.sampled_from(REPLICAS))
    def replica_leaves(self, replica: str) -> None:
        self.live.discard(replica)

    @rule(replica=st.sampled_from(REPLICAS))
    def replica_joins(self, replica: str) -> None:
        self.live.add(replica)

    @rule(dt=st.sampled_from([0.1, 0.25, 0.5, 1.0]))
    def time_passes(self, dt: float) -> None:
        self.now += dt
        out = self.q.timer(self.live, self.now)
        if (
            self.over is None
            and self.phase == "published"
            and self.now >= self.last_event + RESEND_S
        ):
            assert out != [], "the resend timer expired silently"
        self.judge(out)

    @rule()
    @precondition(lambda self: self.phase == "querying")
    def query_replies_all_in(self) -> None:
        out = self.q.query_done(self.live, self.now)
        if self.over is None:
            assert out != []
            assert isinstance(out[0], Done) == self.model_enough()
        self.judge(out)

    @invariant()
    def timer_named_while_published(self) -> None:
        if self.over is None and self.phase == "published":
            assert self.q.deadline_s() == self.last_event + RESEND_S


QuorumVsModel.TestCase.settings = settings(max_examples=200, stateful_step_count=40, deadline=None)
TestQuorum = QuorumVsModel.TestCase


@pytest.mark.parametrize("writes", ["query", "pubsub"])
def test_starting_a_quorum_twice_is_misuse_but_late_input_is_not(writes: str) -> None:
    q = WriteQuorum(1, "pubsub" if writes == "pubsub" else "query", RESEND_S, WAIT_S)
    q.start(0.0)
    with pytest.raises(Misuse, match=r"already (published|querying)"):
        q.start(0.1)
    q.ack("r0", {"r0"}, 0.2)
    if writes == "query":
        assert q.query_done({"r0"}, 0.2) == [Done(frozenset({"r0"}))]
    with pytest.raises(Misuse, match="already over"):
        q.start(0.3)
    # The network's late or duplicated input after the verdict: silent no-ops.
    assert q.ack("r1", {"r0", "r1"}, 0.4) == []
    assert q.refused("bad_db", "late") == []
    assert q.timer({"r0"}, 9.0) == []
    assert q.query_done({"r0"}, 9.0) == []
