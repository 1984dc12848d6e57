"""The thread -> asyncio bridge under subscriptions: no lost wake-ups, policies, close."""

from __future__ import annotations

import asyncio
import threading

import pytest

from services.runtime import Bridge


async def test_block_policy_delivers_everything_in_order_from_threads() -> None:
    bridge: Bridge[tuple[int, int]] = Bridge(asyncio.get_running_loop(), policy="block", maxsize=3)
    n, producers = 3000, 3

    def produce(p: int) -> None:
        for i in range(n):
            bridge.put((p, i))

    threads = [threading.Thread(target=produce, args=(p,)) for p in range(producers)]
    for t in threads:
        t.start()
    seen: dict[int, list[int]] = {p: [] for p in range(producers)}
    for _ in range(n * producers):
        p, i = await asyncio.wait_for(bridge.get(), 10)
        seen[p].append(i)
        assert len(bridge) <= 3
    for t in threads:
        t.join(10)
    assert all(v == list(range(n)) for v in seen.values())
    assert bridge.dropped == 0


async def test_drop_oldest_keeps_the_newest_and_counts() -> None:
    bridge: Bridge[int] = Bridge(asyncio.get_running_loop(), policy="drop_oldest", maxsize=5)
    t = threading.Thread(target=_fill, args=(bridge, 100))
    t.start()
    t.join(10)
    assert bridge.dropped == 95
    assert bridge.get_nowait_batch(100) == [95, 96, 97, 98, 99]


async def test_close_drains_then_ends_and_unblocks_a_waiting_producer() -> None:
    bridge: Bridge[int] = Bridge(asyncio.get_running_loop(), policy="block", maxsize=1)
    bridge.put(1)
    t = threading.Thread(target=bridge.put, args=(2,))  # blocks: the bridge is full
    t.start()
    bridge.close()
    t.join(5)
    assert not t.is_alive()
    assert await bridge.get() == 1
    with pytest.raises(EOFError):
        await bridge.get()
    batches = [b async for b in bridge.batches()]
    assert batches == []


async def test_wakeups_are_coalesced() -> None:
    loop = asyncio.get_running_loop()
    calls = 0
    original = loop.call_soon_threadsafe

    def counting(*args: object, **kw: object) -> object:
        nonlocal calls
        calls += 1
        return original(*args, **kw)  # type: ignore[arg-type]

    loop.call_soon_threadsafe = counting  # type: ignore[method-assign,assignment]
    try:
        bridge: Bridge[int] = Bridge(loop, policy="block", maxsize=10_000)
        t = threading.Thread(target=_fill, args=(bridge, 1000))
        t.start()
        t.join(10)
        got = [b async for b in _take(bridge, 1000)]
    finally:
        del loop.call_soon_threadsafe
    assert got == list(range(1000))
    assert calls < 10  # one wake-up per burst, not one per item


def _fill(bridge: Bridge[int], n: int) -> None:
    for i in range(n):
        bridge.put(i)


async def _take(bridge: Bridge[int], n: int):  # type: ignore[no-untyped-def]
    for _ in range(n):
        yield await bridge.get()


def test_bad_arguments() -> None:
    loop = asyncio.new_event_loop()
    try:
        with pytest.raises(ValueError, match="maxsize"):
            Bridge(loop, policy="block", maxsize=0)
        with pytest.raises(ValueError, match="policy"):
            Bridge(loop, policy="newest", maxsize=1)  # type: ignore[arg-type]
    finally:
        loop.close()


async def test_put_many_keeps_order_bounds_and_policies() -> None:
    loop = asyncio.get_running_loop()
    dropping: Bridge[int] = Bridge(loop, policy="drop_oldest", maxsize=4)
    dropping.put_many([1, 2, 3])
    dropping.put_many([4, 5, 6])
    assert dropping.get_nowait_batch(10) == [3, 4, 5, 6]
    assert dropping.dropped == 2
    blocking: Bridge[int] = Bridge(loop, policy="block", maxsize=3)

    def produce() -> None:
        for i in range(0, 50, 5):
            blocking.put_many(list(range(i, i + 5)))

    t = threading.Thread(target=produce)
    t.start()
    got = [await asyncio.wait_for(blocking.get(), 10) for _ in range(50)]
    t.join(10)
    assert got == list(range(50))
    assert blocking.dropped == 0
