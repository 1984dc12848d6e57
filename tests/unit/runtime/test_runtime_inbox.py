"""The inbox of a consumer thread (the world's and the agents' cycle threads): nothing dropped,
order kept per producer, a full inbox holds its producers, ``force`` never waits, close."""

from __future__ import annotations

import threading
import time

import pytest

from services.runtime.inbox import Inbox


def test_every_item_arrives_in_order_per_producer_and_the_bound_holds() -> None:
    inbox: Inbox[tuple[int, int]] = Inbox(maxsize=3)
    n, producers = 3000, 3

    def produce(p: int) -> None:
        for i in range(n):
            inbox.put((p, i))

    threads = [threading.Thread(target=produce, args=(p,)) for p in range(producers)]
    for t in threads:
        t.start()
    seen: dict[int, list[int]] = {p: [] for p in range(producers)}
    for _ in range(n * producers):
        item = inbox.get(10.0)
        assert item is not None
        seen[item[0]].append(item[1])
        # Producers that passed the size check together may each add one: the bound is soft by
        # at most one item per producer, never unbounded.
        assert len(inbox) <= 3 + producers
    for t in threads:
        t.join(10)
    assert all(v == list(range(n)) for v in seen.values())
    assert inbox.get(0.0) is None


def test_get_returns_none_once_its_timeout_passes() -> None:
    inbox: Inbox[int] = Inbox(maxsize=1)
    t0 = time.monotonic()
    assert inbox.get(0.05) is None
    assert time.monotonic() - t0 >= 0.04


def test_a_full_inbox_holds_its_producer_until_an_item_is_taken() -> None:
    inbox: Inbox[int] = Inbox(maxsize=1)
    inbox.put(1)
    put_done = threading.Event()

    def produce() -> None:
        inbox.put(2)
        put_done.set()

    t = threading.Thread(target=produce)
    t.start()
    assert not put_done.wait(0.2)  # held: the inbox is full
    assert inbox.get(1.0) == 1
    assert put_done.wait(2.0)
    assert inbox.get(1.0) == 2
    t.join(2.0)


def test_force_appends_to_a_full_inbox_without_waiting() -> None:
    inbox: Inbox[int] = Inbox(maxsize=1)
    inbox.put(1)
    inbox.put(2, force=True)  # the loop's own items (a robot lost, stop) never wait
    assert [inbox.get(0.1), inbox.get(0.1)] == [1, 2]


def test_close_releases_a_waiting_producer_and_discards_later_items() -> None:
    inbox: Inbox[int] = Inbox(maxsize=1)
    inbox.put(1)
    t = threading.Thread(target=inbox.put, args=(2,))
    t.start()
    time.sleep(0.05)
    inbox.close()
    t.join(2.0)
    assert not t.is_alive()  # let go: a Zenoh callback thread must not hang at a run's end
    inbox.put(3)
    assert inbox.get(0.05) == 1
    assert inbox.get(0.05) is None  # 2 came after the close released it, 3 after the close


def test_a_bad_size_is_refused() -> None:
    with pytest.raises(ValueError, match="maxsize"):
        Inbox(maxsize=0)
