"""The replica's anti-entropy schedule as pure state machines (no asyncio, no Zenoh, no clock).

``AntiEntropy`` decides, tick by tick, which digests to publish and which peers to pull from;
``CatchUp`` says when a starting replica has pulled every live peer and may serve reads. The
shell (services/vt_store/replica.py) feeds them the time ``now_s``, the databases' versions (a
counter bumped by every change) and the digests heard from peers, and executes the actions.

The schedule (docs/vt_store.md): every tick a replica publishes the digest of each quiet
database; one written to since the previous tick is busy (its digest would be stale before it
arrived) and is published only every ``busy_digest_s``. A quiet database whose digest every
peer heard from has already sent back equal is published only every ``quiet_digest_s``: idle
replicas re-sent every agreed digest four times a second (a replica's CPU grew with the databases
it holds), while any difference is still published, compared and repaired every tick. Once every
peer this replica knows of (it has heard from on any database) has sent back an equal digest,
that heartbeat backs off, doubling up to ``quiet_digest_max_s``: a replica holding hundreds of
databases sent hundreds of agreed digests a second (docs/performance.md section 8.3). Any change,
a disagreement, a pull or a peer not yet heard on the database puts it back at the base rate;
nothing else depends on the heartbeat, because the side that changed keeps publishing its
differing digest every tick until its peers agree. A pull of (database, peer) is due when the
peer's latest digest differs from ours and neither changed since the previous tick (settled), or
after ``unsettled_before_sync`` differing ticks (both keep changing), or when only the peer holds
the database. Due pulls run at most once per ``sync_gap_s`` per (database, peer): under a steady
stream of writes, digests differ all the time only because they are taken at different instants.
Pulling is a join (the CRDT), so a pull too many is harmless and a failed one is retried by the
peer's next digest.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

from services.misuse import Misuse


@dataclass(frozen=True)
class PublishDigest:
    name: str
    digest: str


@dataclass(frozen=True)
class Pull:
    name: str
    peer: str


@dataclass(frozen=True)
class ListDatabases:
    """Ask ``peer`` which databases it holds (its stats)."""

    peer: str


@dataclass(frozen=True)
class ServeReads:
    """Caught up: declare the read queryables and the liveliness token."""


CatchUpAction = ListDatabases | Pull | ServeReads  # what ``CatchUp`` asks of the shell
TickAction = PublishDigest | Pull  # what ``AntiEntropy.tick`` asks of the shell


@dataclass(frozen=True, kw_only=True)
class ScheduleSettings:
    busy_digest_s: float = 2.0
    unsettled_before_sync: int = 12
    sync_gap_s: float = 1.0
    quiet_digest_s: float = 2.0  # a quiet database every heard peer agrees on
    quiet_digest_max_s: float = 32.0  # the same, once every known peer agrees, backed off


NEVER = -1e18


@dataclass
class AntiEntropy:
    replica_id: str
    settings: ScheduleSettings = field(default_factory=ScheduleSettings)
    peer_digests: dict[tuple[str, str], str] = field(default_factory=dict)  # latest per peer
    mismatches: dict[tuple[str, str], int] = field(default_factory=dict)
    due: set[tuple[str, str]] = field(default_factory=set)
    last_pull_s: dict[tuple[str, str], float] = field(default_factory=dict)
    last_version: dict[str, int] = field(default_factory=dict)
    last_sent_s: dict[str, float] = field(default_factory=dict)
    last_seen: dict[tuple[str, str], tuple[str, str]] = field(default_factory=dict)
    quiet_gap_s: dict[str, float] = field(default_factory=dict)  # the backed-off heartbeats
    peers: set[str] = field(default_factory=set)  # every peer heard from, on any database

    def peer_digest(self, name: str, peer: str, digest: str) -> None:
        """A digest arrived (late, duplicated, reordered: only the latest heard counts)."""
        if peer != self.replica_id:
            self.peer_digests[(name, peer)] = digest
            self.peers.add(peer)

    def tick(
        self, now_s: float, versions: Mapping[str, int], digest: Callable[[str], str]
    ) -> list[TickAction]:
        """One period: ``versions`` of the databases held; ``digest(name)`` their digests (only
        called for the databases published this tick: it costs O(N) after a change)."""
        s = self.settings
        out: list[TickAction] = []
        for name, version in versions.items():
            quiet = self.last_version.get(name) == version
            self.last_version[name] = version
            since_s = now_s - self.last_sent_s.get(name, NEVER)
            if not quiet and since_s < s.busy_digest_s:
                continue
            mine = digest(name)
            agreed = quiet and self._agreed(name, mine)
            everyone = agreed and self._agreed_by_all(name, mine)
            gap = self.quiet_gap_s.get(name, s.quiet_digest_s) if everyone else s.quiet_digest_s
            if agreed and since_s < gap:
                continue  # nothing to compare, nothing a peer lacks: the slow heartbeat only
            if everyone:
                self.quiet_gap_s[name] = min(2.0 * gap, s.quiet_digest_max_s)
            else:
                self.quiet_gap_s.pop(name, None)
            self.last_sent_s[name] = now_s
            out.append(PublishDigest(name, mine))
            for (pname, peer), theirs in list(self.peer_digests.items()):
                if pname != name:
                    continue
                key = (name, peer)
                if theirs == mine:
                    self.mismatches.pop(key, None)
                    continue
                settled = quiet and self.last_seen.get(key) == (theirs, mine)
                self.last_seen[key] = (theirs, mine)
                n = self.mismatches[key] = self.mismatches.get(key, 0) + 1
                if settled or n >= s.unsettled_before_sync:
                    self.due.add(key)
        for name, peer in list(self.peer_digests):
            if name not in versions:  # only a peer holds it
                self.due.add((name, peer))
        for key in sorted(self.due):
            if now_s - self.last_pull_s.get(key, NEVER) < s.sync_gap_s:
                continue
            self.due.discard(key)
            self.mismatches.pop(key, None)
            self.peer_digests.pop(key, None)  # the peer's next digest says what is left
            self.last_pull_s[key] = now_s
            out.append(Pull(*key))
        return out

    def _agreed_by_all(self, name: str, mine: str) -> bool:
        """Every peer known has sent ``mine`` for ``name`` (a pull forgets the peer's digest)."""
        return all(self.peer_digests.get((name, peer)) == mine for peer in self.peers)

    def _agreed(self, name: str, mine: str) -> bool:
        """Every peer digest heard for ``name`` equals ours (none heard: vacuously)."""
        return all(
            theirs == mine for (pname, _), theirs in self.peer_digests.items() if pname == name
        )


@dataclass
class CatchUp:
    """A starting replica pulls every database of every live peer before it serves reads.

    A listing of a peer not (or no longer) asked, or a pull reported twice, is a no-op (a late
    reply); ``start`` twice raises ``Misuse`` (services/misuse.py)."""

    peers: list[str]
    listing: set[str] = field(default_factory=set)
    pulls: set[tuple[str, str]] = field(default_factory=set)
    serving: bool = False
    started: bool = False

    def start(self) -> list[ListDatabases | ServeReads]:
        if self.started:
            raise Misuse("start() of a catch-up already started")
        self.started = True
        self.listing = set(self.peers)
        return [ListDatabases(p) for p in sorted(self.peers)] + self._maybe_serve()

    def listed(self, peer: str, names: Iterable[str]) -> list[Pull | ServeReads]:
        if peer not in self.listing:
            return []
        self.listing.discard(peer)
        new = sorted({(n, peer) for n in names} - self.pulls)
        self.pulls.update(new)
        return [*(Pull(n, p) for n, p in new), *self._maybe_serve()]

    def unreachable(self, peer: str) -> list[ServeReads]:
        """The peer cannot be asked (gone, or not routable yet): nothing to wait for from it."""
        self.listing.discard(peer)
        self.pulls = {(n, p) for n, p in self.pulls if p != peer}
        return self._maybe_serve()

    def pulled(self, name: str, peer: str) -> list[ServeReads]:
        self.pulls.discard((name, peer))
        return self._maybe_serve()

    def _maybe_serve(self) -> list[ServeReads]:
        if self.serving or self.listing or self.pulls:
            return []
        self.serving = True
        return [ServeReads()]
