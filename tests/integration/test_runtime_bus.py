"""The asyncio adapter over real Zenoh sessions on loopback (two sessions, peer to peer)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import pytest
from conftest import bus_settings, free_port

from protocol import Command, ErrorReply, ProtocolError, RobotPose, decode
from services.runtime import Bus, IncomingQuery, MembershipEvent

pytestmark = pytest.mark.integration

ROOT = "cpt"


@pytest.fixture
async def pair() -> AsyncIterator[tuple[Bus, Bus]]:
    """Two peer sessions: ``a`` listens on a free port, ``b`` connects to it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    async with (
        Bus(bus_settings(listen=(endpoint,))) as a,
        Bus(bus_settings(endpoint)) as b,
    ):
        yield a, b


async def test_publish_subscribe_messages_in_order(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    key = a.keys.cmd("r1", 2)
    async with a.subscribe(a.keys.cmd("r1", "*"), policy="block", maxsize=16) as sub:
        await b.wait_subscribers(key, timeout_s=5)
        sent = [Command(run="r1", robot=2, k=k, v_m_s=0.1, omega_rad_s=0.0) for k in range(500)]
        for m in sent:
            await b.publish(key, m)
        got: list[Command] = [
            decode(s.payload, expect=[Command]) for s in [await sub.get(5) for _ in sent]
        ]
        assert got == sent
        assert sub.dropped == 0


async def test_block_policy_never_drops_with_a_slow_consumer(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    key = a.keys.diag("flood")
    n = 5000
    async with a.subscribe(key, policy="block", maxsize=4) as sub:
        await b.wait_subscribers(key, timeout_s=5)

        async def produce() -> None:
            pub = b.publisher(key)
            with pub:
                for i in range(n):
                    await pub.publish(i.to_bytes(4, "big"))

        producer = asyncio.create_task(produce())
        received = []
        async for s in sub:
            received.append(int.from_bytes(s.payload, "big"))
            if len(received) % 500 == 0:
                await asyncio.sleep(0.01)  # a slow consumer: the queue of 4 overflows constantly
            if len(received) == n:
                break
        await producer
        assert received == list(range(n))
        assert sub.dropped == 0


async def test_drop_oldest_keeps_the_newest(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    key = a.keys.diag("poses")
    n = 2000
    async with a.subscribe(key, policy="drop_oldest", maxsize=8) as sub:
        await b.wait_subscribers(key, timeout_s=5)
        for i in range(n):
            await b.publish(key, RobotPose(robot=1, x=1.0, y=1.0, theta=i / 1000), reliable=False)
        await b.publish(key, b"end")
        # the consumer was not reading: the oldest were dropped, the newest kept, in order
        kept: list[int] = []
        while (s := await sub.get(5)).payload != b"end":
            kept.append(round(decode(s.payload, expect=[RobotPose]).theta * 1000))
        assert sub.dropped > 0
        assert sub.received == n + 1
        assert sub.dropped + len(kept) == n
        assert kept == sorted(kept)
        assert kept[-1] == n - 1


async def test_query_collects_every_reply_from_several_queryables(pair: tuple[Bus, Bus]) -> None:
    a, b = pair

    def handler(name: str):  # type: ignore[no-untyped-def]
        async def h(q: IncomingQuery) -> None:
            await asyncio.sleep(0.01)
            # two replies on the same key: consolidation NONE keeps both
            q.reply(a.keys.diag("q", name), name.encode() + b"-1")
            q.reply(a.keys.diag("q", name), name.encode() + b"-2")

        return h

    async with (
        a.queryable(a.keys.diag("q", "x"), handler("x")),
        a.queryable(a.keys.diag("q", "y"), handler("y")),
        b.queryable(b.keys.diag("q", "z"), handler("z")),
    ):
        await b.wait_queryables(b.keys.diag("q", "x"), timeout_s=5)
        await b.wait_queryables(b.keys.diag("q", "y"), timeout_s=5)
        replies = await b.query(b.keys.diag("q", "*"), timeout_s=5)
        assert all(r.ok for r in replies)
        assert sorted(r.payload for r in replies) == [
            b"x-1",
            b"x-2",
            b"y-1",
            b"y-2",
            b"z-1",
            b"z-2",
        ]


async def test_query_parameters_and_payload_reach_the_handler(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    seen: list[tuple[dict[str, str], bytes | None]] = []

    async def h(q: IncomingQuery) -> None:
        seen.append((q.parameters, q.payload))
        q.reply(q.key, b"ok")

    key = a.keys.vt_near("db1", "r0")
    async with a.queryable(key, h):
        await b.wait_queryables(key, timeout_s=5)
        replies = await b.query(key, parameters={"x": 1.5, "y": 2, "r": 0.3}, payload=b"body")
    assert [r.payload for r in replies] == [b"ok"]
    assert seen == [({"x": "1.5", "y": "2", "r": "0.3"}, b"body")]


async def test_no_queryable_gives_no_replies_at_once(pair: tuple[Bus, Bus]) -> None:
    _, b = pair
    assert await b.query(b.keys.diag("nobody", "home"), timeout_s=5) == []


async def test_handler_errors_become_error_replies(pair: tuple[Bus, Bus]) -> None:
    a, b = pair

    async def bad_input(q: IncomingQuery) -> None:
        raise ProtocolError("bad_args", "x is missing")

    async def crash(q: IncomingQuery) -> None:
        raise RuntimeError("boom")

    k1, k2 = a.keys.diag("err", "proto"), a.keys.diag("err", "crash")
    async with a.queryable(k1, bad_input), a.queryable(k2, crash):
        await b.wait_queryables(k1, timeout_s=5)
        await b.wait_queryables(k2, timeout_s=5)
        (r1,) = await b.query(k1, timeout_s=5)
        (r2,) = await b.query(k2, timeout_s=5)
        # the queryable survives its handler's failures
        (r3,) = await b.query(k2, timeout_s=5)
    assert not r1.ok
    e1 = decode(r1.payload, expect=[ErrorReply])
    assert (e1.code, e1.message) == ("bad_args", "x is missing")
    assert not r2.ok
    assert decode(r2.payload, expect=[ErrorReply]).code == "internal"
    assert "boom" in decode(r2.payload, expect=[ErrorReply]).message
    assert not r3.ok


async def test_slow_queryable_times_out_with_a_timeout_reply(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    release = asyncio.Event()

    async def slow(q: IncomingQuery) -> None:
        await release.wait()

    key = a.keys.diag("slow")
    async with a.queryable(key, slow):
        await b.wait_queryables(key, timeout_s=5)
        replies = await b.query(key, timeout_s=0.3)
        release.set()
    assert [r.is_timeout for r in replies] == [True]


async def test_membership_join_and_leave(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    k1, k2 = a.keys.alive("robot_agent", 1), a.keys.alive("robot_agent", 2)
    early = a.token(k1)  # alive before the view exists: must be found by its snapshot
    try:
        async with b.membership(b.keys.alive_all("robot_agent")) as view:
            # b opened a moment ago and may still be learning a's declarations; without the
            # snapshot (the subscriber has no history) k1 would never appear at all
            await view.wait_alive(k1, timeout_s=5)
            assert view.alive == {k1}
            events = view.events()
            nxt = asyncio.ensure_future(anext(events))
            with a.token(k2):
                assert await asyncio.wait_for(nxt, 5) == MembershipEvent("join", k2)
                assert view.alive == {k1, k2}
            assert await asyncio.wait_for(anext(events), 5) == MembershipEvent("leave", k2)
            early.close()
            await view.wait_gone(k1, timeout_s=5)
            assert view.alive == set()
            assert await b.alive(b.keys.alive_all()) == set()
            await events.aclose()
    finally:
        early.close()


async def test_wait_subscribers_says_what_it_waited_for(pair: tuple[Bus, Bus]) -> None:
    _, b = pair
    with pytest.raises(TimeoutError, match="subscriber of cpt/v1/diag/none"):
        await b.wait_subscribers(b.keys.diag("none"), timeout_s=0.2)


async def test_client_without_router_fails_with_advice() -> None:
    settings = bus_settings(f"tcp/127.0.0.1:{free_port()}", mode="client")
    with pytest.raises(ConnectionError, match="is a router running"):
        async with Bus(settings):
            pass
