"""The anti-entropy schedule against a model: replicas holding grow-only sets, digests over a
lossy, duplicating, reordering network, pulls that may fail. Whatever happened, once writes stop
and digests flow, every replica holds every database's union; and no step breaks the schedule."""

from __future__ import annotations

import itertools
from random import Random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from services.misuse import Misuse
from services.vt_store.anti_entropy import (
    AntiEntropy,
    CatchUp,
    CatchUpAction,
    ListDatabases,
    PublishDigest,
    Pull,
    ScheduleSettings,
    ServeReads,
)

IDS = ("a", "b", "c")
DBS = ("d1", "d2")
TICK_S = 0.25
S = ScheduleSettings(
    busy_digest_s=2.0,
    quiet_digest_s=2.0,
    quiet_digest_max_s=8.0,
    unsettled_before_sync=12,
    sync_gap_s=1.0,
)


class AntiEntropyVsModel(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.now = 0.0
        self.held: dict[str, dict[str, frozenset[int]]] = {r: {} for r in IDS}
        self.versions: dict[str, dict[str, int]] = {r: {} for r in IDS}
        self.cores = {r: AntiEntropy(r, S) for r in IDS}
        self.net: list[tuple[str, str, str, str]] = []  # (to, db, from, digest)
        self.heard: set[tuple[str, str, str]] = set()  # (replica, db, peer): a digest arrived
        self.last_pull: dict[tuple[str, str, str], float] = {}
        self.last_pub: dict[tuple[str, str], float] = {}
        self.ticked_version: dict[tuple[str, str], int] = {}
        self.item = 0

    def digest(self, r: str, name: str) -> str:
        return ",".join(map(str, sorted(self.held[r][name])))

    def write_to(self, r: str, name: str, items: frozenset[int]) -> None:
        old = self.held[r].get(name, frozenset())
        if name not in self.held[r] or not items <= old:
            self.held[r][name] = old | items
            self.versions[r][name] = self.versions[r].get(name, 0) + 1

    @rule(r=st.sampled_from(IDS), name=st.sampled_from(DBS))
    def write(self, r: str, name: str) -> None:
        self.item += 1
        self.write_to(r, name, frozenset({self.item}))

    @rule(dt=st.sampled_from([TICK_S, 0.5, 1.5]))
    def time_passes(self, dt: float) -> None:
        self.now += dt

    @rule(r=st.sampled_from(IDS), fail=st.booleans())
    def tick(self, r: str, fail: bool) -> None:
        self.tick_one(r, fail, check=True)

    def tick_one(self, r: str, fail: bool, check: bool) -> None:
        versions = dict(self.versions[r])
        asked: list[str] = []
        before = dict(self.cores[r].peer_digests)  # what the tick decides on

        def digest(name: str) -> str:
            asked.append(name)
            return self.digest(r, name)

        for a in self.cores[r].tick(self.now, versions, digest):
            if isinstance(a, PublishDigest):
                key = (r, a.name)
                assert a.digest == self.digest(r, a.name)
                busy = self.ticked_version.get(key) != versions[a.name]
                if check and busy and key in self.last_pub:
                    assert self.now - self.last_pub[key] >= S.busy_digest_s, "busy digest spam"
                heard = [d for (db, _), d in before.items() if db == a.name]
                if (
                    check
                    and not busy
                    and key in self.last_pub
                    and all(d == a.digest for d in heard)
                ):
                    assert self.now - self.last_pub[key] >= S.quiet_digest_s, "agreed digest spam"
                self.last_pub[key] = self.now
                self.net += [(p, a.name, r, a.digest) for p in IDS if p != r]
            else:
                key3 = (r, a.name, a.peer)
                assert a.peer != r, "a pull from itself"
                assert key3 in self.heard, "a pull nobody asked for"
                if check and key3 in self.last_pull:
                    assert self.now - self.last_pull[key3] >= S.sync_gap_s, "pulls too often"
                self.last_pull[key3] = self.now
                self.heard.discard(key3)
                if not fail and a.name in self.held[a.peer]:
                    self.write_to(r, a.name, self.held[a.peer][a.name])
        assert set(asked) <= set(versions)
        for name, v in versions.items():
            self.ticked_version[(r, name)] = v

    @rule(data=st.data(), keep=st.booleans())
    @precondition(lambda self: bool(self.net))
    def deliver(self, data: st.DataObject, keep: bool) -> None:
        i = data.draw(st.integers(0, len(self.net) - 1))
        msg = self.net[i] if keep else self.net.pop(i)
        self.receive(msg)

    def receive(self, msg: tuple[str, str, str, str]) -> None:
        to, name, peer, digest = msg
        self.cores[to].peer_digest(name, peer, digest)
        self.heard.add((to, name, peer))

    @rule(i=st.integers(0, 100))
    @precondition(lambda self: bool(self.net))
    def lose(self, i: int) -> None:
        self.net.pop(i % len(self.net))

    @rule()
    def a_replica_hears_itself(self) -> None:
        """Its own digest comes back (a wildcard subscription): never a reason to pull."""
        for name in self.held["a"]:
            self.cores["a"].peer_digest(name, "a", "bogus")

    @invariant()
    def converges_once_writes_stop(self) -> None:
        """Checked on a copy of the world: stop writing, deliver every digest, tick everyone."""
        if self.item % 3:  # the check costs; every third written item is plenty
            return
        saved = self.snapshot()
        self.net = []
        slowest_s = max(S.busy_digest_s, S.quiet_digest_max_s)
        rounds = int((slowest_s + S.sync_gap_s) / TICK_S) * 3 + S.unsettled_before_sync
        for _ in range(rounds):
            self.now += TICK_S
            for r in IDS:
                self.tick_one(r, fail=False, check=False)
            net, self.net = self.net, []
            for msg in net:
                self.receive(msg)
        union = {
            name: frozenset().union(*(h.get(name, frozenset()) for h in self.held.values()))
            for name in DBS
        }
        for r in IDS:
            for name, items in union.items():
                if items:
                    assert self.held[r].get(name) == items, f"{r} never got all of {name}"
        self.restore(saved)

    def snapshot(self) -> object:
        import copy

        return copy.deepcopy(
            (
                self.now,
                self.held,
                self.versions,
                self.cores,
                self.net,
                self.heard,
                self.last_pull,
                self.last_pub,
                self.ticked_version,
            )
        )

    def restore(self, saved: object) -> None:
        (
            self.now,
            self.held,
            self.versions,
            self.cores,
            self.net,
            self.heard,
            self.last_pull,
            self.last_pub,
            self.ticked_version,
        ) = saved  # type: ignore[misc]


AntiEntropyVsModel.TestCase.settings = settings(
    max_examples=60, stateful_step_count=30, deadline=None
)
TestAntiEntropy = AntiEntropyVsModel.TestCase


@given(
    listing=st.dictionaries(
        st.sampled_from(IDS), st.none() | st.frozensets(st.sampled_from(DBS)), min_size=0
    ),
    order=st.randoms(use_true_random=False),
)
@settings(max_examples=200, deadline=None)
def test_catch_up_serves_reads_only_after_every_pull(
    listing: dict[str, frozenset[str] | None], order: Random
) -> None:
    """Peers answer in any order (None: unreachable); reads start exactly when nothing is left."""
    plan = CatchUp(sorted(listing))
    todo: list[CatchUpAction] = list(plan.start())
    assert [a for a in todo if isinstance(a, ListDatabases)] == [
        ListDatabases(p) for p in sorted(listing)
    ]
    pulled: set[tuple[str, str]] = set()
    served = 0
    while todo:
        a = todo.pop(order.randrange(len(todo)))
        if isinstance(a, ServeReads):
            served += 1
            assert not todo, "serving reads before the catch-up ended"
        elif isinstance(a, ListDatabases):
            names = listing[a.peer]
            todo += plan.unreachable(a.peer) if names is None else plan.listed(a.peer, names)
        elif isinstance(a, Pull):
            pulled.add((a.name, a.peer))
            todo += plan.pulled(a.name, a.peer)
    assert served == 1
    assert pulled == {(n, p) for p, names in listing.items() if names for n in names}


def test_starting_a_catch_up_twice_is_misuse_but_late_replies_are_not() -> None:
    plan = CatchUp(["r1"])
    assert plan.start() == [ListDatabases("r1")]
    with pytest.raises(Misuse, match="already started"):
        plan.start()
    assert plan.listed("r1", ["db-a"]) == [Pull("db-a", "r1")]
    assert plan.listed("r1", ["db-a", "db-b"]) == []  # a duplicated listing: nothing new
    assert plan.pulled("db-a", "r1") == [ServeReads()]
    assert plan.pulled("db-a", "r1") == []  # reported twice
    assert plan.unreachable("r1") == []  # the peer vanished after the catch-up
    assert plan.serving


def _idle_publications(core: AntiEntropy, names: list[str], until_s: float) -> list[float]:
    """Times ``core`` published ``names[0]``'s digest while its peers b and c agree on all."""
    times = []
    now = 0.0
    versions = dict.fromkeys(names, 1)
    while now < until_s:
        actions = core.tick(now, versions, lambda n: "same")
        times += [now for a in actions if isinstance(a, PublishDigest) and a.name == names[0]]
        for name in names:
            for peer in ("b", "c"):
                core.peer_digest(name, peer, "same")
        now += TICK_S
    return times


def test_an_agreed_idle_databases_heartbeat_backs_off_to_the_maximum() -> None:
    """An idle replica's digests no longer grow with the databases it holds: once every known
    peer agrees, each heartbeat comes twice as late as the one before, up to the maximum."""
    s = ScheduleSettings(quiet_digest_s=2.0, quiet_digest_max_s=32.0)
    times = _idle_publications(AntiEntropy("a", s), [f"d{i}" for i in range(200)], 200.0)
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert gaps[:4] == [2.0, 4.0, 8.0, 16.0]
    assert set(gaps[4:]) == {32.0}


def test_a_change_a_pull_or_an_unheard_peer_brings_the_heartbeat_back() -> None:
    s = ScheduleSettings(quiet_digest_s=2.0, quiet_digest_max_s=32.0, busy_digest_s=2.0)
    core = AntiEntropy("a", s)
    _idle_publications(core, ["d1"], 100.0)
    assert core.quiet_gap_s["d1"] == 32.0
    # a peer d (heard on another database) has not sent its digest of d1: base rate again
    core.peer_digest("d2", "d", "x")
    core.tick(100.0, {"d1": 1, "d2": 1}, lambda n: "same")
    assert "d1" not in core.quiet_gap_s
    core.peer_digest("d1", "d", "same")
    core.tick(102.0, {"d1": 1, "d2": 1}, lambda n: "same")
    assert core.quiet_gap_s["d1"] == 4.0
    # a write: busy, then quiet again from the base rate
    core.tick(104.0, {"d1": 2, "d2": 1}, lambda n: "same")
    assert "d1" not in core.quiet_gap_s
