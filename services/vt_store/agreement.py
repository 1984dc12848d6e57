"""How a replica comes to agree with its peers: the catch-up at start and the anti-entropy loop.

The shell around the pure schedule of services/vt_store/anti_entropy.py: it asks the peers for
their databases, pulls their state by ``sync`` queries and merges it (a join), publishes digests
and listens to the peers' ones. ``Replica`` (services/vt_store/replica.py) owns the databases;
this module only moves bytes and time for the schedule.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
from typing import Protocol, assert_never

from protocol import ProtocolError, decode
from protocol.keys import Keys
from protocol.vt import VtDigest, VtState, VtStats
from services.runtime import Bus, Subscription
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
from services.vt_store.core import Database


class Held(Protocol):
    """What agreement needs of the replica that holds the databases."""

    id: str
    bus: Bus
    log: logging.Logger
    dbs: dict[str, Database]
    versions: dict[str, int]
    counters: dict[str, int]

    @property
    def keys(self) -> Keys: ...
    def digest(self, name: str) -> str: ...
    def merge_state(self, msg: VtState) -> None: ...


class Agreement:
    def __init__(
        self,
        replica: Held,
        schedule: ScheduleSettings,
        *,
        digest_interval_s: float,
        sync_timeout_s: float,
    ) -> None:
        self.replica = replica
        self.schedule = AntiEntropy(replica.id, schedule)
        self.digest_interval_s = digest_interval_s
        self.sync_timeout_s = sync_timeout_s

    async def catch_up(self) -> None:
        """Pull the state of every live peer (they are caught up: they hold a token)."""
        peers = sorted(await self._settled_peers())
        plan = CatchUp(peers)
        todo: collections.deque[CatchUpAction] = collections.deque(plan.start())
        while todo:
            action = todo.popleft()
            match action:
                case ListDatabases(peer=peer):
                    names = await self._list_databases(peer)
                    todo += plan.unreachable(peer) if names is None else plan.listed(peer, names)
                case Pull(name=name, peer=peer):
                    await self.sync_from(peer, name)
                    todo += plan.pulled(name, peer)
                case ServeReads():
                    pass  # the replica declares its read queryables once this returns
                case _:
                    assert_never(action)
        assert plan.serving
        self.replica.log.info(
            "caught up",
            extra={
                "peers": peers,
                "databases": {n: len(d.entries()) for n, d in self.replica.dbs.items()},
            },
        )

    async def _list_databases(self, peer: str) -> set[str] | None:
        """The databases ``peer`` holds, or None if it cannot be reached."""
        try:
            # A just-opened session may see a peer's token before it can route to the
            # peer's queryables; a query sent then would find nothing to pull.
            await self.replica.bus.wait_queryables(
                self.replica.keys.vt_sync("*", peer), timeout_s=self.sync_timeout_s
            )
        except TimeoutError:
            self.replica.log.warning("peer unreachable: not pulled", extra={"peer": peer})
            return None
        replies = await self.replica.bus.query(
            self.replica.keys.vt_stats("*", peer), timeout_s=self.sync_timeout_s
        )
        names = set()
        for r in replies:
            if r.ok:
                with contextlib.suppress(ProtocolError):
                    names.add(decode(r.payload, [VtStats]).db)
        return names

    async def _settled_peers(self, settle_s: float = 0.1, timeout_s: float = 3.0) -> set[str]:
        """The other live replicas, once two liveliness snapshots settle_s apart agree (a fresh
        session's first snapshot can miss tokens)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        pattern = self.replica.keys.alive_all("vt_store")
        last: set[str] | None = None
        while True:
            alive = await self.replica.bus.alive(pattern)
            now = set(self.replica.keys.alive_ids(alive)) - {self.replica.id}
            if now == last or loop.time() >= deadline:
                return now
            last = now
            await asyncio.sleep(settle_s)  # tokens still propagating: no event tells when done

    async def sync_from(self, peer: str, name: str) -> None:
        replies = await self.replica.bus.query(
            self.replica.keys.vt_sync(name, peer), timeout_s=self.sync_timeout_s
        )
        for r in replies:
            if not r.ok:
                continue
            try:
                self.replica.merge_state(decode(r.payload, [VtState]))
            except ProtocolError as exc:
                self.replica.log.warning(
                    "bad state from peer", extra={"peer": peer, "reason": str(exc)}
                )
        self.replica.counters["syncs"] += 1

    async def digest_loop(self) -> None:
        """Every ``digest_interval_s``: publish and pull as the schedule says (anti_entropy.py)."""
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(self.digest_interval_s)  # a period, not a wait for an event
            versions = {name: self.replica.versions.get(name, 0) for name in self.replica.dbs}
            for action in self.schedule.tick(loop.time(), versions, self.replica.digest):
                match action:
                    case PublishDigest(name=name, digest=digest):
                        db = self.replica.dbs[name]
                        await self.replica.bus.publish(
                            self.replica.keys.vt_digest(name, self.replica.id),
                            VtDigest(
                                db=name,
                                replica=self.replica.id,
                                digest=digest,
                                size=db.size,
                                capacity=db.capacity,
                            ),
                            reliable=False,
                            priority="data_low",
                        )
                    case Pull(name=name, peer=peer):
                        await self._repair(name, peer)
                    case _:
                        assert_never(action)

    async def _repair(self, name: str, peer: str) -> None:
        self.replica.log.debug("repairing", extra={"db": name, "peer": peer})
        try:
            await self.sync_from(peer, name)
        except Exception:  # a peer gone mid-sync: its next digest tries again
            self.replica.counters["sync_failures"] += 1
            self.replica.log.exception("repair failed", extra={"db": name, "peer": peer})

    async def listen(self, sub: Subscription) -> None:
        async for sample in sub:
            try:
                msg = decode(sample.payload, [VtDigest])
            except ProtocolError:
                self.replica.counters["bad_digests"] += 1
                continue
            self.schedule.peer_digest(msg.db, msg.replica, msg.digest)
