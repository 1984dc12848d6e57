"""The VT store over real Zenoh: three replica processes, four robot clients, faults, bad input."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from pathlib import Path

import msgpack
import numpy as np
import pytest
from conftest import Router, ServiceProcess, bus_settings

from protocol import ErrorReply, decode, encode
from protocol.vt import VtNear, VtWrite
from services.runtime import Bus
from services.vt_store import Delta, Insert, VTId, WriteBatch, vt_id
from services.vt_store.bus_client import BusStore, StoreRefused

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

REPLICAS = ("r0", "r1", "r2")
N_ROBOTS = 4
CAPACITY = 100_000  # nothing is evicted: every acknowledged delta must be visible


def _start_replica(
    spawn: Callable[..., ServiceProcess], router: Router, rid: str, data: Path
) -> ServiceProcess:
    return spawn(
        "services.vt_store",
        "--replica-id",
        rid,
        "--connect",
        router.endpoint,
        "--data",
        str(data / f"{rid}.sqlite"),
        "--digest-interval-s",
        "0.1",
        name=f"vt_store {rid}",
    )


@pytest.fixture
def replicas(
    spawn: Callable[..., ServiceProcess], router: Router, tmp_path: Path
) -> dict[str, ServiceProcess]:
    return {rid: _start_replica(spawn, router, rid, tmp_path) for rid in REPLICAS}


class Robot:
    """A robot client: one bus session, one BusStore, and its record of what was acknowledged."""

    def __init__(self, index: int, store: BusStore) -> None:
        self.index = index
        self.actor = f"r{index}"
        self.store = store
        self.rng = np.random.default_rng([7, index])
        self.inserted: dict[VTId, Insert] = {}
        self.acked: dict[VTId, float] = {}  # this actor's acknowledged delta sum per VT

    async def cycle(self, db: str, k: int, known: list[VTId]) -> None:
        await self.store.near(db, 1.0, 1.0, 10.0, k=k)
        x, y = (float(v) for v in self.rng.uniform(0.0, 5.0, 2))
        ins = Insert(vt_id(k, self.index, self.actor), x, y, x + 0.2, y, float(self.rng.uniform()))
        picks = [known[int(i)] for i in self.rng.integers(0, len(known), 5)] if known else []
        deltas = [Delta(i, float(self.rng.normal())) for i in picks]
        await self.store.write(db, WriteBatch(k=k, actor=self.actor, inserts=[ins], deltas=deltas))
        self.inserted[ins.id] = ins
        for d in deltas:
            self.acked[d.id] = self.acked.get(d.id, 0.0) + d.dq


async def _burst(
    robots: list[Robot], db: str, cycles: range, on_cycle: Callable[[int], object] | None = None
) -> None:
    for k in cycles:
        if on_cycle is not None:
            on_cycle(k)
        known = sorted(i for r in robots for i in r.inserted)
        await asyncio.gather(*(r.cycle(db, k, known) for r in robots))


def _expected(robots: list[Robot]) -> dict[VTId, float]:
    # Q = q0 + fsum over actors of each actor's partial (its deltas summed in order).
    inserts = {i: ins for r in robots for i, ins in r.inserted.items()}
    return {
        i: ins.q0 + math.fsum(r.acked[i] for r in robots if i in r.acked)
        for i, ins in inserts.items()
    }


async def _converged(store: BusStore, db: str, n: int, timeout_s: float = 30.0) -> str:
    """Wait until n replicas report the same digest for db; return it."""
    async with asyncio.timeout(timeout_s):
        while True:
            stats = [s for s in await store.stats(db) if s.caught_up]
            digests = {s.digest for s in stats}
            if len(stats) == n and len(digests) == 1:
                return digests.pop()
            await asyncio.sleep(0.05)  # polling the replicas' answers: there is no event to await


async def _robots(endpoint: str, stack: list[Bus], writes: str = "query") -> list[Robot]:
    """One client per robot; on the batch path two robots share a client (as the robots of one
    agent process do), so their writes travel in shared batches."""
    robots: list[Robot] = []
    per_client = 2 if writes == "batch" else 1
    for i in range(N_ROBOTS):
        if i % per_client == 0:
            bus = Bus(bus_settings(endpoint))
            await bus.open()
            stack.append(bus)
            store = BusStore(bus, capacity=CAPACITY, writes=writes)  # type: ignore[arg-type]
            await store.__aenter__()
            await store.wait_replicas(len(REPLICAS))
        robots.append(Robot(i, store))
    return robots


async def _close(robots: list[Robot], buses: list[Bus]) -> None:
    for store in {id(r.store): r.store for r in robots}.values():
        await store.__aexit__(None, None, None)
    for b in buses:
        b.close()


async def _check_all_replicas(store: BusStore, db: str, expected: dict[VTId, float]) -> None:
    for rid in REPLICAS:
        got = {v.id: v.q for v in await store.dump(db, replica=rid)}
        assert got == expected, f"replica {rid} differs from the acknowledged writes"


@pytest.mark.parametrize("writes", ["query", "pubsub", "batch"])
def test_burst_of_concurrent_writes_converges_with_nothing_lost(
    router: Router, replicas: dict[str, ServiceProcess], writes: str
) -> None:
    async def run() -> None:
        buses: list[Bus] = []
        robots = await _robots(router.endpoint, buses, writes)
        try:
            await _burst(robots, "burst", range(30))
            await _converged(robots[0].store, "burst", len(REPLICAS))
            await _check_all_replicas(robots[0].store, "burst", _expected(robots))
            if writes == "batch":  # the writes did travel in batch publications
                assert all(r.store.batch_counters["batched"] > 0 for r in robots)
        finally:
            await _close(robots, buses)

    asyncio.run(run())


@pytest.mark.parametrize("writes", ["query", "pubsub", "batch"])
def test_replica_killed_mid_burst_restarts_and_converges(
    router: Router,
    replicas: dict[str, ServiceProcess],
    spawn: Callable[..., ServiceProcess],
    tmp_path: Path,
    writes: str,
) -> None:
    async def run() -> None:
        buses: list[Bus] = []
        robots = await _robots(router.endpoint, buses, writes)
        try:
            await _burst(robots, "crash", range(10))
            replicas["r1"].proc.kill()  # SIGKILL: no shutdown code runs
            await _burst(robots, "crash", range(10, 25))
            restarted = await asyncio.to_thread(_start_replica, spawn, router, "r1", tmp_path)
            loaded = restarted.wait_log("loaded")
            assert loaded["records"]["crash"] > 0  # type: ignore[index]  # its SQLite file
            await _burst(robots, "crash", range(25, 30))
            await _converged(robots[0].store, "crash", len(REPLICAS))
            await _check_all_replicas(robots[0].store, "crash", _expected(robots))
        finally:
            await _close(robots, buses)

    asyncio.run(run())


def test_reads_see_only_earlier_cycles_and_fail_over(
    router: Router, replicas: dict[str, ServiceProcess]
) -> None:
    async def run() -> None:
        async with Bus(bus_settings(router.endpoint)) as bus, BusStore(bus) as store:
            await store.wait_replicas(3)
            vid = vt_id(0, 0, "r0")
            await store.write(
                "ls", WriteBatch(k=0, actor="r0", inserts=[Insert(vid, 1, 1, 1, 1, 0.5)])
            )
            assert await store.near("ls", 1, 1, 1, k=0) == []
            await store.write("ls", WriteBatch(k=1, actor="r1", deltas=[Delta(vid, 0.25)]))
            assert [v.q for v in await store.near("ls", 1, 1, 1, k=1)] == [0.5]
            reader = store._reader
            assert reader is not None
            replicas[reader].proc.kill()
            async with bus.membership(store.keys.alive_all("vt_store")) as view:
                await view.wait_gone(store.keys.alive("vt_store", reader), timeout_s=10)
            assert [v.q for v in await store.near("ls", 1, 1, 1, k=2)] == [0.75]
            assert store._reader not in (None, reader)
            assert await store.near("never-written", 1, 1, 1, k=2) == []

    asyncio.run(run())


def _nan_write() -> bytes:
    good = msgpack.unpackb(
        encode(VtWrite(db="bad", k=1, actor="r0", seq=1, partials=[]))  # type: ignore[arg-type]
    )
    good["partials"] = [{"order": 1, "origin": "r0", "partial": float("nan")}]
    return bytes(msgpack.packb(good))


def test_bad_input_at_every_key_is_refused_and_changes_nothing(
    router: Router, replicas: dict[str, ServiceProcess]
) -> None:
    async def run() -> None:
        async with Bus(bus_settings(router.endpoint)) as bus, BusStore(bus) as store:
            await store.wait_replicas(3)
            vid = vt_id(0, 0, "r0")
            await store.write(
                "bad", WriteBatch(k=0, actor="r0", inserts=[Insert(vid, 1, 1, 1, 1, 0.5)])
            )
            before = await _converged(store, "bad", 3)
            k = bus.keys
            oversize = VtWrite.model_construct(
                db="bad", k=1, actor="r0", seq=1, capacity=200, inserts=[], partials=[]
            )
            big = msgpack.unpackb(encode(oversize))
            big["partials"] = [{"order": 1, "origin": "r0", "partial": 0.1}] * 2000
            cases = [
                (k.vt_write("bad"), b"\xc1\xff not msgpack"),
                (k.vt_write("bad"), encode(VtNear(x=1, y=1, r=1, k=0))),  # wrong kind
                (k.vt_write("bad"), _nan_write()),
                (k.vt_write("bad"), bytes(msgpack.packb(big))),
                (k.vt_write("bad"), b""),
                (k.vt_near("bad"), b"\x93\x01\x02\x03"),
                (k.vt_near("bad") + "?x=nan;y=1;r=1", None),
                (k.vt_near("bad") + "?x=1", None),
                (k.vt_near("nosuchdb"), encode(VtNear(x=1, y=1, r=1, k=0))),
                (k.vt_stats("nosuchdb"), None),
                (k.vt_dump("nosuchdb"), None),
                (k.vt_sync("nosuchdb"), None),
            ]
            for key, payload in cases:
                replies = await bus.query(key, payload=payload, timeout_s=5)
                assert len(replies) == len(REPLICAS), (key, replies)
                for r in replies:
                    assert not r.ok, (key, r)
                    assert decode(r.payload, [ErrorReply]).code
            # A write for one database sent on another database's key is refused too.
            mismatched = encode(VtWrite(db="bad", k=1, actor="r9", seq=1))
            replies = await bus.query(k.vt_write("other"), payload=mismatched, timeout_s=5)
            assert replies
            assert all(not r.ok for r in replies)
            assert {s.digest for s in await store.stats("bad")} == {before}
            assert {s.db for s in await store.stats()} == {"bad"}

            # The published path has no reply: bad writes there are dropped; a good write sent
            # after them by the same session is acknowledged only once they were all handled.
            for payload in (b"\xc1garbage", _nan_write(), encode(VtNear(x=1, y=1, r=1, k=0))):
                await bus.publish(k.vt_ops("bad", "r0"), payload)
            await bus.publish(k.vt_ops("other", "r0"), _nan_write())
            pub = BusStore(bus, writes="pubsub")
            async with pub:
                vid2 = vt_id(1, 1, "r1")
                await pub.write(
                    "bad", WriteBatch(k=1, actor="r1", inserts=[Insert(vid2, 1, 1, 1, 1, 0.5)])
                )
            for rid in REPLICAS:
                assert [v.q for v in await store.dump("bad", replica=rid)] == [0.5, 0.5]
            assert {s.db for s in await store.stats()} == {"bad"}

    asyncio.run(run())


def test_plain_get_on_stats_returns_documented_maps(
    router: Router, replicas: dict[str, ServiceProcess]
) -> None:
    async def run() -> None:
        async with Bus(bus_settings(router.endpoint)) as bus, BusStore(bus) as store:
            await store.wait_replicas(3)
            for db in ("a", "b"):
                await store.write(
                    db,
                    WriteBatch(
                        k=0, actor="r0", inserts=[Insert(vt_id(0, 0, "r0"), 1, 1, 1, 1, 2.0)]
                    ),
                )
            selector = bus.keys.vt_stats()
            assert selector == "cpt/v1/vt/*/stats/*"  # the documented key
            replies = await bus.query(selector, timeout_s=5)
            maps = [msgpack.unpackb(r.payload) for r in replies if r.ok]
            assert sorted((m["db"], m["replica"]) for m in maps) == [
                (db, rid) for db in ("a", "b") for rid in REPLICAS
            ]
            for r, m in zip(replies, maps, strict=True):
                assert r.key == f"cpt/v1/vt/{m['db']}/stats/{m['replica']}"
                assert m["size"] == 1
                assert m["q_mean"] == 2.0
                assert isinstance(m["digest"], str)

    asyncio.run(run())


def _freeze_write(seq: int) -> VtWrite:
    """Issue 24's freeze attack: 64 inserts at order 2**62 in one write."""
    return VtWrite.model_validate(
        {
            "db": "frozen",
            "k": 3,
            "actor": "evil",
            "seq": seq,
            "inserts": [
                {"order": 2**62 - i, "origin": "evil", "sx": 1, "sy": 1, "ex": 1, "ey": 1, "q0": 9}
                for i in range(64)
            ],
        }
    )


def test_huge_orders_are_refused_by_every_replica_and_later_writes_kept(
    router: Router, replicas: dict[str, ServiceProcess]
) -> None:
    async def run() -> None:
        async with Bus(bus_settings(router.endpoint)) as bus, BusStore(bus, capacity=8) as store:
            await store.wait_replicas(3)
            await store.write(
                "frozen",
                WriteBatch(k=0, actor="r0", inserts=[Insert(vt_id(0, 0, "r0"), 1, 1, 1, 1, 0.5)]),
            )
            k = bus.keys
            for seq in range(1, 5):  # four writes, on the query path: every replica says why
                replies = await bus.query(
                    k.vt_write("frozen"), payload=encode(_freeze_write(seq)), timeout_s=5
                )
                assert len(replies) == len(REPLICAS)
                for r in replies:
                    assert not r.ok
                    assert decode(r.payload, [ErrorReply]).code == "out_of_window"
            # the published paths take no reply: the replicas drop and count them
            for seq in range(5, 9):
                await bus.publish(k.vt_ops("frozen", "evil"), encode(_freeze_write(seq)))
            # A buggy client through BusStore gets the refusal as StoreRefused.
            buggy = WriteBatch(
                k=1, actor="r1", inserts=[Insert(VTId(2**62, "r1"), 1, 1, 1, 1, 0.5)]
            )
            with pytest.raises(StoreRefused, match="out_of_window"):
                await store.write("frozen", buggy)
            # Later valid writes are kept by every replica (N = 8: the window moves on them).
            for kk in range(1, 20):
                ins = Insert(vt_id(kk, 0, "r0"), 1, 1, 1, 1, 0.5)
                await store.write("frozen", WriteBatch(k=kk, actor="r0", inserts=[ins]))
            await _converged(store, "frozen", 3)
            want = [vt_id(kk, 0, "r0") for kk in range(12, 20)]
            for rid in REPLICAS:
                assert [v.id for v in await store.dump("frozen", replica=rid)] == want

    asyncio.run(run())


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for {pid}")


def test_a_64_mib_message_is_dropped_at_the_transport(
    router: Router, replicas: dict[str, ServiceProcess]
) -> None:
    """Every session caps a message at the codec's limit plus headroom
    (transport/link/rx/max_message_size): the router drops a 64 MiB publication before any
    replica sees it, so no replica grows, and the next write goes through."""

    async def run() -> None:
        async with Bus(bus_settings(router.endpoint)) as bus, BusStore(bus) as store:
            await store.wait_replicas(3)
            await store.write(
                "big",
                WriteBatch(k=0, actor="r0", inserts=[Insert(vt_id(0, 0, "r0"), 1, 1, 1, 1, 1)]),
            )
            pids = {rid: p.proc.pid for rid, p in replicas.items()}
            before = {rid: _rss_mb(pid) for rid, pid in pids.items()}
            router_before = _rss_mb(router.process.proc.pid)
            blob = bytes(64 * 1024 * 1024)
            # The attacker's own session takes messages of any size: the cap that counts is the
            # receiving side's (the router's, then each replica's).
            raw = bus_settings(
                router.endpoint, extra={"transport/link/rx/max_message_size": 1 << 30}
            )
            async with Bus(raw) as evil:
                for key in (evil.keys.vt_ops("big", "evil"), evil.keys.vt_batch("big", "wevil")):
                    await evil.publish(key, blob)
                await evil.query(evil.keys.vt_write("big"), payload=blob, timeout_s=5)
            await store.write(
                "big",
                WriteBatch(k=1, actor="r0", inserts=[Insert(vt_id(1, 0, "r0"), 1, 1, 1, 1, 1)]),
            )
            await _converged(store, "big", 3)
            for rid, pid in pids.items():
                assert _rss_mb(pid) - before[rid] < 50, (rid, before[rid], _rss_mb(pid))
            assert _rss_mb(router.process.proc.pid) - router_before < 50 + 64
            stats = await store.stats("big")
            assert {s.size for s in stats} == {2}

    asyncio.run(run())
